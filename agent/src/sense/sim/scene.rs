//! Spatial queries over a world: 3D ray casting (laser), ground height and footprint collision
//! (robot), through a uniform grid over the solids' footprints.
//!
//! A solid is the intersection of half-spaces (its footprint's edges, its bottom, its top plane),
//! so one slab-clipping routine intersects rays with walls, boxes, ramps, steps and victims alike.

use super::robot::RobotConfig;
use super::world::{Solid, SolidKind, TopPlane, World};
use glam::{DVec2, DVec3};

/// Grid cell size (m): a few walls per cell, few cells per metre of ray.
const CELL: f64 = 0.5;

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HitTarget {
    /// The floor (z = 0).
    Floor,
    /// A static solid (index into [`World::solids`]).
    Solid(usize),
    /// A walking person (index into [`World::people`]).
    Person(usize),
}

/// The first surface along a ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayHit {
    /// Distance along the (unit) ray (m).
    pub distance: f64,
    /// What was hit.
    pub target: HitTarget,
    /// Outward unit normal of the face that was hit.
    pub normal: DVec3,
}

/// Half-space `n·p ≤ k` with unit normal n.
#[derive(Clone, Copy, Debug)]
struct Plane {
    n: DVec3,
    k: f64,
}

#[derive(Clone, Debug)]
struct SolidPlanes {
    first: u32,
    count: u32,
}

fn planes_of(solid: &Solid, out: &mut Vec<Plane>) -> SolidPlanes {
    let first = out.len() as u32;
    let n = solid.footprint.len();
    for i in 0..n {
        let a = solid.footprint[i];
        let e = solid.footprint[(i + 1) % n] - a;
        let normal = DVec2::new(e.y, -e.x).normalize();
        out.push(Plane {
            n: normal.extend(0.0),
            k: normal.dot(a),
        });
    }
    out.push(Plane {
        n: DVec3::NEG_Z,
        k: -solid.z_bottom,
    });
    let top = DVec3::new(-solid.top.gx, -solid.top.gy, 1.0);
    let len = top.length();
    out.push(Plane {
        n: top / len,
        k: solid.top.z0 / len,
    });
    SolidPlanes {
        first,
        count: out.len() as u32 - first,
    }
}

/// Clips the ray against a convex set of half-spaces; the entry distance and the entered plane.
#[inline]
fn intersect(planes: &[Plane], origin: DVec3, dir: DVec3, t_limit: f64) -> Option<(f64, usize)> {
    let mut t_in = 0.0;
    let mut t_out = t_limit;
    let mut entered = usize::MAX;
    for (i, plane) in planes.iter().enumerate() {
        let denom = plane.n.dot(dir);
        let dist = plane.k - plane.n.dot(origin);
        if denom.abs() < 1e-12 {
            if dist < 0.0 {
                return None;
            }
            continue;
        }
        let t = dist / denom;
        if denom < 0.0 {
            if t > t_in {
                t_in = t;
                entered = i;
            }
        } else if t < t_out {
            t_out = t;
        }
        if t_in > t_out {
            return None;
        }
    }
    // A ray starting inside a solid (entered unset) sees nothing of it.
    (entered != usize::MAX).then_some((t_in, entered))
}

/// Where the robot rests: its underside as a plane in world coordinates.
pub type SupportPlane = TopPlane;

/// Ray casting and collision queries over one world.
#[derive(Clone, Debug)]
pub struct Scene {
    planes: Vec<Plane>,
    solids: Vec<SolidPlanes>,
    solid_data: Vec<Solid>,
    origin: DVec2,
    nx: usize,
    ny: usize,
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    people_planes: Vec<Plane>,
    people: Vec<(SolidPlanes, Solid)>,
}

impl Scene {
    /// Indexes the static solids of `world`; people are placed at time 0.
    pub fn new(world: &World) -> Self {
        let (lo, hi) = world.bounds();
        let nx = (((hi.x - lo.x) / CELL).ceil() as usize).max(1);
        let ny = (((hi.y - lo.y) / CELL).ceil() as usize).max(1);
        let mut planes = Vec::new();
        let solids: Vec<SolidPlanes> = world
            .solids
            .iter()
            .map(|s| planes_of(s, &mut planes))
            .collect();
        let mut per_cell: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (i, solid) in world.solids.iter().enumerate() {
            let (a, b) = solid.bounds();
            let (x0, y0) = Self::cell_of_raw(lo, nx, ny, a);
            let (x1, y1) = Self::cell_of_raw(lo, nx, ny, b);
            for cy in y0..=y1 {
                for cx in x0..=x1 {
                    per_cell[cy * nx + cx].push(i as u32);
                }
            }
        }
        let mut cell_start = Vec::with_capacity(nx * ny + 1);
        let mut cell_items = Vec::new();
        for items in &per_cell {
            cell_start.push(cell_items.len() as u32);
            cell_items.extend_from_slice(items);
        }
        cell_start.push(cell_items.len() as u32);
        let mut scene = Self {
            planes,
            solids,
            solid_data: world.solids.clone(),
            origin: lo,
            nx,
            ny,
            cell_start,
            cell_items,
            people_planes: Vec::new(),
            people: Vec::new(),
        };
        scene.place_people(world, 0.0);
        scene
    }

    /// Moves the walking people to where they are at time `t`.
    pub fn place_people(&mut self, world: &World, t: f64) {
        let clocks = vec![t; world.people.len()];
        self.place_people_at(world, &clocks);
    }

    /// Places each person where their own walk clock (s) puts them: a person who waited for
    /// the robot is behind the schedule.
    pub fn place_people_at(&mut self, world: &World, clocks: &[f64]) {
        self.people_planes.clear();
        self.people.clear();
        for (i, (person, &t)) in world.people.iter().zip(clocks).enumerate() {
            let solid = person.solid_at(i, t);
            let planes = planes_of(&solid, &mut self.people_planes);
            self.people.push((planes, solid));
        }
    }

    /// The people as solids at the time of the last [`Scene::place_people`].
    pub fn people(&self) -> impl Iterator<Item = &Solid> {
        self.people.iter().map(|(_, s)| s)
    }

    fn cell_of_raw(origin: DVec2, nx: usize, ny: usize, p: DVec2) -> (usize, usize) {
        let cx = ((p.x - origin.x) / CELL)
            .floor()
            .clamp(0.0, (nx - 1) as f64) as usize;
        let cy = ((p.y - origin.y) / CELL)
            .floor()
            .clamp(0.0, (ny - 1) as f64) as usize;
        (cx, cy)
    }

    fn cell_items(&self, cx: usize, cy: usize) -> &[u32] {
        let c = cy * self.nx + cx;
        &self.cell_items[self.cell_start[c] as usize..self.cell_start[c + 1] as usize]
    }

    fn solid_planes(&self, i: usize) -> &[Plane] {
        let s = &self.solids[i];
        &self.planes[s.first as usize..(s.first + s.count) as usize]
    }

    /// The first surface along the ray from `origin` in unit direction `dir`, up to `max_range`.
    pub fn cast_ray(&self, origin: DVec3, dir: DVec3, max_range: f64) -> Option<RayHit> {
        let (mut best_t, mut best) = self.cast_floor_and_people(origin, dir, max_range);
        // 2D DDA over the grid cells the ray's ground track crosses.
        let size = DVec2::new(self.nx as f64, self.ny as f64) * CELL;
        let o = DVec2::new(origin.x, origin.y) - self.origin;
        let d = DVec2::new(dir.x, dir.y);
        let (mut t_enter, mut t_exit) = (0.0f64, best_t);
        for axis in 0..2 {
            let (oa, da, sa) = (o[axis], d[axis], size[axis]);
            if da.abs() < 1e-15 {
                if oa < 0.0 || oa >= sa {
                    return self.finish(best_t, best);
                }
            } else {
                let (t0, t1) = ((0.0 - oa) / da, (sa - oa) / da);
                t_enter = t_enter.max(t0.min(t1));
                t_exit = t_exit.min(t0.max(t1));
            }
        }
        if t_enter > t_exit {
            return self.finish(best_t, best);
        }
        let p = o + d * t_enter;
        let mut cx = ((p.x / CELL).floor() as isize).clamp(0, self.nx as isize - 1);
        let mut cy = ((p.y / CELL).floor() as isize).clamp(0, self.ny as isize - 1);
        let step_x: isize = if d.x > 0.0 { 1 } else { -1 };
        let step_y: isize = if d.y > 0.0 { 1 } else { -1 };
        let next_boundary = |c: isize, step: isize| (c + (step > 0) as isize) as f64 * CELL;
        let mut t_max_x = if d.x.abs() < 1e-15 {
            f64::INFINITY
        } else {
            (next_boundary(cx, step_x) - o.x) / d.x
        };
        let mut t_max_y = if d.y.abs() < 1e-15 {
            f64::INFINITY
        } else {
            (next_boundary(cy, step_y) - o.y) / d.y
        };
        let t_delta_x = CELL / d.x.abs();
        let t_delta_y = CELL / d.y.abs();
        loop {
            for &item in self.cell_items(cx as usize, cy as usize) {
                let planes = self.solid_planes(item as usize);
                if let Some((t, p)) = intersect(planes, origin, dir, best_t) {
                    best_t = t;
                    best = Some((HitTarget::Solid(item as usize), planes[p].n));
                }
            }
            let t_next = t_max_x.min(t_max_y);
            if best_t <= t_next || t_next > t_exit {
                break;
            }
            if t_max_x < t_max_y {
                cx += step_x;
                t_max_x += t_delta_x;
                if cx < 0 || cx >= self.nx as isize {
                    break;
                }
            } else {
                cy += step_y;
                t_max_y += t_delta_y;
                if cy < 0 || cy >= self.ny as isize {
                    break;
                }
            }
        }
        self.finish(best_t, best)
    }

    /// The same query as [`Scene::cast_ray`] by testing every solid: the reference the grid
    /// traversal is checked and benchmarked against.
    pub fn cast_ray_exhaustive(&self, origin: DVec3, dir: DVec3, max_range: f64) -> Option<RayHit> {
        let (mut best_t, mut best) = self.cast_floor_and_people(origin, dir, max_range);
        for i in 0..self.solids.len() {
            let planes = self.solid_planes(i);
            if let Some((t, p)) = intersect(planes, origin, dir, best_t) {
                best_t = t;
                best = Some((HitTarget::Solid(i), planes[p].n));
            }
        }
        self.finish(best_t, best)
    }

    /// The nearest of the floor and the people along a ray, within `max_range`.
    fn cast_floor_and_people(
        &self,
        origin: DVec3,
        dir: DVec3,
        max_range: f64,
    ) -> (f64, Option<(HitTarget, DVec3)>) {
        let mut best_t = max_range;
        let mut best = None;
        if dir.z < -1e-12 && origin.z >= 0.0 {
            let t = -origin.z / dir.z;
            if t < best_t {
                best_t = t;
                best = Some((HitTarget::Floor, DVec3::Z));
            }
        }
        for (i, (planes, _)) in self.people.iter().enumerate() {
            let slice =
                &self.people_planes[planes.first as usize..(planes.first + planes.count) as usize];
            if let Some((t, p)) = intersect(slice, origin, dir, best_t) {
                best_t = t;
                best = Some((HitTarget::Person(i), slice[p].n));
            }
        }
        (best_t, best)
    }

    fn finish(&self, t: f64, best: Option<(HitTarget, DVec3)>) -> Option<RayHit> {
        best.map(|(target, normal)| RayHit {
            distance: t,
            target,
            normal,
        })
    }

    /// Height of the ground at `p`: the highest top, no higher than `max_z`, of the solids standing
    /// on the floor there (ramps, steps, platforms), or the floor.
    pub fn ground_height(&self, p: DVec2, max_z: f64) -> f64 {
        let (cx, cy) = Self::cell_of_raw(self.origin, self.nx, self.ny, p);
        let mut ground = 0.0f64;
        for &item in self.cell_items(cx, cy) {
            let solid = &self.solid_data[item as usize];
            if solid.z_bottom > 1e-9 || !solid.footprint_contains(p) {
                continue;
            }
            let top = solid.top.height_at(p);
            if top <= max_z {
                ground = ground.max(top);
            }
        }
        ground
    }

    /// The first obstacle the robot's circular footprint at `center` would touch, resting on
    /// `support`: a solid rising more than the robot's step height above its underside and not
    /// passing above the robot.
    pub fn footprint_obstacle(
        &self,
        center: DVec2,
        radius: f64,
        support: &SupportPlane,
        robot: &RobotConfig,
    ) -> Option<SolidKind> {
        self.contacts(center, radius, support, robot)
            .next()
            .map(|(kind, _)| kind)
    }

    /// The obstacle the footprint overlaps deepest, and by how much (m): what blocks the robot
    /// and whether a move takes it farther in or out.
    pub fn footprint_contact(
        &self,
        center: DVec2,
        radius: f64,
        support: &SupportPlane,
        robot: &RobotConfig,
    ) -> Option<(SolidKind, f64)> {
        self.contacts(center, radius, support, robot)
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// Every obstacle the footprint overlaps, with the depth of the overlap (m), lazily: a solid
    /// rising more than the robot's step height above its underside and not passing above it.
    fn contacts<'a>(
        &'a self,
        center: DVec2,
        radius: f64,
        support: &'a SupportPlane,
        robot: &'a RobotConfig,
    ) -> impl Iterator<Item = (SolidKind, f64)> + 'a {
        let lo = Self::cell_of_raw(self.origin, self.nx, self.ny, center - DVec2::splat(radius));
        let hi = Self::cell_of_raw(self.origin, self.nx, self.ny, center + DVec2::splat(radius));
        let statics = (lo.1..=hi.1)
            .flat_map(move |cy| (lo.0..=hi.0).map(move |cx| (cx, cy)))
            .flat_map(move |(cx, cy)| self.cell_items(cx, cy))
            .map(move |&item| &self.solid_data[item as usize]);
        statics
            .chain(self.people.iter().map(|(_, s)| s))
            .filter_map(move |solid| {
                let (d, q) = solid.footprint_distance(center);
                if d >= radius {
                    return None;
                }
                let underside = support.height_at(q);
                (solid.z_bottom < underside + robot.height
                    && solid.top.height_at(q) > underside + robot.max_step_height)
                    .then_some((solid.kind, radius - d))
            })
    }

    /// The highest static solid whose footprint contains `p` (for top views).
    pub fn top_solid_at(&self, p: DVec2) -> Option<usize> {
        let (cx, cy) = Self::cell_of_raw(self.origin, self.nx, self.ny, p);
        self.cell_items(cx, cy)
            .iter()
            .map(|&i| i as usize)
            .filter(|&i| self.solid_data[i].footprint_contains(p))
            .max_by(|&a, &b| {
                let ha = self.solid_data[a].top.height_at(p);
                let hb = self.solid_data[b].top.height_at(p);
                ha.total_cmp(&hb)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::sense::sim::world::load_world;

    #[test]
    fn grid_traversal_finds_what_testing_every_solid_finds() {
        let robot = RobotConfig::default();
        for name in crate::sense::sim::world::BUILTIN_WORLDS {
            let world = load_world(name, &robot).unwrap();
            let scene = Scene::new(&world);
            let (lo, hi) = world.bounds();
            let mut rng = Rng::new(5, "rays");
            for _ in 0..5000 {
                let origin = DVec3::new(
                    rng.uniform_in(lo.x, hi.x),
                    rng.uniform_in(lo.y, hi.y),
                    rng.uniform_in(0.01, 2.0),
                );
                let yaw = rng.uniform_in(-3.2, 3.2);
                let elevation = rng.uniform_in(-0.6, 0.6);
                let dir = DVec3::new(
                    yaw.cos() * elevation.cos(),
                    yaw.sin() * elevation.cos(),
                    elevation.sin(),
                );
                let fast = scene.cast_ray(origin, dir, 30.0);
                let slow = scene.cast_ray_exhaustive(origin, dir, 30.0);
                match (fast, slow) {
                    (None, None) => {}
                    (Some(a), Some(b)) => {
                        assert!(
                            (a.distance - b.distance).abs() < 1e-9,
                            "{name}: {a:?} vs {b:?}"
                        );
                    }
                    other => panic!("{name}: from {origin:?} along {dir:?}: {other:?}"),
                }
            }
        }
    }

    #[test]
    fn a_ray_hits_a_ramp_on_its_tilted_top() {
        let robot = RobotConfig::default();
        let source = "[start]\nx = 0.0\ny = 0.0\n\n[[ramps]]\ncenter = [2.0, 0.0]\nsize = [2.0, 1.0]\nslope = 0.2618\n";
        let world =
            crate::sense::sim::world::load_world_from_str(source, "t.toml", None, &robot).unwrap();
        let scene = Scene::new(&world);
        // Straight down onto the middle of the ramp: height = 1 m along it × tan(15°).
        let hit = scene
            .cast_ray(DVec3::new(2.0, 0.0, 2.0), DVec3::NEG_Z, 10.0)
            .unwrap();
        assert!((hit.distance - (2.0 - 0.2618f64.tan())).abs() < 1e-9);
        assert!((hit.normal.dot(DVec3::Z) - 0.2618f64.cos()).abs() < 1e-9);
        assert!(matches!(hit.target, HitTarget::Solid(0)));
        assert_eq!(
            scene.ground_height(glam::DVec2::new(2.0, 0.0), 1.0),
            0.2618f64.tan()
        );
    }
}
