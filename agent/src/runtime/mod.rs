//! Wires the stages together into the programs the robot runs (live, replay, offline SLAM,
//! simulated recordings) and owns the clock.

pub mod autonomy;
pub mod exploration;
pub mod export;
pub mod keyframes;
pub mod landmarks;
pub mod live;
pub mod mapping;
pub mod offline_slam;
pub mod perception;
pub mod reconstruct;
pub mod reconstruction;
pub mod replay;
pub mod serve;
pub mod sim_recording;
