//! What the 3D view draws besides clouds, as vertex lists in the map frame: the map as a floor
//! with its walls extruded, robots, paths, victim markers and planes.

use super::gpu::MeshVertex;
use glam::{Vec2, Vec3};
use proto::tiles::{TILE_SIDE, TileKey};
use std::collections::HashMap;
use std::sync::Arc;

/// Quantised log-odds beyond which a cell is drawn occupied (log-odds 0.5, as the agent's map
/// pictures) or free.
pub const OCCUPIED: i8 = 5;
/// See [`OCCUPIED`].
pub const FREE: i8 = -5;

/// Height of the walls extruded from occupied cells (m): low enough to look over.
const WALL_HEIGHT: f32 = 0.5;

fn v(p: Vec3, colour: [u8; 4]) -> MeshVertex {
    MeshVertex {
        position: p.to_array(),
        colour,
    }
}

/// Two triangles of the quad a, b, c, d (in order round it).
fn quad(out: &mut Vec<MeshVertex>, [a, b, c, d]: [Vec3; 4], colour: [u8; 4]) {
    out.extend([a, b, c, a, c, d].map(|p| v(p, colour)));
}

/// A box from `min` to `max`, without its bottom; the sides shaded darker than the top so edges
/// read without lighting.
pub fn add_box(out: &mut Vec<MeshVertex>, min: Vec3, max: Vec3, colour: [u8; 4]) {
    let shade = |f: f32| {
        [
            (f32::from(colour[0]) * f) as u8,
            (f32::from(colour[1]) * f) as u8,
            (f32::from(colour[2]) * f) as u8,
            colour[3],
        ]
    };
    let c = |x: f32, y: f32, z: f32| Vec3::new(x, y, z);
    let (x0, y0, z0, x1, y1, z1) = (min.x, min.y, min.z, max.x, max.y, max.z);
    quad(
        out,
        [c(x0, y0, z1), c(x1, y0, z1), c(x1, y1, z1), c(x0, y1, z1)],
        colour,
    );
    quad(
        out,
        [c(x0, y0, z0), c(x1, y0, z0), c(x1, y0, z1), c(x0, y0, z1)],
        shade(0.7),
    );
    quad(
        out,
        [c(x0, y1, z0), c(x1, y1, z0), c(x1, y1, z1), c(x0, y1, z1)],
        shade(0.7),
    );
    quad(
        out,
        [c(x0, y0, z0), c(x0, y1, z0), c(x0, y1, z1), c(x0, y0, z1)],
        shade(0.55),
    );
    quad(
        out,
        [c(x1, y0, z0), c(x1, y1, z0), c(x1, y1, z1), c(x1, y0, z1)],
        shade(0.55),
    );
}

/// The map as triangles: free cells as a floor at z = 0, occupied cells as walls, both merged
/// into runs along x so a wall is a few boxes, not one per cell.
pub fn map_mesh(tiles: &HashMap<TileKey, (u64, Arc<[i8]>)>, resolution: f64) -> Vec<MeshVertex> {
    let r = resolution as f32;
    let mut out = Vec::new();
    let side = TILE_SIDE as i32;
    let mut keys: Vec<&TileKey> = tiles.keys().collect();
    keys.sort_unstable();
    for key in keys {
        let cells = &tiles[key].1;
        for row in 0..TILE_SIDE {
            let j = key.y * side + row as i32;
            let y0 = j as f32 * r;
            let mut col = 0;
            while col < TILE_SIDE {
                let class = |c: i8| (c >= OCCUPIED, c <= FREE);
                let this = class(cells[row * TILE_SIDE + col]);
                let start = col;
                while col < TILE_SIDE && class(cells[row * TILE_SIDE + col]) == this {
                    col += 1;
                }
                let x0 = (key.x * side + start as i32) as f32 * r;
                let x1 = (key.x * side + col as i32) as f32 * r;
                match this {
                    (true, _) => add_box(
                        &mut out,
                        Vec3::new(x0, y0, 0.0),
                        Vec3::new(x1, y0 + r, WALL_HEIGHT),
                        [150, 150, 160, 255],
                    ),
                    (_, true) => quad(
                        &mut out,
                        [
                            Vec3::new(x0, y0, 0.0),
                            Vec3::new(x1, y0, 0.0),
                            Vec3::new(x1, y0 + r, 0.0),
                            Vec3::new(x0, y0 + r, 0.0),
                        ],
                        [62, 66, 72, 255],
                    ),
                    _ => {}
                }
            }
        }
    }
    out
}

/// A robot: a body box of `length` × `width` at its pose, with a wedge on top pointing ahead.
pub fn robot(
    out: &mut Vec<MeshVertex>,
    position: Vec2,
    heading: f32,
    length: f32,
    width: f32,
    colour: [u8; 4],
) {
    let mut body = Vec::new();
    let (l, w) = (length / 2.0, width / 2.0);
    add_box(
        &mut body,
        Vec3::new(-l, -w, 0.02),
        Vec3::new(l, w, 0.25),
        colour,
    );
    // The nose: a bright triangle on top, pointing along +x.
    body.extend(
        [
            Vec3::new(l, 0.0, 0.26),
            Vec3::new(-l * 0.2, w * 0.8, 0.26),
            Vec3::new(-l * 0.2, -w * 0.8, 0.26),
        ]
        .map(|p| v(p, [250, 250, 250, 255])),
    );
    let (s, c) = heading.sin_cos();
    for mut vertex in body {
        let [x, y, z] = vertex.position;
        vertex.position = [position.x + c * x - s * y, position.y + s * x + c * y, z];
        out.push(vertex);
    }
}

/// A polyline as line segments, a little above the floor.
pub fn path_lines(out: &mut Vec<MeshVertex>, points: &[Vec2], z: f32, colour: [u8; 4]) {
    for pair in points.windows(2) {
        out.push(v(pair[0].extend(z), colour));
        out.push(v(pair[1].extend(z), colour));
    }
}

/// A victim's marker: a pole with a diamond on top, seen from any side.
pub fn marker(out: &mut Vec<MeshVertex>, at: Vec3, colour: [u8; 4]) {
    let top = at + Vec3::Z * 0.9;
    let s = 0.12;
    add_box(
        out,
        at + Vec3::new(-0.015, -0.015, 0.0),
        top + Vec3::new(0.015, 0.015, 0.0),
        colour,
    );
    let (up, down) = (top + Vec3::Z * (2.0 * s), top);
    let centre = top + Vec3::Z * s;
    let ring = [
        centre + Vec3::X * s,
        centre + Vec3::Y * s,
        centre - Vec3::X * s,
        centre - Vec3::Y * s,
    ];
    for i in 0..4 {
        let (a, b) = (ring[i], ring[(i + 1) % 4]);
        out.extend([up, a, b].map(|p| v(p, colour)));
        out.extend([down, b, a].map(|p| v(p, colour)));
    }
}

/// A convex planar outline as a translucent triangle fan.
pub fn polygon(out: &mut Vec<MeshVertex>, outline: &[Vec3], colour: [u8; 4]) {
    if outline.len() < 3 {
        return;
    }
    for pair in outline[1..].windows(2) {
        out.extend([outline[0], pair[0], pair[1]].map(|p| v(p, colour)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wall_row_becomes_one_box_and_free_cells_one_floor_quad() {
        let mut cells = vec![0i8; TILE_SIDE * TILE_SIDE];
        // Row 3: cells 10..20 occupied, 20..40 free.
        for c in 10..20 {
            cells[3 * TILE_SIDE + c] = 40;
        }
        for c in 20..40 {
            cells[3 * TILE_SIDE + c] = -30;
        }
        let tiles = HashMap::from([(TileKey { x: 1, y: -1 }, (0, cells.into()))]);
        let mesh = map_mesh(&tiles, 0.05);
        // A box without bottom is 5 quads of 6 vertices, the floor run 1 quad.
        assert_eq!(mesh.len(), 5 * 6 + 6);
        let xs: Vec<f32> = mesh.iter().map(|v| v.position[0]).collect();
        let min = xs.iter().copied().fold(f32::MAX, f32::min);
        let max = xs.iter().copied().fold(f32::MIN, f32::max);
        assert!((min - (64.0 + 10.0) * 0.05).abs() < 1e-4, "{min}");
        assert!((max - (64.0 + 40.0) * 0.05).abs() < 1e-4, "{max}");
        let y = mesh[0].position[1];
        assert!((y - (-64.0 + 3.0) * 0.05).abs() < 1e-4, "{y}");
    }
}
