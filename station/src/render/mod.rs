//! The renderer: the wgpu pipelines of the 3D view ([`gpu`]), what it draws ([`cloud`],
//! [`meshes`]), its camera ([`camera`]), and the 2D map's tile textures ([`tiles`]).

pub mod camera;
pub mod cloud;
pub mod gpu;
pub mod meshes;
pub mod thinning;
pub mod tiles;
