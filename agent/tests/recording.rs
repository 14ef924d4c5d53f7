//! Recordings survive a crash: `agent serve --record` killed with SIGKILL leaves a recording that
//! opens and holds everything but at most its last chunk (one second).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn a_killed_recording_is_recovered_up_to_its_last_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let agent = env!("CARGO_BIN_EXE_agent");
    let keygen = Command::new(agent)
        .args(["keygen"])
        .arg(dir.path().join("id"))
        .output()
        .unwrap();
    assert!(keygen.status.success());
    std::fs::write(dir.path().join("authorized"), "# nobody\n").unwrap();
    let recording = dir.path().join("run.mcap");
    let mut child = Command::new(agent)
        .args([
            "serve",
            "--world",
            "arena",
            "--listen",
            "127.0.0.1:0",
            "--identity",
        ])
        .arg(dir.path().join("id"))
        .arg("--authorized")
        .arg(dir.path().join("authorized"))
        .arg("--record")
        .arg(&recording)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.starts_with("serving"), "{line}");
    let started = Instant::now();
    std::thread::sleep(Duration::from_millis(3500));
    child.kill().unwrap(); // SIGKILL: no chance to finish the file
    child.wait().unwrap();
    let ran = started.elapsed().as_secs_f64();
    let recovered = agent::record::read(&recording).unwrap();
    println!("{} after {ran:.1} s", recovered.summary());
    assert!(
        recovered.damage.is_some(),
        "a killed recording cannot be complete"
    );
    let last = recovered.records.last().expect("records recovered").0;
    // Chunks close every second of robot time, and robot time keeps pace with the clock: at
    // most the last second (plus start-up) is lost.
    assert!(
        last >= ran - 1.0 - 0.5,
        "recovered up to {last:.2} s of {ran:.2} s"
    );
    let laser = recovered
        .records
        .iter()
        .filter(|(_, r)| matches!(r, agent::record::Record::Laser { .. }))
        .count();
    assert!(
        laser as f64 >= 30.0 * (last - 0.1),
        "{laser} scans in {last:.1} s"
    );
}

#[test]
fn a_file_that_is_not_a_recording_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    std::fs::write(&path, b"this is not MCAP at all").unwrap();
    let err = agent::record::read(&path).unwrap_err().to_string();
    assert!(
        err.contains("bad.mcap") && err.contains("not an MCAP recording"),
        "{err}"
    );
}

#[test]
fn a_recording_of_another_format_is_refused_naming_both_formats() {
    use agent::record::{ChunkedWriter, Record};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("old.mcap");
    // A recording as agents wrote them before formats were named: no format in its channels.
    let writer = ChunkedWriter::create(&path, "usar-robot", 16).unwrap();
    writer.add_channel(0, "/loop/idle", std::collections::BTreeMap::new());
    let idle = proto::codec::encode(&Record::Idle { time: 1.0 }).unwrap();
    writer.write(0, 1.0, idle);
    writer.finish().unwrap();
    let err = agent::record::read(&path).unwrap_err().to_string();
    assert!(
        err.contains("old.mcap")
            && err.contains("format 1, unversioned")
            && err.contains(&format!("reads format {}", agent::record::RECORDING_FORMAT)),
        "{err}"
    );
}
