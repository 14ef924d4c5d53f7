//! The real benchmark logs in `../shared/data` read completely and as documented.

use agent::sense::carmen::{CarmenReader, CarmenRecord};
use std::fs::File;
use std::io::BufReader;
mod common;

use common::shared_data;

fn count(relative: &str) -> (usize, usize, usize, f64) {
    let path = shared_data(relative);
    let reader = CarmenReader::new(BufReader::new(File::open(&path).unwrap()), relative);
    let (mut scans, mut odometry, mut backwards) = (0, 0, 0);
    let (mut first, mut last, mut previous) = (None, 0.0, f64::NEG_INFINITY);
    for record in reader {
        match record.unwrap_or_else(|e| panic!("{e}")) {
            CarmenRecord::Laser(l) => {
                assert_eq!(l.scan.ranges.len(), 180);
                scans += 1;
                if l.scan.time < previous {
                    backwards += 1;
                }
                previous = l.scan.time;
                first.get_or_insert(l.scan.time);
                last = l.scan.time;
            }
            CarmenRecord::Odometry(_) => odometry += 1,
            _ => {}
        }
    }
    (scans, odometry, backwards, last - first.unwrap())
}

#[test]
fn the_intel_log_reads_whole() {
    let (scans, odometry, backwards, span) = count("intel/intel.clf");
    assert_eq!((scans, odometry), (13_631, 26_915));
    assert_eq!(backwards, 631);
    assert!((span - 2691.3).abs() < 1.0, "{span}");
}

#[test]
fn the_aces_log_reads_whole() {
    let (scans, _, _, span) = count("aces/aces.clf");
    assert_eq!(scans, 7_374);
    assert!((span - 1365.7).abs() < 1.0, "{span}");
}
