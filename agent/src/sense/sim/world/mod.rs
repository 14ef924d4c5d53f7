//! The simulated world: a 2.5D scene of convex solids standing on a flat floor, with victims,
//! walking people, floor regions of different grip, a start pose and an optional route.
//!
//! Every object is reduced to a [`Solid`]: a convex footprint extruded from `z_bottom` up to a top
//! plane (flat for walls and boxes, tilted for ramps). One primitive keeps ray casting, rendering
//! and collision checking small and shared.

mod builtin;
mod file;
mod occupancy_map;

pub use builtin::{BUILTIN_WORLDS, builtin_world_source};
pub use file::describe_toml_error as file_error;
pub use file::{WorldError, load_world, load_world_from_str};
pub use occupancy_map::{MapServerMap, read_map_server};

use crate::geom::Pose2;
use crate::sense::Twist;
use glam::DVec2;

/// A procedural pattern, so that camera images have texture for image-based alignment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Texture {
    /// One colour.
    Plain,
    /// Squares of `scale` metres in two colours.
    Checker,
    /// Bricks `scale` metres long and half as high, `color2` mortar.
    Bricks,
    /// Smooth value noise of feature size `scale` between the two colours.
    Noise,
    /// Horizontal bands `scale` metres high, measured from the solid's base.
    Stripes,
}

/// How a surface looks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    /// Pattern.
    pub texture: Texture,
    /// Main colour (sRGB).
    pub color: [u8; 3],
    /// Second colour of the pattern (sRGB).
    pub color2: [u8; 3],
    /// Pattern size (m).
    pub scale: f64,
}

impl Surface {
    /// A plain surface of one colour.
    pub const fn plain(color: [u8; 3]) -> Self {
        Self {
            texture: Texture::Plain,
            color,
            color2: color,
            scale: 1.0,
        }
    }
}

/// What a solid is, for ground truth and rendering.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolidKind {
    /// Part of a wall.
    Wall,
    /// A free-standing box.
    Box,
    /// A ramp (tilted top).
    Ramp,
    /// A step or a block of a step field.
    Step,
    /// One step of a staircase.
    Stair,
    /// Furniture (table tops and legs).
    Furniture,
    /// A victim (index into [`World::victims`]).
    Victim(usize),
    /// A walking person (index into [`World::people`]).
    Person(usize),
}

/// A plane `z = z0 + gx·x + gy·y` in world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TopPlane {
    /// Height at the world origin (m).
    pub z0: f64,
    /// Slope along x (m/m).
    pub gx: f64,
    /// Slope along y (m/m).
    pub gy: f64,
}

impl TopPlane {
    /// A flat top at height `z`.
    pub const fn flat(z: f64) -> Self {
        Self {
            z0: z,
            gx: 0.0,
            gy: 0.0,
        }
    }

    /// Height of the plane above `p` (m).
    pub fn height_at(&self, p: DVec2) -> f64 {
        self.z0 + self.gx * p.x + self.gy * p.y
    }

    /// Angle of the plane to the horizontal (rad).
    pub fn slope(&self) -> f64 {
        (self.gx * self.gx + self.gy * self.gy).sqrt().atan()
    }
}

/// A convex footprint (counter-clockwise) extruded from `z_bottom` to a top plane.
#[derive(Clone, Debug, PartialEq)]
pub struct Solid {
    /// What it is.
    pub kind: SolidKind,
    /// Convex footprint, counter-clockwise, in world coordinates (m).
    pub footprint: Vec<DVec2>,
    /// Height of the underside (m); 0 for anything standing on the floor.
    pub z_bottom: f64,
    /// The top.
    pub top: TopPlane,
    /// Look.
    pub surface: Surface,
    /// Surface temperature (K).
    pub temperature: f64,
}

impl Solid {
    /// A rectangle of `size` (length along its own x, width along its y) centred on `center`,
    /// turned by `yaw`, from the floor up to `height`.
    pub fn rectangle(
        kind: SolidKind,
        center: DVec2,
        size: DVec2,
        yaw: f64,
        height: f64,
        surface: Surface,
        temperature: f64,
    ) -> Self {
        let pose = Pose2::new(center.x, center.y, yaw);
        let (hl, hw) = (size.x / 2.0, size.y / 2.0);
        let footprint = [(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)]
            .iter()
            .map(|&(x, y)| pose.transform_point(DVec2::new(x, y)))
            .collect();
        Self {
            kind,
            footprint,
            z_bottom: 0.0,
            top: TopPlane::flat(height),
            surface,
            temperature,
        }
    }

    /// A regular `sides`-gon prism approximating a vertical cylinder.
    pub fn cylinder(
        kind: SolidKind,
        center: DVec2,
        radius: f64,
        z_bottom: f64,
        z_top: f64,
        surface: Surface,
        temperature: f64,
    ) -> Self {
        const SIDES: usize = 12;
        let footprint = (0..SIDES)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / SIDES as f64;
                center + radius * DVec2::new(a.cos(), a.sin())
            })
            .collect();
        Self {
            kind,
            footprint,
            z_bottom,
            top: TopPlane::flat(z_top),
            surface,
            temperature,
        }
    }

    /// Whether the footprint contains `p`.
    pub fn footprint_contains(&self, p: DVec2) -> bool {
        let n = self.footprint.len();
        (0..n).all(|i| {
            let a = self.footprint[i];
            let b = self.footprint[(i + 1) % n];
            (b - a).perp_dot(p - a) >= 0.0
        })
    }

    /// Distance from `p` to the footprint (0 inside) and the nearest footprint point.
    pub fn footprint_distance(&self, p: DVec2) -> (f64, DVec2) {
        if self.footprint_contains(p) {
            return (0.0, p);
        }
        let n = self.footprint.len();
        let mut best = (f64::INFINITY, p);
        for i in 0..n {
            let a = self.footprint[i];
            let b = self.footprint[(i + 1) % n];
            let ab = b - a;
            let t = ((p - a).dot(ab) / ab.length_squared().max(1e-18)).clamp(0.0, 1.0);
            let q = a + t * ab;
            let d = (p - q).length();
            if d < best.0 {
                best = (d, q);
            }
        }
        best
    }

    /// The axis-aligned bounds of the footprint.
    pub fn bounds(&self) -> (DVec2, DVec2) {
        let mut lo = DVec2::splat(f64::INFINITY);
        let mut hi = DVec2::splat(f64::NEG_INFINITY);
        for p in &self.footprint {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        (lo, hi)
    }

    /// The highest point of the top over the footprint (m).
    pub fn max_height(&self) -> f64 {
        self.footprint
            .iter()
            .map(|p| self.top.height_at(*p))
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// A victim to be found: a warm, coloured figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Victim {
    /// Name, for reports.
    pub name: String,
    /// Position of the figure's axis (m).
    pub position: DVec2,
    /// Height of the figure's base above the floor (m).
    pub z: f64,
    /// Height of the figure (m).
    pub height: f64,
    /// Radius of the figure (m).
    pub radius: f64,
    /// Body colour (lower half) and head colour (upper half).
    pub colors: [[u8; 3]; 2],
    /// Body temperature (K).
    pub temperature: f64,
}

/// A person walking back and forth along a segment: a short-lived obstacle.
#[derive(Clone, Debug, PartialEq)]
pub struct Person {
    /// One end of the walk (m).
    pub from: DVec2,
    /// The other end (m).
    pub to: DVec2,
    /// Walking speed (m/s).
    pub speed: f64,
    /// Body radius (m).
    pub radius: f64,
    /// Height (m).
    pub height: f64,
    /// Where the walk starts, as a fraction of one way (0 = at `from`).
    pub phase: f64,
    /// Clothing.
    pub surface: Surface,
    /// Surface temperature (K).
    pub temperature: f64,
}

impl Person {
    /// Position at time `t` (s): a triangle wave between the ends.
    pub fn position_at(&self, t: f64) -> DVec2 {
        let length = (self.to - self.from).length();
        if length < 1e-9 || self.speed <= 0.0 {
            return self.from;
        }
        let travelled = self.phase * length + self.speed * t;
        let s = travelled.rem_euclid(2.0 * length);
        let along = if s <= length { s } else { 2.0 * length - s };
        self.from + (self.to - self.from) * (along / length)
    }

    /// The person as a solid at time `t`.
    pub fn solid_at(&self, index: usize, t: f64) -> Solid {
        Solid::cylinder(
            SolidKind::Person(index),
            self.position_at(t),
            self.radius,
            0.0,
            self.height,
            self.surface,
            self.temperature,
        )
    }
}

/// A floor area with its own grip (and look).
#[derive(Clone, Debug, PartialEq)]
pub struct FloorRegion {
    /// Simple polygon (m).
    pub polygon: Vec<DVec2>,
    /// Slip factor: 0 = dry floor, 1 = ice.
    pub slip: f64,
    /// Floor colour inside the region, if it differs.
    pub color: Option<[u8; 3]>,
}

impl FloorRegion {
    /// Whether the region contains `p` (even–odd rule).
    pub fn contains(&self, p: DVec2) -> bool {
        let n = self.polygon.len();
        let mut inside = false;
        let mut j = n - 1;
        for i in 0..n {
            let (a, b) = (self.polygon[i], self.polygon[j]);
            if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
                inside = !inside;
            }
            j = i;
        }
        inside
    }
}

/// One segment of a scripted drive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DriveSegment {
    /// How long (s).
    pub duration: f64,
    /// Commanded velocity during it.
    pub twist: Twist,
}

/// Waypoints for the built-in route follower.
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    /// Waypoints (m), driven in order.
    pub waypoints: Vec<DVec2>,
    /// Start again from the first waypoint after the last.
    pub repeat: bool,
    /// Cruise speed (m/s).
    pub speed: f64,
}

/// A loaded and checked world.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// Name (built-in name or file stem).
    pub name: String,
    /// Static solids.
    pub solids: Vec<Solid>,
    /// Victims (each also a solid in `solids`).
    pub victims: Vec<Victim>,
    /// Walking people (dynamic solids).
    pub people: Vec<Person>,
    /// Floor regions with their slip factor.
    pub floor_regions: Vec<FloorRegion>,
    /// The floor's look.
    pub floor_surface: Surface,
    /// Temperature of everything that is not warm (K).
    pub ambient_temperature: f64,
    /// Where the robot starts.
    pub start: Pose2,
    /// A route to drive, if any.
    pub route: Option<Route>,
    /// A velocity script to drive, if any (takes precedence over the route).
    pub script: Vec<DriveSegment>,
}

impl World {
    /// Slip factor of the floor at `p` (the largest of the regions containing it).
    pub fn slip_at(&self, p: DVec2) -> f64 {
        self.floor_regions
            .iter()
            .filter(|r| r.contains(p))
            .map(|r| r.slip)
            .fold(0.0, f64::max)
    }

    /// Axis-aligned bounds of everything in the world, with a margin (m).
    pub fn bounds(&self) -> (DVec2, DVec2) {
        let mut lo = self.start.position();
        let mut hi = lo;
        let mut grow = |p: DVec2| {
            lo = lo.min(p);
            hi = hi.max(p);
        };
        for s in &self.solids {
            for p in &s.footprint {
                grow(*p);
            }
        }
        for person in &self.people {
            grow(person.from);
            grow(person.to);
        }
        for region in &self.floor_regions {
            for p in &region.polygon {
                grow(*p);
            }
        }
        if let Some(route) = &self.route {
            for p in &route.waypoints {
                grow(*p);
            }
        }
        (lo - DVec2::splat(1.0), hi + DVec2::splat(1.0))
    }
}
