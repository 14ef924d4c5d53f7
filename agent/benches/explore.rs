//! Speed of the exploration stages on a 1000 × 1000 grid (a 50 m × 50 m building at 5 cm: rooms
//! of 5 m with doors, boxes in them): the whole Voronoi grid, its incremental update for one
//! scan's changes (someone walking past), A* across the building, and the search's goal scoring
//! over the whole of it.
//! `cargo bench -p agent --bench explore`

use agent::explore::astar::{self, Goal, PlannerConfig};
use agent::explore::goals::{GoalConfig, UnsearchedArea};
use agent::explore::searched::Searched;
use agent::explore::voronoi::{VoronoiConfig, VoronoiGrid};
use agent::rng::Rng;
use criterion::{Criterion, criterion_group, criterion_main};
use glam::DVec2;
use std::hint::black_box;

const SIDE: usize = 1000;

/// Walls of the building: a wall every 100 cells both ways with a 24-cell door in each span,
/// and a box in most rooms.
fn building() -> Vec<bool> {
    let mut wall = vec![false; SIDE * SIDE];
    let mut rng = Rng::new(11, "building");
    for line in (0..SIDE).step_by(100).chain([SIDE - 1]) {
        for along in 0..SIDE {
            let door = along % 100;
            if line > 0 && line < SIDE - 1 && (38..62).contains(&door) {
                continue;
            }
            wall[along + line * SIDE] = true;
            wall[line + along * SIDE] = true;
        }
    }
    for room_y in 0..10 {
        for room_x in 0..10 {
            if rng.uniform() < 0.3 {
                continue;
            }
            let (cx, cy) = (
                room_x * 100 + 20 + (rng.uniform() * 50.0) as usize,
                room_y * 100 + 20 + (rng.uniform() * 50.0) as usize,
            );
            for y in cy..cy + 10 {
                for x in cx..cx + 12 {
                    wall[x + y * SIDE] = true;
                }
            }
        }
    }
    wall
}

fn grid(wall: &[bool]) -> VoronoiGrid {
    let mut g = VoronoiGrid::of_walls(VoronoiConfig::default(), 0.05, (0, 0), (SIDE, SIDE), wall);
    g.mark_all_known();
    g
}

/// A person's outline (a disc of radius 0.2 m as the laser sees it) at cell (x, y).
fn person(x: usize, y: usize) -> Vec<u32> {
    let mut cells = Vec::new();
    for dy in -4i32..=4 {
        for dx in -4i32..=4 {
            let r2 = dx * dx + dy * dy;
            if (9..=16).contains(&r2) {
                cells.push(((x as i32 + dx) as usize + (y as i32 + dy) as usize * SIDE) as u32);
            }
        }
    }
    cells
}

fn voronoi(c: &mut Criterion) {
    let wall = building();
    c.bench_function("voronoi grid, whole 1000 x 1000", |b| {
        b.iter(|| black_box(grid(black_box(&wall))))
    });
    // What `update` does on a big change (a corrected map): the same walls set on an empty grid.
    c.bench_function(
        "voronoi grid, whole 1000 x 1000, set on an empty grid",
        |b| {
            b.iter(|| {
                let mut g = VoronoiGrid::new(VoronoiConfig::default(), 0.05, (0, 0), SIDE, SIDE);
                g.set_walls(black_box(&wall));
                black_box(g)
            })
        },
    );
    let mut g = grid(&wall);
    // A person steps 5 cm (one cell) along a room per scan: their old outline frees, the new one
    // fills; they walk to and fro across the room.
    let (mut at, mut step) = (150usize, 1i32);
    g.apply(&person(at, 150), &[]);
    c.bench_function("voronoi grid, one scan's changes (a person steps)", |b| {
        b.iter(|| {
            if !(130..=170).contains(&((at as i32 + step) as usize)) {
                step = -step;
            }
            let next = (at as i32 + step) as usize;
            g.apply(&person(next, 150), &person(at, 150));
            at = next;
        })
    });
}

fn planning(c: &mut Criterion) {
    let g = grid(&building());
    let config = PlannerConfig::default();
    let (start, goal) = ((50, 50), (950, 950));
    c.bench_function("A* across 1000 x 1000 (corner room to corner room)", |b| {
        b.iter(|| {
            let plan = astar::plan(&g, &config, start, Goal::Cell(goal)).expect("a way");
            black_box(plan.cells.len())
        })
    });
}

/// Goal scoring as the search does it at each choice: the table of unsearched cells over the
/// whole grid, then every candidate valued, with the west half of the building searched.
fn goal_scoring(c: &mut Criterion) {
    let g = grid(&building());
    let mut searched = Searched::new(0.05);
    for row in 0..SIDE {
        let y = row as f64 * 0.05 + 0.025;
        searched.look(DVec2::new(0.0, y), &[DVec2::new(25.0, y)], 30.0);
    }
    let config = GoalConfig::default();
    let here = DVec2::new(20.0, 20.0);
    c.bench_function("goal scoring across 1000 x 1000 (half searched)", |b| {
        b.iter(|| {
            let unsearched = UnsearchedArea::new(&g, Some(&searched));
            let goals = unsearched.candidates(&config, 4.0, black_box(here), &[], 1.0);
            black_box(goals.len())
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = voronoi, planning, goal_scoring
}
criterion_main!(benches);
