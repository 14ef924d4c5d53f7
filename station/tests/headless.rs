//! The headless station (this crate's binary) stopped as a service manager or a shell stops it:
//! TERM before its `--duration` ends the run with its figures written, as the duration's end
//! does. A long mission's station stopped by `kill` once lost every figure it had gathered.

use agent::commands::serve::{ServeOptions, serve};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The agent's QUIC port on loopback.
const PORT: u16 = 7483;

fn identity(dir: &Path, name: &str) -> String {
    proto::identity::Identity::create(dir, name)
        .unwrap_or_else(|e| panic!("identity in {}: {e}", dir.display()))
        .fingerprint()
        .to_string()
}

#[test]
fn a_headless_station_stopped_by_term_writes_its_figures() {
    let dir = tempfile::tempdir().unwrap();
    let (agent_id, station_id) = (dir.path().join("agent-id"), dir.path().join("station-id"));
    let agent_fingerprint = identity(&agent_id, "robot");
    let authorized = dir.path().join("authorized");
    std::fs::write(
        &authorized,
        format!("{}\n", identity(&station_id, "station")),
    )
    .unwrap();
    // `agent serve --world arena`, in this process, for longer than the test needs.
    let options = ServeOptions {
        world: "arena".into(),
        listen: format!("127.0.0.1:{PORT}").parse().unwrap(),
        identity: agent_id,
        authorized,
        duration: Some(60.0),
        seed: 1,
        config: None,
        settings: None,
        record: None,
        laser: None,
        robot: None,
        scip_laser: None,
        ros2: None,
        ros2_names: Default::default(),
        lockstep: false,
        autonomy: None,
        figures_every: None,
    };
    // Left running when the test ends: the process goes with it.
    std::thread::spawn(move || serve(&options).map_err(|e| format!("{e:#}")));
    let stats = dir.path().join("stats.json");
    let mut station = Command::new(env!("CARGO_BIN_EXE_station"))
        .args(["--headless", "--connect", &format!("127.0.0.1:{PORT}")])
        .arg("--identity")
        .arg(&station_id)
        .args(["--agent-fingerprint", &agent_fingerprint])
        .args(["--duration", "120"])
        .arg("--stats")
        .arg(&stats)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the station starts");
    // Connected (its first line says so), then a few seconds of the robot's stream.
    let mut stdout = BufReader::new(station.stdout.take().unwrap());
    let started = Instant::now();
    let mut line = String::new();
    while !line.contains("connected to robot") {
        line.clear();
        let read = stdout.read_line(&mut line).unwrap();
        assert!(
            read > 0 && started.elapsed() < Duration::from_secs(60),
            "the station never said it connected (last line {line:?})"
        );
    }
    std::thread::sleep(Duration::from_secs(4));
    let sent = Instant::now();
    let killed = Command::new("kill")
        .args(["-TERM", &station.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(killed.success());
    let mut printed = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut printed).unwrap();
    let status = station.wait().unwrap();
    assert!(
        status.success(),
        "the station ended {status} on TERM; it printed {printed}"
    );
    assert!(
        sent.elapsed() < Duration::from_secs(5),
        "the station took {:?} to stop on TERM",
        sent.elapsed()
    );
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&stats).expect("the figures were written"))
            .expect("the figures are JSON");
    let duration = written["duration_s"].as_f64().unwrap();
    assert!(
        (3.0..60.0).contains(&duration),
        "a run of {duration} s reported"
    );
    assert!(written["pose_rate_hz"].as_f64().unwrap() > 5.0, "{written}");
    // What it printed on stdout is what it wrote.
    let from_stdout: serde_json::Value = serde_json::from_str(printed.trim()).unwrap();
    assert_eq!(from_stdout, written);
}
