//! The robot's landmarks (victims, hazards, points of interest) as the operators marked and
//! edited them. Every change gets a new revision; an edit must name the revision it was made
//! against, so two operators never overwrite each other unknowingly. Deleted landmarks leave a
//! tombstone, so a station that reconnects learns of the deletion too.

use crate::geom::Pose3;
use crate::sense::RgbdFrame;
use proto::geometry::Point3;
use proto::messages::{
    AgentMessage, Landmark, LandmarkChange, LandmarkEdit, LandmarkKind, LandmarkMark, Mode,
    VictimState,
};
use std::collections::{BTreeMap, HashMap};

/// Longest note kept (bytes).
pub const MAX_NOTE: usize = 4096;

/// The landmarks, with tombstones of deleted ones.
#[derive(Debug, Default)]
pub struct LandmarkStore {
    live: BTreeMap<u64, Landmark>,
    /// Deleted landmark id → the revision that deleted it.
    removed: BTreeMap<u64, u64>,
    next_id: u64,
    revision: u64,
}

fn valid_point(p: &Point3) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

impl LandmarkStore {
    fn next_revision(&mut self) -> u64 {
        self.revision += 1;
        self.revision
    }

    /// The latest revision: it changes with every mark, move, edit and deletion.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Marks a new landmark by `author` at `now`; the message to send everyone.
    pub fn mark(
        &mut self,
        mark: &LandmarkMark,
        author: &str,
        now: f64,
    ) -> Result<AgentMessage, String> {
        if !valid_point(&mark.position) {
            return Err("the landmark's position is not a finite point".into());
        }
        if mark.note.len() > MAX_NOTE {
            return Err(format!("the note is longer than {MAX_NOTE} bytes"));
        }
        self.next_id += 1;
        let landmark = Landmark {
            id: self.next_id,
            revision: self.next_revision(),
            kind: mark.kind,
            position: mark.position,
            victim_state: mark.victim_state,
            note: mark.note.clone(),
            author: author.to_string(),
            created: now,
            evidence: Vec::new(),
        };
        self.live.insert(landmark.id, landmark.clone());
        Ok(AgentMessage::Landmark(landmark))
    }

    /// A victim the thermal camera found at `position` (m, map frame), its warmest pixel
    /// `kelvin`: a landmark by the agent for the operators to judge; the message to send (none
    /// for a position that is not a finite point).
    pub fn victim_found(
        &mut self,
        position: [f64; 2],
        kelvin: f64,
        now: f64,
    ) -> Option<AgentMessage> {
        let mark = LandmarkMark {
            kind: LandmarkKind::Victim,
            position: Point3 {
                x: position[0],
                y: position[1],
                z: 0.0,
            },
            victim_state: VictimState::Unknown,
            note: format!("found by the thermal camera: {:.1} °C", kelvin - 273.15),
        };
        self.mark(&mark, "agent", now).ok()
    }

    /// Applies an edit by `author`; the message to send everyone.
    pub fn edit(&mut self, edit: &LandmarkEdit, author: &str) -> Result<AgentMessage, String> {
        if self.removed.contains_key(&edit.id) {
            return Err(format!("landmark {} was deleted", edit.id));
        }
        let current = self
            .live
            .get(&edit.id)
            .map(|l| l.revision)
            .ok_or_else(|| format!("there is no landmark {}", edit.id))?;
        if current != edit.base_revision {
            return Err(format!(
                "landmark {} changed since you saw it (revision {current}, yours {}): look again",
                edit.id, edit.base_revision
            ));
        }
        match &edit.change {
            LandmarkChange::Move(p) if !valid_point(p) => {
                return Err("the new position is not a finite point".into());
            }
            LandmarkChange::Note(n) if n.len() > MAX_NOTE => {
                return Err(format!("the note is longer than {MAX_NOTE} bytes"));
            }
            _ => {}
        }
        let revision = self.next_revision();
        if edit.change == LandmarkChange::Remove {
            self.live.remove(&edit.id);
            self.removed.insert(edit.id, revision);
            return Ok(AgentMessage::LandmarkRemoved {
                id: edit.id,
                revision,
            });
        }
        let landmark = self.live.get_mut(&edit.id).expect("checked above");
        match &edit.change {
            LandmarkChange::Move(p) => landmark.position = *p,
            LandmarkChange::VictimState(v) => landmark.victim_state = *v,
            LandmarkChange::Note(n) => landmark.note = n.clone(),
            LandmarkChange::Kind(k) => landmark.kind = *k,
            LandmarkChange::Remove => unreachable!("handled above"),
        }
        landmark.revision = revision;
        landmark.author = author.to_string();
        Ok(AgentMessage::Landmark(landmark.clone()))
    }

    /// SLAM has corrected the path landmark `id` was placed from: it moves to `position` with
    /// it. The message to send everyone (none for a landmark gone or a position not finite).
    pub fn relocate(&mut self, id: u64, position: Point3) -> Option<AgentMessage> {
        if !valid_point(&position) || !self.live.contains_key(&id) {
            return None;
        }
        let revision = self.next_revision();
        let landmark = self.live.get_mut(&id)?;
        landmark.position = position;
        landmark.revision = revision;
        Some(AgentMessage::Landmark(landmark.clone()))
    }

    /// What a station holding `held` (id, revision) lacks: landmarks it does not hold in their
    /// latest revision, and deletions of ones it holds.
    pub fn due(&self, held: &[(u64, u64)]) -> Vec<AgentMessage> {
        let held: HashMap<u64, u64> = held.iter().copied().collect();
        let mut out: Vec<AgentMessage> = self
            .live
            .values()
            .filter(|l| held.get(&l.id) != Some(&l.revision))
            .map(|l| AgentMessage::Landmark(l.clone()))
            .collect();
        out.extend(
            self.removed
                .iter()
                .filter(|(id, _)| held.contains_key(id))
                .map(|(&id, &revision)| AgentMessage::LandmarkRemoved { id, revision }),
        );
        out
    }

    /// The landmarks now.
    pub fn landmarks(&self) -> impl Iterator<Item = &Landmark> {
        self.live.values()
    }

    /// Keyframe `keyframe` shows landmark `id`: it joins the landmark's evidence; the message to
    /// send everyone, if that is news.
    pub fn add_evidence(&mut self, id: u64, keyframe: u64) -> Option<AgentMessage> {
        if self.live.get(&id)?.evidence.contains(&keyframe) {
            return None;
        }
        let revision = self.next_revision();
        let landmark = self.live.get_mut(&id).expect("checked above");
        landmark.evidence.push(keyframe);
        landmark.revision = revision;
        Some(AgentMessage::Landmark(landmark.clone()))
    }
}

/// Makes a landmark of each victim the thermal camera found for the first time and sends it
/// with `send`; whether autonomy should stop and scan there (it does at every victim it sees).
pub fn victims_seen(
    landmarks: &mut LandmarkStore,
    victims: &[([f64; 2], f64)],
    now: f64,
    mode: Mode,
    mut send: impl FnMut(AgentMessage),
) -> bool {
    for &(position, kelvin) in victims {
        if let Some(message) = landmarks.victim_found(position, kelvin, now) {
            send(message);
        }
    }
    !victims.is_empty() && matches!(mode, Mode::Autonomy(_))
}

/// Victims this far from the camera (m) are too small in its image to be evidence.
const EVIDENCE_RANGE: f64 = 6.0;

/// The victims a frame taken by `camera` (optical frame, map) shows: in its view, within
/// [`EVIDENCE_RANGE`], and not behind what its depth image saw there.
pub fn victims_in_view(landmarks: &LandmarkStore, frame: &RgbdFrame, camera: &Pose3) -> Vec<u64> {
    let k = &frame.intrinsics;
    let to_camera = camera.inverse();
    landmarks
        .landmarks()
        .filter(|l| l.kind == proto::messages::LandmarkKind::Victim)
        .filter(|l| {
            // A victim lies on the floor: look at a point a little above it.
            let p = glam::DVec3::new(l.position.x, l.position.y, l.position.z + 0.15);
            let q = to_camera.transform_point(p);
            if !(0.3..EVIDENCE_RANGE).contains(&q.z) {
                return false;
            }
            let u = q.x / q.z * k.fx + k.cx;
            let v = q.y / q.z * k.fy + k.cy;
            if u < 0.0 || v < 0.0 || u >= f64::from(k.width) || v >= f64::from(k.height) {
                return false;
            }
            let seen = f64::from(frame.depth[v as usize * k.width as usize + u as usize]);
            // No reading there, or one at or beyond the victim: nothing stands in between.
            seen <= 0.0 || seen >= q.z - 0.5
        })
        .map(|l| l.id)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::messages::{LandmarkKind, VictimState};

    #[test]
    fn a_keyframe_that_shows_a_victim_becomes_its_evidence_once() {
        let mut store = LandmarkStore::default();
        let Some(AgentMessage::Landmark(v)) = store.victim_found([1.0, 2.0], 309.0, 5.0) else {
            panic!("a victim is marked");
        };
        let Some(AgentMessage::Landmark(with)) = store.add_evidence(v.id, 7) else {
            panic!("new evidence is news");
        };
        assert_eq!(with.evidence, vec![7]);
        assert!(
            with.revision > v.revision,
            "a new revision, for stations to take it"
        );
        assert!(
            store.add_evidence(v.id, 7).is_none(),
            "the same keyframe twice is not news"
        );
        assert!(store.add_evidence(99, 7).is_none(), "no such landmark");
    }

    fn victim(note: &str) -> LandmarkMark {
        LandmarkMark {
            kind: LandmarkKind::Victim,
            position: Point3 {
                x: 2.0,
                y: -1.0,
                z: 0.3,
            },
            victim_state: VictimState::Unknown,
            note: note.into(),
        }
    }

    #[test]
    fn edits_of_a_stale_revision_are_refused_and_deletions_reach_late_stations() {
        let mut store = LandmarkStore::default();
        let AgentMessage::Landmark(first) =
            store.mark(&victim("under the table"), "a", 1.0).unwrap()
        else {
            panic!()
        };
        let edit = |base, change| LandmarkEdit {
            id: first.id,
            base_revision: base,
            change,
        };
        store
            .edit(
                &edit(
                    first.revision,
                    LandmarkChange::VictimState(VictimState::Conscious),
                ),
                "b",
            )
            .unwrap();
        // "a" edits what it saw before "b"'s change: refused, with both revisions.
        let err = store
            .edit(
                &edit(first.revision, LandmarkChange::Note("moved".into())),
                "a",
            )
            .unwrap_err();
        assert!(err.contains("changed since you saw it"), "{err}");
        let now = store.landmarks().next().unwrap().clone();
        assert_eq!(now.victim_state, VictimState::Conscious);
        assert_eq!(now.author, "b");
        // A station holding the old revision is due the new one; one holding it, nothing.
        assert_eq!(store.due(&[(first.id, first.revision)]).len(), 1);
        assert!(store.due(&[(now.id, now.revision)]).is_empty());
        store
            .edit(&edit(now.revision, LandmarkChange::Remove), "b")
            .unwrap();
        assert!(matches!(
            store.due(&[(now.id, now.revision)])[..],
            [AgentMessage::LandmarkRemoved { .. }]
        ));
        assert!(
            store.due(&[]).is_empty(),
            "a new station needs no tombstones"
        );
        let bad = LandmarkMark {
            position: Point3 {
                x: f64::NAN,
                y: 0.0,
                z: 0.0,
            },
            ..victim("")
        };
        assert!(store.mark(&bad, "a", 2.0).is_err());
    }
}
