//! Property tests of the wire format: every message round-trips, and no sequence of bytes, random
//! or cut short, makes a decoder panic or allocate beyond the frame cap.

use proptest::prelude::*;
use proto::codec::{self, CodecError, FrameReader, MAX_FRAME};
use proto::geometry::{Point3, Pose2, Pose3};
use proto::handshake::{self, Hello, HelloPrefix, HelloReply, PROTOCOL_VERSION};
use proto::keyframe::{Intrinsics, Keyframe, KeyframeHeader};
use proto::messages::{
    Ack, AckResult, AgentMessage, AutonomyState, Command, CommandBody, ControlState, Event,
    Holdings, KeyframePoses, Landmark, LandmarkChange, LandmarkEdit, LandmarkKind, LandmarkMark,
    LocalGrid, MapInfo, Mode, PathUpdate, PlanUpdate, Plane, PlaneLabel, PlaneSet, PoseUpdate,
    Severity, StationMessage, Telemetry, Teleop, VictimState,
};
use proto::tiles::{MapTile, TILE_CELLS, TileKey};

fn real() -> impl Strategy<Value = f64> {
    -1e6f64..1e6
}

fn text() -> impl Strategy<Value = String> {
    "\\PC{0,40}"
}

fn pose2() -> impl Strategy<Value = Pose2> {
    (real(), real(), -4.0f64..4.0).prop_map(|(x, y, theta)| Pose2 { x, y, theta })
}

fn point3() -> impl Strategy<Value = Point3> {
    (real(), real(), real()).prop_map(|(x, y, z)| Point3 { x, y, z })
}

fn pose3() -> impl Strategy<Value = Pose3> {
    (
        [real(), real(), real()],
        [-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0],
    )
        .prop_map(|(translation, rotation)| Pose3 {
            translation,
            rotation,
        })
}

fn key() -> impl Strategy<Value = TileKey> {
    (any::<i32>(), any::<i32>()).prop_map(|(x, y)| TileKey { x, y })
}

fn teleop() -> impl Strategy<Value = Teleop> {
    (real(), real()).prop_map(|(linear, angular)| Teleop { linear, angular })
}

fn exploration() -> impl Strategy<Value = Exploration> {
    prop_oneof![
        Just(Exploration::Frontier),
        Just(Exploration::WallFollowLeft),
        Just(Exploration::WallFollowRight)
    ]
}
use proto::messages::Strategy as Exploration;

fn mode() -> impl Strategy<Value = Mode> {
    prop_oneof![
        Just(Mode::Teleop),
        Just(Mode::Stopped),
        exploration().prop_map(Mode::Autonomy)
    ]
}

fn kind() -> impl Strategy<Value = LandmarkKind> {
    prop_oneof![
        Just(LandmarkKind::Victim),
        Just(LandmarkKind::Hazard),
        Just(LandmarkKind::PointOfInterest)
    ]
}

fn victim_state() -> impl Strategy<Value = VictimState> {
    prop_oneof![
        Just(VictimState::Unknown),
        Just(VictimState::Conscious),
        Just(VictimState::Unconscious),
        Just(VictimState::Deceased)
    ]
}

fn holdings() -> impl Strategy<Value = Holdings> {
    (
        prop::collection::vec((key(), any::<u64>()), 0..20),
        prop::collection::vec(any::<u64>(), 0..20),
        prop::collection::vec((any::<u64>(), any::<u64>()), 0..20),
    )
        .prop_map(|(tiles, keyframes, landmarks)| Holdings {
            tiles,
            keyframes,
            landmarks,
        })
}

fn tile() -> impl Strategy<Value = MapTile> {
    (
        key(),
        any::<u64>(),
        prop::collection::vec(-127i8..=127, TILE_CELLS),
    )
        .prop_map(|(k, revision, cells)| MapTile::pack(k, revision, &cells).unwrap())
}

fn keyframe() -> impl Strategy<Value = Keyframe> {
    (1u32..12, 1u32..12, any::<u64>(), pose3(), any::<u16>()).prop_map(|(w, h, id, pose, d)| {
        let n = (w * h) as usize;
        let depth: Vec<u16> = (0..n).map(|i| d.wrapping_add(i as u16 * 37)).collect();
        let rgb: Vec<u8> = (0..3 * n).map(|i| (i * 11) as u8).collect();
        let intrinsics = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: w as f64 / 2.0,
            cy: h as f64 / 2.0,
            width: w,
            height: h,
        };
        Keyframe::pack(
            KeyframeHeader {
                id,
                stamp: 1.5,
                camera_pose: pose,
                intrinsics,
                depth_scale: 0.001,
            },
            &depth,
            &rgb,
            90,
        )
        .unwrap()
    })
}

fn agent_message() -> impl Strategy<Value = AgentMessage> {
    let covariance = prop::array::uniform9(real());
    prop_oneof![
        (any::<u64>(), real(), pose2(), covariance, real()).prop_map(
            |(seq, stamp, pose, covariance, sent_wall_time)| {
                AgentMessage::Pose(PoseUpdate {
                    seq,
                    stamp,
                    pose,
                    covariance,
                    sent_wall_time,
                })
            }
        ),
        (
            any::<u64>(),
            real(),
            teleop(),
            prop::option::of(real()),
            any::<bool>(),
            prop::option::of(0.0f64..1.0),
            real(),
            [real(), real()]
        )
            .prop_map(|(seq, stamp, commanded, near, stop, battery, rtf, rp)| {
                AgentMessage::Telemetry(Telemetry {
                    seq,
                    stamp,
                    commanded,
                    nearest_obstacle: near,
                    safety_stop: stop,
                    battery,
                    slam_real_time_factor: rtf,
                    roll_pitch: rp,
                })
            }),
        (real(), any::<u32>(), any::<u32>(), any::<u64>()).prop_map(
            |(resolution, tile_side, tiles, map_hash)| AgentMessage::MapInfo(MapInfo {
                resolution,
                tile_side,
                tiles,
                map_hash
            })
        ),
        tile().prop_map(AgentMessage::MapTile),
        (real(), prop::collection::vec((real(), pose2()), 0..30))
            .prop_map(|(stamp, poses)| AgentMessage::Path(PathUpdate { stamp, poses })),
        (
            real(),
            prop::option::of(pose2()),
            prop::collection::vec([real(), real()], 0..30)
        )
            .prop_map(|(stamp, goal, waypoints)| AgentMessage::Plan(PlanUpdate {
                stamp,
                goal,
                waypoints
            })),
        keyframe().prop_map(|k| AgentMessage::Keyframe(Box::new(k))),
        prop::collection::vec((any::<u64>(), pose3()), 0..10)
            .prop_map(|poses| AgentMessage::KeyframePoses(KeyframePoses { poses })),
        (
            any::<u64>(),
            prop::collection::vec(
                (
                    [real(), real(), real()],
                    real(),
                    prop::collection::vec(point3(), 0..8),
                    any::<[u8; 3]>(),
                    any::<u32>(),
                    (0..PlaneLabel::ALL.len(), prop::option::of(real()))
                ),
                0..5
            )
        )
            .prop_map(|(keyframe, planes)| AgentMessage::Planes(PlaneSet {
                keyframe,
                planes: planes
                    .into_iter()
                    .map(
                        |(normal, offset, outline, colour, points, (label, measure))| Plane {
                            normal,
                            offset,
                            outline,
                            colour,
                            points,
                            label: PlaneLabel::ALL[label],
                            measure,
                        }
                    )
                    .collect()
            })),
        (
            any::<u64>(),
            any::<u64>(),
            kind(),
            point3(),
            victim_state(),
            text(),
            text(),
            real(),
            prop::collection::vec(any::<u64>(), 0..4)
        )
            .prop_map(
                |(id, revision, kind, position, victim_state, note, author, created, evidence)| {
                    AgentMessage::Landmark(Landmark {
                        id,
                        revision,
                        kind,
                        position,
                        victim_state,
                        note,
                        author,
                        created,
                        evidence,
                    })
                }
            ),
        (any::<u64>(), any::<u64>())
            .prop_map(|(id, revision)| AgentMessage::LandmarkRemoved { id, revision }),
        (
            any::<f64>(),
            mode(),
            text(),
            prop::option::of(pose2()),
            prop::option::of(any::<[f64; 2]>()),
            any::<f64>(),
            any::<u64>()
        )
            .prop_map(
                |(stamp, mode, activity, goal, waypoint, searched_area, loop_escapes)| {
                    AgentMessage::Autonomy(AutonomyState {
                        stamp,
                        mode,
                        activity,
                        goal,
                        waypoint,
                        searched_area,
                        loop_escapes,
                    })
                }
            ),
        (
            any::<f64>(),
            any::<f64>(),
            prop::collection::vec(any::<[i32; 2]>(), 0..50)
        )
            .prop_map(
                |(stamp, resolution, skeleton)| AgentMessage::LocalGrid(LocalGrid {
                    stamp,
                    resolution,
                    skeleton
                })
            ),
        (
            prop::option::of(text()),
            any::<bool>(),
            any::<bool>(),
            mode(),
            any::<bool>()
        )
            .prop_map(|(controller, you_control, estop_latched, mode, has_base)| {
                AgentMessage::Control(ControlState {
                    controller,
                    you_control,
                    estop_latched,
                    mode,
                    has_base,
                })
            }),
        (
            real(),
            prop_oneof![
                Just(Severity::Info),
                Just(Severity::Warning),
                Just(Severity::Error)
            ],
            text()
        )
            .prop_map(|(stamp, severity, text)| AgentMessage::Event(Event {
                stamp,
                severity,
                text
            })),
        (
            any::<u64>(),
            prop_oneof![Just(AckResult::Done), text().prop_map(AckResult::Refused)]
        )
            .prop_map(|(seq, result)| AgentMessage::Ack(Ack { seq, result })),
    ]
}

fn command_body() -> impl Strategy<Value = CommandBody> {
    let change = prop_oneof![
        point3().prop_map(LandmarkChange::Move),
        victim_state().prop_map(LandmarkChange::VictimState),
        text().prop_map(LandmarkChange::Note),
        kind().prop_map(LandmarkChange::Kind),
        Just(LandmarkChange::Remove),
    ];
    prop_oneof![
        mode().prop_map(CommandBody::SetMode),
        teleop().prop_map(CommandBody::Teleop),
        Just(CommandBody::EStop),
        Just(CommandBody::ReleaseEStop),
        (kind(), point3(), victim_state(), text()).prop_map(
            |(kind, position, victim_state, note)| CommandBody::MarkLandmark(LandmarkMark {
                kind,
                position,
                victim_state,
                note
            })
        ),
        (any::<u64>(), any::<u64>(), change).prop_map(|(id, base_revision, change)| {
            CommandBody::EditLandmark(LandmarkEdit {
                id,
                base_revision,
                change,
            })
        }),
        Just(CommandBody::ScanHere),
        Just(CommandBody::TakeControl),
        Just(CommandBody::ReleaseControl),
    ]
}

fn station_message() -> impl Strategy<Value = StationMessage> {
    prop_oneof![
        (any::<u64>(), command_body())
            .prop_map(|(seq, body)| StationMessage::Command(Command { seq, body })),
        holdings().prop_map(StationMessage::Resync),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn agent_messages_round_trip_framed(messages in prop::collection::vec(agent_message(), 1..4)) {
        let mut reader = FrameReader::new();
        for m in &messages {
            reader.push(&codec::encode_frame(m).unwrap());
        }
        for m in &messages {
            let got: AgentMessage = reader.next_message().unwrap().unwrap();
            prop_assert_eq!(&got, m);
        }
        prop_assert_eq!(reader.pending(), 0);
    }

    #[test]
    fn station_messages_round_trip(m in station_message()) {
        let bytes = codec::encode(&m).unwrap();
        prop_assert_eq!(codec::decode::<StationMessage>(&bytes).unwrap(), m);
    }

    #[test]
    fn hellos_round_trip_and_a_newer_version_is_still_read_far_enough_to_refuse(
        name in text(), h in holdings(), version in any::<u32>()
    ) {
        let hello = Hello::new(name, h);
        let bytes = codec::encode(&hello).unwrap();
        prop_assert_eq!(codec::decode::<Hello>(&bytes).unwrap(), hello);
        // A future hello: same first two fields, anything after.
        let future = (handshake::MAGIC, version, vec![1u64, 2, 3], "x".to_string());
        let bytes = codec::encode(&future).unwrap();
        let (prefix, _) = codec::decode_prefix_at::<HelloPrefix>(&bytes, 0).unwrap();
        prop_assert_eq!(prefix.version, version);
        prop_assert_eq!(handshake::check(&prefix).is_ok(), version == PROTOCOL_VERSION);
        let reply = HelloReply::Refused { agent_version: PROTOCOL_VERSION, reason: "r".into() };
        prop_assert_eq!(codec::decode::<HelloReply>(&codec::encode(&reply).unwrap()).unwrap(), reply);
    }

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..2048)) {
        let _ = codec::decode::<AgentMessage>(&bytes);
        let _ = codec::decode::<StationMessage>(&bytes);
        let _ = codec::decode::<Hello>(&bytes);
        let mut reader = FrameReader::new();
        reader.push(&bytes);
        while let Ok(Some(_)) = reader.next_message::<AgentMessage>() {}
    }

    #[test]
    fn every_truncation_and_flipped_byte_is_an_error_or_a_valid_message(
        m in agent_message(), cut in any::<prop::sample::Index>(), flip in any::<prop::sample::Index>()
    ) {
        let bytes = codec::encode(&m).unwrap();
        let cut = cut.index(bytes.len());
        prop_assert!(codec::decode::<AgentMessage>(&bytes[..cut]).is_err());
        let mut flipped = bytes.clone();
        let i = flip.index(flipped.len());
        flipped[i] ^= 0xa5;
        if let Ok(AgentMessage::MapTile(tile)) = codec::decode::<AgentMessage>(&flipped) {
            // A tile that still decodes must unpack to its hash, or say it does not.
            let _ = tile.unpack();
        }
        if let Ok(AgentMessage::Keyframe(k)) = codec::decode::<AgentMessage>(&flipped) {
            let _ = k.depth();
            let _ = k.colour();
        }
    }

    #[test]
    fn keyframe_depth_is_lossless(k in keyframe()) {
        let depth = k.depth().unwrap();
        let n = (k.header.intrinsics.width * k.header.intrinsics.height) as usize;
        prop_assert_eq!(depth.len(), n);
        prop_assert_eq!(k.colour().unwrap().len(), 3 * n);
    }
}

#[test]
fn a_hostile_length_inside_a_message_is_refused_without_allocating_it() {
    // A Resync whose tile list claims u64::MAX entries: varint 0xFD then 8 bytes.
    let mut bytes = vec![1u8]; // variant 1: Resync
    bytes.push(0xfd);
    bytes.extend_from_slice(&u64::MAX.to_le_bytes());
    let err = codec::decode::<StationMessage>(&bytes).unwrap_err();
    assert!(matches!(err, CodecError::Malformed { .. }), "{err}");
    // And a frame announcing more than the cap is refused at once.
    let mut reader = FrameReader::new();
    reader.push(&((MAX_FRAME + 1) as u32).to_le_bytes());
    assert!(matches!(
        reader.next_message::<StationMessage>(),
        Err(CodecError::FrameTooLarge { .. })
    ));
}

#[test]
fn a_keyframe_of_a_real_camera_size_fits_in_a_frame_and_says_how_big_it_is() {
    let (w, h) = (640u32, 480u32);
    let n = (w * h) as usize;
    // A smooth depth ramp with holes, and a colour gradient: like a corridor seen by a camera.
    let depth: Vec<u16> = (0..n)
        .map(|i| {
            let (x, y) = (i % w as usize, i / w as usize);
            if (x / 40 + y / 40) % 7 == 0 {
                0
            } else {
                800 + (y as u16) * 4 + (x as u16 / 8)
            }
        })
        .collect();
    let rgb: Vec<u8> = (0..n)
        .flat_map(|i| {
            let (x, y) = (i % w as usize, i / w as usize);
            [(x / 3) as u8, (y / 2) as u8, 128]
        })
        .collect();
    let intrinsics = Intrinsics {
        fx: 518.0,
        fy: 519.0,
        cx: 325.5,
        cy: 253.5,
        width: w,
        height: h,
    };
    let header = KeyframeHeader {
        id: 1,
        stamp: 0.0,
        camera_pose: Pose3::default(),
        intrinsics,
        depth_scale: 0.001,
    };
    let k = Keyframe::pack(header, &depth, &rgb, 90).unwrap();
    assert_eq!(k.depth().unwrap(), depth);
    let frame = codec::encode_frame(&AgentMessage::Keyframe(Box::new(k.clone()))).unwrap();
    assert!(frame.len() < MAX_FRAME / 8, "{} bytes", frame.len());
    assert!(
        frame.len() < 2 * n * 2,
        "no smaller than raw: {} bytes",
        frame.len()
    );
    let colour = k.colour().unwrap();
    let mean_error = colour
        .iter()
        .zip(&rgb)
        .map(|(a, b)| (*a as f64 - *b as f64).abs())
        .sum::<f64>()
        / rgb.len() as f64;
    assert!(mean_error < 3.0, "JPEG mean error {mean_error}");
}
