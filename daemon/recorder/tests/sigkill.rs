//! SIGKILL: `vsc-record-probe` records 20 kHz ticks in real time and is
//! killed by PID after about 3.5 s; `recover()` gets back all but at most
//! about 1.2 s of the ticks it had sent, into a finished MCAP.

mod support;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use vsc_recorder::{read_run, recover, synthetic};

#[test]
fn a_killed_recording_is_recovered_but_for_the_last_second() {
    let dir = support::tmp_dir("sigkill");
    let mut child = Command::new(env!("CARGO_BIN_EXE_vsc-record-probe"))
        .arg(&dir)
        .arg("20")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if tx.send((Instant::now(), line)).is_err() {
                break;
            }
        }
    });
    let (_, first) = rx.recv_timeout(Duration::from_secs(10)).unwrap();
    let path = std::path::PathBuf::from(first.strip_prefix("file ").expect("file line"));
    let start = Instant::now();
    let mut last: Option<(Instant, u64)> = None;
    while start.elapsed() < Duration::from_millis(3500) {
        if let Ok((t, line)) = rx.recv_timeout(Duration::from_millis(20)) {
            let n: u64 = line.strip_prefix("sent ").unwrap().parse().unwrap();
            last = Some((t, n));
        }
    }
    let kill_at = Instant::now();
    // std's Child::kill is SIGKILL on Unix, sent to this child's PID.
    child
        .kill()
        .unwrap_or_else(|e| panic!("SIGKILL {pid}: {e}"));
    let status = child.wait().unwrap();
    assert!(!status.success());
    let (t_last, n_last) = last.expect("the probe printed its counts");
    // Ticks sent at the kill: the last count plus the real-time rate since.
    let sent_at_kill = n_last + ((kill_at - t_last).as_secs_f64() * 20_000.0) as u64;
    assert!(sent_at_kill >= 50_000, "{sent_at_kill}");

    // The killed file is not finished.
    let buf = std::fs::read(&path).unwrap();
    assert!(mcap::Summary::read(&buf).is_err() || mcap::Summary::read(&buf).unwrap().is_none());
    let partial = read_run(&path).unwrap();
    assert!(!partial.complete);

    let out = dir.join("recovered.mcap");
    let rep = recover(&path, &out).unwrap();
    assert!(rep.truncated);
    let recovered = rep.messages.samples;
    eprintln!(
        "sent at kill ~{sent_at_kill} (last printed {n_last}), recovered {recovered}, lost {}, \
         input {} bytes, problem {:?}",
        sent_at_kill.saturating_sub(recovered),
        rep.input_bytes,
        rep.problem
    );
    assert!(
        recovered + 24_000 >= sent_at_kill,
        "recovered {recovered} of ~{sent_at_kill}"
    );
    assert!(recovered <= sent_at_kill + 200);
    assert_eq!(rep.metadata, 3);
    assert_eq!(rep.attachments, 1);
    let offset = synthetic::meta("probe").mono_to_epoch_ns as u64;
    let last_tick_time = synthetic::T0_NS + (recovered - 1) * synthetic::PERIOD_NS + offset;
    let last = rep.last_log_time.unwrap();
    assert!(
        last >= last_tick_time && last < last_tick_time + 200_000_000,
        "{last}"
    );

    // The recovered file is a finished MCAP with its summary.
    let per_topic = support::check_finished(&out, "probe");
    assert_eq!(per_topic["/samples"], recovered);
    assert_eq!(per_topic["/events"], 3);
    let run = read_run(&out).unwrap();
    assert!(run.complete);
    assert!(
        run.ticks
            .iter()
            .enumerate()
            .all(|(i, r)| r.seq == i as u64 && *r == synthetic::tick(r.seq))
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
