//! A small software rasteriser for the simulated cameras: the faces of the world's solids are
//! drawn into a depth buffer that keeps, per pixel, the nearest face. A z-buffer over a few
//! thousand faces is far cheaper than casting 307 200 rays for every RGB-D frame.

use super::world::{Solid, World};
use crate::geom::Pose3;
use crate::sense::CameraIntrinsics;
use glam::{DVec2, DVec3};

/// What a face belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaceOwner {
    /// The floor.
    Floor,
    /// A static solid (index into [`World::solids`]).
    Solid(usize),
    /// A walking person (index into [`World::people`]).
    Person(usize),
}

/// A planar convex face of the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Face {
    /// Surface id, stable for static faces: 1 is the floor, 0 means "nothing".
    pub id: u32,
    /// What it belongs to.
    pub owner: FaceOwner,
    /// Corners (m), in order around the face.
    pub vertices: Vec<DVec3>,
    /// Outward unit normal.
    pub normal: DVec3,
    /// Texture axis u: texture u = p·u_axis.
    pub u_axis: DVec3,
    /// Texture axis v: texture v = p·v_axis − v_offset.
    pub v_axis: DVec3,
    /// Offset of texture v (m).
    pub v_offset: f64,
}

impl Face {
    /// Texture coordinates (m) of a point on the face.
    pub fn texture_coordinates(&self, p: DVec3) -> (f64, f64) {
        (p.dot(self.u_axis), p.dot(self.v_axis) - self.v_offset)
    }

    /// The plane offset d of n·p + d = 0.
    pub fn plane_offset(&self) -> f64 {
        -self.normal.dot(self.vertices[0])
    }
}

/// The faces of one solid, numbered from `*next_id`.
pub fn solid_faces(solid: &Solid, owner: FaceOwner, next_id: &mut u32, out: &mut Vec<Face>) {
    let n = solid.footprint.len();
    let bottom: Vec<DVec3> = solid
        .footprint
        .iter()
        .map(|p| p.extend(solid.z_bottom))
        .collect();
    let top: Vec<DVec3> = solid
        .footprint
        .iter()
        .map(|p| p.extend(solid.top.height_at(*p)))
        .collect();
    let mut push = |vertices: Vec<DVec3>, normal: DVec3, vertical: bool| {
        let (u_axis, v_axis, v_offset) = if vertical {
            (
                DVec3::new(-normal.y, normal.x, 0.0).normalize(),
                DVec3::Z,
                solid.z_bottom,
            )
        } else {
            (DVec3::X, DVec3::Y, 0.0)
        };
        out.push(Face {
            id: *next_id,
            owner,
            vertices,
            normal,
            u_axis,
            v_axis,
            v_offset,
        });
        *next_id += 1;
    };
    for i in 0..n {
        let j = (i + 1) % n;
        let e = solid.footprint[j] - solid.footprint[i];
        let normal = DVec2::new(e.y, -e.x).normalize().extend(0.0);
        push(vec![bottom[i], bottom[j], top[j], top[i]], normal, true);
    }
    let up = DVec3::new(-solid.top.gx, -solid.top.gy, 1.0).normalize();
    push(top, up, false);
    if solid.z_bottom > 1e-9 {
        push(bottom, DVec3::NEG_Z, false);
    }
}

/// The floor (id 1) and the faces of every static solid (ids from 2).
pub fn static_faces(world: &World) -> Vec<Face> {
    let (lo, hi) = world.bounds();
    let (lo, hi) = (lo - DVec2::splat(20.0), hi + DVec2::splat(20.0));
    let mut faces = vec![Face {
        id: 1,
        owner: FaceOwner::Floor,
        vertices: vec![
            DVec3::new(lo.x, lo.y, 0.0),
            DVec3::new(hi.x, lo.y, 0.0),
            DVec3::new(hi.x, hi.y, 0.0),
            DVec3::new(lo.x, hi.y, 0.0),
        ],
        normal: DVec3::Z,
        u_axis: DVec3::X,
        v_axis: DVec3::Y,
        v_offset: 0.0,
    }];
    let mut next_id = 2;
    for (i, solid) in world.solids.iter().enumerate() {
        solid_faces(solid, FaceOwner::Solid(i), &mut next_id, &mut faces);
    }
    faces
}

/// Per pixel: the nearest face's inverse depth and index.
#[derive(Clone, Debug)]
pub struct DepthBuffer {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// 1/z of the nearest surface (0 = nothing).
    pub inverse_depth: Vec<f32>,
    /// Index of the nearest face in the drawn face list (`u32::MAX` = nothing).
    pub face: Vec<u32>,
}

impl DepthBuffer {
    /// An empty buffer.
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            inverse_depth: vec![0.0; width * height],
            face: vec![u32::MAX; width * height],
        }
    }

    fn clear(&mut self) {
        self.inverse_depth.fill(0.0);
        self.face.fill(u32::MAX);
    }
}

const MAX_CORNERS: usize = 32;

/// Draws `faces` (indices numbered across the lists in order) seen by a camera whose optical
/// frame (z forward, x right, y down) is `camera` in the world.
pub fn rasterize(
    buffer: &mut DepthBuffer,
    camera: &Pose3,
    intrinsics: &CameraIntrinsics,
    near: f64,
    face_lists: &[&[Face]],
) {
    buffer.clear();
    let to_camera = camera.inverse();
    let eye = camera.translation;
    let (w, h) = (buffer.width as f64, buffer.height as f64);
    let mut index = 0u32;
    for list in face_lists {
        for face in *list {
            let this = index;
            index += 1;
            if face.normal.dot(eye - face.vertices[0]) <= 0.0 {
                continue; // back face
            }
            let mut poly = [DVec3::ZERO; MAX_CORNERS];
            let mut count = 0;
            let corners = face.vertices.len();
            for k in 0..corners {
                let a = to_camera.transform_point(face.vertices[k]);
                let b = to_camera.transform_point(face.vertices[(k + 1) % corners]);
                // Sutherland–Hodgman against z = near.
                if a.z >= near && count < MAX_CORNERS {
                    poly[count] = a;
                    count += 1;
                }
                if (a.z >= near) != (b.z >= near) && count < MAX_CORNERS {
                    let t = (near - a.z) / (b.z - a.z);
                    poly[count] = a + (b - a) * t;
                    count += 1;
                }
            }
            if count < 3 {
                continue;
            }
            let mut screen = [(0.0f64, 0.0f64, 0.0f64); MAX_CORNERS];
            let (mut u_lo, mut u_hi, mut v_lo, mut v_hi) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for k in 0..count {
                let p = poly[k];
                let u = intrinsics.fx * p.x / p.z + intrinsics.cx;
                let v = intrinsics.fy * p.y / p.z + intrinsics.cy;
                screen[k] = (u, v, 1.0 / p.z);
                u_lo = u_lo.min(u);
                u_hi = u_hi.max(u);
                v_lo = v_lo.min(v);
                v_hi = v_hi.max(v);
            }
            if u_hi < 0.0 || v_hi < 0.0 || u_lo > w - 1.0 || v_lo > h - 1.0 {
                continue;
            }
            for k in 1..count - 1 {
                draw_triangle(buffer, screen[0], screen[k], screen[k + 1], this);
            }
        }
    }
}

fn draw_triangle(
    buffer: &mut DepthBuffer,
    a: (f64, f64, f64),
    b: (f64, f64, f64),
    c: (f64, f64, f64),
    face: u32,
) {
    let area = (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0);
    if area.abs() < 1e-12 {
        return;
    }
    let (b, c) = if area < 0.0 { (c, b) } else { (b, c) };
    let area = area.abs();
    // Edge functions E(u, v) = A·u + B·v + C, non-negative inside.
    let edge = |p: (f64, f64, f64), q: (f64, f64, f64)| {
        let ea = -(q.1 - p.1);
        let eb = q.0 - p.0;
        (ea, eb, -(ea * p.0 + eb * p.1))
    };
    let edges = [edge(a, b), edge(b, c), edge(c, a)];
    // 1/z is affine in screen space: solve its plane from the three corners.
    let (e_bc, e_ca, e_ab) = (edges[1], edges[2], edges[0]);
    let wa = (e_bc.0 * a.2 + e_ca.0 * b.2 + e_ab.0 * c.2) / area;
    let wb = (e_bc.1 * a.2 + e_ca.1 * b.2 + e_ab.1 * c.2) / area;
    let wc = (e_bc.2 * a.2 + e_ca.2 * b.2 + e_ab.2 * c.2) / area;
    let v_min = a.1.min(b.1).min(c.1).ceil().max(0.0) as usize;
    let v_max =
        a.1.max(b.1)
            .max(c.1)
            .floor()
            .min(buffer.height as f64 - 1.0);
    if v_max < 0.0 {
        return;
    }
    let v_max = v_max as usize;
    let u_limit = buffer.width as f64 - 1.0;
    for v in v_min..=v_max {
        let vf = v as f64;
        let (mut lo, mut hi) = (0.0f64, u_limit);
        for &(ea, eb, ec) in &edges {
            let rest = eb * vf + ec;
            if ea > 1e-15 {
                lo = lo.max(-rest / ea - 1e-9);
            } else if ea < -1e-15 {
                hi = hi.min(-rest / ea + 1e-9);
            } else if rest < -1e-9 {
                hi = -1.0;
            }
        }
        if lo > hi {
            continue;
        }
        let (u0, u1) = (lo.ceil() as usize, hi.floor() as usize);
        let row = v * buffer.width;
        let mut inv_z = wa * u0 as f64 + wb * vf + wc;
        for u in u0..=u1 {
            let slot = row + u;
            let value = inv_z as f32;
            if value > buffer.inverse_depth[slot] {
                buffer.inverse_depth[slot] = value;
                buffer.face[slot] = face;
            }
            inv_z += wa;
        }
    }
}
