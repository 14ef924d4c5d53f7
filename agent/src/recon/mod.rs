//! Virtual reconstruction: RGB-D keyframes placed in the map by the robot's pose and the arm's
//! kinematics, refined by ICP against earlier keyframes, the floor and the laser map, cut into
//! planes, and the planes named (floor, wall, step, ramp, ...). ALGORITHMS.md §6–7.

pub mod classify;
pub mod cloud;
pub mod frames;
pub mod fuse;
pub mod hull;
pub mod icp;
pub mod ply;
pub mod segment;
pub mod stats;
pub mod truth;
