//! CARMEN laser logs, the text format of the public 2D SLAM benchmark logs (Intel, ACES, …):
//! read streamed line by line, and written by the simulator so that simulated and real logs go
//! through the same tools.

mod reader;
mod writer;

pub use reader::{CarmenError, CarmenReader, CarmenRecord, LaserKind, LaserRecord, TruePose};
pub use writer::CarmenWriter;
