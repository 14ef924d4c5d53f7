//! The rescue robot's agent: sensing (and the simulator), and the stages that will follow it.
//! `main.rs` holds only the command line.

pub mod control;
pub mod eval;
pub mod explore;
pub mod export;
pub mod geom;
pub mod link;
pub mod recon;
pub mod record;
pub mod rng;
pub mod runtime;
pub mod sense;
pub mod slam;
pub mod track;
