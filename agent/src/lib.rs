//! The rescue robot's agent: the one robot loop and its stages, the platform seam its bodies
//! (the simulator, recordings, devices) plug into, and the commands that run them. `main.rs`
//! holds only the command line; `ARCHITECTURE.md` at the repository's root maps the modules.

pub mod commands;
pub mod config_file;
pub mod control;
pub mod eval;
pub mod explore;
pub mod export;
pub mod files;
pub mod geom;
pub mod link;
pub mod mission;
pub mod platform;
pub mod process;
pub mod recon;
pub mod record;
pub mod rng;
pub mod robot;
pub mod robot_loop;
pub mod ros2_node;
pub mod sense;
pub mod slam;
pub mod track;
