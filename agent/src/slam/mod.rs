//! Mapping: the tiled, copy-on-write occupancy grid and grid-based FastSLAM over it, fed with the
//! tracker's motion increments.

pub mod fastslam;
pub mod grid;
pub mod picture;
