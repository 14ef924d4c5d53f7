//! A ROS map_server map as read back (the reader is with the world files, which load such maps
//! as worlds too): what a saved map holds for localising on it.

use crate::geom::Pose2;

/// A map_server map read back: each cell occupied, free or unknown.
#[derive(Clone, Debug, PartialEq)]
pub struct MapServerMap {
    /// Metres per cell.
    pub resolution: f64,
    /// Pose of the lower-left cell's corner in the map frame.
    pub origin: Pose2,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Row-major from the bottom row: Some(true) occupied, Some(false) free, None unknown.
    pub cells: Vec<Option<bool>>,
}

impl MapServerMap {
    /// The state of the cell in column `col`, row `row` counted from the bottom.
    pub fn cell(&self, col: u32, row: u32) -> Option<bool> {
        self.cells[(row * self.width + col) as usize]
    }
}
