//! Worlds from ROS map_server occupancy images (PGM + YAML): every occupied cell becomes wall of
//! a given height, so any real floor plan can be driven in the simulator.

use super::file::{Located, SurfaceSpec, WorldError};
use super::{Solid, SolidKind, Surface};
use crate::geom::Pose2;
use glam::DVec2;
use serde::Deserialize;
use std::path::Path;

/// The `[occupancy_map]` section of a world file.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct OccupancyMapSpec {
    /// The map_server YAML file, relative to the world file.
    pub(crate) yaml: String,
    /// Height of the walls made from occupied cells (m).
    #[serde(default = "default_height")]
    pub(crate) wall_height: f64,
    /// Look of those walls.
    #[serde(default)]
    pub(crate) surface: Option<SurfaceSpec>,
}

fn default_height() -> f64 {
    1.0
}

/// The keys of a map_server YAML file.
#[derive(Debug)]
struct MapYaml {
    image: String,
    resolution: f64,
    origin: [f64; 3],
    negate: bool,
    occupied_thresh: f64,
    free_thresh: f64,
}

fn parse_yaml(text: &str, file: &str) -> Result<MapYaml, WorldError> {
    let mut image = None;
    let mut resolution = None;
    let mut origin = None;
    let mut negate = false;
    let mut occupied_thresh = 0.65;
    let mut free_thresh = 0.196;
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let Some((key, value)) = content.split_once(':') else {
            return Err(Located::new(file, "", line).error("", "expected `key: value`"));
        };
        let (key, value) = (key.trim(), value.trim());
        let here = Located::new(file, "", line);
        let number = |v: &str| -> Result<f64, WorldError> {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| here.error(key, format!("expected a number, found `{v}`")))
        };
        match key {
            "image" => image = Some(value.trim_matches(['"', '\'']).to_string()),
            "resolution" => resolution = Some(here.positive(key, number(value)?)?),
            "origin" => {
                let inner = value
                    .strip_prefix('[')
                    .and_then(|v| v.strip_suffix(']'))
                    .ok_or_else(|| here.error(key, "expected `[x, y, yaw]`"))?;
                let parts: Vec<&str> = inner.split(',').map(str::trim).collect();
                if parts.len() != 3 {
                    return Err(here.error(key, "expected three numbers `[x, y, yaw]`"));
                }
                origin = Some([number(parts[0])?, number(parts[1])?, number(parts[2])?]);
            }
            "negate" => negate = number(value)? != 0.0,
            "occupied_thresh" => occupied_thresh = number(value)?,
            "free_thresh" => free_thresh = number(value)?,
            "mode" => {
                if !matches!(value, "trinary" | "scale" | "raw") {
                    return Err(here.error(key, format!("unknown mode `{value}`")));
                }
            }
            other => return Err(here.error(other, "unknown key in a map_server YAML file")),
        }
    }
    let missing = |key: &str| Located::new(file, "", 0).error(key, "missing key");
    Ok(MapYaml {
        image: image.ok_or_else(|| missing("image"))?,
        resolution: resolution.ok_or_else(|| missing("resolution"))?,
        origin: origin.ok_or_else(|| missing("origin"))?,
        negate,
        occupied_thresh,
        free_thresh,
    })
}

pub use crate::slam::map_server::MapServerMap;

/// Reads a ROS map_server YAML and its image, classifying every cell with the YAML's
/// thresholds. Errors name the file, line and key.
pub fn read_map_server(yaml_path: &Path) -> Result<MapServerMap, WorldError> {
    let file = yaml_path.display().to_string();
    let text = std::fs::read_to_string(yaml_path).map_err(|e| {
        Located::new(&file, "", 0).error("", format!("cannot read the map YAML: {e}"))
    })?;
    let meta = parse_yaml(&text, &file)?;
    let image_path = yaml_path
        .parent()
        .unwrap_or(Path::new("."))
        .join(&meta.image);
    let image = image::open(&image_path)
        .map_err(|e| {
            Located::new(&file, "", 0).error(
                "image",
                format!("cannot read map image {}: {e}", image_path.display()),
            )
        })?
        .to_luma8();
    let (width, height) = image.dimensions();
    let mut cells = Vec::with_capacity((width * height) as usize);
    for row in 0..height {
        // Image row 0 is the top of the map.
        let image_row = height - 1 - row;
        for col in 0..width {
            let value = f64::from(image.get_pixel(col, image_row).0[0]) / 255.0;
            let p = if meta.negate { value } else { 1.0 - value };
            cells.push(if p > meta.occupied_thresh {
                Some(true)
            } else if p < meta.free_thresh {
                Some(false)
            } else {
                None
            });
        }
    }
    Ok(MapServerMap {
        resolution: meta.resolution,
        origin: Pose2::new(meta.origin[0], meta.origin[1], meta.origin[2]),
        width,
        height,
        cells,
    })
}

/// Reads a map_server YAML and its image; returns one box solid per rectangle of occupied cells.
pub(crate) fn load(
    yaml_path: &Path,
    wall_height: f64,
    surface: Surface,
) -> Result<Vec<Solid>, WorldError> {
    let map = read_map_server(yaml_path)?;
    let (w, h) = (map.width, map.height);
    // `row` below counts image rows from the top, as the rectangle merge was written.
    let occupied = |col: u32, row: u32| map.cell(col, h - 1 - row) == Some(true);
    // Merge occupied cells into rectangles: runs along rows, extended down while identical.
    let mut open: Vec<(u32, u32, u32)> = Vec::new(); // (first col, last col, first row)
    let mut rects = Vec::new();
    for row in 0..=h {
        let mut runs = Vec::new();
        if row < h {
            let mut col = 0;
            while col < w {
                if occupied(col, row) {
                    let first = col;
                    while col < w && occupied(col, row) {
                        col += 1;
                    }
                    runs.push((first, col - 1));
                } else {
                    col += 1;
                }
            }
        }
        let mut still_open = Vec::new();
        for &(a, b, r0) in &open {
            if let Some(pos) = runs.iter().position(|&(ra, rb)| ra == a && rb == b) {
                runs.remove(pos);
                still_open.push((a, b, r0));
            } else {
                rects.push((a, b, r0, row - 1));
            }
        }
        still_open.extend(runs.into_iter().map(|(a, b)| (a, b, row)));
        open = still_open;
    }
    let res = map.resolution;
    let origin = map.origin;
    Ok(rects
        .into_iter()
        .map(|(c0, c1, r0, r1)| {
            // Image row 0 is the top of the map; the origin is the lower-left pixel's corner.
            let x0 = f64::from(c0) * res;
            let x1 = f64::from(c1 + 1) * res;
            let y0 = f64::from(h - 1 - r1) * res;
            let y1 = f64::from(h - r0) * res;
            let center = origin.transform_point(DVec2::new((x0 + x1) / 2.0, (y0 + y1) / 2.0));
            Solid::rectangle(
                SolidKind::Wall,
                center,
                DVec2::new(x1 - x0, y1 - y0),
                origin.theta,
                wall_height,
                surface,
                293.15,
            )
        })
        .collect())
}
