//! The final map drawn as RoboCup Rescue scores a handed-in map: a 1 m checkerboard behind
//! unknown space, free and occupied cells in colours of their own, the robot's path from its
//! start, and each victim as a numbered marker. The picture knows where it lies in the map
//! frame, so it becomes a GeoTIFF or a crop round a victim as it is.

use super::geotiff::{Canvas, GeoRaster};
use crate::geom::Pose2;
use crate::slam::grid::{DECIDED, OccupancyGrid};
use glam::DVec2;

/// Colours and sizes of the map picture.
#[derive(Clone, Debug, PartialEq)]
pub struct MapStyle {
    /// The two squares of the checkerboard behind unknown space.
    pub unknown: [[u8; 3]; 2],
    /// Free space.
    pub free: [u8; 3],
    /// Walls and obstacles.
    pub occupied: [u8; 3],
    /// The robot's path.
    pub path: [u8; 3],
    /// The start marker.
    pub start: [u8; 3],
    /// Victim markers.
    pub victim: [u8; 3],
    /// Victim numbers.
    pub victim_number: [u8; 3],
    /// Side of a checkerboard square (m).
    pub checker: f64,
    /// Width of the path (m).
    pub path_width: f64,
    /// Radius of a victim marker (m).
    pub victim_radius: f64,
    /// Space kept round what is known (m).
    pub margin: f64,
    /// The picture's longer side is scaled up to about this many pixels (at most 8 pixels a
    /// cell), so markers and numbers stay legible on a small map.
    pub target_pixels: u32,
}

impl Default for MapStyle {
    fn default() -> Self {
        Self {
            unknown: [[226, 226, 227], [237, 237, 238]],
            free: [255, 255, 255],
            occupied: [0, 40, 120],
            path: [120, 0, 240],
            start: [0, 160, 60],
            victim: [220, 20, 20],
            victim_number: [255, 255, 255],
            checker: 1.0,
            path_width: 0.05,
            victim_radius: 0.25,
            margin: 1.0,
            target_pixels: 1200,
        }
    }
}

/// A victim to mark: its number and where it is (m, map frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VictimMark {
    /// The number written on the marker (the landmark's id, as in the victim report).
    pub number: u64,
    /// Position (m, map frame).
    pub position: DVec2,
}

/// The map drawn, and where it lies.
#[derive(Clone, Debug)]
pub struct MapPicture {
    /// The pixels.
    pub canvas: Canvas,
    /// Side of a pixel (m).
    pub pixel_size: f64,
    /// Map-frame position of the top-left corner of the top-left pixel (m).
    pub top_left: DVec2,
}

impl MapPicture {
    /// The pixel position (column, row; fractional) of map point `p`: rows run down, map y up.
    pub fn pixel_of(&self, p: DVec2) -> [f64; 2] {
        [
            (p.x - self.top_left.x) / self.pixel_size,
            (self.top_left.y - p.y) / self.pixel_size,
        ]
    }

    /// The map point at the centre of pixel (column, row).
    pub fn point_of(&self, column: u32, row: u32) -> DVec2 {
        DVec2::new(
            self.top_left.x + (f64::from(column) + 0.5) * self.pixel_size,
            self.top_left.y - (f64::from(row) + 0.5) * self.pixel_size,
        )
    }

    /// The picture as a GeoTIFF raster in the local map frame.
    pub fn geo_raster(&self) -> GeoRaster {
        GeoRaster {
            width: self.canvas.width,
            height: self.canvas.height,
            rgb: self.canvas.rgb.clone(),
            pixel_size: self.pixel_size,
            top_left: self.top_left.to_array(),
            citation: "rescue robot map frame (local, metres; x forward at start, y left)".into(),
        }
    }

    /// The square of side `side` metres round `centre`, cut out (clipped to the picture).
    pub fn crop(&self, centre: DVec2, side: f64) -> image::RgbImage {
        let [cx, cy] = self.pixel_of(centre);
        let half = side / self.pixel_size / 2.0;
        let clamp = |v: f64, max: u32| v.round().clamp(0.0, f64::from(max)) as u32;
        let (x0, x1) = (
            clamp(cx - half, self.canvas.width),
            clamp(cx + half, self.canvas.width),
        );
        let (y0, y1) = (
            clamp(cy - half, self.canvas.height),
            clamp(cy + half, self.canvas.height),
        );
        let (w, h) = ((x1 - x0).max(1), (y1 - y0).max(1));
        image::RgbImage::from_fn(w, h, |x, y| {
            let (px, py) = (
                (x0 + x).min(self.canvas.width - 1),
                (y0 + y).min(self.canvas.height - 1),
            );
            image::Rgb(self.canvas.get(px, py))
        })
    }
}

/// The known cells' bounds (min corner, max corner; m), or None when nothing is known.
fn known_bounds(map: &OccupancyGrid) -> Option<(DVec2, DVec2)> {
    let ((x0, y0), (x1, y1)) = map.cell_bounds()?;
    let mut bounds: Option<(DVec2, DVec2)> = None;
    let r = map.resolution();
    for y in y0..=y1 {
        for x in x0..=x1 {
            if map.log_odds((x, y)).abs() > DECIDED {
                let lo = DVec2::new(f64::from(x), f64::from(y)) * r;
                let hi = lo + DVec2::splat(r);
                bounds = Some(bounds.map_or((lo, hi), |(a, b)| (a.min(lo), b.max(hi))));
            }
        }
    }
    bounds
}

/// Path points and victims farther than this outside the known map are not drawn (m).
const REACH: f64 = 10.0;
/// The longest side a picture may have (px): 1.5 km at 5 cm cells.
const MAX_SIDE: u32 = 30_000;

/// Draws `map` with the robot's `path` and the `victims`; an error if it would be too large.
pub fn draw(
    map: &OccupancyGrid,
    path: &[Pose2],
    victims: &[VictimMark],
    style: &MapStyle,
) -> Result<MapPicture, String> {
    let resolution = map.resolution();
    let known = known_bounds(map);
    let mut bounds = known;
    for p in path
        .iter()
        .map(|p| p.position())
        .chain(victims.iter().map(|v| v.position))
    {
        // A pose or victim far off the map (a diverged estimate) is not drawn, rather than
        // making the picture kilometres wide.
        let near = known.is_none_or(|(a, b)| {
            p.cmpge(a - DVec2::splat(REACH)).all() && p.cmple(b + DVec2::splat(REACH)).all()
        });
        if p.is_finite() && near {
            bounds = Some(bounds.map_or((p, p), |(a, b)| (a.min(p), b.max(p))));
        }
    }
    let (lo, hi) = bounds.unwrap_or((DVec2::ZERO, DVec2::ZERO));
    // Whole checker squares round it, so the squares line up with the map's metres.
    let lo = ((lo - DVec2::splat(style.margin)) / style.checker).floor() * style.checker;
    let hi = ((hi + DVec2::splat(style.margin)) / style.checker).ceil() * style.checker;
    let cells = ((hi - lo) / resolution).round();
    let longer = cells.x.max(cells.y).max(1.0);
    let per_cell = (f64::from(style.target_pixels) / longer)
        .ceil()
        .clamp(1.0, 8.0);
    let pixel_size = resolution / per_cell;
    let (width, height) = (cells.x * per_cell, cells.y * per_cell);
    if !(width <= f64::from(MAX_SIDE) && height <= f64::from(MAX_SIDE)) {
        return Err(format!(
            "the map is {width:.0} × {height:.0} pixels at {resolution} m per cell, more than {MAX_SIDE} a side"
        ));
    }
    let (width, height) = (width as u32, height as u32);
    let mut picture = MapPicture {
        canvas: Canvas::new(width.max(1), height.max(1), style.free),
        pixel_size,
        top_left: DVec2::new(lo.x, hi.y),
    };
    for row in 0..picture.canvas.height {
        for column in 0..picture.canvas.width {
            let p = picture.point_of(column, row);
            let l = map.log_odds(map.cell_of(p));
            let colour = if l > DECIDED {
                style.occupied
            } else if l < -DECIDED {
                style.free
            } else {
                let square = (p / style.checker).floor();
                style.unknown[((square.x + square.y) as i64).rem_euclid(2) as usize]
            };
            picture
                .canvas
                .set(i64::from(column), i64::from(row), colour);
        }
    }
    let width_px = (style.path_width / pixel_size).max(1.0);
    for pair in path.windows(2) {
        let (a, b) = (
            picture.pixel_of(pair[0].position()),
            picture.pixel_of(pair[1].position()),
        );
        picture.canvas.line(a, b, width_px, style.path);
    }
    if let Some(start) = path.first() {
        let at = picture.pixel_of(start.position());
        let radius = style.victim_radius * 0.6 / pixel_size;
        picture.canvas.disc(at, radius, style.start);
    }
    for v in victims {
        let at = picture.pixel_of(v.position);
        let radius = style.victim_radius / pixel_size;
        picture.canvas.disc(at, radius, style.victim);
        // Digits 7 font pixels high fill about the marker's inner half.
        let scale = ((radius / 7.0).floor() as u32).max(1);
        picture
            .canvas
            .number(at, v.number as u32, scale, style.victim_number);
    }
    Ok(picture)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::grid::LogOdds;

    fn room() -> OccupancyGrid {
        let mut grid = OccupancyGrid::new(0.05);
        let model = LogOdds::default();
        // Beams from the middle of a 4 m room hitting its walls.
        let centre = DVec2::new(2.0, 2.0);
        for k in 0..720 {
            let a = k as f64 / 720.0 * std::f64::consts::TAU;
            let d = DVec2::from_angle(a);
            let t = (2.0 / d.x.abs().max(1e-9)).min(2.0 / d.y.abs().max(1e-9)) - 0.01;
            for _ in 0..3 {
                grid.integrate_beam(centre, centre + d * t, true, &model);
            }
        }
        grid
    }

    #[test]
    fn free_occupied_unknown_path_and_victims_land_where_the_map_has_them() {
        let map = room();
        let style = MapStyle::default();
        let path = [
            Pose2 {
                x: 2.0,
                y: 2.0,
                theta: 0.0,
            },
            Pose2 {
                x: 3.0,
                y: 2.0,
                theta: 0.0,
            },
        ];
        let victims = [VictimMark {
            number: 3,
            position: DVec2::new(1.0, 3.0),
        }];
        let picture = draw(&map, &path, &victims, &style).unwrap();
        let colour_at = |p: DVec2| {
            let [x, y] = picture.pixel_of(p);
            picture.canvas.get(x as u32, y as u32)
        };
        // The corner lies on whole metres of the margin.
        assert_eq!(picture.top_left.x.fract(), 0.0);
        assert!(picture.top_left.x <= -0.99 && picture.top_left.y >= 4.99);
        assert_eq!(colour_at(DVec2::new(0.5, 1.5)), style.free);
        assert!(style.unknown.contains(&colour_at(DVec2::new(-0.5, 2.0))));
        // Squares alternate across a metre line.
        assert_ne!(
            colour_at(DVec2::new(-0.5, 2.5)),
            colour_at(DVec2::new(-0.5, 3.5))
        );
        assert_eq!(
            colour_at(DVec2::new(2.0 + 0.03, 4.0 - 0.015)),
            style.occupied
        );
        assert_eq!(colour_at(DVec2::new(2.5, 2.0)), style.path);
        assert_eq!(colour_at(DVec2::new(1.0 + 0.2, 3.0)), style.victim);
        let inner = picture.crop(DVec2::new(1.0, 3.0), 0.3);
        assert!(
            inner.pixels().any(|p| p.0 == style.victim_number),
            "the victim's number is written on its marker"
        );
    }

    #[test]
    fn a_crop_is_centred_on_its_point_and_clipped_to_the_picture() {
        let map = room();
        let picture = draw(&map, &[], &[], &MapStyle::default()).unwrap();
        let crop = picture.crop(DVec2::new(2.0, 2.0), 2.0);
        let side = (2.0 / picture.pixel_size).round() as u32;
        assert_eq!((crop.width(), crop.height()), (side, side));
        let edge = picture.crop(picture.top_left, 2.0);
        assert_eq!(edge.width(), side / 2, "half of it lies outside");
    }
}
