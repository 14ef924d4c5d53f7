//! Ground truth for exploration: the free area the robot can actually reach from its start,
//! on a grid, respecting its footprint and step height.

use super::robot::{RobotConfig, rest_on};
use super::scene::Scene;
use super::world::{TopPlane, World};
use crate::geom::Pose2;
use glam::DVec2;

/// Grid cell size (m), as the SLAM maps use.
pub const RESOLUTION: f64 = 0.05;

/// Cells where the robot's centre can get to from the start.
#[derive(Clone, Debug, PartialEq)]
pub struct ReachableArea {
    /// World position of cell (0, 0)'s corner (m).
    pub origin: DVec2,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Row-major: true where reachable.
    pub cells: Vec<bool>,
}

impl ReachableArea {
    /// Flood-fills from the start pose over cells where the footprint is free.
    pub fn compute(world: &World, scene: &Scene, robot: &RobotConfig) -> Self {
        let (lo, hi) = world.bounds();
        let width = ((hi.x - lo.x) / RESOLUTION).ceil() as usize;
        let height = ((hi.y - lo.y) / RESOLUTION).ceil() as usize;
        let mut cells = vec![false; width * height];

        let center = |i: usize| {
            lo + DVec2::new(
                ((i % width) as f64 + 0.5) * RESOLUTION,
                ((i / width) as f64 + 0.5) * RESOLUTION,
            )
        };
        let start = world.start.position();
        let sx = ((start.x - lo.x) / RESOLUTION) as usize;
        let sy = ((start.y - lo.y) / RESOLUTION) as usize;
        if sx >= width || sy >= height {
            return Self {
                origin: lo,
                width,
                height,
                cells,
            };
        }
        let first = sy * width + sx;
        let mut stack = vec![(first, 0.0f64)];
        while let Some((i, from_height)) = stack.pop() {
            // A cell is settled only once accepted: one refused when reached from a low
            // neighbour may still be reachable from a higher one.
            if cells[i] {
                continue;
            }
            let p = center(i);
            let (z, _, _, support) = rest_on(
                scene,
                Pose2::new(p.x, p.y, 0.0),
                &TopPlane::flat(from_height),
                robot,
            );
            if (z - from_height).abs() > robot.max_step_height
                || scene
                    .footprint_obstacle(p, robot.footprint_radius, &support, robot)
                    .is_some()
            {
                continue;
            }
            cells[i] = true;
            let (x, y) = (i % width, i / width);
            if x > 0 {
                stack.push((i - 1, z));
            }
            if x + 1 < width {
                stack.push((i + 1, z));
            }
            if y > 0 {
                stack.push((i - width, z));
            }
            if y + 1 < height {
                stack.push((i + width, z));
            }
        }
        Self {
            origin: lo,
            width,
            height,
            cells,
        }
    }

    /// The reachable area (m²).
    pub fn area(&self) -> f64 {
        self.cells.iter().filter(|&&c| c).count() as f64 * RESOLUTION * RESOLUTION
    }

    /// Writes the area as a ROS map_server map: `NAME.pgm` (reachable cells white, the rest
    /// black) and `NAME.yaml`, so tools that read occupancy maps can use it as ground truth.
    pub fn write_map_server(&self, dir: &std::path::Path, name: &str) -> std::io::Result<()> {
        let mut pgm = format!("P5\n{} {}\n255\n", self.width, self.height).into_bytes();
        for row in (0..self.height).rev() {
            let cells = &self.cells[row * self.width..(row + 1) * self.width];
            pgm.extend(cells.iter().map(|&free| if free { 254u8 } else { 0 }));
        }
        crate::files::write(&dir.join(format!("{name}.pgm")), pgm)?;
        crate::files::write(
            &dir.join(format!("{name}.yaml")),
            format!(
                "image: {name}.pgm\nresolution: {RESOLUTION}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
                self.origin.x, self.origin.y
            ),
        )?;
        Ok(())
    }

    /// Whether the cell containing `p` is reachable.
    pub fn contains(&self, p: DVec2) -> bool {
        let rel = (p - self.origin) / RESOLUTION;
        if rel.x < 0.0 || rel.y < 0.0 {
            return false;
        }
        let (x, y) = (rel.x as usize, rel.y as usize);
        x < self.width && y < self.height && self.cells[y * self.width + x]
    }
}
