//! A radio you can make bad: a UDP relay between stations and the agent (QUIC is UDP) that
//! loses, delays, reorders, caps and cuts datagrams as a radio at the edge of its range does,
//! seeded so that a run can be had again. The kernel here has no netem, so the impairment is
//! in user space, and only on loopback addresses.

pub mod bench;
pub mod channel;
pub mod relay;
pub mod window;

use channel::{ChannelConfig, Loss};
use std::net::SocketAddr;
use std::time::Duration;

/// The demo's robot (cameras on) behind a relay whose both ways are `channel`, and a station's
/// link to it through the relay: what the benches run each profile on.
pub struct DemoBehindRadio {
    /// The robot.
    pub robot: crate::demo::DemoRobot,
    /// The station's link, through the relay.
    pub link: crate::link::StationLink,
    /// How to connect again (through the relay).
    pub config: crate::link::ConnectConfig,
    /// The relay.
    pub relay: relay::Relay,
    /// What runs the relay: dropped last.
    _runtime: tokio::runtime::Runtime,
}

/// Starts the demo's robot in `world` behind `channel` (chance from `seed`) and connects to it.
pub fn demo_behind(
    world: &str,
    channel: &ChannelConfig,
    seed: u64,
) -> anyhow::Result<DemoBehindRadio> {
    let runtime = tokio::runtime::Runtime::new()?;
    let (robot, direct, mut config) = crate::demo::start(
        &crate::demo::DemoOptions {
            world: world.to_string(),
            seed: 7,
            record: None,
            cameras: true,
        },
        "bench",
    )?;
    drop(direct);
    let relay = runtime.block_on(relay::Relay::start(
        "127.0.0.1:0".parse()?,
        config.agent,
        channel.clone(),
        channel.clone(),
        seed,
    ))?;
    config.agent = relay.address();
    let link = crate::link::StationLink::connect(config.clone())?;
    Ok(DemoBehindRadio {
        robot,
        link,
        config,
        relay,
        _runtime: runtime,
    })
}

/// What `station radio` was asked.
#[derive(clap::Args, Debug, Clone)]
pub struct RadioOptions {
    /// Where stations connect (a loopback address).
    #[arg(long, default_value = "127.0.0.1:7448")]
    pub listen: SocketAddr,
    /// The agent's address (a loopback address).
    #[arg(long, default_value = "127.0.0.1:7447")]
    pub agent: SocketAddr,
    /// good, edge, behind-concrete or outage.
    #[arg(long, default_value = "edge")]
    pub profile: String,
    /// Seed of the radio's chance: the same seed, the same radio.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// With `--profile outage`: when the outage starts (s from the relay's start).
    #[arg(long, default_value_t = 10.0)]
    pub outage_at: f64,
    /// With `--profile outage`: how long it lasts (s).
    #[arg(long, default_value_t = 30.0)]
    pub outage: f64,
    /// Stop after this many seconds (default: when interrupted).
    #[arg(long)]
    pub duration: Option<f64>,
}

/// Runs the relay as `options` say, printing what it did every 5 s.
pub fn run(options: &RadioOptions) -> anyhow::Result<()> {
    let profile =
        profile(&options.profile, options.outage_at, options.outage).ok_or_else(|| {
            anyhow::anyhow!(
                "no radio profile {:?}: one of {}",
                options.profile,
                PROFILES.join(", ")
            )
        })?;
    let runtime = tokio::runtime::Runtime::new()?;
    runtime.block_on(async {
        let relay = relay::Relay::start(
            options.listen,
            options.agent,
            profile.channel.clone(),
            profile.channel.clone(),
            options.seed,
        )
        .await?;
        println!(
            "radio '{}' on {} → {} (seed {})",
            profile.name,
            relay.address(),
            options.agent,
            options.seed
        );
        let started = std::time::Instant::now();
        loop {
            let left = options
                .duration
                .map(|d| d - started.elapsed().as_secs_f64());
            if left.is_some_and(|l| l <= 0.0) {
                break;
            }
            let wait = left.map_or(5.0, |l| l.min(5.0));
            tokio::select! {
                () = tokio::time::sleep(Duration::from_secs_f64(wait)) => {}
                _ = tokio::signal::ctrl_c() => break,
            }
            let s = relay.stats();
            let seconds = started.elapsed().as_secs_f64();
            for (way, d) in [("up", s.up), ("down", s.down)] {
                println!(
                    "{seconds:6.1} s {way:>4}: {} offered, {} arrived ({:.1} kB/s), {} lost, {} \
                     dropped by the full queue, {} in outages; queue wait p50 {:.0} ms, p99 {:.0} ms; \
                     transit p50 {:.0} ms, p99 {:.0} ms",
                    d.offered,
                    d.arrived,
                    d.bytes_arrived as f64 / seconds / 1e3,
                    d.lost,
                    d.queue_full,
                    d.outage,
                    d.queue_wait(0.5) * 1e3,
                    d.queue_wait(0.99) * 1e3,
                    d.transit(0.5) * 1e3,
                    d.transit(0.99) * 1e3,
                );
            }
        }
        anyhow::Ok(())
    })
}

/// A radio as the operators meet it, both directions alike.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// Its name (`good`, `edge`, `behind-concrete`, `outage`).
    pub name: &'static str,
    /// Each direction.
    pub channel: ChannelConfig,
}

/// The mean length of a burst of loss (datagrams): a few, as a person or a door passing.
const BURST: f64 = 4.0;

/// The radio profiles by name: `good` (1 % loss, 20 ms), `edge` (10 % bursty loss, 150 ± 50 ms,
/// 1 Mbit/s with a 64 kB queue), `behind-concrete` (30 % bursty loss, 300 ± 100 ms, 200 kbit/s)
/// and `outage` (good, but cut for `outage` seconds from `outage_at`).
pub fn profile(name: &str, outage_at: f64, outage: f64) -> Option<Profile> {
    let channel = match name {
        "good" => ChannelConfig {
            loss: Loss::independent(0.01),
            delay: 0.020,
            ..ChannelConfig::default()
        },
        "edge" => ChannelConfig {
            loss: Loss::bursty(0.10, BURST),
            delay: 0.150,
            jitter: 0.050,
            rate: Some(1e6),
            queue: 64_000,
            ..ChannelConfig::default()
        },
        "behind-concrete" => ChannelConfig {
            loss: Loss::bursty(0.30, BURST),
            delay: 0.300,
            jitter: 0.100,
            rate: Some(200e3),
            queue: 64_000,
            ..ChannelConfig::default()
        },
        "outage" => ChannelConfig {
            outages: vec![(outage_at, outage)],
            ..profile("good", 0.0, 0.0)?.channel
        },
        _ => return None,
    };
    let name = PROFILES.iter().find(|p| **p == name)?;
    Some(Profile { name, channel })
}

/// The profiles' names.
pub const PROFILES: [&str; 4] = ["good", "edge", "behind-concrete", "outage"];

#[cfg(test)]
mod tests {
    #[test]
    fn every_profile_is_known_by_its_name_and_none_other() {
        for name in super::PROFILES {
            let p = super::profile(name, 10.0, 30.0).unwrap();
            assert_eq!(p.name, name);
        }
        let edge = super::profile("edge", 0.0, 0.0).unwrap().channel;
        assert!((edge.loss.mean() - 0.10).abs() < 1e-9);
        assert_eq!(edge.rate, Some(1e6));
        let out = super::profile("outage", 10.0, 30.0).unwrap().channel;
        assert_eq!(out.outages, vec![(10.0, 30.0)]);
        assert!(super::profile("wifi", 0.0, 0.0).is_none());
    }
}
