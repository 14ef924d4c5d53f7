//! `agent laser-emulator` (a Hokuyo played by the simulator, over SCIP 2.0 on TCP) and
//! `agent laser-info` (what a sensor says of itself, in words: the first check of a new one).

use crate::sense::hokuyo::clock::{SensorClock, Unwrapper, shortest_trip};
use crate::sense::hokuyo::driver::{DriverConfig, LaserAddress, Link};
use crate::sense::hokuyo::emulator::{self, EmulatorConfig};
use crate::sense::hokuyo::model::Model;
use crate::sense::sim::world::load_world;
use crate::sense::sim::{SimConfig, Simulator};
use anyhow::Context;
use std::time::Instant;

/// Options of `agent laser-emulator`.
pub struct EmulatorOptions {
    /// The world whose route the sensor is carried along.
    pub world: String,
    /// The model played.
    pub model: Model,
    /// Where to listen.
    pub listen: String,
    /// The counter at start (s).
    pub clock_offset: f64,
    /// The counter's drift (parts per million, fast if positive).
    pub clock_drift_ppm: f64,
    /// Seed of the simulator's noise.
    pub seed: u64,
    /// Also appear as a serial device (a pseudo-terminal), as a USB sensor does.
    pub pty: bool,
}

/// Serves the emulated sensor until interrupted.
pub fn run_emulator(options: EmulatorOptions) -> anyhow::Result<()> {
    let mut config = SimConfig::default();
    emulator::configure_laser(&mut config, options.model);
    let world = load_world(&options.world, &config.robot)?;
    let sim = Simulator::new(world, config, options.seed);
    let emulator = emulator::start(
        EmulatorConfig {
            model: options.model,
            clock_offset: options.clock_offset,
            clock_drift: options.clock_drift_ppm * 1e-6,
            seed: options.seed,
            ..EmulatorConfig::default()
        },
        sim,
    );
    let local = emulator::serve_in_background(emulator, &options.listen)
        .with_context(|| format!("listening on {}", options.listen))?;
    eprintln!(
        "{} emulated on tcp://{local} along the {} route (counter offset {} s, drift {} ppm)",
        options.model.parameters().model,
        options.world,
        options.clock_offset,
        options.clock_drift_ppm
    );
    if options.pty {
        let device = emulator::serve_on_pty(local).context("opening a pseudo-terminal")?;
        eprintln!("and as a USB sensor on serial:{}", device.display());
    }
    // The sensor lives on its own threads until the process is interrupted.
    loop {
        std::thread::park();
    }
}

/// Prints what the sensor at `address` says of itself, and its clock.
pub fn laser_info(address: &LaserAddress) -> anyhow::Result<()> {
    let origin = Instant::now();
    let mut link = Link::open(address, origin).with_context(|| format!("opening {address}"))?;
    let info = link
        .identify()
        .with_context(|| format!("asking {address} who it is"))?;
    println!("{address}");
    println!("version (VV):");
    for (k, v) in &info.version {
        println!("  {k}: {v}");
    }
    let p = &info.parameters;
    println!("parameters (PP):");
    println!("  model: {}", p.model);
    println!(
        "  range: {:.3} to {:.3} m",
        f64::from(p.min_range_mm) * 1e-3,
        f64::from(p.max_range_mm) * 1e-3
    );
    println!(
        "  steps {} to {} of {} a turn ({:.4}° each), straight ahead at {}: {:.1}° to {:.1}°",
        p.first_step,
        p.last_step,
        p.steps_per_turn,
        p.step_angle().to_degrees(),
        p.front_step,
        p.bearing(p.first_step).to_degrees(),
        p.bearing(p.last_step).to_degrees()
    );
    println!(
        "  {} rpm: a scan every {:.1} ms",
        p.rpm,
        p.scan_period() * 1e3
    );
    println!("state (II):");
    for (k, v) in &info.state {
        println!("  {k}: {v}");
    }
    let handshakes = DriverConfig::new(address.clone()).handshakes;
    let exchanges = link.handshake(handshakes, &mut Unwrapper::default())?;
    let trip = shortest_trip(&exchanges);
    if let Some(clock) = SensorClock::from_handshake(&exchanges) {
        println!(
            "clock (TM): the counter read {:.3} s when this host's clock read 0 (shortest round trip {:.3} ms)",
            -clock.offset(),
            trip * 1e3
        );
    }
    Ok(())
}
