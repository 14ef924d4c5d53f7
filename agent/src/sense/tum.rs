//! RGB-D frames in the TUM RGB-D benchmark layout: `rgb/` and `depth/` PNGs (depth 16-bit,
//! 5000 units per metre), `rgb.txt`, `depth.txt` and `groundtruth.txt` (camera poses,
//! `timestamp tx ty tz qx qy qz qw`). Simulated runs add ground truth beside it.

use crate::files::AtomicFile;
use crate::geom::Pose3;
use crate::sense::{CameraIntrinsics, RgbdFrame, ThermalFrame};
use anyhow::{Context, Result};
use image::{DynamicImage, ImageBuffer, ImageFormat, Luma, Rgb};
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Depth PNG units per metre, as in the TUM benchmark.
pub const DEPTH_SCALE: f64 = 5000.0;

/// An index file, put in its place only when the folder is finished: a run cut short leaves
/// frames but no index that claims them whole.
fn create(path: &Path) -> Result<AtomicFile> {
    Ok(AtomicFile::create(path)?)
}

/// Writes an image as a PNG, whole or not at all.
pub fn save_png(image: impl Into<DynamicImage>, path: &Path) -> Result<()> {
    let mut bytes = Vec::new();
    image
        .into()
        .write_to(&mut std::io::Cursor::new(&mut bytes), ImageFormat::Png)
        .with_context(|| format!("cannot encode {}", path.display()))?;
    crate::files::write(path, bytes)?;
    Ok(())
}

fn pose_line(time: f64, pose: &Pose3) -> String {
    let t = pose.translation;
    let q = pose.rotation;
    format!(
        "{time:.6} {:.6} {:.6} {:.6} {:.7} {:.7} {:.7} {:.7}",
        t.x, t.y, t.z, q.x, q.y, q.z, q.w
    )
}

/// Writes frames into a TUM-layout folder.
pub struct TumWriter {
    dir: PathBuf,
    rgb_index: AtomicFile,
    depth_index: AtomicFile,
    groundtruth: AtomicFile,
    surface_index: AtomicFile,
    robot: AtomicFile,
    arm: AtomicFile,
    thermal_index: AtomicFile,
}

impl TumWriter {
    /// Creates the folder layout under `dir`.
    pub fn create(dir: &Path) -> Result<Self> {
        for sub in ["rgb", "depth", "surface", "thermal"] {
            fs::create_dir_all(dir.join(sub))
                .with_context(|| format!("cannot create {}", dir.join(sub).display()))?;
        }
        let mut writer = Self {
            dir: dir.to_path_buf(),
            rgb_index: create(&dir.join("rgb.txt"))?,
            depth_index: create(&dir.join("depth.txt"))?,
            groundtruth: create(&dir.join("groundtruth.txt"))?,
            surface_index: create(&dir.join("surface.txt"))?,
            robot: create(&dir.join("robot.txt"))?,
            arm: create(&dir.join("arm.txt"))?,
            thermal_index: create(&dir.join("thermal.txt"))?,
        };
        writeln!(writer.rgb_index, "# color images\n# timestamp filename")?;
        writeln!(
            writer.depth_index,
            "# depth maps (16-bit PNG, {DEPTH_SCALE} units per metre, 0 = no measurement)\n# timestamp filename"
        )?;
        writeln!(
            writer.groundtruth,
            "# true camera optical frame (z forward, x right, y down) in the world\n# timestamp tx ty tz qx qy qz qw"
        )?;
        writeln!(
            writer.surface_index,
            "# per-pixel surface ids (16-bit PNG, 0 = nothing; see surfaces.txt)\n# timestamp filename"
        )?;
        writeln!(
            writer.robot,
            "# true base_link in the world at each frame\n# timestamp tx ty tz qx qy qz qw"
        )?;
        writeln!(
            writer.arm,
            "# arm joint angles as the encoders reported them (rad)\n# timestamp q1 q2 q3 q4"
        )?;
        writeln!(
            writer.thermal_index,
            "# thermal images (16-bit PNG, centikelvin)\n# timestamp filename tx ty tz qx qy qz qw"
        )?;
        Ok(writer)
    }

    /// Writes the intrinsics file (`fx fy cx cy width height depth_scale`).
    pub fn intrinsics(&self, k: &CameraIntrinsics, name: &str) -> Result<()> {
        let mut out = create(&self.dir.join(name))?;
        writeln!(out, "# fx fy cx cy width height depth_scale")?;
        writeln!(
            out,
            "{} {} {} {} {} {} {}",
            k.fx, k.fy, k.cx, k.cy, k.width, k.height, DEPTH_SCALE
        )?;
        out.commit()?;
        Ok(())
    }

    /// Writes one RGB-D frame with its true camera pose, surface ids and robot pose.
    pub fn frame(
        &mut self,
        frame: &RgbdFrame,
        camera: &Pose3,
        surface_ids: &[u32],
        robot: &Pose3,
    ) -> Result<()> {
        let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
        let name = format!("{:.6}.png", frame.time);
        let rgb: ImageBuffer<Rgb<u8>, Vec<u8>> =
            ImageBuffer::from_raw(w, h, frame.rgb.iter().flatten().copied().collect())
                .context("colour buffer has the wrong size")?;
        let path = self.dir.join("rgb").join(&name);
        save_png(rgb, &path)?;
        let depth: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(
            w,
            h,
            frame
                .depth
                .iter()
                .map(|&d| (f64::from(d) * DEPTH_SCALE).round().clamp(0.0, 65535.0) as u16)
                .collect(),
        )
        .context("depth buffer has the wrong size")?;
        let path = self.dir.join("depth").join(&name);
        save_png(depth, &path)?;
        let ids = surface_ids
            .iter()
            .map(|&i| u16::try_from(i))
            .collect::<Result<Vec<u16>, _>>()
            .map_err(|_| {
                anyhow::anyhow!(
                    "the world has more than 65535 faces: surface ids do not fit the 16-bit PNGs"
                )
            })?;
        let ids: ImageBuffer<Luma<u16>, Vec<u16>> =
            ImageBuffer::from_raw(w, h, ids).context("surface buffer has the wrong size")?;
        let path = self.dir.join("surface").join(&name);
        save_png(ids, &path)?;
        writeln!(self.rgb_index, "{:.6} rgb/{name}", frame.time)?;
        writeln!(self.depth_index, "{:.6} depth/{name}", frame.time)?;
        writeln!(self.surface_index, "{:.6} surface/{name}", frame.time)?;
        writeln!(self.groundtruth, "{}", pose_line(frame.time, camera))?;
        writeln!(self.robot, "{}", pose_line(frame.time, robot))?;
        let q = frame.arm.joints;
        writeln!(
            self.arm,
            "{:.6} {:.6} {:.6} {:.6} {:.6}",
            frame.time, q[0], q[1], q[2], q[3]
        )?;
        Ok(())
    }

    /// Writes one thermal frame with its true camera pose.
    pub fn thermal(&mut self, frame: &ThermalFrame, camera: &Pose3) -> Result<()> {
        let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
        let name = format!("{:.6}.png", frame.time);
        let image: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(
            w,
            h,
            frame
                .kelvin
                .iter()
                .map(|&k| (f64::from(k) * 100.0).round().clamp(0.0, 65535.0) as u16)
                .collect(),
        )
        .context("thermal buffer has the wrong size")?;
        let path = self.dir.join("thermal").join(&name);
        save_png(image, &path)?;
        let pose = pose_line(frame.time, camera);
        let pose = pose.split_once(' ').map_or("", |(_, rest)| rest);
        writeln!(
            self.thermal_index,
            "{:.6} thermal/{name} {pose}",
            frame.time
        )?;
        Ok(())
    }

    /// Puts every index file in its place: the folder is whole from here.
    pub fn finish(self) -> Result<()> {
        for out in [
            self.rgb_index,
            self.depth_index,
            self.groundtruth,
            self.surface_index,
            self.robot,
            self.arm,
            self.thermal_index,
        ] {
            out.commit()?;
        }
        Ok(())
    }
}
