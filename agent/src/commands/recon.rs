//! `agent recon`: fuses a folder of RGB-D frames with their poses into one coloured cloud and a
//! set of named planes, and, for the simulator's frames, scores it against ground truth.

use crate::recon::classify::PlaneLabel;
use crate::recon::frames::{LoadOptions, load};
use crate::recon::fuse::{FrameInput, ReconConfig, Reconstruction, WorldPlane, estimate_floor};
use crate::recon::icp::{KeyframeSurface, overlap_residual};
use crate::recon::icp::{SCAN_HEIGHTS, ScanWalls};
use crate::recon::ply;
use crate::recon::truth::{TruthReport, evaluate};
use anyhow::{Context, Result};
use glam::DVec3;
use serde::Serialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// What to do.
#[derive(Clone, Debug)]
pub struct ReconOptions {
    /// Frames and how to read them.
    pub frames: PathBuf,
    /// Reading options.
    pub load: LoadOptions,
    /// Coloured cloud out (PLY); the planes go beside it as `<stem>_planes.ply`.
    pub ply: Option<PathBuf>,
    /// Planes out (JSON).
    pub planes: Option<PathBuf>,
    /// Segmentation pictures out (PNG; frames after the first get `-N` before the extension).
    pub png: Option<PathBuf>,
    /// Voxel size of the exported cloud (m).
    pub voxel: f64,
    /// Skip ICP (placement by the given poses only).
    pub no_icp: bool,
    /// A 2D laser map (map_server YAML) whose walls ICP aligns to, in the SLAM trajectory's
    /// frame (or the frames' world, without one).
    pub map: Option<PathBuf>,
    /// For the simulator's frames: the 2D map made from the recording's scans at their true
    /// poses (`../laser.clf`, `../truth.txt`), an undistorted SLAM map.
    pub true_map: bool,
}

/// One plane as written to the planes file.
#[derive(Serialize)]
struct PlaneRecord {
    id: usize,
    label: PlaneLabel,
    normal: [f64; 3],
    offset: f64,
    centroid: [f64; 3],
    hull: Vec<[f64; 3]>,
    area_m2: f64,
    tilt_deg: f64,
    height_m: f64,
    slope_deg: Option<f64>,
    step_height_m: Option<f64>,
    staircase: Option<usize>,
    keyframes: Vec<u64>,
}

/// What a run found and measured.
#[derive(Debug, Serialize)]
pub struct ReconSummary {
    /// Frames fused.
    pub frames: usize,
    /// How they were placed.
    pub placement: String,
    /// Up and the floor's height along it.
    pub up: [f64; 3],
    /// (m)
    pub floor_height: f64,
    /// Whether up came from the data (no IMU).
    pub up_from_data: bool,
    /// Mean point-to-plane distance between overlapping frames as placed (m) ...
    pub overlap_before: Option<f64>,
    /// ... and after ICP (m).
    pub overlap_after: Option<f64>,
    /// Overlapping pairs measured.
    pub overlap_pairs: usize,
    /// Planes in the world, merged.
    pub planes: Vec<(String, f64, f64)>,
    /// Staircases found.
    pub staircases: usize,
    /// Points exported.
    pub cloud_points: usize,
    /// Ground-truth scores, for simulated frames.
    pub truth: Option<TruthReport>,
    /// Seconds spent segmenting, per frame (median).
    pub segment_seconds: f64,
    /// Seconds spent in ICP, per frame (median).
    pub icp_seconds: f64,
}

impl fmt::Display for ReconSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "frames: {} ({})", self.frames, self.placement)?;
        writeln!(
            f,
            "up: ({:.3}, {:.3}, {:.3}){}, floor at {:.3} m",
            self.up[0],
            self.up[1],
            self.up[2],
            if self.up_from_data {
                " from the floor in the data"
            } else {
                " (gravity)"
            },
            self.floor_height
        )?;
        if let (Some(b), Some(a)) = (self.overlap_before, self.overlap_after) {
            writeln!(
                f,
                "residual between overlapping frames ({} pairs): {:.1} mm as placed, {:.1} mm after ICP",
                self.overlap_pairs,
                b * 1000.0,
                a * 1000.0
            )?;
        }
        writeln!(
            f,
            "per frame (median): segmentation {:.1} ms, ICP {:.1} ms",
            self.segment_seconds * 1000.0,
            self.icp_seconds * 1000.0
        )?;
        writeln!(
            f,
            "planes: {} ({} staircases); cloud: {} points",
            self.planes.len(),
            self.staircases,
            self.cloud_points
        )?;
        for (label, area, tilt) in &self.planes {
            writeln!(f, "  {label:<10} {area:>7.2} m²  tilt {tilt:>5.1}°")?;
        }
        if let Some(t) = &self.truth {
            writeln!(
                f,
                "ground truth over {} keyframes, {} points: mean distance to the true surfaces {:.1} mm as placed, {:.1} mm after ICP ({:.1} mm at the true camera poses: the depth noise)",
                t.keyframes,
                t.points,
                t.distance_before * 1000.0,
                t.distance_after * 1000.0,
                t.distance_floor * 1000.0
            )?;
            writeln!(
                f,
                "camera pose error: {:.1} mm, {:.2}° as placed; {:.1} mm, {:.2}° after ICP",
                t.camera_before * 1000.0,
                t.turn_before.to_degrees(),
                t.camera_after * 1000.0,
                t.turn_after.to_degrees()
            )?;
            writeln!(
                f,
                "recall of true planes over {} m²: {}/{} = {:.1} %",
                crate::recon::truth::RECALL_AREA,
                t.recalled,
                t.true_planes,
                100.0 * t.recall()
            )?;
            writeln!(
                f,
                "labels right: {}/{} = {:.1} %",
                t.labels_right,
                t.labelled,
                100.0 * t.label_accuracy()
            )?;
            for (truth, found, n) in t.confusions.iter().take(6) {
                writeln!(f, "  {n} × {truth} taken for {found}")?;
            }
        }
        Ok(())
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `agent recon`.
pub fn run(options: &ReconOptions) -> Result<ReconSummary> {
    let set = load(&options.frames, &options.load)?;
    let config = ReconConfig::default();
    let mut reconstruction = Reconstruction::new(config.clone(), set.up.map(|up| (up, 0.0)));
    let up_from_data = set.up.is_none();
    if up_from_data {
        // Without gravity, the floor is found from every frame's planes as placed.
        let mut planes = Vec::new();
        let mut cameras = Vec::new();
        for frame in &set.frames {
            let (_, s) = reconstruction.segment_frame(&frame.depth, &frame.rgb, &frame.intrinsics);
            planes.extend(s.planes.iter().map(|p| p.transformed(&frame.camera)));
            cameras.push((
                frame.camera.transform_vector(DVec3::NEG_Y),
                frame.camera.translation,
            ));
        }
        if let Some(floor) = estimate_floor(&planes, &cameras, &config.classify) {
            reconstruction.set_floor(floor);
        } else {
            eprintln!("no floor found in the frames: up is taken as the world's +z");
        }
    }
    let map = match &options.map {
        Some(path) => {
            let m = crate::sense::sim::world::read_map_server(path)
                .with_context(|| format!("cannot read the map {}", path.display()))?;
            Some(crate::slam::grid::OccupancyGrid::from_map_server(&m, 3.0))
        }
        None if options.true_map => Some(map_from_truth(&options.frames)?),
        None => None,
    };
    let map_frame = set.map_frame.unwrap_or_default();
    let mut segment_seconds = Vec::new();
    let mut icp_seconds = Vec::new();
    for (i, frame) in set.frames.iter().enumerate() {
        let scan = frame.laser.as_ref().map(|(scan, laser)| {
            let base = frame.robot.map_or(0.0, |r| r.translation.z);
            ScanWalls::from_scan(scan, *laser, (base + SCAN_HEIGHTS.0, base + SCAN_HEIGHTS.1))
        });
        let k = reconstruction.add(
            i as u64 + 1,
            FrameInput {
                depth: &frame.depth,
                rgb: &frame.rgb,
                intrinsics: &frame.intrinsics,
                placed: frame.camera,
                scan: scan.as_ref(),
            },
            map.as_ref().map(|m| (m, map_frame)),
            !options.no_icp,
        );
        segment_seconds.push(k.segment_seconds);
        icp_seconds.push(k.icp_seconds);
    }
    let (overlap_before, overlap_after, overlap_pairs) = overlaps(&reconstruction);
    let (planes, stairs) = reconstruction.world_planes();
    let cloud = reconstruction.cloud(options.voxel);
    if let Some(path) = &options.ply {
        ply::write_points(path, &cloud.points())?;
        ply::write_polygons(&planes_path(path), &plane_polygons(&planes))?;
    }
    if let Some(path) = &options.planes {
        write_planes(path, &planes)?;
    }
    if let Some(path) = &options.png {
        for (i, k) in reconstruction.keyframes().iter().enumerate() {
            let out = numbered(path, i);
            segmentation_picture(k)
                .save(&out)
                .with_context(|| format!("cannot write {}", out.display()))?;
        }
    }
    let (up, floor_height) = reconstruction.floor().unwrap_or((DVec3::Z, 0.0));
    Ok(ReconSummary {
        frames: set.frames.len(),
        placement: set.placement.clone(),
        up: up.to_array(),
        floor_height,
        up_from_data,
        overlap_before,
        overlap_after,
        overlap_pairs,
        planes: planes
            .iter()
            .map(|p| {
                (
                    p.class.label.name().to_string(),
                    p.plane.area,
                    p.class.tilt.to_degrees(),
                )
            })
            .collect(),
        staircases: stairs.len(),
        cloud_points: cloud.len(),
        truth: evaluate(&reconstruction, &set),
        segment_seconds: median(segment_seconds),
        icp_seconds: median(icp_seconds),
    })
}

/// The occupancy grid of a simulated recording's scans, each laid in at its true pose.
fn map_from_truth(frames: &Path) -> Result<crate::slam::grid::OccupancyGrid> {
    let scans = crate::recon::frames::read_scans(frames)?;
    anyhow::ensure!(
        !scans.is_empty(),
        "{}: --true-map needs the recording's ../laser.clf and ../truth.txt",
        frames.display()
    );
    let mut grid = crate::slam::grid::OccupancyGrid::new(0.05);
    let model = crate::slam::grid::LogOdds::default();
    for (_, (scan, mount, pose)) in &scans {
        crate::slam::fastslam::integrate_scan(
            &mut grid,
            scan,
            pose.compose(mount),
            scan.range_max,
            &model,
        );
    }
    Ok(grid)
}

/// Mean residual between each keyframe and the earlier ones it overlaps, as placed and as
/// refined.
fn overlaps(r: &Reconstruction) -> (Option<f64>, Option<f64>, usize) {
    let ks = r.keyframes();
    let (mut before, mut after, mut pairs) = (0.0, 0.0, 0);
    for (i, a) in ks.iter().enumerate() {
        for b in &ks[..i] {
            let surface = |camera| KeyframeSurface {
                cloud: &b.cloud,
                normals: &b.normals,
                intrinsics: &b.intrinsics,
                camera,
            };
            let n = &a.normals;
            let (placed, count) =
                overlap_residual(&a.cloud, n, &a.placed, surface(b.placed), 0.1, 4);
            let (refined, count_after) =
                overlap_residual(&a.cloud, n, &a.camera, surface(b.camera), 0.1, 4);
            // Frames that share less than a few hundred pairs do not overlap.
            if count >= 300 && count_after >= 300 {
                before += placed;
                after += refined;
                pairs += 1;
            }
        }
    }
    if pairs == 0 {
        return (None, None, 0);
    }
    (
        Some(before / pairs as f64),
        Some(after / pairs as f64),
        pairs,
    )
}

pub(crate) fn planes_path(ply: &Path) -> PathBuf {
    let stem = ply
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "cloud".into());
    ply.with_file_name(format!("{stem}_planes.ply"))
}

fn numbered(path: &Path, index: usize) -> PathBuf {
    if index == 0 {
        return path.to_path_buf();
    }
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let ext = path
        .extension()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "png".into());
    path.with_file_name(format!("{stem}-{}.{ext}", index + 1))
}

pub(crate) fn plane_polygons(planes: &[WorldPlane]) -> Vec<(Vec<DVec3>, [u8; 3])> {
    planes
        .iter()
        .map(|p| (p.plane.hull.clone(), p.class.label.colour()))
        .collect()
}

fn write_planes(path: &Path, planes: &[WorldPlane]) -> Result<()> {
    let records: Vec<PlaneRecord> = planes
        .iter()
        .enumerate()
        .map(|(id, p)| PlaneRecord {
            id,
            label: p.class.label,
            normal: p.plane.normal.to_array(),
            offset: p.plane.offset,
            centroid: p.plane.centroid.to_array(),
            hull: p.plane.hull.iter().map(|q| q.to_array()).collect(),
            area_m2: p.plane.area,
            tilt_deg: p.class.tilt.to_degrees(),
            height_m: p.class.height,
            slope_deg: p.class.slope.map(f64::to_degrees),
            step_height_m: p.class.step_height,
            staircase: p.class.staircase,
            keyframes: p.keyframes.clone(),
        })
        .collect();
    let text = serde_json::to_string_pretty(&records).context("cannot describe the planes")?;
    Ok(crate::files::write(path, text)?)
}

/// The frame's colour image with each plane's pixels tinted by a colour of its own, its
/// outline drawn over it.
fn segmentation_picture(k: &crate::recon::fuse::ReconKeyframe) -> image::RgbImage {
    let (w, h) = (k.cloud.width, k.cloud.height);
    let labels = &k.segmentation.labels;
    let palette = |l: u16| -> [u8; 3] {
        // Well-separated hues by the golden angle.
        let hue = (f64::from(l) * 137.508) % 360.0;
        let (r, g, b) = hsv(hue, 0.85, 0.95);
        [r, g, b]
    };
    image::RgbImage::from_fn(w as u32, h as u32, |u, v| {
        let i = v as usize * w + u as usize;
        let base = k.rgb[i];
        let l = labels[i];
        if l == 0 {
            // Unassigned pixels greyed, so that planes stand out.
            let grey = ((u16::from(base[0]) + u16::from(base[1]) + u16::from(base[2])) / 6) as u8;
            return image::Rgb([grey, grey, grey]);
        }
        let edge = [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)]
            .iter()
            .any(|&(du, dv)| {
                let (x, y) = (u as i64 + du, v as i64 + dv);
                x < 0
                    || y < 0
                    || x >= w as i64
                    || y >= h as i64
                    || labels[y as usize * w + x as usize] != l
            });
        let c = palette(l);
        if edge {
            return image::Rgb([255, 255, 255]);
        }
        image::Rgb(std::array::from_fn(|j| {
            ((u16::from(base[j]) * 2 + u16::from(c[j]) * 3) / 5) as u8
        }))
    })
}

fn hsv(h: f64, s: f64, v: f64) -> (u8, u8, u8) {
    let c = v * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let m = v - c;
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let to = |f: f64| ((f + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    (to(r), to(g), to(b))
}
