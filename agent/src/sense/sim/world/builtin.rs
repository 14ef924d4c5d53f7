//! The worlds built into the binary (also under `agent/worlds/`).

/// Names of the built-in worlds.
pub const BUILTIN_WORLDS: [&str; 6] = ["maze", "arena", "lab", "office", "collapsed", "large"];

/// The TOML text of a built-in world.
pub fn builtin_world_source(name: &str) -> Option<&'static str> {
    match name {
        "maze" => Some(include_str!("../../../../worlds/maze.toml")),
        "arena" => Some(include_str!("../../../../worlds/arena.toml")),
        "lab" => Some(include_str!("../../../../worlds/lab.toml")),
        "office" => Some(include_str!("../../../../worlds/office.toml")),
        "collapsed" => Some(include_str!("../../../../worlds/collapsed.toml")),
        "large" => Some(include_str!("../../../../worlds/large.toml")),
        _ => None,
    }
}
