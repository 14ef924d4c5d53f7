//! A top view of a world (solids shaded by height, slippery floor tinted, victims, people's
//! walks) with paths drawn over it, for `world.png`.

use super::reachable::ReachableArea;
use super::scene::Scene;
use super::world::{SolidKind, World};
use glam::DVec2;
use image::{Rgb, RgbImage};

/// Pixels per metre of the top view.
pub const PIXELS_PER_METRE: f64 = 40.0;

/// A drawn top view and the mapping from world to pixels.
pub struct TopView {
    /// The picture.
    pub image: RgbImage,
    origin: DVec2,
}

impl TopView {
    /// Draws the world.
    pub fn new(world: &World, scene: &Scene, reachable: Option<&ReachableArea>) -> Self {
        let (lo, hi) = world.bounds();
        let w = ((hi.x - lo.x) * PIXELS_PER_METRE).ceil() as u32;
        let h = ((hi.y - lo.y) * PIXELS_PER_METRE).ceil() as u32;
        let mut image = RgbImage::new(w.max(1), h.max(1));
        for py in 0..h {
            for px in 0..w {
                let p = lo
                    + DVec2::new(
                        (f64::from(px) + 0.5) / PIXELS_PER_METRE,
                        (f64::from(h - 1 - py) + 0.5) / PIXELS_PER_METRE,
                    );
                let color = match scene.top_solid_at(p) {
                    Some(i) => {
                        let solid = &world.solids[i];
                        let height = solid.top.height_at(p);
                        let base = match solid.kind {
                            SolidKind::Wall => [40.0, 40.0, 45.0],
                            SolidKind::Victim(_) => [220.0, 30.0, 30.0],
                            _ => solid.surface.color.map(f64::from),
                        };
                        let light = (0.75 + 0.5 * height.min(1.0)).min(1.2);
                        base.map(|c| (c * light).min(255.0) as u8)
                    }
                    None => {
                        let slip = world.slip_at(p);
                        let mut c = [235.0, 235.0, 230.0];
                        if slip > 0.0 {
                            c = [235.0 - 90.0 * slip, 235.0 - 40.0 * slip, 250.0];
                        }
                        if reachable.is_some_and(|r| !r.contains(p)) {
                            c = c.map(|v| v * 0.85);
                        }
                        c.map(|v| v as u8)
                    }
                };
                image.put_pixel(px, py, Rgb(color));
            }
        }
        let mut view = Self { image, origin: lo };
        for person in &world.people {
            view.polyline(&[person.from, person.to], [200, 0, 200], 1);
        }
        view.cross(world.start.position(), [0, 160, 0]);
        view
    }

    fn to_pixel(&self, p: DVec2) -> (f64, f64) {
        let h = f64::from(self.image.height());
        (
            (p.x - self.origin.x) * PIXELS_PER_METRE,
            h - (p.y - self.origin.y) * PIXELS_PER_METRE,
        )
    }

    fn dot(&mut self, x: f64, y: f64, color: [u8; 3], radius: i64) {
        let (cx, cy) = (x as i64, y as i64);
        for dy in -radius..=radius {
            for dx in -radius..=radius {
                let (px, py) = (cx + dx, cy + dy);
                if px >= 0
                    && py >= 0
                    && (px as u32) < self.image.width()
                    && (py as u32) < self.image.height()
                {
                    self.image.put_pixel(px as u32, py as u32, Rgb(color));
                }
            }
        }
    }

    /// Draws a path as connected line segments `radius` pixels thick.
    pub fn polyline(&mut self, points: &[DVec2], color: [u8; 3], radius: i64) {
        for pair in points.windows(2) {
            let (a, b) = (self.to_pixel(pair[0]), self.to_pixel(pair[1]));
            let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
            for s in 0..=steps {
                let t = s as f64 / steps as f64;
                self.dot(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t, color, radius);
            }
        }
    }

    /// Marks a point with a small cross.
    pub fn cross(&mut self, p: DVec2, color: [u8; 3]) {
        let (x, y) = self.to_pixel(p);
        for d in -6..=6 {
            self.dot(x + f64::from(d), y, color, 1);
            self.dot(x, y + f64::from(d), color, 1);
        }
    }
}
