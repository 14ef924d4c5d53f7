//! A ROS 2 robot's RGB-D camera as the loop takes it: colour and depth come as two
//! `sensor_msgs/Image` streams at the camera's rate, their intrinsics in `CameraInfo`, and, where
//! the camera is on an arm, the joints in `JointState`. A frame is a colour image and the depth
//! image whose stamps are within [`PAIRED_WITHIN`], placed by the joints read within
//! [`JOINTS_WITHIN`] of it. The loop wants a frame now and then (what perception sees) and one
//! at once after it asks (a keyframe, taken once the robot stands), not 30 a second: only those
//! are decoded.

use super::readings;
use crate::ros2_node::msgs::Image;
use crate::sense::{ArmState, CameraIntrinsics, RgbdFrame};
use std::collections::VecDeque;

/// Colour and depth whose stamps are this close (s) are one frame: half a frame at 30 Hz, so a
/// camera whose streams are not synchronised still pairs each image with its own moment's.
pub const PAIRED_WITHIN: f64 = 0.017;

/// Joints read this close (s) to a frame place it: at a 50 Hz joint state, within two readings.
pub const JOINTS_WITHIN: f64 = 0.05;

/// A frame is passed on this often (s) when none is asked for.
pub const FRAME_EVERY: f64 = 1.0;

/// Images older than the newest by more than this (s) are let go unpaired: enough for the
/// other stream and the joints to catch up, and no more (a second of 640 × 480 colour and depth
/// at 30 Hz would hold 45 MB that no frame is ever made of: a frame is the newest pair).
const KEPT: f64 = 0.25;

/// Which of the camera's messages a fault is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// The colour image.
    Colour,
    /// The depth image.
    Depth,
    /// The camera info.
    Info,
    /// The joint states.
    Joints,
}

/// The camera's messages as they come, and the frames made of them.
#[derive(Debug)]
pub struct CameraStream {
    colour: VecDeque<(f64, Image)>,
    depth: VecDeque<(f64, Image)>,
    intrinsics: Option<CameraIntrinsics>,
    /// The arm's joints by time; None where frames are placed by the arm's rest (no joint
    /// states are read).
    joints: Option<VecDeque<(f64, [f64; 4])>>,
    rest: [f64; 4],
    /// When a frame was asked for (our clock, s): the next one taken at or after it goes out.
    asked: Option<f64>,
    /// The stamp of the last frame passed on.
    last_passed: Option<f64>,
}

impl CameraStream {
    /// A camera whose frames are placed by joint states (`with_joints`) or, without them, by
    /// the arm's `rest` joints (a fixed camera ignores them).
    pub fn new(with_joints: bool, rest: [f64; 4]) -> Self {
        Self {
            colour: VecDeque::new(),
            depth: VecDeque::new(),
            intrinsics: None,
            joints: with_joints.then(VecDeque::new),
            rest,
            asked: None,
            last_passed: None,
        }
    }

    /// A colour image taken at `time`.
    pub fn colour(&mut self, time: f64, image: Image) {
        keep(&mut self.colour, time, image);
    }

    /// A depth image taken at `time`.
    pub fn depth(&mut self, time: f64, image: Image) {
        keep(&mut self.depth, time, image);
    }

    /// The camera's intrinsics, from its latest camera info.
    pub fn intrinsics(&mut self, intrinsics: CameraIntrinsics) {
        self.intrinsics = Some(intrinsics);
    }

    /// The arm's joints read at `time`.
    pub fn joints(&mut self, time: f64, joints: [f64; 4]) {
        if let Some(trail) = &mut self.joints {
            keep(trail, time, joints);
        }
    }

    /// The loop asks for a frame taken at `now` or later.
    pub fn ask(&mut self, now: f64) {
        self.asked = Some(now);
    }

    /// The next frame due, if one is: the newest colour image with its depth (and joints) at
    /// or after the time asked, or, unasked, once every [`FRAME_EVERY`]. A pair that cannot be
    /// made into a frame is given up, and said which part was at fault.
    pub fn next_frame(&mut self) -> Option<Result<RgbdFrame, (Part, String)>> {
        let after = match (self.asked, self.last_passed) {
            (Some(asked), _) => asked,
            (None, Some(last)) => last + FRAME_EVERY,
            (None, None) => f64::NEG_INFINITY,
        };
        let (time, colour, depth) = self.pair(after)?;
        let arm = match &self.joints {
            None => self.rest,
            Some(trail) => match nearest(trail, time) {
                Some(joints) => joints,
                // Joints later than the frame came, none close to it: the frame cannot be placed.
                None if trail.back().is_some_and(|(t, _)| *t > time + JOINTS_WITHIN) => {
                    self.passed(time);
                    return Some(Err((
                        Part::Joints,
                        format!("no joint state within {JOINTS_WITHIN} s of a camera frame"),
                    )));
                }
                None => {
                    // Not yet: they may be on their way.
                    self.colour.push_front((time, colour));
                    self.depth.push_front((time, depth));
                    return None;
                }
            },
        };
        self.passed(time);
        Some(self.frame(time, &colour, &depth, arm))
    }

    fn passed(&mut self, time: f64) {
        self.last_passed = Some(time);
        self.asked = None;
    }

    /// The newest colour image at or after `after` with a depth image within [`PAIRED_WITHIN`]
    /// of it, taken out with everything older.
    fn pair(&mut self, after: f64) -> Option<(f64, Image, Image)> {
        let (index, depth_index) = self
            .colour
            .iter()
            .enumerate()
            .rev()
            .filter(|(_, (t, _))| *t >= after)
            .find_map(|(i, (t, _))| {
                self.depth
                    .iter()
                    .position(|(d, _)| (d - t).abs() <= PAIRED_WITHIN)
                    .map(|j| (i, j))
            })?;
        let (time, colour) = self.colour.drain(..=index).next_back()?;
        let (_, depth) = self.depth.drain(..=depth_index).next_back()?;
        Some((time, colour, depth))
    }

    fn frame(
        &self,
        time: f64,
        colour: &Image,
        depth: &Image,
        joints: [f64; 4],
    ) -> Result<RgbdFrame, (Part, String)> {
        let intrinsics = self.intrinsics.ok_or((
            Part::Info,
            "no camera info yet: a frame left unplaced".to_string(),
        ))?;
        let size = |i: &Image| (i.width, i.height);
        if size(colour) != size(depth) {
            return Err((
                Part::Depth,
                format!(
                    "depth of {}×{} beside colour of {}×{}: depth must be registered to colour",
                    depth.width, depth.height, colour.width, colour.height
                ),
            ));
        }
        if size(colour) != (intrinsics.width, intrinsics.height) {
            return Err((
                Part::Info,
                format!(
                    "camera info for {}×{} images, and images of {}×{}",
                    intrinsics.width, intrinsics.height, colour.width, colour.height
                ),
            ));
        }
        let rgb = readings::colour(colour).map_err(|e| (Part::Colour, e))?;
        let depth = readings::depth(depth).map_err(|e| (Part::Depth, e))?;
        Ok(RgbdFrame {
            time,
            intrinsics,
            depth,
            rgb,
            arm: ArmState { time, joints },
        })
    }
}

/// Adds `value` taken at `time`, in time order (an older one is dropped), keeping [`KEPT`].
fn keep<T>(queue: &mut VecDeque<(f64, T)>, time: f64, value: T) {
    if queue.back().is_some_and(|(t, _)| *t > time) {
        return;
    }
    queue.push_back((time, value));
    while queue.front().is_some_and(|(t, _)| time - t > KEPT) {
        queue.pop_front();
    }
}

/// The joints read nearest `time`, within [`JOINTS_WITHIN`].
fn nearest(trail: &VecDeque<(f64, [f64; 4])>, time: f64) -> Option<[f64; 4]> {
    trail
        .iter()
        .filter(|(t, _)| (t - time).abs() <= JOINTS_WITHIN)
        .min_by(|a, b| (a.0 - time).abs().total_cmp(&(b.0 - time).abs()))
        .map(|(_, j)| *j)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, width: u32, bytes: usize, fill: u8) -> Image {
        Image {
            width,
            height: 1,
            encoding: encoding.into(),
            step: width * bytes as u32,
            data: vec![fill; width as usize * bytes],
            ..Image::default()
        }
    }

    fn camera(with_joints: bool) -> CameraStream {
        let mut c = CameraStream::new(with_joints, [0.0; 4]);
        c.intrinsics(CameraIntrinsics {
            width: 2,
            height: 1,
            fx: 1.0,
            fy: 1.0,
            cx: 0.5,
            cy: 0.0,
        });
        c
    }

    #[test]
    fn colour_pairs_with_the_depth_of_its_own_moment_and_frames_come_when_due() {
        let mut c = camera(false);
        // Unsynchronised streams at 30 Hz, depth 10 ms after colour.
        for k in 0..30 {
            let t = f64::from(k) / 30.0;
            c.colour(t, image("rgb8", 2, 3, k as u8));
            c.depth(t + 0.010, image("16UC1", 2, 2, 0));
        }
        // The first frame is the newest pair.
        let first = c.next_frame().unwrap().unwrap();
        assert!((first.time - 29.0 / 30.0).abs() < 1e-9);
        assert_eq!(first.rgb[0], [29; 3]);
        // Nothing more until a second has passed, unless asked.
        for k in 30..45 {
            let t = f64::from(k) / 30.0;
            c.colour(t, image("rgb8", 2, 3, k as u8));
            c.depth(t + 0.010, image("16UC1", 2, 2, 0));
        }
        assert!(c.next_frame().is_none());
        c.ask(1.4);
        let asked = c.next_frame().unwrap().unwrap();
        assert!(asked.time >= 1.4 && asked.time < 1.5, "{}", asked.time);
        // Depth too far from any colour image: no frame.
        let mut c = camera(false);
        c.colour(1.0, image("rgb8", 2, 3, 0));
        c.depth(1.03, image("16UC1", 2, 2, 0));
        assert!(c.next_frame().is_none());
    }

    #[test]
    fn a_frame_on_an_arm_waits_for_its_joints_and_is_given_up_without_them() {
        let mut c = camera(true);
        c.colour(1.0, image("rgb8", 2, 3, 0));
        c.depth(1.0, image("16UC1", 2, 2, 0));
        assert!(c.next_frame().is_none(), "no joints yet: it waits");
        c.joints(1.02, [0.1, 0.2, 0.3, 0.4]);
        let frame = c.next_frame().unwrap().unwrap();
        assert_eq!(frame.arm.joints, [0.1, 0.2, 0.3, 0.4]);
        c.ask(2.0);
        c.colour(2.0, image("rgb8", 2, 3, 0));
        c.depth(2.0, image("16UC1", 2, 2, 0));
        c.joints(2.2, [0.0; 4]);
        let (part, why) = c.next_frame().unwrap().unwrap_err();
        assert_eq!(part, Part::Joints);
        assert!(why.contains("joint state"), "{why}");
    }

    #[test]
    fn images_of_other_sizes_than_their_camera_info_are_refused_by_part() {
        let mut c = camera(false);
        c.colour(1.0, image("rgb8", 2, 3, 0));
        c.depth(1.0, image("16UC1", 3, 2, 0));
        assert_eq!(c.next_frame().unwrap().unwrap_err().0, Part::Depth);
        c.ask(2.0);
        c.colour(2.0, image("rgb8", 3, 3, 0));
        c.depth(2.0, image("16UC1", 3, 2, 0));
        assert_eq!(c.next_frame().unwrap().unwrap_err().0, Part::Info);
        c.ask(3.0);
        let mut short = image("rgb8", 2, 3, 0);
        short.data.truncate(4);
        c.colour(3.0, short);
        c.depth(3.0, image("16UC1", 2, 2, 0));
        let (part, why) = c.next_frame().unwrap().unwrap_err();
        assert_eq!(part, Part::Colour);
        assert!(why.contains("4 bytes"), "{why}");
    }
}
