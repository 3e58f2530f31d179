//! A subscriber nobody here wrote (Python, eclipse-zenoh from PyPI, the
//! reference batch decoder `proto/python/vsc_batch.py`), started before the
//! daemon, sees the whole of a `vscd --emulate --lockstep` run over
//! 127.0.0.1 with multicast scouting off (issue 14, items 5 and 6):
//! - every sample batch, by `batch_seq`: 0 through the last, no gap, as many
//!   as the daemon reports published, and the ticks 0 through the last with
//!   no gap (lockstep: nothing skipped), each put with a zenoh timestamp and
//!   the `vsc.samples.v2` encoding;
//! - the first event, `init -> wait_grid`, live, as `msg_seq` 0;
//! - as a late joiner, mid-run: every event so far and the last state
//!   message from the publisher's cache (a plain zenoh `get`), and the run
//!   information with its monotonic -> Unix clock offset;
//! - the rig's liveliness token appear and go.
//!
//! The Python subscriber is a zenoh peer listening on a loopback port; the
//! daemon connects to it, and zenoh's session open waits for the declarations
//! of the peers it connects to, so nothing is published before the
//! subscriber is known. Python comes from the venv `cargo xtask test`
//! creates (`cargo xtask clients`: `<target>/clients/py`): without it this
//! test fails, it never skips.

use crate::{figure_after, free_port};
use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const RIG: &str = "py-late";

/// The clients' venv interpreter (`cargo xtask clients`):
/// `<target>/clients/py/bin/python`.
fn python() -> PathBuf {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .expect("CARGO_TARGET_TMPDIR is <target>/tmp")
        .join("clients/py/bin/python");
    assert!(
        p.exists(),
        "no Python with eclipse-zenoh at {}: `cargo xtask clients` installs it \
         (tools/clients/requirements.txt; cargo xtask test does it)",
        p.display()
    );
    p
}

/// Our child, killed (by its PID) if the test ends before it does.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn config(py_port: u16, own_port: u16) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mut text = std::fs::read_to_string(root.join("example2.toml")).expect("example2.toml");
    text.push_str(&format!(
        "\n# --- appended by daemon/vscd/tests/zenoh/python_late_joiner.rs ---\n[daemon]\nrig_id = \"{RIG}\"\nduration_s = 1.2\nconnect_s = 0.8\ndisconnect_s = 1.0\nstatus_hz = 0.0\n\n[rt]\npriority = 0\nmlockall = false\ncpu_dma_latency_zero = false\n\n[telemetry]\nrequired = true\nlisten = [\"tcp/127.0.0.1:{own_port}\"]\nconnect = [\"tcp/127.0.0.1:{py_port}\"]\n"
    ));
    let path = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("vscd-python-late-joiner.toml");
    std::fs::write(&path, text).expect("config");
    path
}

#[test]
fn a_python_subscriber_started_before_the_daemon_sees_every_batch_and_the_first_event() {
    let _one = crate::serial_lock();
    let t_start = Instant::now();
    let (py_port, own_port) = (free_port(), free_port());
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/python/late_joiner.py");
    let mut py = Guard(Some(
        Command::new(python())
            .arg(&script)
            .arg("--listen")
            .arg(format!("tcp/127.0.0.1:{py_port}"))
            .arg("--rig")
            .arg(RIG)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("python starts"),
    ));
    let child = py.0.as_mut().expect("running");
    let mut out = BufReader::new(child.stdout.take().expect("stdout"));
    let mut err = child.stderr.take().expect("stderr");
    let mut line = String::new();
    out.read_line(&mut line).expect("python's first line");
    if line.trim() != "READY" {
        let mut e = String::new();
        let _ = err.read_to_string(&mut e);
        panic!("the Python subscriber did not start: {line:?}\n{e}");
    }
    let t_ready = t_start.elapsed();

    let cfg = config(py_port, own_port);
    let daemon = Command::new(env!("CARGO_BIN_EXE_vscd"))
        .args(["--emulate", "--lockstep", "-q"])
        .arg(&cfg)
        .output()
        .expect("vscd runs");
    let stdout = String::from_utf8_lossy(&daemon.stdout).to_string();
    let stderr = String::from_utf8_lossy(&daemon.stderr).to_string();
    assert_eq!(daemon.status.code(), Some(0), "{stdout}\n{stderr}");
    let published = figure_after(&stdout, "telemetry: ");
    let samples = figure_after(&stdout, "batches (");

    // Python ends by itself once the liveliness token is gone and the
    // batches have stopped.
    let t0 = Instant::now();
    let mut report = String::new();
    out.read_line(&mut report).expect("python's report");
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "python did not end");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut py_err = String::new();
    let _ = err.read_to_string(&mut py_err);
    assert!(status.success(), "python: {status}\n{report}\n{py_err}");
    let r: Value = serde_json::from_str(&report).unwrap_or_else(|e| panic!("{e}: {report}"));
    eprintln!(
        "python ready in {:.2} s; test {:.2} s; {published} batches ({samples} samples) published, python got {} ({} records)",
        t_ready.as_secs_f64(),
        t_start.elapsed().as_secs_f64(),
        r["batches"],
        r["records"]
    );

    // Every batch, 0 through the last, every tick from 0.
    assert!(published >= 200, "a 1.2 s run is 240 batches: {published}");
    assert_eq!(r["decode_errors"], serde_json::json!([]), "{report}");
    assert_eq!(r["batches"], published, "{report}");
    assert_eq!(r["records"], samples, "{report}");
    assert_eq!(r["first_batch_seq"], 0, "{report}");
    assert_eq!(r["last_batch_seq"], published - 1, "{report}");
    assert_eq!(r["lost_batches"], 0, "{report}");
    assert_eq!(r["out_of_order"], 0, "{report}");
    assert_eq!(r["first_seq"], 0, "{report}");
    assert_eq!(r["last_seq"], samples - 1, "{report}");
    assert_eq!(r["skipped_ticks"], 0, "{report}");
    assert_eq!(
        r["timestamped"], published,
        "every put has a zenoh timestamp"
    );
    assert_eq!(
        r["encodings"],
        serde_json::json!(["application/octet-stream;vsc.samples.v2"])
    );

    // The first event, live.
    let ev0 = &r["events"][0];
    assert_eq!(ev0["msg"]["msg_seq"], 0, "{report}");
    assert_eq!(
        (ev0["msg"]["from"].as_str(), ev0["msg"]["to"].as_str()),
        (Some("init"), Some("wait_grid")),
        "{report}"
    );
    assert_eq!(ev0["timestamp"], true);
    let live: Vec<u64> = r["events"]
        .as_array()
        .expect("events")
        .iter()
        .map(|e| e["msg"]["msg_seq"].as_u64().expect("msg_seq"))
        .collect();
    assert_eq!(
        live,
        (0..live.len() as u64).collect::<Vec<_>>(),
        "no event lost"
    );
    // init -> wait_grid -> ramp -> running, then shutdown at the end.
    assert!(live.len() >= 4, "{report}");

    // The late joiner's view, mid-run: every event so far, in order, and
    // the last state message.
    let h = &r["history"];
    let past = h["events"].as_array().expect("history events");
    assert!(!past.is_empty(), "{report}");
    for (i, e) in past.iter().enumerate() {
        assert_eq!(e["msg_seq"], i as u64, "{report}");
        assert_eq!(e["from"], r["events"][i]["msg"]["from"], "{report}");
        assert_eq!(e["to"], r["events"][i]["msg"]["to"], "{report}");
    }
    assert_eq!(
        (past[0]["from"].as_str(), past[0]["to"].as_str()),
        (Some("init"), Some("wait_grid"))
    );
    let state = h["state"].as_array().expect("history state");
    assert_eq!(state.len(), 1, "the last state message: {report}");
    assert!(state[0]["msg_seq"].as_u64().is_some(), "{report}");
    assert!(
        state[0]["vo_mean_v"]
            .as_f64()
            .is_some_and(|v| (300.0..450.0).contains(&v)),
        "{report}"
    );
    // The run information: lockstep, and a clock offset that maps the
    // daemon's monotonic times to today.
    let run = &h["run"][0];
    assert_eq!(run["rig_id"], RIG);
    assert_eq!(run["clock"], "lockstep");
    assert_eq!(run["batch_samples"], 100);
    let offset = run["mono_to_unix_ns"].as_i64().expect("mono_to_unix_ns");
    let now_unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_nanos() as i64;
    let now_mono = vsc_bus::monotonic_ns() as i64;
    let err_ms = (now_mono + offset - now_unix).abs() as f64 / 1e6;
    assert!(err_ms < 1000.0, "offset off by {err_ms} ms");

    // The liveliness token came with the daemon and went with it.
    assert_eq!(r["alive"], serde_json::json!(["put", "delete"]), "{report}");
}
