//! A recording that fails is loud and kept, and control does not notice.
//!
//! Lockstep `--emulate` runs (example 2, 6 s of plant time, the paper's
//! load steps) whose recorder writes fail with ENOSPC once the run's files
//! hold `FAIL_AFTER` bytes (`RecorderTuning::fail_after_bytes`, a full
//! disk):
//! - control finishes as without the failure (`running` at the stop, no
//!   fault, every tick answered);
//! - the failure is an event: a `recording_failed` `events` message on
//!   zenoh (`from == to`, `detail` the error) and the hub's report;
//! - the summary's `recording` names it (`error`, `failed` with the sample)
//!   in the text and the `--json` summary;
//! - the run's exit code is 5 (`record.required`, the default), 0 with
//!   `record.required = false` (the failure still in the summary);
//! - the file holds the ticks before the failure, consecutive from 0, and
//!   reads (`complete == false`) or recovers.

use crate::free_port;
use crate::peer;

use std::path::{Path, PathBuf};
use std::time::Duration;

use vsc_payload::CAUSE_RECORDING_FAILED;
use vsc_proto::DaemonState;
use vsc_recorder::{RecorderTuning, read_run};
use vsc_telemetry::Incoming;
use vscd::emulate::{self, EmulateOptions, EmulateReport};
use vscd::session::Signals;
use vscd::{EXIT_RECORDING_FAILED, RunEnd};

/// The "disk" is full after this many bytes of the run's files.
const FAIL_AFTER: u64 = 1_500_000;
/// Plant time of each run \[s\].
const RUN_S: f64 = 6.0;

fn tmp(name: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&p);
    p
}

fn settings(dir: &Path, required: bool, port: Option<u16>) -> vscd::config::Settings {
    let mut s = vscd::config::example2().expect("embedded example 2 is valid");
    // Long enough for a zenoh client to join while it runs.
    s.file.daemon.duration_s = Some(RUN_S);
    s.file.rt.priority = None;
    s.file.rt.mlockall = false;
    s.file.rt.cpu_dma_latency_zero = false;
    s.file.record.enabled = true;
    s.file.record.dir = dir.to_path_buf();
    s.file.record.required = required;
    // Chunks reach the disk at least every 0.1 s: the failure comes
    // mid-run, not at the final flush.
    s.file.record.flush_s = 0.1;
    let t = &mut s.file.telemetry;
    t.enabled = port.is_some();
    if let Some(p) = port {
        s.file.daemon.rig_id = format!("recfail-{p}");
        t.required = true;
        t.listen = vec![format!("tcp/127.0.0.1:{p}")];
        t.connect = Vec::new();
    }
    s
}

fn full_disk(hub: &mut vscd::hub::HubConfig) {
    hub.print_events = true;
    hub.recorder_tuning = RecorderTuning {
        fail_after_bytes: Some(FAIL_AFTER),
        ..RecorderTuning::default()
    };
}

fn run(s: &vscd::config::Settings) -> EmulateReport {
    let opts = EmulateOptions {
        lockstep: true,
        status: false,
        ..EmulateOptions::default()
    };
    emulate::run_with_hub(s, opts, Signals::default(), full_disk).expect("the run finishes")
}

/// What every failed run shares: control unaffected, the failure in the
/// report and the summary, the file readable up to it.
fn check_failed_run(r: &EmulateReport, dir: &Path, required: bool) {
    let run = &r.run;
    // Control: as if nothing happened.
    assert_eq!(run.outcome.state_at_stop, DaemonState::Running);
    assert!(run.outcome.latched_at_stop.is_empty());
    assert!(
        run.events
            .iter()
            .all(|e| e.transition.to != DaemonState::Fault),
        "{:?}",
        run.events
    );
    assert_eq!(r.emu.pwm_timeouts, 0);
    let f = run
        .recording_failure
        .as_ref()
        .expect("the failure is reported");
    assert!(f.error.contains("I/O error"), "{}", f.error);
    assert!(f.seq > 0, "seen during the run: {f:?}");
    let last_seq = run.outcome.ticks.saturating_sub(1);
    assert!(f.seq < last_seq, "mid-run: {f:?} of {last_seq}");
    assert!(matches!(&run.recording, Some(Err(e)) if e.contains("I/O error")));
    // The summary: text and JSON.
    let s = run.summary.as_ref().expect("summary");
    let rec = s.recording.as_ref().expect("recording figures");
    assert!(rec.error.as_deref().unwrap().contains("I/O error"));
    let failed = rec.failed.as_ref().expect("failed");
    assert_eq!((failed.seq, failed.state), (f.seq, "running"));
    assert_eq!(rec.required, required);
    assert!(rec.samples > 0 && rec.dropped_ticks > 0, "{rec:?}");
    let j = s.to_json();
    assert!(
        j.contains(&format!("\"failed\":{{\"seq\":{},", f.seq))
            && j.contains("I/O error")
            && j.contains(&format!("\"required\":{required}")),
        "{j}"
    );
    // The file: every tick before the failure's last chunk, consecutive.
    let files: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("the MCAP folder")
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let data = read_run(&files[0]).expect("the file up to the failure reads");
    assert!(!data.complete, "no footer after a full disk");
    assert!(!data.ticks.is_empty(), "{:?}", data.problem);
    for (i, t) in data.ticks.iter().enumerate() {
        assert_eq!(t.seq, i as u64, "tick {i}");
    }
    let kept = data.ticks.len() as u64;
    // The batch being written when the disk filled may reach the file in
    // part while it is counted as refused (seen: 37 ticks of it): at most
    // one batch (100 ticks) more than the counted samples.
    assert!(
        kept <= f.seq + 1 && kept <= rec.samples + 100,
        "{kept} {f:?}"
    );
    assert!(
        data.events
            .iter()
            .any(|e| e.to == vsc_proto::DaemonState::Running),
        "the start-up's events are in the file"
    );
    let fixed = dir.with_extension("recovered.mcap");
    let rr = vsc_recorder::recover(&files[0], &fixed).expect("recovers");
    assert!(rr.truncated);
    assert_eq!(rr.messages.samples, kept);
    let again = read_run(&fixed).expect("reads");
    assert!(again.complete);
    assert_eq!(again.ticks.len() as u64, kept);
    let _ = std::fs::remove_file(&fixed);
    eprintln!(
        "full disk after {FAIL_AFTER} bytes: failure seen at sample {} ({:.3} s of {:.3} s), \
         {} ticks written before it ({} in the file, readable and recoverable: {:.3} s), \
         {} refused after it",
        f.seq,
        f.seq as f64 * 50e-6,
        last_seq as f64 * 50e-6,
        rec.samples,
        kept,
        kept as f64 * 50e-6,
        rec.dropped_ticks
    );
}

#[test]
fn a_full_disk_is_an_event_a_summary_field_and_exit_code_5() {
    let _one = crate::serial_lock();
    let dir = tmp("recfail-required");
    let port = free_port();
    let s = settings(&dir, true, Some(port));
    let rig = s.file.daemon.rig_id.clone();
    let rt = tokio::runtime::Runtime::new().expect("tokio");
    let daemon = std::thread::spawn(move || run(&s));
    // The daemon's peer listens once its hub runs; events published before
    // the subscription come as its late-joiner history.
    let c = peer::client(&rt, port, || daemon.is_finished());
    let mut feed = rt.block_on(c.subscribe(Some(&rig))).expect("subscribe");
    // Every event of the run, until the daemon's thread ends and a second
    // has passed without messages.
    let mut events = Vec::new();
    rt.block_on(async {
        let mut quiet_since = None;
        loop {
            match tokio::time::timeout(Duration::from_millis(200), feed.recv()).await {
                Ok(Some(Incoming::Event { msg, .. })) => events.push(msg),
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(_) if daemon.is_finished() => {
                    let t = *quiet_since.get_or_insert_with(std::time::Instant::now);
                    if t.elapsed() > Duration::from_secs(1) {
                        break;
                    }
                }
                Err(_) => {}
            }
        }
    });
    let r = daemon.join().expect("the run's thread");
    check_failed_run(&r, &dir, true);
    let f = r.run.recording_failure.as_ref().unwrap();
    let ev = events
        .iter()
        .find(|e| e.cause == CAUSE_RECORDING_FAILED)
        .unwrap_or_else(|| panic!("no recording_failed event on zenoh: {events:?}"));
    assert_eq!(
        (ev.from, ev.to),
        (
            vsc_proto::DaemonState::Running,
            vsc_proto::DaemonState::Running
        )
    );
    assert_eq!(ev.seq, f.seq);
    assert!(ev.detail.as_deref().unwrap().contains("I/O error"));
    assert!(
        events
            .iter()
            .any(|e| e.to == vsc_proto::DaemonState::Running
                && e.from == vsc_proto::DaemonState::Ramp),
        "the transitions too: {events:?}"
    );
    // The exit code of the run: 5, documented in daemon/vscd/README.md.
    let end = RunEnd::of(&r.run, true);
    assert_eq!(end.exit_code(), EXIT_RECORDING_FAILED);
    assert_eq!(EXIT_RECORDING_FAILED, 5);
    assert!(end.line().unwrap().contains("record.required = true"));
    // A latched fault still takes precedence (4), an unwritten output
    // does not (5 stays).
    assert_eq!(RunEnd::of(&r.run, false).exit_code(), 5);
    rt.block_on(c.close()).ok();
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn with_record_required_false_the_run_exits_0_and_the_failure_is_still_reported() {
    let _one = crate::serial_lock();
    let dir = tmp("recfail-optional");
    let s = settings(&dir, false, None);
    let r = run(&s);
    check_failed_run(&r, &dir, false);
    assert_eq!(RunEnd::of(&r.run, true), RunEnd::Clean);
    assert_eq!(RunEnd::of(&r.run, true).exit_code(), 0);
    // An output file that failed is still "other".
    assert_eq!(RunEnd::of(&r.run, false).exit_code(), 1);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_recording_that_does_not_fail_ends_clean() {
    let _one = crate::serial_lock();
    let dir = tmp("recfail-none");
    let s = settings(&dir, true, None);
    let opts = EmulateOptions {
        lockstep: true,
        status: false,
        ..EmulateOptions::default()
    };
    let r = emulate::run_with_hub(&s, opts, Signals::default(), |h| h.print_events = false)
        .expect("runs");
    assert!(r.run.recording_failure.is_none());
    assert!(matches!(r.run.recording, Some(Ok(_))));
    let rec = r.run.summary.as_ref().unwrap().recording.clone().unwrap();
    assert!(rec.error.is_none() && rec.failed.is_none() && rec.required);
    assert_eq!(RunEnd::of(&r.run, true).exit_code(), 0);
    std::fs::remove_dir_all(&dir).ok();
}
