//! Autonomous exploration (ALGORITHMS §4–5): the Voronoi grid that says where the robot may go
//! and which lines it follows, and the strategies that drive on it.

pub mod astar;
pub mod distance;
pub mod drive;
pub mod explorer;
pub mod follower;
pub mod frontier;
pub mod gaze;
pub mod goals;
pub mod loops;
pub mod low_obstacles;
pub mod searched;
pub mod victims;
pub mod voronoi;
