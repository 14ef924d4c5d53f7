//! Wires the stages together and owns the clock. For now: recording a simulated run to disk.

pub mod landmarks;
pub mod live;
pub mod offline_slam;
pub mod replay;
pub mod serve;
pub mod sim_recording;
