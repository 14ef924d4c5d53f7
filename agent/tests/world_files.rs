//! World and configuration files: every kind of mistake gets a message naming file, line and key.

use agent::sense::sim::SimConfig;
use agent::sense::sim::robot::RobotConfig;
use agent::sense::sim::world::{BUILTIN_WORLDS, WorldError, load_world, load_world_from_str};

const ROOM: &str = "[start]\nx = 0.0\ny = 0.0\n\n[[walls]]\npoints = [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0], [-2.0, -2.0]]\n";

fn error_of(source: &str) -> WorldError {
    load_world_from_str(source, "bad.toml", None, &RobotConfig::default())
        .expect_err("the world should be refused")
}

fn assert_names(err: &WorldError, line: usize, key: &str, words: &str) {
    let text = err.to_string();
    assert_eq!(err.file, "bad.toml", "{text}");
    assert_eq!(err.line, line, "{text}");
    assert!(
        err.key.contains(key),
        "key `{}` lacks `{key}`: {text}",
        err.key
    );
    assert!(text.contains(words), "message lacks `{words}`: {text}");
    assert!(text.starts_with(&format!("bad.toml:{line}:")), "{text}");
}

#[test]
fn the_plain_room_loads() {
    let world = load_world_from_str(ROOM, "room.toml", None, &RobotConfig::default()).unwrap();
    assert_eq!(world.solids.len(), 4);
}

#[test]
fn an_unknown_key_is_an_error() {
    let err = error_of(&format!("{ROOM}colour = [1, 2, 3]\n"));
    assert_names(&err, 7, "colour", "unknown field `colour`");
}

#[test]
fn a_misspelt_section_is_an_error() {
    let err = error_of(&format!("{ROOM}\n[[victim]]\nposition = [1.0, 1.0]\n"));
    assert_names(&err, 8, "victim", "unknown field `victim`");
}

#[test]
fn a_value_of_the_wrong_type_is_an_error() {
    let err = error_of(&format!("{ROOM}height = \"tall\"\n"));
    assert_names(&err, 7, "height", "invalid type");
}

#[test]
fn a_missing_key_is_an_error() {
    let err = error_of(&format!(
        "{ROOM}\n[[boxes]]\ncenter = [1.0, 1.0]\nsize = [0.2, 0.2]\n"
    ));
    assert!(err.to_string().contains("missing field `height`"), "{err}");
    assert_eq!(err.key, "height");
    assert!(err.line >= 8, "{err}");
}

#[test]
fn a_syntax_error_names_its_line() {
    let err = error_of(&format!("{ROOM}\n[[boxes]\n"));
    assert_eq!(err.line, 8, "{err}");
}

#[test]
fn a_negative_size_is_an_error() {
    let err = error_of(&format!(
        "{ROOM}\n[[boxes]]\ncenter = [1.0, 1.0]\nsize = [-0.2, 0.2]\nheight = 0.3\n"
    ));
    assert_names(&err, 8, "boxes[0].size", "must be a positive number");
}

#[test]
fn a_start_inside_an_obstacle_is_an_error() {
    let err = error_of(&format!(
        "{ROOM}\n[[boxes]]\ncenter = [0.2, 0.0]\nsize = [0.4, 0.4]\nheight = 0.5\n"
    ));
    assert_names(&err, 1, "start", "inside an obstacle");
}

#[test]
fn a_ramp_too_steep_to_climb_is_an_error() {
    let err = error_of(&format!(
        "{ROOM}\n[[ramps]]\ncenter = [1.0, 0.0]\nsize = [1.0, 1.0]\nslope = 0.6\n"
    ));
    assert_names(
        &err,
        8,
        "ramps[0].slope",
        "steeper than the robot can climb",
    );
}

#[test]
fn a_slope_in_degrees_is_caught() {
    let err = error_of(&format!(
        "{ROOM}\n[[ramps]]\ncenter = [1.0, 0.0]\nsize = [1.0, 1.0]\nslope = 15.0\n"
    ));
    assert_names(&err, 8, "ramps[0].slope", "radians, not degrees");
}

#[test]
fn a_world_with_no_free_space_is_an_error() {
    // Walls whose inner faces leave 0.62 m: the 0.6 m robot fits, but cannot move.
    let source = "[start]\nx = 0.0\ny = 0.0\n\n[[walls]]\npoints = [[-0.36, -0.36], [0.36, -0.36], [0.36, 0.36], [-0.36, 0.36], [-0.36, -0.36]]\n";
    let err = error_of(source);
    assert!(err.to_string().contains("no free space"), "{err}");
}

#[test]
fn a_slip_factor_out_of_range_is_an_error() {
    let err = error_of(&format!(
        "{ROOM}\n[[floor_regions]]\npolygon = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]\nslip = 1.5\n"
    ));
    assert_names(
        &err,
        8,
        "floor_regions[0].slip",
        "between 0 (dry) and 1 (ice)",
    );
}

#[test]
fn a_short_wall_is_an_error() {
    let err = error_of(&format!("{ROOM}\n[[walls]]\npoints = [[1.0, 1.0]]\n"));
    assert_names(&err, 8, "walls[1].points", "at least two points");
}

#[test]
fn a_missing_world_file_names_the_built_in_worlds() {
    let err = load_world("no/such/world.toml", &RobotConfig::default()).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("no/such/world.toml")
            && text.contains("maze, arena, lab, office, collapsed, large"),
        "{text}"
    );
}

#[test]
fn every_built_in_world_loads_with_victims_and_a_route() {
    for name in BUILTIN_WORLDS {
        let world = load_world(name, &RobotConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        assert!(!world.victims.is_empty(), "{name} has no victims");
        assert!(world.route.is_some(), "{name} has no route");
    }
    let arena = load_world("arena", &RobotConfig::default()).unwrap();
    assert!(arena.victims.len() >= 6);
    let (lo, hi) = arena.bounds();
    let size = hi - lo;
    assert!(
        (size.x - 22.0).abs() < 1.0 && (size.y - 17.0).abs() < 1.0,
        "{size:?}"
    );
}

#[test]
fn the_built_in_worlds_are_also_files() {
    for name in BUILTIN_WORLDS {
        let path = format!("{}/worlds/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let from_file = load_world(&path, &RobotConfig::default()).unwrap();
        let built_in = load_world(name, &RobotConfig::default()).unwrap();
        assert_eq!(from_file.solids, built_in.solids);
    }
}

#[test]
fn a_config_with_an_unknown_key_names_it() {
    let err = SimConfig::from_toml(
        "[laser]\nmodel = \"utm30lx\"\nbeem_count = 3\n",
        "robot.toml",
    )
    .unwrap_err();
    assert_eq!(err.line, 3, "{err}");
    assert_eq!(err.key, "beem_count");
    assert!(err.to_string().starts_with("robot.toml:3:"), "{err}");
}

#[test]
fn a_config_with_a_bad_value_names_it() {
    let err = SimConfig::from_toml("[robot]\nmax_linear_speed = -1.0\n", "robot.toml").unwrap_err();
    assert_eq!(err.key, "robot.max_linear_speed", "{err}");
    let err = SimConfig::from_toml("[laser]\nmodel = \"lms200\"\n", "robot.toml").unwrap_err();
    assert_eq!(err.line, 2, "{err}");
    assert!(err.to_string().contains("unknown variant"), "{err}");
}

#[test]
fn a_config_picks_the_laser_model() {
    let config = SimConfig::from_toml("[laser]\nmodel = \"urg04lx\"\n", "robot.toml").unwrap();
    let spec = config.laser.spec();
    assert_eq!(spec.beams, 683);
    assert!((spec.range_max - 5.6).abs() < 1e-12);
}

mod occupancy_maps {
    use super::*;
    use std::io::Write;

    fn write_map(dir: &std::path::Path, yaml: &str) -> std::path::PathBuf {
        // A 40 × 40 map at 0.1 m with a one-cell border of walls and origin at its corner.
        let (w, h) = (40usize, 40usize);
        let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
        for row in 0..h {
            for col in 0..w {
                let border = row == 0 || col == 0 || row == h - 1 || col == w - 1;
                pgm.push(if border { 0 } else { 254 });
            }
        }
        std::fs::File::create(dir.join("map.pgm"))
            .unwrap()
            .write_all(&pgm)
            .unwrap();
        let path = dir.join("map.yaml");
        std::fs::write(&path, yaml).unwrap();
        path
    }

    #[test]
    fn a_map_server_map_becomes_walls() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = "image: map.pgm\nresolution: 0.1\norigin: [-2.0, -2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";
        let path = write_map(dir.path(), yaml);
        let world = load_world(path.to_str().unwrap(), &RobotConfig::default()).unwrap();
        // Four border runs merge into four rectangles.
        assert_eq!(world.solids.len(), 4, "{:?}", world.solids.len());
        let scene = agent::sense::sim::scene::Scene::new(&world);
        let hit = scene
            .cast_ray(glam::DVec3::new(0.0, 0.0, 0.3), glam::DVec3::X, 30.0)
            .expect("the east wall");
        assert!((hit.distance - 1.9).abs() < 1e-9, "{}", hit.distance);
    }

    #[test]
    fn a_bad_map_yaml_names_the_line_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_map(
            dir.path(),
            "image: map.pgm\nresolution: fine\norigin: [0.0, 0.0, 0.0]\n",
        );
        let err = load_world(path.to_str().unwrap(), &RobotConfig::default()).unwrap_err();
        assert_eq!((err.line, err.key.as_str()), (2, "resolution"), "{err}");
        let path = write_map(dir.path(), "image: map.pgm\nresolution: 0.1\n");
        let err = load_world(path.to_str().unwrap(), &RobotConfig::default()).unwrap_err();
        assert_eq!(err.key, "origin", "{err}");
        let path = write_map(
            dir.path(),
            "image: gone.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n",
        );
        let err = load_world(path.to_str().unwrap(), &RobotConfig::default()).unwrap_err();
        assert!(err.to_string().contains("gone.pgm"), "{err}");
    }

    #[test]
    fn a_world_file_can_embed_a_map() {
        let dir = tempfile::tempdir().unwrap();
        write_map(
            dir.path(),
            "image: map.pgm\nresolution: 0.1\norigin: [-2.0, -2.0, 0.0]\n",
        );
        let world_path = dir.path().join("world.toml");
        std::fs::write(
            &world_path,
            "[start]\nx = 0.0\ny = 0.0\n\n[occupancy_map]\nyaml = \"map.yaml\"\nwall_height = 0.8\n\n[[victims]]\nposition = [1.0, 1.0]\n",
        )
        .unwrap();
        let world = load_world(world_path.to_str().unwrap(), &RobotConfig::default()).unwrap();
        assert_eq!(world.victims.len(), 1);
        assert!(world.solids.iter().any(|s| (s.top.z0 - 0.8).abs() < 1e-12));
    }
}

#[test]
fn a_world_in_millimetres_is_refused_before_it_fills_memory() {
    let err = error_of(
        "[start]\nx = 0.0\ny = 0.0\n\n[[walls]]\npoints = [[-2000.0, -2000.0], [2000.0, -2000.0]]\n",
    );
    assert!(
        err.to_string().contains("are its lengths in metres"),
        "{err}"
    );
}

#[test]
fn arm_and_slip_settings_are_checked() {
    for (text, key) in [
        ("[arm]\nbacklash = -0.1\n", "arm.backlash"),
        ("[arm]\nmax_joint_speed = nan\n", "arm.max_joint_speed"),
        ("[robot.slip]\nnoise = -1.0\n", "robot.slip.noise"),
        (
            "[thermal]\nhorizontal_fov = 3.5\n",
            "thermal.horizontal_fov",
        ),
        ("[rgbd]\nfocal_length = 0.0\n", "rgbd.focal_length"),
    ] {
        let err = SimConfig::from_toml(text, "robot.toml").unwrap_err();
        assert_eq!(err.key, key, "{err}");
    }
}
