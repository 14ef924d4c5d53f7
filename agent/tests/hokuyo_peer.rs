//! The SCIP 2.0 emulator against a client nobody here wrote: `hokuyolx` (PyPI) reads single and
//! continuous scans from it, and they are the scans the emulated mirror took, reading for
//! reading. `.ci/run` installs `hokuyolx` into `.venv-peers`; the test does if it is missing,
//! and fails, saying why, if it cannot.

use agent::sense::hokuyo::emulator::{self, EmulatorConfig};
use agent::sense::hokuyo::model::Model;
use agent::sense::sim::world::load_world;
use agent::sense::sim::{SimConfig, Simulator};
use std::collections::HashMap;
use std::process::{Command, Stdio};

mod common;
use std::sync::{Arc, Mutex};

#[test]
fn hokuyolx_reads_the_scans_the_emulator_took() {
    let python = common::peers::python_with("hokuyolx", "0.9.0", &["numpy<3"]);
    let model = Model::Ust10lx;
    let mut config = SimConfig::default();
    emulator::configure_laser(&mut config, model);
    let world = load_world("arena", &config.robot).expect("the built-in arena loads");
    let emulator = emulator::start(
        EmulatorConfig {
            model,
            ..EmulatorConfig::default()
        },
        Simulator::new(world, config, 5),
    );
    // Every scan the mirror takes, by its 24-bit stamp, gathered while hokuyolx reads.
    let truth: Arc<Mutex<HashMap<u32, Vec<u32>>>> = Arc::default();
    let mut taken = emulator.subscribe();
    let gathered = Arc::clone(&truth);
    std::thread::spawn(move || {
        loop {
            match taken.blocking_recv() {
                Ok(s) => {
                    let mut t = gathered.lock().unwrap();
                    t.insert((s.counter_ms & 0xff_ffff) as u32, s.ranges_mm.clone());
                }
                Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                    panic!("the test fell {n} scans behind the emulator")
                }
                Err(_) => return,
            }
        }
    });
    let port = emulator::serve_in_background(Arc::clone(&emulator), "127.0.0.1:0")
        .expect("the emulator listens on loopback")
        .port();

    let script = common::peers::script("hokuyolx_read.py");
    // Both pipes read to their ends together (wait_with_output), so a chatty peer cannot
    // block on a full pipe; its stderr is shown before any of its output is judged.
    let output = Command::new(python)
        .arg(script)
        .args(["127.0.0.1", &port.to_string(), "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python runs")
        .wait_with_output()
        .expect("python ends");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "hokuyolx failed: {stderr}");
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str(l).unwrap_or_else(|e| {
                panic!("hokuyolx's script printed {l:?} ({e}); stderr: {stderr}")
            })
        })
        .collect();

    // What hokuyolx learnt of the sensor from PP.
    let p = model.parameters();
    let info = &lines[0];
    assert_eq!(info["model"], p.model);
    assert_eq!(info["amin"], p.first_step);
    assert_eq!(info["amax"], p.last_step);
    assert_eq!(info["aforw"], p.front_step);
    assert_eq!(info["scan_freq"], 40);

    let truth = truth.lock().unwrap();
    let scans = &lines[1..];
    assert_eq!(scans.len(), 21, "one GD scan and 20 MD scans");
    assert_eq!(scans[0]["kind"], "GD");
    for s in scans {
        let stamp = s["timestamp"].as_u64().unwrap() as u32;
        let ranges: Vec<u32> = s["ranges"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_u64().unwrap() as u32)
            .collect();
        let expected = truth
            .get(&stamp)
            .unwrap_or_else(|| panic!("hokuyolx got a scan stamped {stamp} the mirror never took"));
        assert_eq!(&ranges, expected, "scan {stamp}");
        assert!(ranges.iter().filter(|&&r| r >= 20).count() > 500);
    }
}
