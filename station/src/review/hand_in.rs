//! The hand-in files of a reviewed session, from what the station holds at the moment shown:
//! the GeoTIFF map with the path and numbered victims, the victim report (HTML and CSV) and the
//! coloured cloud with its planes. The agent's recording gives more (`agent export`: the
//! trajectory with its times and a Foxglove file); a station's session has no laser scans.

use agent::commands::export::{ExportOptions, write};
use agent::geom::{Pose2, Pose3};
use agent::mission::{Mission, MissionKeyframe};
use agent::sense::{ArmState, CameraIntrinsics, RgbdFrame};
use agent::slam::grid::OccupancyGrid;
use anyhow::{Context, Result};
use proto::tiles::{TILE_SIDE, dequantise};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::state::Mirror;

/// What the agent's map holds at most (log-odds), as quantised tiles can carry it.
const CLAMP: f32 = 12.7;

/// The folder the files of the session `session` go to: `<stem>-hand-in` beside it.
pub fn folder_for(session: &Path) -> PathBuf {
    let stem = session
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "session".into());
    session.with_file_name(format!("{stem}-hand-in"))
}

/// What `mirror` holds as the export's mission: the map from its tiles, the path, the
/// landmarks, and the keyframes decoded where their newest poses put them.
pub fn mission(mirror: &Mirror) -> Result<Mission> {
    let map = mirror.map_info.as_ref().map(|info| {
        let mut grid = OccupancyGrid::new(info.resolution);
        let side = TILE_SIDE as i32;
        for (key, (_, cells)) in &mirror.tiles {
            for (k, &cell) in cells.iter().enumerate() {
                if cell != 0 {
                    let at = (
                        key.x * side + k as i32 % side,
                        key.y * side + k as i32 / side,
                    );
                    grid.add(at, dequantise(cell), CLAMP);
                }
            }
        }
        grid
    });
    let mut keyframes = Vec::new();
    for (id, k) in &mirror.keyframes {
        let h = &k.header;
        let depth = k
            .depth()
            .with_context(|| format!("keyframe {id}: its depth"))?;
        let colour = k
            .colour()
            .with_context(|| format!("keyframe {id}: its colour"))?;
        let i = &h.intrinsics;
        let pixels = i.width as usize * i.height as usize;
        if depth.len() != pixels || colour.len() != 3 * pixels {
            anyhow::bail!(
                "keyframe {id}: its images do not match its {}×{} pixels",
                i.width,
                i.height
            );
        }
        keyframes.push(MissionKeyframe {
            id: *id,
            frame: Box::new(RgbdFrame {
                time: h.stamp,
                intrinsics: CameraIntrinsics {
                    width: i.width,
                    height: i.height,
                    fx: i.fx,
                    fy: i.fy,
                    cx: i.cx,
                    cy: i.cy,
                },
                depth: depth
                    .iter()
                    .map(|&d| (f64::from(d) * h.depth_scale) as f32)
                    .collect(),
                rgb: colour.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                arm: ArmState {
                    time: h.stamp,
                    joints: [0.0; 4],
                },
            }),
            // The station knows the camera's pose in the map only: it stands in for the mount,
            // on a robot at the map's origin.
            camera_in_base: Pose3::from(h.camera_pose),
            robot: Pose2::default(),
            scan: None,
        });
    }
    Ok(Mission {
        map,
        // The station keeps the path's points, not their times.
        trajectory: mirror
            .path
            .iter()
            .map(|p| {
                (
                    0.0,
                    Pose2 {
                        x: p[0],
                        y: p[1],
                        theta: 0.0,
                    },
                )
            })
            .collect(),
        scans: Vec::new(),
        landmarks: mirror.landmarks.values().cloned().collect(),
        keyframes,
        start_time: 0.0,
        end_time: mirror.pose.as_ref().map_or(0.0, |p| p.stamp),
    })
}

/// Writes the hand-in files of `mirror` (of the session `session`) into `folder`; each file
/// written, with what it holds.
pub fn export(mirror: &Mirror, session: &Path, folder: &Path) -> Result<Vec<(PathBuf, String)>> {
    let mission = mission(mirror)?;
    let title = format!("Victims of {}", session.display());
    let all = ExportOptions::hand_in(session, folder);
    let options = ExportOptions {
        geotiff: mission.map.as_ref().and(all.geotiff),
        map: mission.map.as_ref().and(all.map),
        trajectory: None,
        foxglove: None,
        ..all
    };
    write(&mission, &options, &title)
}

/// An export running on its own thread (fusing the clouds takes seconds), and its outcome.
#[derive(Clone, Default)]
pub struct ExportJob {
    /// None while it runs; then what it wrote, or why it failed.
    pub outcome: Arc<Mutex<Option<Result<String, String>>>>,
}

impl ExportJob {
    /// Starts exporting a copy of `mirror`, of the session `session`, into `folder`.
    pub fn start(mirror: Mirror, session: PathBuf, folder: PathBuf) -> Self {
        let job = Self::default();
        let outcome = job.outcome.clone();
        std::thread::spawn(move || {
            // A panic must still end the job, or the button would wait for ever.
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                export(&mirror, &session, &folder)
            }));
            let result = run
                .unwrap_or_else(|_| Err(anyhow::anyhow!("the export stopped on an internal error")))
                .map(|written| format!("wrote {} files into {}", written.len(), folder.display()))
                .map_err(|e| format!("{e:#}"));
            if let Ok(mut slot) = outcome.lock() {
                *slot = Some(result);
            }
        });
        job
    }

    /// What it came to, once done.
    pub fn outcome(&self) -> Option<Result<String, String>> {
        self.outcome.lock().ok().and_then(|o| o.clone())
    }
}
