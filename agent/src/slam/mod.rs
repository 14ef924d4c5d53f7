//! Mapping: the tiled, copy-on-write occupancy grid and grid-based FastSLAM over it, fed with the
//! tracker's motion increments, and a loop-closing pose graph that corrects the trajectory
//! globally.

pub mod fastslam;
pub mod graph;
pub mod grid;
pub mod map_server;
pub mod picture;
