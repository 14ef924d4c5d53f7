//! The operator's station. Data flows one way: the link ([`link`]: QUIC client on its own tokio
//! thread) feeds each [`robot::Robot`]'s mirror ([`state`]); the panels ([`panels`]) and views
//! ([`views`]) read the robots and say what the operator asked; the [`app`] carries it out,
//! sending commands back over the link. [`render`] holds every wgpu pipeline; [`review`]
//! records sessions and plays them back. [`script`] drives
//! the robot headless, [`demo`] runs a simulated robot in-process.

pub mod app;
pub mod demo;
pub mod latencies;
pub mod link;
pub mod panels;
pub mod radio;
pub mod render;
pub mod review;
pub mod robot;
pub mod script;
pub mod staleness;
pub mod state;
pub mod views;
