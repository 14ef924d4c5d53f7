//! Protocol peers nobody here wrote, from PyPI, in the checkout's `.venv-peers` (as `.ci/run`
//! makes it): a test that needs one installs it if it is missing, and fails, saying why, if it
//! cannot.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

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
