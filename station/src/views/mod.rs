//! The views of the robot's world: the 2D map ([`map2d`]) and the 3D scene ([`scene3d`]).

pub mod map2d;
pub mod scene3d;
