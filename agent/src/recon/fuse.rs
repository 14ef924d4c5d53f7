//! The reconstruction: keyframes in the world, each refined by ICP against the keyframes before
//! it that overlap it, the floor and the laser map; their planes merged across keyframes in the
//! world frame and named with gravity.

use super::classify::{Classified, ClassifyConfig, Staircase, classify, find_floor};
use super::cloud::{OrganisedCloud, VoxelCloud, normals};
use super::hull::{plane_hull, polygon_area_3d};
use super::icp::{Alignment, IcpConfig, KeyframeSurface, MapWalls, ScanWalls, Surfaces, align};
use super::segment::{Segment, SegmentConfig, Segmentation, segment};
use crate::geom::{Pose2, Pose3};
use crate::sense::CameraIntrinsics;
use crate::slam::grid::OccupancyGrid;
use glam::{DVec3, Vec3};

/// Reconstruction parameters.
#[derive(Clone, Debug, Default)]
pub struct ReconConfig {
    /// Plane segmentation.
    pub segment: SegmentConfig,
    /// ICP.
    pub icp: IcpConfig,
    /// Naming planes.
    pub classify: ClassifyConfig,
}

/// One RGB-D frame to add, and where the robot and arm place it.
pub struct FrameInput<'a> {
    /// Depth (m), row-major, 0 = none.
    pub depth: &'a [f32],
    /// Colour, row-major.
    pub rgb: &'a [[u8; 3]],
    /// Intrinsics.
    pub intrinsics: &'a CameraIntrinsics,
    /// Camera optical frame in the world.
    pub placed: Pose3,
    /// The laser scan taken with it, laid into the world by the same robot pose.
    pub scan: Option<&'a ScanWalls>,
}

/// Keyframes whose points and normals are kept for aligning new ones against, at most (about
/// 7 MB each at 640 × 480; see [`Reconstruction::thin_clouds`]). A new keyframe is aligned
/// against at most [`REFERENCES`] within [`OVERLAP_DISTANCE`], and a robot exploring takes one
/// every 8 m: eight cover the last 60 m of its way, all that a new one can overlap but on a
/// return, where the laser map and scan hold it instead. With 24, a two-hour mission's memory
/// rose by 3.5 MB a keyframe until the 24th, in its second hour.
pub const KEPT_CLOUDS: usize = 8;
/// Earlier keyframes a new one is aligned against, at most.
const REFERENCES: usize = 3;
/// A keyframe overlaps another if their cameras are this near (m) ...
const OVERLAP_DISTANCE: f64 = 3.0;
/// ... and look within this angle of each other (rad).
const OVERLAP_ANGLE: f64 = 1.2;
/// A newer keyframe whose camera is this near (m) and turned this little (rad) from an older
/// one's sees what it saw: half the overlap's reach, so whatever overlapped the older overlaps
/// the newer.
const SUPERSEDED: (f64, f64) = (OVERLAP_DISTANCE / 2.0, OVERLAP_ANGLE / 2.0);

/// How far apart cameras `a` and `b` are (m), and the angle between their optical axes (rad).
fn view_gap(a: &Pose3, b: &Pose3) -> (f64, f64) {
    let axis = |c: &Pose3| c.transform_vector(DVec3::Z);
    (
        a.translation.distance(b.translation),
        axis(a).angle_between(axis(b)),
    )
}

/// Whether cameras `a` and `b` look at the same place ([`SUPERSEDED`]).
fn same_view(a: &Pose3, b: &Pose3) -> bool {
    let (d, angle) = view_gap(a, b);
    d < SUPERSEDED.0 && angle < SUPERSEDED.1
}

/// One keyframe of the reconstruction.
pub struct ReconKeyframe {
    /// Its id.
    pub id: u64,
    /// Intrinsics.
    pub intrinsics: CameraIntrinsics,
    /// Cloud in its camera frame.
    pub cloud: OrganisedCloud,
    /// Normals in its camera frame.
    pub normals: Vec<Vec3>,
    /// Colour per pixel.
    pub rgb: Vec<[u8; 3]>,
    /// Where the robot and arm placed it.
    pub placed: Pose3,
    /// Where ICP put it.
    pub camera: Pose3,
    /// Its planes (camera frame).
    pub segmentation: Segmentation,
    /// What ICP did.
    pub alignment: Option<Alignment>,
    /// Seconds spent segmenting it (back-projection included) ...
    pub segment_seconds: f64,
    /// ... and aligning it.
    pub icp_seconds: f64,
}

impl ReconKeyframe {
    /// Its planes in the world.
    pub fn world_planes(&self) -> Vec<Segment> {
        self.segmentation
            .planes
            .iter()
            .map(|p| p.transformed(&self.camera))
            .collect()
    }
}

/// A plane of the world, merged from the keyframes that saw it.
#[derive(Clone, Debug)]
pub struct WorldPlane {
    /// The merged plane.
    pub plane: Segment,
    /// Keyframes that saw it.
    pub keyframes: Vec<u64>,
    /// Its label and measurements.
    pub class: Classified,
}

/// The keyframes so far.
#[derive(Default)]
pub struct Reconstruction {
    config: ReconConfig,
    keyframes: Vec<ReconKeyframe>,
    /// Gravity's up and the floor's height along it, once known.
    floor: Option<(DVec3, f64)>,
}

impl Reconstruction {
    /// An empty reconstruction; `floor` is up and the floor's height where known (a robot on its
    /// map's ground: +z and 0), otherwise found from the first keyframes.
    pub fn new(config: ReconConfig, floor: Option<(DVec3, f64)>) -> Self {
        Self {
            config,
            keyframes: Vec::new(),
            floor,
        }
    }

    /// The keyframes.
    pub fn keyframes(&self) -> &[ReconKeyframe] {
        &self.keyframes
    }

    /// Up and the floor's height, if known.
    pub fn floor(&self) -> Option<(DVec3, f64)> {
        self.floor
    }

    /// Sets up and the floor (found from data by [`estimate_floor`]).
    pub fn set_floor(&mut self, floor: (DVec3, f64)) {
        self.floor = Some(floor);
    }

    /// Segments a frame without adding it (to find the floor from data first).
    pub fn segment_frame(
        &self,
        depth: &[f32],
        rgb: &[[u8; 3]],
        k: &CameraIntrinsics,
    ) -> (OrganisedCloud, Segmentation) {
        let cloud = OrganisedCloud::from_depth(depth, k);
        let s = segment(&cloud, rgb, k, &self.config.segment);
        (cloud, s)
    }

    /// Adds a keyframe placed at `placed` (camera optical frame in the world): segments it and
    /// aligns it with ICP (when `refine`) against earlier keyframes, the floor and `map`.
    pub fn add(
        &mut self,
        id: u64,
        frame: FrameInput,
        map: Option<(&OccupancyGrid, Pose2)>,
        refine: bool,
    ) -> &ReconKeyframe {
        let FrameInput {
            depth,
            rgb,
            intrinsics: k,
            placed,
            scan,
        } = frame;
        let started = std::time::Instant::now();
        let (cloud, segmentation) = self.segment_frame(depth, rgb, k);
        let segment_seconds = started.elapsed().as_secs_f64();
        let normals = plane_normals(&cloud, &segmentation);
        let on_floor = self
            .floor
            .map(|floor| floor_pixels(&segmentation, &placed, floor));
        let aligning = std::time::Instant::now();
        let alignment = refine.then(|| {
            let references = self.references(&placed);
            let surfaces = Surfaces {
                keyframes: references
                    .iter()
                    .map(|&i| {
                        let r = &self.keyframes[i];
                        KeyframeSurface {
                            cloud: &r.cloud,
                            normals: &r.normals,
                            intrinsics: &r.intrinsics,
                            camera: r.camera,
                        }
                    })
                    .collect(),
                floor: self.floor,
                walls: map.map(|(map, frame)| MapWalls {
                    map,
                    frame,
                    occupied: 1.0,
                    heights: (0.1, 2.0),
                }),
                scan,
            };
            align(
                &cloud,
                &normals,
                on_floor.as_deref(),
                placed,
                &surfaces,
                &self.config.icp,
            )
        });
        let icp_seconds = aligning.elapsed().as_secs_f64();
        let camera = alignment.as_ref().map_or(placed, |a| a.camera);
        self.keyframes.push(ReconKeyframe {
            id,
            intrinsics: *k,
            cloud,
            normals,
            rgb: rgb.to_vec(),
            placed,
            camera,
            segmentation,
            alignment,
            segment_seconds,
            icp_seconds,
        });
        self.keyframes.last().expect("just pushed")
    }

    /// Moves keyframe `id` to `camera` (SLAM corrected the robot's pose it was taken at).
    pub fn move_keyframe(&mut self, id: u64, camera: Pose3) -> Option<&ReconKeyframe> {
        let k = self.keyframes.iter_mut().find(|k| k.id == id)?;
        k.camera = camera;
        Some(k)
    }

    /// Keyframe `id`.
    pub fn keyframe(&self, id: u64) -> Option<&ReconKeyframe> {
        self.keyframes.iter().find(|k| k.id == id)
    }

    /// Thins the pixels kept for aligning new keyframes against, so that they are bounded by the
    /// places and views seen, not by the time spent: the newest keyframe keeps all of its pixels
    /// (the caller may still want its colour); an older one keeps only what ICP reads (points and
    /// normals, about 7 MB at 640 × 480), drops them when a newer kept keyframe looks at the same
    /// place (cameras within [`SUPERSEDED`]: any keyframe that would have been aligned against it
    /// finds the newer one there), and drops them beyond the newest `count`. A thinned keyframe
    /// keeps its pose and planes.
    pub fn thin_clouds(&mut self, count: usize) {
        let newest = self.keyframes.len().saturating_sub(1);
        // Newest first: a keyframe gives way only to newer ones that keep their pixels.
        let mut kept: Vec<Pose3> = Vec::new();
        for (i, k) in self.keyframes.iter_mut().enumerate().rev() {
            if k.cloud.points.is_empty() {
                continue;
            }
            if i != newest {
                k.rgb = Vec::new();
                k.segmentation.labels = Vec::new();
                if kept.len() >= count || kept.iter().any(|newer| same_view(newer, &k.camera)) {
                    k.cloud.points = Vec::new();
                    k.normals = Vec::new();
                    continue;
                }
            }
            kept.push(k.camera);
        }
    }

    /// One keyframe's planes in the world, named with the floor.
    pub fn keyframe_planes(&self, id: u64) -> Vec<(Segment, Classified)> {
        let Some(k) = self.keyframe(id) else {
            return Vec::new();
        };
        let planes = k.world_planes();
        let (up, floor) = self.floor.unwrap_or((DVec3::Z, 0.0));
        let (classes, _) = classify(&planes, up, floor, &self.config.classify);
        planes.into_iter().zip(classes).collect()
    }

    /// Earlier keyframes that overlap a camera at `camera`, nearest first.
    fn references(&self, camera: &Pose3) -> Vec<usize> {
        let mut near: Vec<(f64, usize)> = self
            .keyframes
            .iter()
            .enumerate()
            .filter(|(_, k)| !k.cloud.points.is_empty())
            .filter_map(|(i, k)| {
                let (d, angle) = view_gap(&k.camera, camera);
                (d < OVERLAP_DISTANCE && angle < OVERLAP_ANGLE).then_some((d + angle, i))
            })
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        near.into_iter().take(REFERENCES).map(|(_, i)| i).collect()
    }

    /// Every keyframe's planes merged in the world and named.
    pub fn world_planes(&self) -> (Vec<WorldPlane>, Vec<Staircase>) {
        let mut merged: Vec<(Segment, Vec<u64>)> = Vec::new();
        for k in &self.keyframes {
            for p in k.world_planes() {
                match merged.iter_mut().find(|(m, _)| same_plane(m, &p)) {
                    Some((m, ids)) => {
                        *m = merge(m, &p);
                        if !ids.contains(&k.id) {
                            ids.push(k.id);
                        }
                    }
                    None => merged.push((p, vec![k.id])),
                }
            }
        }
        merged.sort_by(|a, b| b.0.area.total_cmp(&a.0.area));
        let planes: Vec<Segment> = merged.iter().map(|(p, _)| p.clone()).collect();
        let (up, floor) = self.floor.unwrap_or_else(|| {
            estimate_floor(&planes, &self.camera_ups(), &self.config.classify)
                .unwrap_or((DVec3::Z, 0.0))
        });
        let (classes, stairs) = classify(&planes, up, floor, &self.config.classify);
        let planes = merged
            .into_iter()
            .zip(classes)
            .map(|((plane, keyframes), class)| WorldPlane {
                plane,
                keyframes,
                class,
            })
            .collect();
        (planes, stairs)
    }

    /// Each keyframe's camera "up" (−y of the optical frame) and position, in the world.
    pub fn camera_ups(&self) -> Vec<(DVec3, DVec3)> {
        self.keyframes
            .iter()
            .map(|k| {
                (
                    k.camera.transform_vector(DVec3::NEG_Y),
                    k.camera.translation,
                )
            })
            .collect()
    }

    /// The coloured cloud of every keyframe as refined, one point per `voxel` metres.
    pub fn cloud(&self, voxel: f64) -> VoxelCloud {
        let mut cloud = VoxelCloud::new(voxel);
        for k in self.keyframes.iter().filter(|k| !k.cloud.points.is_empty()) {
            cloud.add_cloud(&k.cloud, &k.rgb, &k.camera);
        }
        cloud
    }
}

/// Normals for ICP: a plane's own for its pixels (fitted to thousands of points, so free of the
/// sensor's per-pixel noise), the local one elsewhere, over a span wide enough to average it.
pub fn plane_normals(cloud: &OrganisedCloud, segmentation: &Segmentation) -> Vec<Vec3> {
    let mut out = normals(cloud, 4);
    for (n, &l) in out.iter_mut().zip(&segmentation.labels) {
        if l > 0 {
            *n = segmentation.planes[l as usize - 1].normal.as_vec3();
        }
    }
    out
}

/// Pixels of the frame's planes that lie level and at the floor's height as placed.
fn floor_pixels(
    segmentation: &Segmentation,
    placed: &Pose3,
    (up, height): (DVec3, f64),
) -> Vec<bool> {
    let floor: Vec<bool> = segmentation
        .planes
        .iter()
        .map(|p| {
            let w = p.transformed(placed);
            w.normal.dot(up) > 10f64.to_radians().cos()
                && (w.centroid.dot(up) - height).abs() < 0.03
        })
        .collect();
    segmentation
        .labels
        .iter()
        .map(|&l| l > 0 && floor[l as usize - 1])
        .collect()
}

/// Whether two world planes are one: parallel within 10°, within the noise of each other along
/// the normal, and touching.
fn same_plane(a: &Segment, b: &Segment) -> bool {
    if a.normal.dot(b.normal) < 10f64.to_radians().cos() {
        return false;
    }
    let gap = 0.03 + 2.0 * (a.rms + b.rms);
    if (a.normal.dot(b.centroid) - a.offset).abs() > gap
        || (b.normal.dot(a.centroid) - b.offset).abs() > gap
    {
        return false;
    }
    // Touching: a hull corner of one within reach of the other's hull.
    let reach = 0.15;
    let near = |x: &Segment, y: &Segment| {
        x.hull
            .iter()
            .any(|p| y.hull.iter().any(|q| p.distance(*q) < reach) || inside(y, *p, reach))
    };
    near(a, b) || near(b, a)
}

/// Whether `p` lies within the convex hull of `plane`, grown by `margin` (m).
fn inside(plane: &Segment, p: DVec3, margin: f64) -> bool {
    let n = plane.hull.len();
    if n < 3 {
        return false;
    }
    (0..n).all(|i| {
        let a = plane.hull[i];
        let b = plane.hull[(i + 1) % n];
        // The hull runs anticlockwise about its normal: inside is to the left of each edge.
        let edge = b - a;
        let left = plane.normal.cross(edge).normalize_or_zero();
        (p - a).dot(left) >= -margin
    })
}

fn merge(a: &Segment, b: &Segment) -> Segment {
    let (wa, wb) = (a.pixels as f64, b.pixels as f64);
    let normal = (a.normal * wa + b.normal * wb).normalize();
    let centroid = (a.centroid * wa + b.centroid * wb) / (wa + wb);
    let corners: Vec<DVec3> = a.hull.iter().chain(&b.hull).copied().collect();
    let hull = plane_hull(&corners, centroid, normal);
    let area = (a.area + b.area)
        .min(polygon_area_3d(&hull))
        .max(a.area.max(b.area));
    let colour = std::array::from_fn(|i| {
        ((f64::from(a.colour[i]) * wa + f64::from(b.colour[i]) * wb) / (wa + wb)) as u8
    });
    Segment {
        normal,
        offset: normal.dot(centroid),
        centroid,
        pixels: a.pixels + b.pixels,
        rms: (a.rms * wa + b.rms * wb) / (wa + wb),
        hull,
        area,
        colour,
        reaches_top: a.reaches_top || b.reaches_top,
    }
}

/// Up and the floor's height from planes alone, for frames without an IMU: the cameras are held
/// about upright, so the floor is the largest plane facing within 35° of the cameras' mean up
/// and below all of them; its normal is up.
pub fn estimate_floor(
    planes: &[Segment],
    cameras: &[(DVec3, DVec3)],
    config: &ClassifyConfig,
) -> Option<(DVec3, f64)> {
    let prior = cameras
        .iter()
        .map(|(up, _)| *up)
        .sum::<DVec3>()
        .normalize_or_zero();
    if prior == DVec3::ZERO {
        return None;
    }
    let floor = planes
        .iter()
        .filter(|p| {
            let up = if p.normal.dot(prior) < 0.0 {
                -p.normal
            } else {
                p.normal
            };
            up.dot(prior) > 35f64.to_radians().cos()
                && cameras
                    .iter()
                    .all(|(_, c)| c.dot(up) - p.centroid.dot(up) > 0.2)
        })
        .max_by(|a, b| a.area.total_cmp(&b.area))?;
    let up = if floor.normal.dot(prior) < 0.0 {
        -floor.normal
    } else {
        floor.normal
    };
    // The lowest large horizontal plane with that up is the floor (a table may be larger).
    let height = find_floor(planes, up, config).unwrap_or(floor.centroid.dot(up));
    Some((up, height))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adds a keyframe of a flat wall 2 m in front of a camera at `x` metres, turned `turn`
    /// radians about its own x axis.
    fn add_wall(reconstruction: &mut Reconstruction, id: u64, x: f64, turn: f64) {
        let k = CameraIntrinsics::kinect(64, 48);
        let depth = vec![2.0f32; k.pixel_count()];
        let rgb = vec![[100u8, 120, 140]; k.pixel_count()];
        let frame = FrameInput {
            depth: &depth,
            rgb: &rgb,
            intrinsics: &k,
            placed: Pose3::from_xyz_rpy(x, 0.0, 1.0, turn, 0.0, 0.0),
            scan: None,
        };
        reconstruction.add(id, frame, None, false);
    }

    fn points_kept(reconstruction: &Reconstruction) -> Vec<bool> {
        let keyframes = reconstruction.keyframes();
        keyframes
            .iter()
            .map(|k| !k.cloud.points.is_empty())
            .collect()
    }

    #[test]
    fn pixels_kept_are_one_keyframe_per_view_and_colour_only_for_the_newest() {
        let mut reconstruction = Reconstruction::new(ReconConfig::default(), None);
        let views = [(0.0, 0.0), (0.5, 0.0), (5.0, 0.0), (0.0, 1.0)];
        for (id, &(x, turn)) in views.iter().enumerate() {
            add_wall(&mut reconstruction, id as u64, x, turn);
            reconstruction.thin_clouds(KEPT_CLOUDS);
        }
        // The first is seen again from 0.5 m away; the third is elsewhere, the fourth looks
        // another way (1 rad) from where the first stood.
        assert_eq!(points_kept(&reconstruction), [false, true, true, true]);
        let keyframes = reconstruction.keyframes();
        assert!(keyframes[1].normals.len() == 64 * 48 && keyframes[1].rgb.is_empty());
        assert!(keyframes[1].segmentation.labels.is_empty());
        assert_eq!(keyframes[3].rgb.len(), 64 * 48);
        assert_eq!(keyframes[3].segmentation.labels.len(), 64 * 48);
        // A thinned keyframe keeps its place and planes.
        assert!(!keyframes[0].segmentation.planes.is_empty());
        assert_eq!(keyframes[0].camera.translation, DVec3::new(0.0, 0.0, 1.0));
        // And the count bounds them where every view is new.
        reconstruction.thin_clouds(2);
        assert_eq!(points_kept(&reconstruction), [false, false, true, true]);
    }

    #[test]
    fn a_robot_going_round_one_room_for_hours_keeps_the_pixels_of_a_few_views() {
        let mut reconstruction = Reconstruction::new(ReconConfig::default(), None);
        // A keyframe every few minutes from one of five places, over and over.
        for id in 0..200u64 {
            let place = (id * 7 % 5) as f64;
            add_wall(&mut reconstruction, id, place * 2.0, 0.0);
            reconstruction.thin_clouds(KEPT_CLOUDS);
        }
        let kept = points_kept(&reconstruction).iter().filter(|&&k| k).count();
        assert_eq!(kept, 5, "one keyframe's pixels for each of the five places");
    }
}
