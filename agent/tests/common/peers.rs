//! Protocol peers nobody here wrote, from PyPI, in the checkout's `.venv-peers` (as `.ci/run`
//! makes it): a test that needs one installs it if it is missing, and fails, saying why, if it
//! cannot.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The path of the peer script `name` (`agent/tests/peers/`), from whichever crate's tests
/// include this file.
pub fn script(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../agent/tests/peers")
        .join(name)
        .display()
        .to_string()
}

/// Whether `python` has `package` at `version`.
fn has(python: &Path, package: &str, version: &str) -> bool {
    Command::new(python)
        .args([
            "-c",
            &format!(
                "import importlib.metadata as m, sys; sys.exit(m.version('{package}') != '{version}')"
            ),
        ])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Runs a set-up step, failing the test with what it said if it fails.
fn set_up(what: &str, command: &mut Command) {
    let output = command
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot run it ({e})"));
    assert!(
        output.status.success(),
        "{what} failed: {}{}\nthe peer tests need python3 with venv (Debian: python3-venv) \
         and PyPI reachable; .ci/run installs both",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
}

/// The venv's python with `package==version` (and `also`, pip requirements it needs), made
/// at the checkout's `.venv-peers` if it is not there.
pub fn python_with(package: &str, version: &str, also: &[&str]) -> PathBuf {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv-peers");
    let python = venv.join("bin/python");
    if !has(&python, package, version) {
        eprintln!("installing {package} {version} into {}", venv.display());
        if !python.exists() {
            set_up(
                "python3 -m venv .venv-peers",
                Command::new("python3").args(["-m", "venv"]).arg(&venv),
            );
        }
        let wanted = format!("{package}=={version}");
        set_up(
            &format!("pip install {wanted}"),
            Command::new(venv.join("bin/pip"))
                .args(["install", "-q", "--disable-pip-version-check", &wanted])
                .args(also),
        );
        assert!(
            has(&python, package, version),
            "{} still has no {package} {version} after installing it",
            python.display()
        );
    }
    python
}

/// How a map read from `/map` (as the peers print it: `width`, `height`, `resolution`,
/// `origin`, row-major `cells` of 100, 0 and -1) agrees with a map_server map on disk.
#[derive(Debug)]
pub struct MapAgreement {
    /// Cells decided (occupied or free) in either map.
    pub decided: usize,
    /// The share of those with the same state in both.
    pub same: f64,
}

/// Compares a `/map` as a peer printed it with the map_server map `yaml`, cell by cell in
/// the map frame (the two may span different cells).
pub fn map_agreement(map: &serde_json::Value, yaml: &std::path::Path) -> MapAgreement {
    let disk = agent::sense::sim::world::read_map_server(yaml)
        .unwrap_or_else(|e| panic!("{}: {e}", yaml.display()));
    let resolution = map["resolution"].as_f64().expect("a resolution");
    assert!(
        (resolution - disk.resolution).abs() < 1e-6,
        "/map at {resolution} m, the file at {} m",
        disk.resolution
    );
    let (width, height) = (
        map["width"].as_i64().unwrap(),
        map["height"].as_i64().unwrap(),
    );
    let cells: Vec<i64> = map["cells"]
        .as_array()
        .expect("the cells")
        .iter()
        .map(|c| c.as_i64().unwrap())
        .collect();
    assert_eq!(cells.len() as i64, width * height);
    let corner = |x: f64| (x / resolution).round() as i64;
    let (mx, my) = (
        corner(map["origin"][0].as_f64().unwrap()),
        corner(map["origin"][1].as_f64().unwrap()),
    );
    let (dx, dy) = (corner(disk.origin.x), corner(disk.origin.y));
    let of_map = |x: i64, y: i64| -> Option<bool> {
        let (c, r) = (x - mx, y - my);
        if c < 0 || r < 0 || c >= width || r >= height {
            return None;
        }
        match cells[(r * width + c) as usize] {
            100 => Some(true),
            0 => Some(false),
            _ => None,
        }
    };
    let of_disk = |x: i64, y: i64| -> Option<bool> {
        let (c, r) = (x - dx, y - dy);
        if c < 0 || r < 0 || c >= i64::from(disk.width) || r >= i64::from(disk.height) {
            return None;
        }
        disk.cell(c as u32, r as u32)
    };
    let (x0, y0) = (mx.min(dx), my.min(dy));
    let (x1, y1) = (
        (mx + width).max(dx + i64::from(disk.width)),
        (my + height).max(dy + i64::from(disk.height)),
    );
    let (mut decided, mut same) = (0usize, 0usize);
    for y in y0..y1 {
        for x in x0..x1 {
            let (a, b) = (of_map(x, y), of_disk(x, y));
            if a.is_some() || b.is_some() {
                decided += 1;
                same += usize::from(a == b);
            }
        }
    }
    MapAgreement {
        decided,
        same: same as f64 / decided.max(1) as f64,
    }
}

/// Set when a test runs inside the network namespace [`rerun_in_own_network`] made for it.
const INSIDE: &str = "RESCUE_TEST_IN_OWN_NETWORK";

/// Whether the test `test` (its full name) has been run again inside a network namespace of its
/// own, with multicast on its loopback (DDS discovers peers by multicast, and no packet may
/// leave the machine): true outside the namespace, once the run inside has passed (it fails as
/// that run fails); false inside, where the test goes on.
pub fn rerun_in_own_network(test: &str) -> bool {
    if std::env::var_os(INSIDE).is_some() {
        return false;
    }
    let exe = std::env::current_exe().expect("the test's own path");
    let inside = format!(
        "ip link set lo up multicast on && ip route add 224.0.0.0/4 dev lo && exec {} --exact {test} --nocapture --test-threads 1",
        exe.display()
    );
    let status = Command::new("unshare")
        .args(["-n", "sh", "-c", &inside])
        .env(INSIDE, "1")
        .status()
        .expect("unshare runs (util-linux)");
    assert!(
        status.success(),
        "{test} failed inside its network namespace (see above), or could not make one: it \
         needs root for `unshare -n`, and iproute2's `ip`"
    );
    true
}
