//! `agent export`: a run's hand-in files from its recording. The recording is replayed through
//! the robot's pipeline (as `agent replay` does) to get what the run ended with, then each file
//! asked for is written from that: the GeoTIFF map, the victim report, the coloured cloud and
//! its planes, the map_server map, the trajectory and a Foxglove-ready MCAP.

use super::recon::{plane_polygons, planes_path};
use super::replay::{ReplayReport, rerun};
use crate::export::map_picture::{self, MapPicture, MapStyle, VictimMark};
use crate::export::{foxglove, geotiff, victims};
use crate::mission::Mission;
use crate::recon::cloud::VoxelCloud;
use crate::recon::fuse::{KEPT_CLOUDS, ReconConfig, Reconstruction};
use crate::recon::ply;
use crate::robot_loop::LoopSettings;
use crate::robot_loop::reconstruction::add_robot_keyframe;
use anyhow::{Context, Result, bail, ensure};
use glam::{DVec2, DVec3};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What to export and where.
#[derive(Clone, Debug, Default)]
pub struct ExportOptions {
    /// The recording (`agent serve --record`).
    pub recording: PathBuf,
    /// The settings it was recorded with (`agent serve --settings`).
    pub settings: Option<PathBuf>,
    /// The map as a GeoTIFF.
    pub geotiff: Option<PathBuf>,
    /// Victim reports: `.html` or `.csv`, by extension.
    pub victims: Vec<PathBuf>,
    /// The coloured cloud (PLY); the planes go beside it as `<stem>_planes.ply`.
    pub ply: Option<PathBuf>,
    /// Voxel size of the cloud (m).
    pub voxel: f64,
    /// The map as map_server YAML + PGM.
    pub map: Option<PathBuf>,
    /// The trajectory (`timestamp x y theta`).
    pub trajectory: Option<PathBuf>,
    /// The run for Foxglove (MCAP).
    pub foxglove: Option<PathBuf>,
}

impl ExportOptions {
    /// Every hand-in file of `recording`, into `folder` under fixed names.
    pub fn hand_in(recording: &Path, folder: &Path) -> Self {
        Self {
            recording: recording.to_path_buf(),
            settings: None,
            geotiff: Some(folder.join("map.tif")),
            victims: vec![folder.join("victims.html"), folder.join("victims.csv")],
            ply: Some(folder.join("cloud.ply")),
            voxel: 0.02,
            map: Some(folder.join("map.yaml")),
            trajectory: Some(folder.join("trajectory.txt")),
            foxglove: Some(folder.join("foxglove.mcap")),
        }
    }
}

/// What an export did.
#[derive(Clone, Debug)]
pub struct ExportSummary {
    /// How the replay went.
    pub replay: ReplayReport,
    /// Victims in the report.
    pub victims: usize,
    /// Keyframes in the cloud.
    pub keyframes: usize,
    /// Each file written, with what it holds.
    pub written: Vec<(PathBuf, String)>,
}

impl std::fmt::Display for ExportSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}", self.replay)?;
        for (path, what) in &self.written {
            writeln!(f, "wrote {}: {what}", path.display())?;
        }
        write!(
            f,
            "{} victim(s), {} keyframe(s)",
            self.victims, self.keyframes
        )
    }
}

/// Which report format a path asks for.
fn report_kind(path: &Path) -> Result<&'static str> {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("html") | Some("htm") => Ok("html"),
        Some("csv") => Ok("csv"),
        _ => bail!(
            "--victims {}: name a report ending in .html or .csv",
            path.display()
        ),
    }
}

fn create_parent(path: &Path) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot make the folder {}", parent.display()))?;
    }
    Ok(())
}

/// The map drawn with the path and numbered victims (None without a map).
pub fn picture(mission: &Mission) -> Result<Option<MapPicture>> {
    let Some(map) = mission.map.as_ref() else {
        return Ok(None);
    };
    let path: Vec<_> = mission.trajectory.iter().map(|t| t.1).collect();
    let marks: Vec<VictimMark> = victims::victims(&mission.landmarks)
        .into_iter()
        .map(|l| VictimMark {
            number: l.id,
            position: DVec2::new(l.position.x, l.position.y),
        })
        .collect();
    map_picture::draw(map, &path, &marks, &MapStyle::default())
        .map(Some)
        .map_err(|e| anyhow::anyhow!("cannot draw the map: {e}"))
}

/// The keyframes fused as on the robot (ICP against the floor, the scan taken with each and the
/// keyframes before it), into one cloud
/// of `voxel` metres and the reconstruction that holds their planes.
pub fn fuse(mission: &Mission, voxel: f64) -> (VoxelCloud, Reconstruction) {
    let mut reconstruction = Reconstruction::new(ReconConfig::default(), Some((DVec3::Z, 0.0)));
    let mut cloud = VoxelCloud::new(voxel);
    for k in &mission.keyframes {
        let done = add_robot_keyframe(
            &mut reconstruction,
            k.id,
            &k.frame,
            k.robot,
            k.camera_in_base,
            k.scan.as_ref(),
        );
        cloud.add_cloud(&done.cloud, &done.rgb, &done.camera);
        reconstruction.thin_clouds(KEPT_CLOUDS);
    }
    (cloud, reconstruction)
}

/// Runs the export: replays the recording, then writes the files.
pub fn run(options: &ExportOptions) -> Result<ExportSummary> {
    check(options)?;
    let settings = match &options.settings {
        Some(path) => LoopSettings::load(path)?,
        None => LoopSettings::default(),
    };
    let (replay, mission) = rerun(&options.recording, &settings, options.foxglove.is_some())
        .with_context(|| format!("cannot replay {}", options.recording.display()))?;
    let title = format!("Victims of {}", options.recording.display());
    let written = write(&mission, options, &title)?;
    Ok(ExportSummary {
        replay,
        victims: victims::victims(&mission.landmarks).len(),
        keyframes: mission.keyframes.len(),
        written,
    })
}

/// Checks what can be checked before the (long) replay: names and numbers.
pub fn check(options: &ExportOptions) -> Result<()> {
    for path in &options.victims {
        report_kind(path)?;
    }
    ensure!(
        options.voxel > 0.0 && options.voxel.is_finite(),
        "--voxel {}: the voxel size must be a positive number of metres",
        options.voxel
    );
    Ok(())
}

/// Writes the files `options` asks for from `mission` (the recording and settings of
/// `options` are not read); each file written, with what it holds.
pub fn write(
    mission: &Mission,
    options: &ExportOptions,
    title: &str,
) -> Result<Vec<(PathBuf, String)>> {
    check(options)?;
    let source = options.recording.display();
    let mut written = Vec::new();
    let needs_map = options.geotiff.is_some() || options.map.is_some();
    if needs_map && mission.map.is_none() {
        bail!(
            "{source}: SLAM never updated its map (too short, or no scans): there is no map to export"
        );
    }
    let picture = if needs_map || !options.victims.is_empty() {
        picture(mission)?
    } else {
        None
    };
    if let (Some(path), Some(picture)) = (&options.geotiff, &picture) {
        create_parent(path)?;
        let bytes = geotiff::encode(&picture.geo_raster())
            .with_context(|| format!("cannot encode {}", path.display()))?;
        crate::files::write(path, bytes)?;
        written.push((
            path.clone(),
            format!(
                "GeoTIFF {}×{} px at {:.4} m/px, top-left corner ({:.2}, {:.2}) m",
                picture.canvas.width,
                picture.canvas.height,
                picture.pixel_size,
                picture.top_left.x,
                picture.top_left.y
            ),
        ));
    }
    for path in &options.victims {
        create_parent(path)?;
        let entries = victims::write_images(
            path,
            &mission.landmarks,
            &mission.keyframes,
            picture.as_ref(),
        )?;
        let text = match report_kind(path)? {
            "html" => victims::html(title, &entries, mission.start_time),
            _ => victims::csv(&entries, mission.start_time),
        };
        crate::files::write(path, text)?;
        written.push((
            path.clone(),
            format!(
                "{} victim(s), images in {}",
                entries.len(),
                victims::files_folder(path).display()
            ),
        ));
    }
    if let Some(path) = &options.map {
        create_parent(path)?;
        let map = mission.map.as_ref().expect("checked above");
        map.write_map_server(path)
            .with_context(|| format!("cannot write the map {}", path.display()))?;
        written.push((path.clone(), "map_server YAML and PGM".into()));
    }
    if let Some(path) = &options.trajectory {
        create_parent(path)?;
        let mut out = crate::files::AtomicFile::create(path)?;
        writeln!(
            out,
            "# timestamp x y theta (map frame; one line per scan SLAM took)"
        )?;
        for (t, p) in &mission.trajectory {
            writeln!(out, "{t:.6} {:.6} {:.6} {:.6}", p.x, p.y, p.theta)?;
        }
        out.commit()?;
        written.push((path.clone(), format!("{} poses", mission.trajectory.len())));
    }
    if let Some(path) = &options.ply {
        create_parent(path)?;
        let (cloud, reconstruction) = fuse(mission, options.voxel);
        let (planes, _) = reconstruction.world_planes();
        ply::write_points(path, &cloud.points())?;
        let planes_file = planes_path(path);
        ply::write_polygons(&planes_file, &plane_polygons(&planes))?;
        written.push((
            path.clone(),
            format!(
                "{} points from {} keyframes",
                cloud.len(),
                mission.keyframes.len()
            ),
        ));
        written.push((planes_file, format!("{} planes as a mesh", planes.len())));
    }
    if let Some(path) = &options.foxglove {
        create_parent(path)?;
        let messages = foxglove::write(mission, path)?;
        written.push((
            path.clone(),
            format!(
                "{messages} messages on {} channels",
                foxglove::CHANNELS.len()
            ),
        ));
    }
    Ok(written)
}
