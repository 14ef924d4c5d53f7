//! `station bench-render`: the 3D view's frame time for clouds of 1, 5 and 20 million points,
//! drawn by the station's own renderer into a window-sized target on the first adapter found.

use anyhow::Result;
use glam::Mat4;
use station::render::camera::OrbitCamera;
use station::render::gpu::{PointVertex, SceneRenderer, headless_device};
use std::time::Instant;

/// What to time.
#[derive(clap::Args, Debug)]
pub struct BenchOptions {
    /// Cloud sizes, in millions of points.
    #[arg(long, value_delimiter = ',', default_value = "1,5,20")]
    points: Vec<f64>,
    /// Frames timed per size (after two untimed ones).
    #[arg(long, default_value_t = 10)]
    frames: usize,
    /// Target width (px).
    #[arg(long, default_value_t = 1280)]
    width: u32,
    /// Target height (px).
    #[arg(long, default_value_t = 720)]
    height: u32,
    /// Points per keyframe buffer: a 320 × 240 frame's worth.
    #[arg(long, default_value_t = 76_800)]
    per_keyframe: usize,
}

/// A keyframe's worth of points in its own frame, as a camera sees a corner: 3 m × 3 m of floor
/// and a wall 3 m wide and 1.5 m high beyond it.
fn keyframe_points(seed: u64, n: usize) -> Vec<PointVertex> {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 40) as f32) / ((1u64 << 24) as f32)
    };
    (0..n)
        .map(|_| {
            let (a, b, face) = (next(), next(), next());
            let position = if face < 0.6 {
                [a * 3.0, b * 3.0 - 1.5, 0.0]
            } else {
                [3.0, a * 3.0 - 1.5, b * 1.5]
            };
            PointVertex {
                position,
                colour: [(a * 255.0) as u8, (b * 255.0) as u8, 160, 255],
            }
        })
        .collect()
}

/// Where keyframe `i` was taken: 4 m apart on a square spiral out from the origin (so the
/// keyframes of any run so far lie round the origin), each turned its own way.
fn keyframe_pose(i: u64) -> Mat4 {
    Mat4::from_rotation_translation(
        glam::Quat::from_rotation_z(i as f32 * 1.3),
        (spiral(i) * 4.0).extend(0.0),
    )
}

/// Cell `i` of a square spiral: (0, 0), (1, 0), (1, 1), (0, 1), (−1, 1), ...
fn spiral(i: u64) -> glam::Vec2 {
    let (mut x, mut y, mut dx, mut dy) = (0i64, 0i64, 1i64, 0i64);
    let (mut run, mut step, mut turns) = (1, 0, 0);
    for _ in 0..i {
        x += dx;
        y += dy;
        step += 1;
        if step == run {
            step = 0;
            (dx, dy) = (-dy, dx);
            turns += 1;
            if turns % 2 == 0 {
                run += 1;
            }
        }
    }
    glam::Vec2::new(x as f32, y as f32)
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// Runs the benchmark and prints its figures.
pub fn run(options: &BenchOptions) -> Result<()> {
    let (adapter, device, queue) = headless_device().map_err(anyhow::Error::msg)?;
    let info = adapter.get_info();
    println!(
        "adapter: {} ({:?}, {:?}), target {} x {}",
        info.name, info.backend, info.device_type, options.width, options.height
    );
    println!(
        "points (M) | keyframes | bytes/point | upload (s) |   view | all splats: median (ms) |    fps | culled, far as pixels: median (ms) |    fps | ratio"
    );
    let size = [options.width, options.height];
    let mut renderer = SceneRenderer::new(&device, &queue);
    let mut held = 0usize;
    let mut next_id = 0u64;
    let mut sizes = options.points.clone();
    sizes.sort_by(f64::total_cmp);
    for millions in sizes {
        let total = (millions * 1e6) as usize;
        let started = Instant::now();
        // Grow the scene to `total` points, keyframe by keyframe, as a run would.
        while held < total {
            let n = options.per_keyframe.min(total - held);
            let points = keyframe_points(next_id, n);
            renderer.set_cloud(next_id, &points, keyframe_pose(next_id));
            next_id += 1;
            held += n;
        }
        let upload = started.elapsed().as_secs_f64();
        // The whole scene in view, and the 3D view's default camera (following a robot) over
        // its middle.
        let extent = spiral(next_id).abs().max_element() * 4.0 + 4.0;
        let overview = OrbitCamera {
            distance: extent * 2.2,
            ..Default::default()
        };
        let frame_ms = |renderer: &mut SceneRenderer, lod: bool, camera: OrbitCamera| {
            renderer.level_of_detail = lod;
            let mut camera = camera;
            let mut times = Vec::with_capacity(options.frames);
            for frame in 0..options.frames + 2 {
                camera.yaw += 0.05;
                let uniform = camera.uniform(size, 0.006);
                let t = Instant::now();
                renderer.render_and_wait(size, &uniform);
                if frame >= 2 {
                    times.push(t.elapsed().as_secs_f64() * 1000.0);
                }
            }
            median(&mut times)
        };
        for (view, camera) in [("whole", overview), ("follow", OrbitCamera::default())] {
            let splats = frame_ms(&mut renderer, false, camera);
            let lod = frame_ms(&mut renderer, true, camera);
            println!(
                "{millions:>10} | {next_id:>9} | {:>11} | {upload:>10.2} | {view:>6} | {splats:>23.2} | {:>6.1} | {lod:>35.2} | {:>6.1} | {:.2}",
                renderer.point_bytes() / renderer.point_count().max(1),
                1000.0 / splats,
                1000.0 / lod,
                splats / lod
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spiral_visits_each_cell_once_and_stays_round_the_origin() {
        let cells: Vec<glam::Vec2> = (0..25).map(spiral).collect();
        assert_eq!(cells[0], glam::Vec2::ZERO);
        assert_eq!(cells[1], glam::Vec2::new(1.0, 0.0));
        assert_eq!(cells[2], glam::Vec2::new(1.0, 1.0));
        for (i, a) in cells.iter().enumerate() {
            assert!(a.abs().max_element() <= 2.0, "{a}");
            assert!(cells[..i].iter().all(|b| b != a), "{a} twice");
        }
    }
}

/// What `bench-seek` times.
#[derive(clap::Args, Debug)]
pub struct SeekOptions {
    /// A session recorded with `station --record`.
    session: std::path::PathBuf,
    /// Play the session this many times end to end, as one session (a 5-minute recording
    /// repeated 6 times is a 30-minute one).
    #[arg(long, default_value_t = 6)]
    repeat: usize,
    /// Seeks timed, to moments spread over the whole session.
    #[arg(long, default_value_t = 200)]
    seeks: usize,
}

/// Indexes a session and times seeks anywhere in it; prints medians and the worst.
pub fn seek(options: &SeekOptions) -> Result<()> {
    use station::review::session::{self, Session};
    use station::review::timeline::Timeline;
    let once = session::read(&options.session)?;
    let span = once
        .robots
        .iter()
        .filter_map(|r| r.messages.last())
        .map(|(t, _)| *t)
        .fold(0.0, f64::max);
    let mut long = Session::default();
    for (index, robot) in once.robots.iter().enumerate() {
        long.robots.push(session::RecordedRobot {
            name: robot.name.clone(),
            messages: Vec::new(),
        });
        for k in 0..options.repeat.max(1) {
            let shift = k as f64 * (span + 1.0);
            long.robots[index].messages.extend(
                robot
                    .messages
                    .iter()
                    .map(|(t, m)| (t + shift, relabel(m, k as u64))),
            );
        }
    }
    let messages: usize = long.robots.iter().map(|r| r.messages.len()).sum();
    let started = Instant::now();
    let timeline = Timeline::new(long);
    let index_s = started.elapsed().as_secs_f64();
    let (start, end) = timeline.span();
    println!(
        "session: {:.1} min, {messages} messages, {} snapshots, indexed in {index_s:.2} s",
        (end - start) / 60.0,
        timeline.snapshots()
    );
    let mut times = Vec::with_capacity(options.seeks);
    for i in 0..options.seeks {
        // Spread over the session, in a scrambled order (never the previous moment's cache).
        let at = start + (end - start) * ((i * 7919) % options.seeks) as f64 / options.seeks as f64;
        let t = Instant::now();
        for robot in 0..timeline.names().len() {
            let (mirror, _) = timeline.seek(robot, at);
            std::hint::black_box(&mirror);
        }
        times.push(t.elapsed().as_secs_f64() * 1000.0);
    }
    let worst = times.iter().copied().fold(0.0, f64::max);
    println!(
        "seek anywhere: median {:.2} ms, worst {worst:.2} ms ({} seeks)",
        median(&mut times),
        options.seeks
    );
    Ok(())
}

/// A message of the `k`-th repetition: keyframes and landmarks get ids of their own, so each
/// repetition adds to the session as a longer run would.
fn relabel(message: &proto::messages::AgentMessage, k: u64) -> proto::messages::AgentMessage {
    use proto::messages::AgentMessage;
    let offset = k << 32;
    match message {
        AgentMessage::Keyframe(kf) => {
            let mut kf = kf.clone();
            kf.header.id += offset;
            AgentMessage::Keyframe(kf)
        }
        AgentMessage::KeyframePoses(p) => {
            let mut p = p.clone();
            for (id, _) in &mut p.poses {
                *id += offset;
            }
            AgentMessage::KeyframePoses(p)
        }
        AgentMessage::Landmark(l) => {
            let mut l = l.clone();
            l.id += offset;
            AgentMessage::Landmark(l)
        }
        other => other.clone(),
    }
}
