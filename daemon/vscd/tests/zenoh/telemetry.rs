//! The built `vscd --emulate --lockstep` with telemetry and recording on,
//! seen from outside over zenoh on 127.0.0.1. Lockstep, because a
//! real-time emulated stage sharing a loaded 2-core machine with the daemon
//! trips the overcurrent protection whenever the daemon is stalled for a
//! millisecond (the stage holds the duty); lockstep runs at 25-100 kHz here,
//! faster than the rig's 20 kHz. (The real-time 20 kHz pace itself is
//! tested on the publisher in `daemon/telemetry/tests/zenoh/samples_at_20khz.rs`.)
//! - a subscriber receives >= 99.9 % of the sample batches over >= 10 s
//!   (lost batches counted from the gaps in the records' sequence numbers: a
//!   batch is 100 consecutive ticks);
//! - the `params` queryable answers; refused sets (out of bounds, wrong
//!   type, unknown key) change nothing; an accepted Vo_ref reaches the loop
//!   (the state messages report it and v_o follows);
//! - the MCAP file of the run, stopped by SIGTERM, is finished (summary and
//!   footer) and reads back with every channel, its schema, message counts
//!   equal to what the daemon published, the gains as metadata and the
//!   configuration file attached;
//! - a daemon killed with SIGKILL leaves an MCAP file from which
//!   `vsc_recorder::recover` gets back all but the last ~1 s.

use crate::{figure_after, free_port};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use vsc_telemetry::{Client, Incoming, ZenohSettings};

const Q: Duration = Duration::from_secs(3);

fn tmp(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name)
}

/// Example 2 with an emulated run of `duration_s` (plant time), telemetry on
/// `port`, remote set allowed.
fn config(tag: &str, rig: &str, port: u16, duration_s: f64) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mut text = std::fs::read_to_string(root.join("example2.toml")).expect("example2.toml");
    text.push_str(&format!(
        "\n# --- appended by daemon/vscd/tests/zenoh/telemetry.rs ---\n[daemon]\nrig_id = \"{rig}\"\nduration_s = {duration_s}\nconnect_s = 0.8\ndisconnect_s = {}\nstatus_hz = 0.0\n\n[rt]\npriority = 0\nmlockall = false\ncpu_dma_latency_zero = false\n\n[telemetry]\nrequired = true\nlisten = [\"tcp/127.0.0.1:{port}\"]\n\n[remote]\nallow_set = true\n",
        duration_s - 1.0
    ));
    let path = tmp(&format!("vscd-telemetry-{tag}.toml"));
    std::fs::write(&path, text).expect("config");
    path
}

fn start(cfg: &Path, mcap: &Path, err: &Path) -> Guard {
    let _ = std::fs::remove_dir_all(mcap);
    Command::new(env!("CARGO_BIN_EXE_vscd"))
        .arg("--emulate")
        .arg("--lockstep")
        .arg("-q")
        .arg(cfg)
        .arg("--mcap")
        .arg(mcap)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(err).expect("stderr file"))
        .spawn()
        .map(|c| Guard(Some(c)))
        .expect("vscd starts")
}

/// A client of the daemon's peer (retried until the daemon listens).
async fn client(port: u16, err: &Path) -> Client {
    let s = ZenohSettings::client(&[format!("tcp/127.0.0.1:{port}")]);
    let t0 = Instant::now();
    loop {
        match Client::open(&s).await {
            Ok(c) => return c,
            Err(e) => assert!(
                t0.elapsed() < Duration::from_secs(30),
                "no zenoh peer on 127.0.0.1:{port}: {e}\n{}",
                std::fs::read_to_string(err).unwrap_or_default()
            ),
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Our child, killed (by its PID) if the test ends before it does.
struct Guard(Option<Child>);

impl Guard {
    fn pid(&self) -> Pid {
        Pid::from_raw(self.0.as_ref().expect("running").id() as i32)
    }

    fn wait(mut self) -> std::process::Output {
        self.0
            .take()
            .expect("running")
            .wait_with_output()
            .expect("vscd exits")
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = kill(Pid::from_raw(c.id() as i32), Signal::SIGKILL);
            let _ = c.wait();
        }
    }
}

/// Waits until `rig` answers a params get (the daemon is up).
async fn wait_up(c: &Client, rig: &str, err: &Path) {
    let t0 = Instant::now();
    loop {
        if c.params_get(rig, Duration::from_millis(500)).await.is_ok() {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "vscd did not answer on vsc/{rig}/params: {}",
            std::fs::read_to_string(err).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Received sample batches: (first seq, last seq, records, first t, last t).
#[derive(Default)]
struct Batches {
    spans: Vec<(u64, u64, usize, u64, u64)>,
    states: Vec<vsc_payload::StateMsg>,
}

impl Batches {
    fn take(&mut self, m: Incoming) {
        match m {
            Incoming::Samples { records, .. } => {
                let (a, b) = (records.first().unwrap(), records.last().unwrap());
                self.spans
                    .push((a.seq, b.seq, records.len(), a.t_ns, b.t_ns));
            }
            Incoming::State { msg, .. } => self.states.push(msg),
            _ => {}
        }
    }

    /// Batches missing between the received ones (a gap of >= 50 sequence
    /// numbers between one batch's last record and the next one's first is
    /// round(gap / 100) batches; the daemon's own lost samples are 1-3).
    fn lost(&self) -> u64 {
        let mut s = self.spans.clone();
        s.sort_unstable();
        s.windows(2)
            .map(|w| {
                let gap = w[1].0.saturating_sub(w[0].1 + 1);
                if gap >= 50 {
                    (gap as f64 / 100.0).round() as u64
                } else {
                    0
                }
            })
            .sum()
    }

    fn span_s(&self) -> f64 {
        let t0 = self.spans.iter().map(|s| s.3).min().unwrap_or(0);
        let t1 = self.spans.iter().map(|s| s.4).max().unwrap_or(0);
        (t1 - t0) as f64 * 1e-9
    }

    fn samples(&self) -> usize {
        self.spans.iter().map(|s| s.2).sum()
    }
}

#[test]
fn telemetry_params_and_the_mcap_file_of_a_run() {
    crate::serial(async {
        let port = free_port();
        let rig = "tele-run";
        let cfg = config("run", rig, port, 600.0);
        let (mcap, err) = (
            tmp("vscd-telemetry-run-mcap"),
            tmp("vscd-telemetry-run.err"),
        );
        let child = start(&cfg, &mcap, &err);
        let c = client(port, &err).await;
        let mut feed = c.subscribe(Some(rig)).await.expect("subscribe");
        wait_up(&c, rig, &err).await;

        // Params: the configured design (example 2: improved, 45 deg, 2 % I3).
        let p0 = c.params_get(rig, Q).await.expect("get");
        assert!(p0.params.set_allowed);
        assert_eq!(
            (p0.params.vo_ref_v, p0.params.scheme.as_str()),
            (400.0, "improved")
        );
        // Refused: out of bounds (360..=440 by default), wrong type, unknown key.
        for (req, needle) in [
            (r#"{"vo_ref_v": 470}"#, "360 ..= 440"),
            (r#"{"vo_ref_v": "high"}"#, "bad request"),
            (r#"{"kp": 2.0}"#, "unknown field"),
            (
                r#"{"q_ref_var": 500, "target_i3_percent": 40}"#,
                "target_i3_percent",
            ),
        ] {
            // A refusal is a zenoh error reply with the reason.
            match c.params_set(rig, req, Q).await {
                Err(vsc_telemetry::TelemetryError::Refused { key, reason }) => {
                    assert_eq!(key, format!("vsc/{rig}/params/set"));
                    assert!(reason.contains(needle), "{req}: {reason}");
                }
                other => panic!("{req}: {other:?}"),
            }
        }
        match c.command(rig, "reboot", Q).await {
            Err(vsc_telemetry::TelemetryError::Refused { reason, .. }) => {
                assert!(reason.contains("reboot"), "{reason}")
            }
            other => panic!("reboot: {other:?}"),
        }
        assert_eq!(c.params_get(rig, Q).await.unwrap().params, p0.params);

        // Collect for a while, then move Vo_ref to 420 V.
        let mut got = Batches::default();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(4) {
            if let Ok(Some(m)) = tokio::time::timeout(Duration::from_millis(200), feed.recv()).await
            {
                got.take(m);
            }
        }
        let r = c
            .params_set(rig, r#"{"vo_ref_v": 420}"#, Q)
            .await
            .expect("an answer");
        assert_eq!(r.params.vo_ref_v, 420.0);
        assert!(
            (r.params.kp / p0.params.kp - 1.05).abs() < 1e-6,
            "redesigned for 420 V"
        );
        let t_set = got.states.len();
        // Under the 960 W load, the paper's example 2: %I3 = 1.96 (Table 3).
        let mut i3: Vec<f64> = got.states[..t_set]
            .iter()
            .filter(|s| s.state == vsc_proto::DaemonState::Running)
            .filter_map(|s| s.i3_percent)
            .collect();
        assert!(i3.len() >= 10, "{} state messages with %I3", i3.len());
        i3.sort_by(f64::total_cmp);
        let i3_median = i3[i3.len() / 2];
        assert!((1.7..=2.3).contains(&i3_median), "%I3 median {i3_median}");
        // On until the subscriber has >= 11 s of samples and 3 s since the set
        // (lockstep runs at 25-100 kHz here, as the machine allows), then
        // SIGTERM: the clean stop finishes the MCAP file.
        let t_set_wall = Instant::now();
        while got.span_s() < 11.0 || t_set_wall.elapsed() < Duration::from_secs(3) {
            match tokio::time::timeout(Duration::from_secs(3), feed.recv()).await {
                Ok(Some(m)) => got.take(m),
                _ => panic!(
                    "the feed stopped: {}",
                    std::fs::read_to_string(&err).unwrap_or_default()
                ),
            }
            assert!(t0.elapsed() < Duration::from_secs(120), "too slow");
        }
        kill(child.pid(), Signal::SIGTERM).expect("signal our own child");
        while let Ok(Some(m)) = tokio::time::timeout(Duration::from_secs(2), feed.recv()).await {
            got.take(m);
        }
        let out = child.wait();
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        let stderr = std::fs::read_to_string(&err).unwrap_or_default();
        assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
        assert!(stdout.contains("stopped early by SIGTERM"), "{stdout}");

        // >= 99.9 % of the batches over >= 10 s.
        let (n, lost) = (got.spans.len() as u64, got.lost());
        let ratio = n as f64 / (n + lost) as f64;
        eprintln!(
            "received {n} batches ({} samples), {lost} lost, {:.4} %, over {:.2} s",
            got.samples(),
            ratio * 100.0,
            got.span_s()
        );
        assert!(
            got.span_s() >= 10.0,
            "only {:.2} s of samples",
            got.span_s()
        );
        assert!(ratio >= 0.999, "{n} received, {lost} lost");
        let published = figure_after(&stdout, "telemetry: ");
        assert!(n <= published, "{n} received of {published} published");

        // The new setpoint reached the loop and v_o followed it.
        let after: Vec<_> = got.states[t_set..].iter().skip(5).collect();
        assert!(!after.is_empty(), "no state messages after the set");
        for s in &after {
            assert_eq!(s.vo_ref_v, 420.0, "{s:?}");
        }
        let settled: Vec<f64> = after.iter().skip(5).map(|s| s.vo_mean_v).collect();
        let mean = settled.iter().sum::<f64>() / settled.len() as f64;
        assert!(
            (mean - 420.0).abs() < 2.0,
            "v_o mean {mean:.2} V after the set"
        );
        // In steady state under load (not in the transient of the
        // disconnection near the end) every state message carries %I3, still
        // near the 2 % the redesign kept.
        let loaded: Vec<_> = after
            .iter()
            .filter(|s| {
                s.state == vsc_proto::DaemonState::Running
                    && s.ip_ref_mean_a > 5.0
                    && (s.vo_mean_v - 420.0).abs() < 1.5
            })
            .collect();
        assert!(loaded.len() >= 20, "{} loaded state messages", loaded.len());
        for s in &loaded {
            let i3 = s.i3_percent.unwrap_or_else(|| panic!("no %I3 in {s:?}"));
            assert!((1.5..=2.6).contains(&i3), "{s:?}");
        }

        // The MCAP file: every channel, schema and count the daemon reports.
        let files: Vec<PathBuf> = std::fs::read_dir(&mcap)
            .expect("the MCAP folder")
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let run = vsc_recorder::read_run(&files[0]).expect("a finished MCAP file");
        assert!(
            run.complete,
            "summary and footer written at the end: {:?}",
            run.problem
        );
        // The computed gains as metadata (the design at start: 400 V).
        let gains = &run.metadata["vsc.gains"];
        let kp: f64 = gains["kp_a_per_v"].parse().expect("Kp");
        assert!((kp - p0.params.kp).abs() < 1e-12, "{gains:?}");
        assert_eq!(gains["scheme"], "improved");
        assert_eq!(run.metadata["vsc.run"]["rig_id"], rig);
        let samples = figure_after(&stdout, "messages (");
        assert_eq!(run.ticks.len() as u64, samples, "{stdout}");
        assert_eq!(
            samples,
            figure_after(&stdout, "batches ("),
            "recorded = published samples"
        );
        let names: Vec<&str> = run.channels.iter().map(|c| c.topic.as_str()).collect();
        for t in ["/samples", "/state", "/deadline", "/events"] {
            assert!(names.contains(&t), "{names:?}");
        }
        for ch in &run.channels {
            assert_eq!(ch.schema_encoding, "jsonschema", "{ch:?}");
            assert_eq!(ch.message_encoding, "json", "{ch:?}");
        }
        assert!(run.events.len() >= 4, "{:?}", run.events);
        // 10 Hz over the run (at least the subscriber's 11 s), 10 % slack.
        assert!(
            run.states.len() as f64 >= 9.0 * got.span_s(),
            "{} states over {:.1} s",
            run.states.len(),
            got.span_s()
        );
        let cfg_text = std::fs::read_to_string(&cfg).unwrap();
        assert!(
            run.attachments
                .iter()
                .any(|a| a.data == cfg_text.as_bytes()),
            "the config file is attached"
        );
        c.close().await.ok();
    });
}

#[test]
fn a_killed_daemon_leaves_a_recoverable_file() {
    crate::serial(async {
        let port = free_port();
        let rig = "tele-kill";
        let cfg = config("kill", rig, port, 60.0);
        let (mcap, err) = (
            tmp("vscd-telemetry-kill-mcap"),
            tmp("vscd-telemetry-kill.err"),
        );
        let child = start(&cfg, &mcap, &err);
        let c = client(port, &err).await;
        let mut feed = c.subscribe(Some(rig)).await.expect("subscribe");
        wait_up(&c, rig, &err).await;
        let mut got = Batches::default();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(4) {
            if let Ok(Some(m)) = tokio::time::timeout(Duration::from_millis(200), feed.recv()).await
            {
                got.take(m);
            }
        }
        kill(child.pid(), Signal::SIGKILL).expect("kill our own child");
        let _ = child.wait();
        while let Ok(m) = feed.try_recv() {
            got.take(m);
        }
        let last_seen = got.spans.iter().map(|s| s.4).max().expect("samples seen");
        let files: Vec<PathBuf> = std::fs::read_dir(&mcap)
            .expect("the MCAP folder")
            .map(|e| e.unwrap().path())
            .collect();
        assert_eq!(files.len(), 1, "{files:?}");
        let out = tmp("vscd-telemetry-kill-recovered.mcap");
        let rep = vsc_recorder::recover(&files[0], &out).expect("recover");
        assert!(rep.truncated, "a killed recorder leaves no footer: {rep:?}");
        let run = vsc_recorder::read_run(&out).expect("the recovered file is a finished MCAP");
        let last_rec = run
            .ticks
            .iter()
            .map(|t| t.t_ns)
            .max()
            .expect("ticks recovered");
        // The subscriber's newest sample is at most a few ms older than the kill.
        let lost_s = last_seen.saturating_sub(last_rec) as f64 * 1e-9;
        eprintln!(
            "SIGKILL: {} ticks recovered; the newest {lost_s:.3} s the subscriber saw are missing; {rep:?}",
            run.ticks.len()
        );
        assert!(lost_s <= 1.25, "lost {lost_s:.3} s");
        // Every batch the subscriber saw up to the file's end is in it,
        // whole (on a loaded machine the daemon ticks fewer than 20 000 a
        // second: count the ticks seen, not the seconds).
        let mut recovered: Vec<u64> = run.ticks.iter().map(|t| t.seq).collect();
        recovered.sort_unstable();
        let in_file = |a: u64, b: u64| {
            recovered.partition_point(|&q| q <= b) - recovered.partition_point(|&q| q < a)
        };
        let covered: Vec<_> = got.spans.iter().filter(|s| s.4 <= last_rec).collect();
        let seen: usize = covered.iter().map(|s| s.2).sum();
        assert!(
            seen as f64 >= (got.span_s() - 1.25) * 1000.0,
            "{seen} ticks seen up to the file's end in {:.2} s",
            got.span_s()
        );
        for &&(a, b, n, _, _) in &covered {
            assert_eq!(
                in_file(a, b),
                n,
                "batch {a}..={b} of {n} ticks seen, not whole in the file"
            );
        }
        eprintln!(
            "SIGKILL: all {seen} ticks the subscriber saw up to the file's end are in it ({} recovered)",
            recovered.len()
        );
        // And what was recovered is whole: no gap of a batch inside it.
        let mut seqs: Vec<u64> = run.ticks.iter().map(|t| t.seq).collect();
        seqs.sort_unstable();
        let max_gap = seqs.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
        assert!(
            max_gap < 50,
            "a gap of {max_gap} samples in the recovered file"
        );
        c.close().await.ok();
    });
}
