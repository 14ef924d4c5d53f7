//! `station bench-window`: whether the operator's window stays responsive, and says what is out
//! of date, while the radio is bad. For each profile: the demo's robot (cameras on) exploring on
//! its own behind the relay, and the station's whole window (top bar, map, panels; the 3D view
//! needs a GPU and is left out) run frame after frame at 60 Hz in a headless egui, each frame
//! timed from its input to its triangles. The link runs on its own thread and the window only
//! takes what has arrived, so a bad radio must not lengthen a frame; the figures show whether
//! it does, against the good radio's in the same run.

use crate::app::StationApp;
use crate::latencies::Latencies;
use crate::link::wall_time;
use crate::panels::Action;
use crate::robot::{ROBOT_COLOURS, Robot};
use crate::staleness::Severity;
use proto::messages::{CommandBody, Mode, Strategy};
use std::time::{Duration, Instant};

/// What `station bench-window` was asked.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchWindowOptions {
    /// The profiles, in order (comma-separated); the first is the baseline.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "good,edge,behind-concrete,outage"
    )]
    pub profiles: Vec<String>,
    /// Seconds of frames per profile (an outage takes 10 s from a quarter of it).
    #[arg(long, default_value_t = 40.0)]
    pub seconds: f64,
    /// Seed of the radio's chance.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The robot's world.
    #[arg(long, default_value = "arena")]
    pub world: String,
}

/// One profile's figures.
struct WindowFigures {
    profile: String,
    frames: Latencies,
    slow_frames: u64,
    stale_frames: u64,
    lost_frames: u64,
    worst_told: Option<String>,
    tiles: usize,
}

/// A frame slower than this is one a 30 Hz eye sees dropped (ms).
const SLOW_FRAME_MS: f64 = 33.3;
const FRAME_PERIOD: Duration = Duration::from_micros(16_667);

/// Runs every profile asked and prints the table.
pub fn run(options: &BenchWindowOptions) -> anyhow::Result<()> {
    let mut rows: Vec<WindowFigures> = Vec::new();
    for name in &options.profiles {
        let profile = super::profile(name, options.seconds / 4.0, 10.0).ok_or_else(|| {
            anyhow::anyhow!(
                "no radio profile {name:?}: one of {}",
                super::PROFILES.join(", ")
            )
        })?;
        eprintln!("radio '{name}': {:.0} s of frames...", options.seconds);
        rows.push(bench_profile(name, &profile.channel, options)?);
    }
    println!();
    println!(
        "| profile | frame p50 / p99 / worst (ms) | p50 against {} | frames over {SLOW_FRAME_MS:.0} ms | frames telling something late / lost | the most told | map tiles held |",
        rows.first().map_or("–", |r| r.profile.as_str())
    );
    println!("|---|---|---|---|---|---|---|");
    let base = rows.first().and_then(|r| r.frames.quantile(0.5));
    let ms = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.2}"));
    for f in &rows {
        let n = f.frames.count().max(1) as f64;
        let ratio = match (f.frames.quantile(0.5), base) {
            (Some(a), Some(b)) if b > 0.0 => format!("{:.2}×", a / b),
            _ => "–".into(),
        };
        println!(
            "| {} | {} / {} / {} | {ratio} | {} of {} | {:.1} % / {:.1} % | {} | {} |",
            f.profile,
            ms(f.frames.quantile(0.5)),
            ms(f.frames.quantile(0.99)),
            ms(f.frames.quantile(1.0)),
            f.slow_frames,
            f.frames.count(),
            100.0 * f.stale_frames as f64 / n,
            100.0 * f.lost_frames as f64 / n,
            f.worst_told.as_deref().unwrap_or("nothing"),
            f.tiles
        );
    }
    Ok(())
}

fn bench_profile(
    name: &str,
    channel: &super::channel::ChannelConfig,
    options: &BenchWindowOptions,
) -> anyhow::Result<WindowFigures> {
    let radio = super::demo_behind(&options.world, channel, options.seed)?;
    let mut app = StationApp::new(
        None,
        vec![Robot::reconnecting(
            radio.link,
            radio.config,
            ROBOT_COLOURS[0],
        )],
    );
    let ctx = egui::Context::default();
    let screen = egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1280.0, 800.0));
    let started = Instant::now();
    let mut figures = WindowFigures {
        profile: name.to_string(),
        frames: Latencies::default(),
        slow_frames: 0,
        stale_frames: 0,
        lost_frames: 0,
        worst_told: None,
        tiles: 0,
    };
    let mut worst_age = 0.0;
    let mut asked = Instant::now() - Duration::from_secs(10);
    let mut next = Instant::now();
    while started.elapsed().as_secs_f64() < options.seconds {
        // Let loose, and asked again until the agent says so (the radio may lose the asking).
        let exploring = app.robots[0].mode() == Some(Mode::Autonomy(Strategy::WallFollowLeft));
        if !exploring && asked.elapsed() > Duration::from_secs(1) {
            asked = Instant::now();
            app.act(Action::Command(
                0,
                CommandBody::SetMode(Mode::Autonomy(Strategy::WallFollowLeft)),
            ));
        }
        let input = egui::RawInput {
            screen_rect: Some(screen),
            time: Some(started.elapsed().as_secs_f64()),
            ..Default::default()
        };
        let frame_start = Instant::now();
        let output = ctx.run_ui(input, |ui| app.frame(ui));
        let triangles = ctx.tessellate(output.shapes, output.pixels_per_point);
        let took_ms = frame_start.elapsed().as_secs_f64() * 1e3;
        drop(triangles);
        figures.frames.push(took_ms);
        if took_ms > SLOW_FRAME_MS {
            figures.slow_frames += 1;
        }
        let stale = app.robots[0].staleness(wall_time());
        if let Some(worst) = stale.first() {
            figures.stale_frames += 1;
            if worst.severity == Severity::Lost {
                figures.lost_frames += 1;
            }
            if worst.age_s > worst_age {
                worst_age = worst.age_s;
                figures.worst_told = Some(worst.words());
            }
        }
        next += FRAME_PERIOD;
        match next.checked_duration_since(Instant::now()) {
            Some(wait) => std::thread::sleep(wait),
            None => next = Instant::now(),
        }
    }
    figures.tiles = app.robots[0].mirror.tiles.len();
    Ok(figures)
}
