//! The 3D view's camera: it orbits a target point in the map frame (z up), pans and zooms.

use super::gpu::CameraUniform;
use glam::{Mat4, Vec2, Vec3};

/// An orbit camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    /// The point looked at (m, map frame).
    pub target: Vec3,
    /// Distance from the target (m).
    pub distance: f32,
    /// Heading of the camera around the target (rad, counter-clockwise from x).
    pub yaw: f32,
    /// Elevation above the horizon (rad).
    pub pitch: f32,
    /// Vertical field of view (rad).
    pub fov_y: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self {
            target: Vec3::ZERO,
            distance: 14.0,
            yaw: -2.2,
            pitch: 0.85,
            fov_y: 50f32.to_radians(),
        }
    }
}

const NEAR: f32 = 0.05;
const FAR: f32 = 500.0;

impl OrbitCamera {
    /// Where the camera is.
    pub fn eye(&self) -> Vec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + self.distance * Vec3::new(cp * cy, cp * sy, sp)
    }

    /// Projection × view for a viewport of `aspect` width / height (wgpu's 0 to 1 depth).
    pub fn view_proj(&self, aspect: f32) -> Mat4 {
        let view = glam::camera::rh::view::look_at_mat4(self.eye(), self.target, Vec3::Z);
        // WebGPU's clip space is DirectX's: depth 0 to 1, y up.
        let proj =
            glam::camera::rh::proj::directx::perspective(self.fov_y, aspect.max(1e-3), NEAR, FAR);
        proj * view
    }

    /// The shader's uniform for a `size` (px) viewport, splats of `point_radius` (m).
    pub fn uniform(&self, size: [u32; 2], point_radius: f32) -> CameraUniform {
        let [w, h] = [size[0].max(1) as f32, size[1].max(1) as f32];
        CameraUniform {
            view_proj: self.view_proj(w / h).to_cols_array_2d(),
            viewport: [w, h],
            focal_px: 0.5 * h / (0.5 * self.fov_y).tan(),
            point_radius,
            eye: self.eye().to_array(),
            _pad: 0.0,
        }
    }

    /// Where a map point appears in a `size` viewport (px from its top left), if in front.
    pub fn project(&self, point: Vec3, size: Vec2) -> Option<Vec2> {
        let clip = self.view_proj(size.x / size.y.max(1.0)) * point.extend(1.0);
        if clip.w <= NEAR {
            return None;
        }
        let ndc = clip.truncate() / clip.w;
        Some(Vec2::new(
            (ndc.x + 1.0) * 0.5 * size.x,
            (1.0 - ndc.y) * 0.5 * size.y,
        ))
    }

    /// Turns the camera by a drag of `delta` px.
    pub fn orbit(&mut self, delta: Vec2) {
        self.yaw -= delta.x * 0.008;
        self.pitch = (self.pitch + delta.y * 0.008).clamp(0.05, 1.55);
    }

    /// Moves the target by a drag of `delta` px in a viewport `height` px high, in the ground
    /// plane, so the point under the cursor stays under it.
    pub fn pan(&mut self, delta: Vec2, height: f32) {
        let metres_per_px = 2.0 * self.distance * (0.5 * self.fov_y).tan() / height.max(1.0);
        let (sy, cy) = self.yaw.sin_cos();
        // Screen right and screen up, flattened onto the ground.
        let right = Vec3::new(-sy, cy, 0.0);
        let up = Vec3::new(-cy, -sy, 0.0);
        self.target += (-delta.x * right + delta.y * up) * metres_per_px;
    }

    /// Zooms by `factor` (> 1: closer).
    pub fn zoom(&mut self, factor: f32) {
        self.distance = (self.distance / factor.max(1e-3)).clamp(0.5, 300.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_projects_to_the_centre_and_map_y_to_the_right_when_looking_back_along_x() {
        let camera = OrbitCamera {
            target: Vec3::new(2.0, 1.0, 0.0),
            yaw: 0.0,
            pitch: 0.6,
            ..Default::default()
        };
        let size = Vec2::new(800.0, 600.0);
        let centre = camera.project(camera.target, size).unwrap();
        assert!((centre - size / 2.0).length() < 1e-3, "{centre}");
        // Looking along −x from +x: map +y is on the screen's right.
        let plus_y = camera
            .project(camera.target + Vec3::new(0.0, 1.0, 0.0), size)
            .unwrap();
        assert!(plus_y.x > centre.x, "{plus_y} vs {centre}");
        let above = camera.project(camera.target + Vec3::Z, size).unwrap();
        assert!(above.y < centre.y);
        // Behind the camera: nothing.
        assert!(camera.project(camera.eye() * 2.0, size).is_none());
    }

    #[test]
    fn panning_keeps_the_ground_point_under_the_cursor() {
        let mut camera = OrbitCamera {
            pitch: 1.5,
            ..Default::default()
        };
        let size = Vec2::new(800.0, 600.0);
        let ground = Vec3::new(0.5, -0.3, 0.0);
        let before = camera.project(ground, size).unwrap();
        camera.pan(Vec2::new(40.0, -25.0), size.y);
        let after = camera.project(ground, size).unwrap();
        let moved = after - before;
        assert!((moved - Vec2::new(40.0, -25.0)).length() < 3.0, "{moved}");
    }
}
