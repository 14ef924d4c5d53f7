//! The agent's commands, one file each: what `agent <command>` does, from its options to its
//! figures. Those that run the robot run the one robot loop (`robot_loop::run`) on a platform.

pub mod eval;
pub mod explore;
pub mod export;
pub mod interrupt;
pub mod laser;
pub mod recon;
pub mod record;
pub mod replay;
pub mod serve;
pub mod sim;
pub mod sim_robot;
pub mod slam;
