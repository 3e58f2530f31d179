//! SIGTERM and SIGINT on the built `vscd --emulate --lockstep`: the run stops
//! early, the supervisor goes to `shutdown` (its transition is logged), the
//! `--record` CSV and `--json` summary are written, and the exit code is 0
//! (no fault latched). The frames of the stop itself (PWM-off hold, then a
//! `shutdown` DaemonStatus) are asserted on the bus in `tests/faults.rs` and,
//! over vcan, in `tests/vcan/kill_tests.rs`.

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

fn config(tag: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mut text = std::fs::read_to_string(root.join("example2.toml")).expect("example2.toml");
    text.push_str(
        "\n# --- appended by daemon/vscd/tests/shutdown.rs ---\n[daemon]\nduration_s = 60.0\nstatus_hz = 0.0\n\n[rt]\npriority = 0\nmlockall = false\ncpu_dma_latency_zero = false\n",
    );
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("vscd-shutdown-{tag}.toml"));
    std::fs::write(&path, text).expect("config");
    path
}

fn stop_with(sig: Signal, tag: &str) {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let (csv, json) = (
        dir.join(format!("vscd-shutdown-{tag}.csv")),
        dir.join(format!("vscd-shutdown-{tag}.json")),
    );
    let _ = std::fs::remove_file(&csv);
    let _ = std::fs::remove_file(&json);
    let err_path = dir.join(format!("vscd-shutdown-{tag}.err"));
    let child = Command::new(env!("CARGO_BIN_EXE_vscd"))
        .arg("--emulate")
        .arg("--lockstep")
        .arg("-q")
        // Both signal tests run at once: not both on zenoh's 7447.
        .arg("--no-telemetry")
        .arg(config(tag))
        .arg("--record")
        .arg(&csv)
        .arg("--json")
        .arg(&json)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&err_path).expect("stderr file"))
        .spawn()
        .expect("vscd starts");
    // Until it is running (its transitions go to stderr as they happen).
    let t0 = Instant::now();
    while !std::fs::read_to_string(&err_path)
        .unwrap_or_default()
        .contains("-> running")
    {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "vscd did not reach running"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    kill(Pid::from_raw(child.id() as i32), sig).expect("signal our own child");
    let t_sig = Instant::now();
    let out = child.wait_with_output().expect("vscd exits");
    let took = t_sig.elapsed();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = std::fs::read_to_string(&err_path).unwrap_or_default();
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
    // 60 s of run asked for: it stopped early, within the 50 ms hold plus
    // the summary's work.
    assert!(took < Duration::from_secs(10), "took {took:?}");
    assert!(
        stdout.contains("stopped early by SIGINT/SIGTERM"),
        "{stdout}"
    );
    assert!(stderr.contains("running -> shutdown (stop)"), "{stderr}");
    let rows = std::fs::read_to_string(&csv).expect("the --record CSV was written");
    assert!(rows.lines().count() > 1000, "{} rows", rows.lines().count());
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("the --json summary"))
            .expect("valid JSON");
    assert_eq!(j["state_at_stop"], "running", "{j}");
    assert_eq!(j["latched_at_stop"], serde_json::json!([]), "{j}");
    let path: Vec<&str> = j["transitions"]
        .as_array()
        .expect("transitions")
        .iter()
        .map(|t| t["to"].as_str().expect("to"))
        .collect();
    assert_eq!(path, ["wait_grid", "ramp", "running", "shutdown"], "{j}");
}

#[test]
fn sigterm_stops_safely_flushes_and_exits_0() {
    stop_with(Signal::SIGTERM, "term");
}

#[test]
fn sigint_stops_safely_flushes_and_exits_0() {
    stop_with(Signal::SIGINT, "int");
}
