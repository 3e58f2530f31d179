//! `vscd` under a service manager: the `sd_notify(3)` messages the built
//! daemon sends when `NOTIFY_SOCKET` / `WATCHDOG_USEC` / `WATCHDOG_PID` are
//! set, read from a datagram socket this test binds (as systemd would):
//! `READY=1` once the RT loop ticks, `WATCHDOG=1` every half interval while
//! it runs, `STOPPING=1` at the end, exit status 0. The run is
//! `vscd --emulate --lockstep --quiet` on design example 2 with 20 s of
//! plant time (about 3 s of wall time here), normal scheduler.
//!
//! That the feeding stops when the ticks stall is the feeder's job
//! (`vscd::notify::WatchdogFeeder`), asserted at the end of this file and in
//! the module's unit tests: the emulated loop cannot be stalled from outside.

use std::io::ErrorKind;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::PathBuf;
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use vscd::notify::{Lifecycle, WatchdogFeeder};

/// `WATCHDOG_USEC` given to the daemon: 200 ms, so it feeds every 100 ms.
const WATCHDOG_USEC: u64 = 200_000;
/// Plant time of the run [s] (lockstep: faster than real time).
const RUN_S: f64 = 20.0;
/// Give up on a run after this long.
const RUN_TIMEOUT: Duration = Duration::from_secs(120);
/// How much earlier than the daemon sent it this test may see a datagram's
/// successor: the reader thread's own scheduling delay on a loaded box
/// (20 ms was exceeded once with the whole suite and two builds sharing the
/// two cores).
const READ_JITTER: Duration = Duration::from_millis(40);

/// Design example 2 with a fixed run length, no status line, no RT
/// scheduling or memory locking (polite on a shared machine).
fn config(tag: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let mut text = std::fs::read_to_string(root.join("example2.toml")).expect("example2.toml");
    text.push_str(&format!(
        r#"
# --- appended by daemon/vscd/tests/sd_notify.rs ---
[daemon]
rig_id = "sd-notify-test"
duration_s = {RUN_S:?}
status_hz = 0.0

[rt]
priority = 0
mlockall = false
cpu_dma_latency_zero = false
"#
    ));
    let path =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("vscd-sd-notify-{tag}.toml"));
    std::fs::write(&path, text).expect("writing the test configuration");
    path
}

/// One datagram and when this test received it (since the spawn).
#[derive(Debug)]
struct Msg {
    at: Duration,
    text: String,
}

/// Runs the daemon with `NOTIFY_SOCKET = notify_socket` (bound here as
/// `addr`) and the watchdog variables; `watchdog_pid`: `None` = the
/// daemon's own PID (set by the shell that `exec`s it), `Some(p)` = `p`.
fn run_daemon(
    addr: &SocketAddr,
    notify_socket: &str,
    watchdog_pid: Option<u32>,
) -> (Vec<Msg>, ExitStatus, String) {
    let server = UnixDatagram::bind_addr(addr).expect("binding the notify socket");
    server
        .set_read_timeout(Some(Duration::from_millis(20)))
        .unwrap();
    let cfg = config(if watchdog_pid.is_none() {
        "own"
    } else {
        "other"
    });
    // `exec` keeps the shell's PID, so $$ is the daemon's PID, as systemd
    // sets WATCHDOG_PID to the main process.
    let pid = watchdog_pid.map_or_else(|| "$$".to_owned(), |p| p.to_string());
    let script = format!("WATCHDOG_PID={pid}; export WATCHDOG_PID; exec \"$0\" \"$@\"");
    let t0 = Instant::now();
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_vscd"))
        .args(["--emulate", "--lockstep", "--quiet", "--no-telemetry"])
        .arg(&cfg)
        .env("NOTIFY_SOCKET", notify_socket)
        .env("WATCHDOG_USEC", WATCHDOG_USEC.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning vscd");
    let mut msgs = Vec::new();
    let mut buf = [0u8; 4096];
    let status = loop {
        match server.recv(&mut buf) {
            Ok(n) => msgs.push(Msg {
                at: t0.elapsed(),
                text: String::from_utf8_lossy(&buf[..n]).into_owned(),
            }),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                if let Some(st) = child.try_wait().expect("waiting for vscd") {
                    break st;
                }
                if t0.elapsed() > RUN_TIMEOUT {
                    let _ = child.kill();
                    let _ = child.wait();
                    panic!("vscd did not finish within {RUN_TIMEOUT:?}; got {msgs:?}");
                }
            }
            Err(e) => panic!("reading the notify socket: {e}"),
        }
    };
    // Whatever was sent before the exit is queued: drain it.
    server.set_nonblocking(true).unwrap();
    while let Ok(n) = server.recv(&mut buf) {
        msgs.push(Msg {
            at: t0.elapsed(),
            text: String::from_utf8_lossy(&buf[..n]).into_owned(),
        });
    }
    let out = child.wait_with_output().expect("vscd output");
    let mut log = String::from_utf8_lossy(&out.stdout).into_owned();
    log.push_str(&String::from_utf8_lossy(&out.stderr));
    (msgs, status, log)
}

fn count(msgs: &[Msg], text: &str) -> usize {
    msgs.iter().filter(|m| m.text == text).count()
}

#[test]
fn ready_then_watchdog_every_half_interval_then_stopping() {
    let path = std::env::temp_dir().join(format!("vscd-sd-notify-{}.sock", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let addr = SocketAddr::from_pathname(&path).unwrap();
    let (msgs, status, log) = run_daemon(&addr, path.to_str().unwrap(), None);
    let _ = std::fs::remove_file(&path);
    assert!(status.success(), "vscd exited with {status}:\n{log}");
    assert!(log.contains("disconnect"), "no summary:\n{log}");

    // READY=1 first, with the status line, once.
    let first = msgs.first().expect("no notification at all");
    let mut lines = first.text.lines();
    assert_eq!(lines.next(), Some("READY=1"), "{msgs:?}");
    let status_line = lines.next().unwrap_or_default();
    assert!(
        status_line.starts_with("STATUS=RT loop running"),
        "{status_line:?}"
    );
    assert_eq!(
        msgs.iter()
            .filter(|m| m.text.starts_with("READY=1"))
            .count(),
        1,
        "{msgs:?}"
    );
    // STOPPING=1 last, once; nothing else but WATCHDOG=1 in between.
    let last = msgs.last().unwrap();
    assert_eq!(last.text, "STOPPING=1", "{msgs:?}");
    assert_eq!(count(&msgs, "STOPPING=1"), 1, "{msgs:?}");
    let middle = &msgs[1..msgs.len() - 1];
    assert!(
        middle.iter().all(|m| m.text == "WATCHDOG=1"),
        "unexpected messages: {msgs:?}"
    );

    // WATCHDOG=1 at the half interval: at least one per 100 ms of the run
    // (less the first and last partial periods), never two within one.
    let half = Duration::from_micros(WATCHDOG_USEC / 2);
    let running = last.at - first.at;
    let n = middle.len();
    let expected = running.as_secs_f64() / half.as_secs_f64();
    assert!(
        n >= 10,
        "{n} WATCHDOG=1 in {running:?} (expected about {expected:.1})"
    );
    assert!(
        (n as f64) >= expected - 3.0 && (n as f64) <= expected + 2.0,
        "{n} WATCHDOG=1 in {running:?}: expected about {expected:.1} at one per {half:?}"
    );
    let mut min_gap = Duration::MAX;
    for w in middle.windows(2) {
        let gap = w[1].at - w[0].at;
        min_gap = min_gap.min(gap);
        assert!(
            gap + READ_JITTER >= half,
            "two WATCHDOG=1 {gap:?} apart (half interval {half:?}): {msgs:?}"
        );
    }
    eprintln!(
        "READY at {:?}, {n} WATCHDOG=1 over {running:?} (closest {min_gap:?} apart), STOPPING at {:?}",
        first.at, last.at
    );
}

#[test]
fn no_watchdog_for_another_pid_and_abstract_sockets_work() {
    let name = format!("vscd-sd-notify-abstract-{}", std::process::id());
    let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
    // WATCHDOG_PID 1: systemd watches another process, so vscd must not
    // feed (sd_watchdog_enabled(3)); READY and STOPPING still go out.
    let (msgs, status, log) = run_daemon(&addr, &format!("@{name}"), Some(1));
    assert!(status.success(), "vscd exited with {status}:\n{log}");
    let texts: Vec<&str> = msgs.iter().map(|m| m.text.as_str()).collect();
    assert_eq!(texts.len(), 2, "{texts:?}");
    assert!(texts[0].starts_with("READY=1\nSTATUS="), "{texts:?}");
    assert_eq!(texts[1], "STOPPING=1");
}

/// The decision the daemon takes every 5 ms, over 10 s of stalled ticks:
/// after the stall not one more feed than the one the last ticks paid for.
#[test]
fn no_watchdog_while_the_ticks_do_not_advance() {
    let mut life = Lifecycle::new(Some(WatchdogFeeder::new(Duration::from_millis(200))));
    let mut fed = Vec::new();
    for i in 0..=2000u64 {
        let t = Duration::from_millis(5 * i);
        // 20 kHz for the first second, then the RT loop hangs.
        let ticks = (t.as_micros() as u64 / 50).min(20_000);
        let due = life.poll(ticks, false, t);
        assert_eq!(due.ready, i == 1, "READY at poll {i}");
        if due.watchdog {
            fed.push(t.as_millis() as u64);
        }
    }
    // 5 ms (first tick) then every 100 ms; the ticks stop at 1000 ms,
    // after the feed at 905 ms: one more at 1005 ms, none after.
    let want: Vec<u64> = (0..=10).map(|k| 5 + 100 * k).collect();
    assert_eq!(fed, want);
    let last = *fed.last().unwrap();
    assert!(
        last + 200 <= 1000 + 300,
        "systemd would kill at {} ms, more than 1.5 intervals after the stall",
        last + 200
    );
}
