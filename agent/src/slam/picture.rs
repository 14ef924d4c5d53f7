//! A map as a picture with the robot's path drawn on it.

use super::grid::OccupancyGrid;
use crate::geom::Pose2;
use image::{Rgb, RgbImage};

/// The known area of `grid` (free white, occupied black, unknown grey) with `path` in blue.
pub fn map_with_path(grid: &OccupancyGrid, path: &[Pose2]) -> RgbImage {
    let ((x0, y0), (x1, y1)) = grid.cell_bounds().unwrap_or(((0, 0), (0, 0)));
    let (w, h) = ((x1 - x0 + 1) as u32, (y1 - y0 + 1) as u32);
    let mut image = RgbImage::from_fn(w, h, |col, row| {
        let l = grid.log_odds((x0 + col as i32, y1 - row as i32));
        let v = if l > 0.5 {
            0
        } else if l < -0.5 {
            255
        } else {
            190
        };
        Rgb([v, v, v])
    });
    for p in path {
        let c = grid.cell_of(p.position());
        let (col, row) = (c.0 - x0, y1 - c.1);
        if col >= 0 && row >= 0 && (col as u32) < w && (row as u32) < h {
            image.put_pixel(col as u32, row as u32, Rgb([30, 80, 230]));
        }
    }
    image
}
