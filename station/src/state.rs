//! The station's mirror of the robot: fed by the link (or, later, a recording), read by the UI
//! and by the headless figures.

use crate::latencies::Latencies;
use crate::staleness::Heard;
use proto::keyframe::Keyframe;
use proto::messages::{
    Ack, AgentMessage, AutonomyState, ControlState, Event, Holdings, Landmark, Lane, LocalGrid,
    MapInfo, PlanUpdate, PlaneSet, PoseUpdate, Telemetry,
};
use proto::tiles::{TileKey, map_hash};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::Arc;

/// What the station knows of the robot. Cheap to clone: tiles and keyframes are shared until
/// one changes (the review's snapshots are clones).
#[derive(Clone, Debug, Default)]
pub struct Mirror {
    /// The newest pose.
    pub pose: Option<PoseUpdate>,
    /// The newest telemetry.
    pub telemetry: Option<Telemetry>,
    /// Who controls, e-stop, mode.
    pub control: Option<ControlState>,
    /// Answers to this station's commands, oldest first: the latest [`ACKS_KEPT`].
    pub acks: VecDeque<Ack>,
    /// Commands the agent refused, all told.
    pub refused: u64,
    /// Events, oldest first.
    pub events: Vec<Event>,
    /// Map tiles: content hash and quantised log-odds cells.
    pub tiles: HashMap<TileKey, (u64, Arc<[i8]>)>,
    /// The agent's latest word on its map.
    pub map_info: Option<MapInfo>,
    /// Tiles taken in so far: changes whenever the map held does, so views redraw the map only
    /// then (the same number always means the same map, a review's seeks included).
    pub map_revision: u64,
    /// Tiles that failed their checks (corrupt, wrong hash), dropped.
    pub bad_tiles: u64,
    /// Landmarks by id.
    pub landmarks: BTreeMap<u64, Landmark>,
    /// Keyframes by id, each with its newest camera pose.
    pub keyframes: BTreeMap<u64, Arc<Keyframe>>,
    /// What autonomy is doing, as of its latest word.
    pub autonomy: Option<AutonomyState>,
    /// The route autonomy plans to take.
    pub plan: Option<PlanUpdate>,
    /// The Voronoi grid around the robot (its skeleton), for the overlay.
    pub local_grid: Option<LocalGrid>,
    /// Where the robot has been (m, map frame), from its poses: a point each time it moved
    /// [`PATH_STEP`] from the last, or the agent's own path when it sends one.
    pub path: Vec<[f64; 2]>,
    /// Planar segments by keyframe.
    pub planes: BTreeMap<u64, PlaneSet>,
    /// Figures of the link.
    pub stats: LinkStats,
    /// When each stream was last heard, for what the operator is told is out of date.
    pub heard: Heard,
}

/// Answers kept: enough for any command still awaited (a station hours on sends 40 teleops a
/// second, whose refusals are answered once a second).
pub const ACKS_KEPT: usize = 256;

/// Distance between recorded path points (m).
pub const PATH_STEP: f64 = 0.05;

/// Figures of the link, as it ran.
#[derive(Clone, Debug, Default)]
pub struct LinkStats {
    /// Poses received.
    pub poses: u64,
    /// Pose latencies (ms): arrival minus the agent's sending time.
    pub pose_latency: Latencies,
    /// Bytes received per lane.
    pub bytes: BTreeMap<&'static str, u64>,
    /// Map tiles received.
    pub tiles: u64,
    /// Keyframes received.
    pub keyframes: u64,
    /// Bytes of those keyframes on the wire.
    pub keyframe_bytes: u64,
}

fn lane_name(lane: Lane) -> &'static str {
    match lane {
        Lane::Control => "control",
        Lane::Datagram => "datagram",
        Lane::Landmarks => "landmarks",
        Lane::Map => "map",
        Lane::Keyframes => "keyframes",
    }
}

impl Mirror {
    /// Takes in one message that arrived at `wall_time` (s since the UNIX epoch) as `bytes`
    /// bytes on the wire.
    pub fn apply(&mut self, message: AgentMessage, bytes: usize, wall_time: f64) {
        let s = &mut self.stats;
        *s.bytes.entry(lane_name(message.lane())).or_default() += bytes as u64;
        self.heard.any = Some(wall_time);
        match message {
            // Datagrams may arrive out of order: an older pose never replaces a newer one.
            AgentMessage::Pose(p) if self.pose.is_none_or(|old| p.seq > old.seq) => {
                s.poses += 1;
                s.pose_latency.push((wall_time - p.sent_wall_time) * 1000.0);
                let here = [p.pose.x, p.pose.y];
                if self
                    .path
                    .last()
                    .is_none_or(|l| (l[0] - here[0]).hypot(l[1] - here[1]) >= PATH_STEP)
                {
                    self.path.push(here);
                }
                self.pose = Some(p);
                self.heard.pose = Some(wall_time);
            }
            AgentMessage::Telemetry(t) if self.telemetry.is_none_or(|old| t.seq > old.seq) => {
                self.telemetry = Some(t);
                self.heard.telemetry = Some(wall_time);
            }
            AgentMessage::Control(c) => self.control = Some(c),
            AgentMessage::Ack(a) => {
                if matches!(a.result, proto::messages::AckResult::Refused(_)) {
                    self.refused += 1;
                }
                if self.acks.len() == ACKS_KEPT {
                    self.acks.pop_front();
                }
                self.acks.push_back(a);
            }
            AgentMessage::Event(e) => self.events.push(e),
            AgentMessage::MapTile(tile) => {
                s.tiles += 1;
                match tile.unpack() {
                    Ok(cells) => {
                        self.tiles.insert(tile.key, (tile.hash, cells.into()));
                        self.map_revision += 1;
                    }
                    Err(_) => self.bad_tiles += 1,
                }
            }
            AgentMessage::MapInfo(info) => {
                // The map's geometry is part of what views draw (tiles come before it).
                if self.map_info != Some(info) {
                    self.map_revision += 1;
                }
                self.map_info = Some(info);
                self.heard.map = Some(wall_time);
            }
            // An older revision never replaces a newer one.
            AgentMessage::Landmark(l)
                if self
                    .landmarks
                    .get(&l.id)
                    .is_none_or(|old| l.revision > old.revision) =>
            {
                self.landmarks.insert(l.id, l);
            }
            AgentMessage::LandmarkRemoved { id, .. } => {
                self.landmarks.remove(&id);
            }
            AgentMessage::Keyframe(k) => {
                s.keyframes += 1;
                s.keyframe_bytes += bytes as u64;
                self.keyframes.insert(k.header.id, Arc::new(*k));
            }
            AgentMessage::Autonomy(a) => self.autonomy = Some(a),
            AgentMessage::Plan(p) => self.plan = Some(p),
            AgentMessage::LocalGrid(g) => self.local_grid = Some(g),
            AgentMessage::Path(p) => {
                self.path = p.poses.iter().map(|(_, q)| [q.x, q.y]).collect();
            }
            AgentMessage::Planes(p) => {
                self.planes.insert(p.keyframe, p);
            }
            // The pixels stay; only where the camera was changes.
            AgentMessage::KeyframePoses(moved) => {
                for (id, pose) in moved.poses {
                    if let Some(k) = self.keyframes.get_mut(&id) {
                        Arc::make_mut(k).header.camera_pose = pose;
                    }
                }
            }
            _ => {}
        }
    }
}

impl Mirror {
    /// Hash of the map held, comparable with the agent's [`MapInfo::map_hash`].
    pub fn map_hash(&self) -> u64 {
        map_hash(self.tiles.iter().map(|(k, (h, _))| (*k, *h)))
    }

    /// Whether the map held is the agent's, as of its latest word; `None` before any.
    pub fn map_equal(&self) -> Option<bool> {
        self.map_info.map(|info| info.map_hash == self.map_hash())
    }

    /// What this station holds, for a reconnection.
    pub fn holdings(&self) -> Holdings {
        Holdings {
            tiles: self.tiles.iter().map(|(k, (h, _))| (*k, *h)).collect(),
            landmarks: self
                .landmarks
                .values()
                .map(|l| (l.id, l.revision))
                .collect(),
            keyframes: self.keyframes.keys().copied().collect(),
        }
    }
}

/// The headless station's figures, as written to `--stats`.
#[derive(Debug, Serialize)]
pub struct StatsReport {
    /// Seconds the station was connected.
    pub duration_s: f64,
    /// Poses per second.
    pub pose_rate_hz: f64,
    /// Median pose latency (ms).
    pub pose_latency_p50_ms: Option<f64>,
    /// 99th-percentile pose latency (ms).
    pub pose_latency_p99_ms: Option<f64>,
    /// Bytes per second per lane.
    pub bytes_per_s: BTreeMap<&'static str, f64>,
    /// Map tiles received.
    pub tiles_received: u64,
    /// Keyframes received.
    pub keyframes_received: u64,
    /// Mean bytes per keyframe on the wire (`null` before any).
    pub bytes_per_keyframe: Option<f64>,
    /// Whether the mirror's map equals the agent's as of its latest map round (`null` before).
    pub map_hash_equal: Option<bool>,
    /// The hash of the map held.
    pub map_hash: u64,
    /// Whether the e-stop was latched as of the agent's latest word (`null` before any).
    pub estop_latched: Option<bool>,
    /// Commands refused by the agent (a refused teleop is answered once a second).
    pub commands_refused: u64,
    /// What autonomy said it was doing last (`null` if it never ran).
    pub autonomy_activity: Option<String>,
    /// The area autonomy has searched (m², `null` if it never ran).
    pub searched_area_m2: Option<f64>,
    /// Landmarks held at the end, of every kind and author.
    pub landmarks: usize,
    /// Of those, the victims the agent's thermal camera found.
    pub victims_found_by_agent: usize,
    /// Links made again after the radio dropped one (set by whoever reconnects).
    pub reconnections: u64,
}

/// The `p`-quantile (0 to 1) of `values` by the nearest-rank method.
pub fn quantile(values: &[f64], p: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Some(sorted[rank - 1])
}

impl Mirror {
    /// The figures over `duration_s` seconds of connection.
    pub fn report(&self, duration_s: f64) -> StatsReport {
        let s = &self.stats;
        let d = duration_s.max(1e-9);
        StatsReport {
            duration_s,
            pose_rate_hz: s.poses as f64 / d,
            pose_latency_p50_ms: s.pose_latency.quantile(0.5),
            pose_latency_p99_ms: s.pose_latency.quantile(0.99),
            bytes_per_s: s.bytes.iter().map(|(k, v)| (*k, *v as f64 / d)).collect(),
            tiles_received: s.tiles,
            keyframes_received: s.keyframes,
            bytes_per_keyframe: (s.keyframes > 0)
                .then(|| s.keyframe_bytes as f64 / s.keyframes as f64),
            map_hash_equal: self.map_equal(),
            map_hash: self.map_hash(),
            estop_latched: self.control.as_ref().map(|c| c.estop_latched),
            commands_refused: self.refused,
            autonomy_activity: self.autonomy.as_ref().map(|a| a.activity.clone()),
            searched_area_m2: self.autonomy.as_ref().map(|a| a.searched_area),
            landmarks: self.landmarks.len(),
            victims_found_by_agent: self
                .landmarks
                .values()
                .filter(|l| l.author == "agent" && l.kind == proto::messages::LandmarkKind::Victim)
                .count(),
            reconnections: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_quantiles() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.5), Some(50.0));
        assert_eq!(quantile(&v, 0.99), Some(99.0));
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn an_older_pose_never_replaces_a_newer_one() {
        let pose = |seq| {
            AgentMessage::Pose(PoseUpdate {
                seq,
                stamp: seq as f64,
                pose: Default::default(),
                covariance: [0.0; 9],
                sent_wall_time: 0.0,
            })
        };
        let mut m = Mirror::default();
        m.apply(pose(2), 50, 0.001);
        m.apply(pose(1), 50, 0.002);
        assert_eq!(m.pose.unwrap().seq, 2);
        assert_eq!(m.stats.poses, 1);
        assert_eq!(m.stats.bytes["datagram"], 100);
    }
}
