//! The loop's settings: one file (`--settings S.toml`) for every command that runs the loop.

use crate::control::arbiter::ArbiterConfig;
use crate::control::safety::SafetyConfig;
use crate::explore::explorer::ExplorerConfig;
use crate::slam::fastslam::FastSlamConfig;
use crate::slam::graph::{ClosureTrust, GraphConfig};
use crate::track::TrackerConfig;

/// How the robot runs: `[arbiter]`, `[safety]`, `[tracker]`, `[fastslam]`, `[graph]`,
/// `[closure_trust]`, `[explorer.*]` and `[live]` of a settings file.
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopSettings {
    /// The command arbiter.
    pub arbiter: ArbiterConfig,
    /// The safety layer (its footprint is the robot description's).
    pub safety: SafetyConfig,
    /// The tracker.
    pub tracker: TrackerConfig,
    /// The SLAM stage (its `resolution` is the map's the stations get).
    pub fastslam: FastSlamConfig,
    /// Loop closure by the pose graph, on its own thread (`[graph]`; see [`robot_graph`]).
    pub graph: GraphConfig,
    /// When the graph takes a closure that disagrees with SLAM's path (`[closure_trust]`).
    pub closure_trust: ClosureTrust,
    /// Autonomous exploration (`[explorer.voronoi]`, `[explorer.explore]`, ...).
    pub explorer: ExplorerConfig,
    /// Rates of the loop's periodic work.
    pub live: RatesConfig,
}

/// Rates of what the loop does periodically (`[live]`).
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RatesConfig {
    /// Telemetry messages per second.
    pub telemetry_rate: f64,
    /// Seconds between rounds of map tiles to the stations.
    pub map_period: f64,
    /// Explorer steps per second.
    pub autonomy_rate: f64,
}

impl Default for RatesConfig {
    fn default() -> Self {
        Self {
            telemetry_rate: 5.0,
            map_period: 1.0,
            autonomy_rate: 10.0,
        }
    }
}

/// The pose graph as the robot loop runs it: on, as offline. Its corrections once lost the robot
/// by metres in maze and arena runs, each time after closures to like-looking places, 1.6–2.1 m
/// off SLAM's path; [`ClosureTrust`] now keeps such closures out until others agree with them.
pub fn robot_graph() -> GraphConfig {
    GraphConfig::default()
}

impl Default for LoopSettings {
    fn default() -> Self {
        Self {
            arbiter: ArbiterConfig::default(),
            safety: SafetyConfig::default(),
            tracker: TrackerConfig::default(),
            fastslam: FastSlamConfig::default(),
            graph: robot_graph(),
            closure_trust: ClosureTrust::default(),
            explorer: ExplorerConfig::default(),
            live: RatesConfig::default(),
        }
    }
}

impl LoopSettings {
    /// Reads a settings file; errors name the file, line and key.
    pub fn load(path: &std::path::Path) -> anyhow::Result<Self> {
        Ok(crate::config_file::load_toml(path)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_take_partial_sections_and_name_a_wrong_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("live.toml");
        std::fs::write(
            &path,
            "[arbiter]\nautonomy_without_link = false\n\n[live]\nmap_period = 2.0\n",
        )
        .unwrap();
        let s = LoopSettings::load(&path).unwrap();
        assert!(!s.arbiter.autonomy_without_link);
        assert_eq!(s.arbiter.deadman, 0.25);
        assert_eq!(s.live.map_period, 2.0);
        assert_eq!(s.live.telemetry_rate, 5.0);
        std::fs::write(&path, "[safety]\nstop_distance = 0.2\n").unwrap();
        let err = LoopSettings::load(&path).unwrap_err().to_string();
        assert!(
            err.contains("live.toml") && err.contains("stop_distance"),
            "{err}"
        );
        assert!(err.contains(":2:") || err.contains("line 2"), "{err}");
    }
}
