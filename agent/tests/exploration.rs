//! The explorer in the closed loop on the built-in maze (an island the corridor loops round),
//! with the true pose so that exploration is judged apart from localisation: wall following
//! detects going round the island and escapes, and every strategy covers the maze without a
//! collision, the search with every victim found; the keyframes taken on the way are reconstructed as on the live robot. In the lab,
//! with someone walking across it, every victim is reported once and the walker never.

use agent::commands::explore::{
    self as exploration, ExplorationOptions, ExplorationSettings, PoseSource,
};
use agent::explore::explorer::Strategy;

fn explore(strategy: Strategy) -> exploration::ExplorationReport {
    explore_in("maze", strategy)
}

fn explore_in(world: &str, strategy: Strategy) -> exploration::ExplorationReport {
    exploration::run(&ExplorationOptions {
        world: world.into(),
        strategy,
        seed: 7,
        max_time: 900.0,
        pose: PoseSource::Truth,
        sim_config: None,
        settings: ExplorationSettings::default(),
        record: None,
    })
    .unwrap_or_else(|e| panic!("{world} runs: {e}"))
    .report
}

#[test]
fn wall_following_escapes_the_island_loop_and_covers_the_maze() {
    let r = explore(Strategy::Left);
    println!(
        "left: coverage {:.3}, T99 {:?} s, path {:.1} m, {} escapes, {} collisions, {} keyframes, {} planes",
        r.coverage,
        r.t99_s,
        r.path_length_m,
        r.loop_escapes,
        r.collisions,
        r.keyframes,
        r.keyframe_planes
    );
    assert!(r.loop_escapes >= 1, "{r:?}");
    assert!(r.coverage >= 0.99, "coverage {}", r.coverage);
    assert!(r.finished, "the explorer did not say it had finished");
    assert_eq!(r.collisions, 0);
    // Its stop-and-scan keyframes go through the reconstruction stage, as on the live robot:
    // aligned (the residual falls) and cut into named planes.
    assert!(r.keyframes >= 3, "{} keyframes", r.keyframes);
    assert!(
        r.keyframe_planes as u64 >= r.keyframes,
        "{} planes",
        r.keyframe_planes
    );
    let (before, after) = (
        r.icp_residual_before_m.expect("keyframes aligned"),
        r.icp_residual_after_m.expect("keyframes aligned"),
    );
    assert!(after < before, "ICP residual {before} → {after} m");
}

#[test]
fn the_frontier_baseline_covers_the_maze() {
    let r = explore(Strategy::Frontier);
    println!(
        "frontier: coverage {:.3}, T99 {:?} s, path {:.1} m, {} collisions",
        r.coverage, r.t99_s, r.path_length_m, r.collisions
    );
    assert!(r.coverage >= 0.99, "coverage {}", r.coverage);
    assert_eq!(r.collisions, 0);
}

#[test]
fn the_search_covers_the_maze_and_finds_every_victim_once() {
    let r = explore(Strategy::Search);
    println!(
        "search: coverage {:.3}, T99 {:?} s, path {:.1} m, victims {} of {} ({} reported), {} collisions",
        r.coverage,
        r.t99_s,
        r.path_length_m,
        r.victims_found,
        r.victims_total,
        r.victims_reported,
        r.collisions
    );
    assert!(r.coverage >= 0.99, "coverage {}", r.coverage);
    assert!(r.finished, "the search did not say it had finished");
    assert_eq!(r.victims_total, 3);
    // It counts a place searched only once the cameras have looked at it.
    assert_eq!(r.victims_found, r.victims_total, "{r:?}");
    assert_eq!(r.victims_reported, r.victims_total, "{r:?}");
    assert_eq!(r.collisions, 0);
}

#[test]
fn in_the_lab_every_victim_is_reported_once_and_the_person_walking_never() {
    let r = explore_in("lab", Strategy::Left);
    println!(
        "lab: coverage {:.3}, victims {} of {} ({} reported), {} collisions",
        r.coverage, r.victims_found, r.victims_total, r.victims_reported, r.collisions
    );
    assert!(r.coverage >= 0.99, "coverage {}", r.coverage);
    assert_eq!(r.victims_total, 2);
    assert_eq!(r.victims_found, 2, "{r:?}");
    // Someone walking past is no victim, nor is a victim seen twice two victims.
    assert_eq!(r.victims_reported, 2, "{r:?}");
    assert_eq!(r.collisions, 0);
}
