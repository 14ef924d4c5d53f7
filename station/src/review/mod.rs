//! Offline review: a session the station recorded ([`session`]) played back through the same
//! mirrors and views as a live robot, on a [`timeline`].

pub mod hand_in;
pub mod session;
pub mod timeline;
