//! Sample -> duty round trip over a real vcan interface, against a raw
//! socket echo: the benchmark behind `cargo xtask bench-vcan`.
//!
//! Two peers answer the same client, in alternating rounds, under the same
//! conditions (SCHED_FIFO, memory locked, one request per period on an
//! absolute 50 us grid, the next request only after the answer):
//! - `echo`: a second process (this binary, `echo` mode) that reads a frame on
//!   a raw socket and writes it back under the next id: the floor any CAN
//!   peer process can reach on this kernel;
//! - `vscd`: the daemon (`vscd --interface IF --timing sample --priority P`);
//!   the client acts as the power stage and sends E2E-protected `Samples`
//!   frames (vsc_proto encode), the round trip ends when the `Duty` frame
//!   answering that sample (its `sample_counter`) is received.
//!
//! Printed: min / median / p99 / max of both, and the ratios vscd / echo
//! (target median <= 1.5x). These are figures, not assertions: under qemu TCG
//! the host's scheduling dominates the tail.
//!
//! Usage: `rtt_bench [--vscd PATH [--vscd-config FILE]] [--n N] [--warmup N]
//! [--rounds R] [--period-us US] [--priority P] [--out FILE]` (`--vscd` absent: echo
//! only; without `--vscd-config` vscd uses its embedded default, whose base
//! id 0x100 this client assumes), and internally
//! `rtt_bench echo PRIORITY`. The interface is `$VSC_VCAN_IF` (default vcan0).
//!
//! Invariants: a peer that never answers is an error, not a figure; every
//! process this starts is stopped by its own PID and waited for.

// SIGTERM to our own child is a libc call with plain arguments.
#![allow(unsafe_code)]

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use socketcan::{CanFrame, EmbeddedFrame, Frame as _};
use vsc_proto::{CanBase, Counter, Message, MsgKind, Samples, decode, encode};
use vsc_vcan_tests::{Stats, TestSocket, VcanError, iface, stats, std_frame};

/// The echo peer's request id (outside the daemon's 0x100 base block).
const ECHO_REQ_ID: u32 = 0x600;
/// The echo peer's answer id.
const ECHO_ANS_ID: u32 = 0x601;
/// How long one answer may take once the peer is up.
const REPLY_TIMEOUT: Duration = Duration::from_millis(200);
/// How long a freshly started peer has to answer its first request.
const STARTUP_TIMEOUT: Duration = Duration::from_secs(20);

/// Why the benchmark could not produce its figures.
#[derive(Debug, thiserror::Error)]
enum BenchError {
    #[error(transparent)]
    Vcan(#[from] VcanError),
    #[error("bad arguments: {0}")]
    Usage(String),
    #[error("starting {what}: {source}")]
    Spawn {
        what: String,
        source: std::io::Error,
    },
    #[error("{what} did not answer within {timeout:?} (request {seq})")]
    NoAnswer {
        what: &'static str,
        seq: u64,
        timeout: Duration,
    },
    #[error("{what} lost {lost} of {n} requests (no answer within {REPLY_TIMEOUT:?})")]
    Lost {
        what: &'static str,
        lost: u64,
        n: u64,
    },
    #[error("writing {path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

/// Options of a measuring run.
#[derive(Debug, Clone)]
struct Opts {
    vscd: Option<PathBuf>,
    vscd_config: Option<PathBuf>,
    n: u64,
    rounds: u64,
    warmup: u64,
    period_ns: u64,
    priority: i32,
    out: Option<PathBuf>,
}

fn parse(args: &[String]) -> Result<Opts, BenchError> {
    let mut o = Opts {
        vscd: None,
        vscd_config: None,
        n: 10_000,
        rounds: 3,
        warmup: 500,
        period_ns: 50_000,
        priority: 80,
        out: None,
    };
    let mut it = args.iter();
    let num = |name: &str, v: Option<&String>| -> Result<u64, BenchError> {
        v.and_then(|s| s.parse().ok())
            .ok_or_else(|| BenchError::Usage(format!("{name} needs a whole number")))
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--vscd" => o.vscd = it.next().map(PathBuf::from),
            "--vscd-config" => o.vscd_config = it.next().map(PathBuf::from),
            "--n" => o.n = num("--n", it.next())?.max(1),
            "--rounds" => o.rounds = num("--rounds", it.next())?.max(1),
            "--warmup" => o.warmup = num("--warmup", it.next())?,
            "--period-us" => o.period_ns = num("--period-us", it.next())?.max(1) * 1000,
            "--priority" => o.priority = num("--priority", it.next())?.clamp(1, 99) as i32,
            "--out" => o.out = it.next().map(PathBuf::from),
            // `cargo bench` passes --bench to harness-less targets.
            "--bench" => {}
            other => return Err(BenchError::Usage(format!("unknown argument {other:?}"))),
        }
    }
    Ok(o)
}

/// SCHED_FIFO `priority` and locked memory for the calling thread, as the
/// daemon sets itself up ([`vscd::rt::setup`]); what was refused is returned
/// as text (the figures are then worth less, not wrong).
fn go_realtime(priority: i32) -> Option<String> {
    let r = vscd::rt::setup(&vsc_config::daemon::RtParams {
        priority: u8::try_from(priority.clamp(1, 99)).ok(),
        cpu: None,
        mlockall: true,
        timing: vsc_config::daemon::Timing::Sample,
        overrun_limit: 0,
        cpu_dma_latency_zero: false,
    });
    (!r.all_ok()).then(|| r.message())
}

/// `echo` mode: answer every request frame with the same payload under the
/// next id, until killed by the parent.
fn echo(priority: i32) -> Result<(), BenchError> {
    if let Some(w) = go_realtime(priority) {
        eprintln!("rtt_bench echo: WARNING: {w}");
    }
    let sock = TestSocket::open(&iface(), ECHO_REQ_ID, 0x7FF)?;
    loop {
        match sock.recv_id(ECHO_REQ_ID, Duration::from_secs(3600)) {
            Ok(f) => {
                let ans = std_frame(ECHO_ANS_ID, f.data()).unwrap_or(f);
                sock.send(&ans)?;
            }
            Err(VcanError::Timeout { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
}

/// A child process stopped (SIGTERM, then SIGKILL) and reaped on drop.
struct Peer {
    child: Option<Child>,
    name: &'static str,
}

impl Peer {
    fn spawn(name: &'static str, mut cmd: Command) -> Result<Self, BenchError> {
        let child = cmd.spawn().map_err(|source| BenchError::Spawn {
            what: format!("{name} ({cmd:?})"),
            source,
        })?;
        Ok(Self {
            child: Some(child),
            name,
        })
    }

    /// SIGTERM, wait (up to 5 s, then SIGKILL); returns its stdout.
    fn stop(&mut self) -> String {
        let Some(mut c) = self.child.take() else {
            return String::new();
        };
        if let Ok(pid) = i32::try_from(c.id()) {
            // SAFETY: signals our own, not yet reaped, child by its PID.
            unsafe { libc::kill(pid, libc::SIGTERM) };
        }
        let t0 = vsc_bus::monotonic_ns();
        while matches!(c.try_wait(), Ok(None)) && vsc_bus::monotonic_ns() - t0 < 5_000_000_000 {
            std::thread::sleep(Duration::from_millis(20));
        }
        if matches!(c.try_wait(), Ok(None)) {
            eprintln!("rtt_bench: {} ignored SIGTERM, killing it", self.name);
            let _ = c.kill();
        }
        match c.wait_with_output() {
            Ok(o) => String::from_utf8_lossy(&o.stdout).into_owned(),
            Err(_) => String::new(),
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// One request/answer protocol.
trait Exchange {
    const WHAT: &'static str;
    /// Sends request `seq`.
    fn send(&mut self, seq: u64) -> Result<(), BenchError>;
    /// Waits up to `timeout` for the answer to request `seq`; false on timeout.
    fn answer(&mut self, seq: u64, timeout: Duration) -> Result<bool, BenchError>;
}

/// The raw echo peer: 8-byte requests carrying the sequence number.
struct Echo {
    tx: TestSocket,
    rx: TestSocket,
}

impl Exchange for Echo {
    const WHAT: &'static str = "raw echo";

    fn send(&mut self, seq: u64) -> Result<(), BenchError> {
        let f = std_frame(ECHO_REQ_ID, &seq.to_le_bytes()).unwrap_or_else(|| unreachable!());
        Ok(self.tx.send(&f)?)
    }

    fn answer(&mut self, seq: u64, timeout: Duration) -> Result<bool, BenchError> {
        let deadline = vsc_bus::monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            let left = Duration::from_nanos(deadline.saturating_sub(vsc_bus::monotonic_ns()));
            match self.rx.recv_id(ECHO_ANS_ID, left) {
                Ok(f) if f.data() == seq.to_le_bytes() => return Ok(true),
                // A late answer to an earlier request.
                Ok(_) => {}
                Err(VcanError::Timeout { .. }) => return Ok(false),
                Err(e) => return Err(e.into()),
            }
        }
    }
}

/// The daemon: Samples in, Duty (answering that sample's counter) out.
struct Daemon {
    tx: TestSocket,
    rx: TestSocket,
    base: CanBase,
    counter: Counter,
}

impl Exchange for Daemon {
    const WHAT: &'static str = "vscd";

    fn send(&mut self, seq: u64) -> Result<(), BenchError> {
        // A 50 Hz grid with the bus at its reference: values the controller
        // sees on a rig, so its arithmetic takes its normal path.
        let t = seq as f64 * 50e-6;
        let s = Samples {
            v_s: 325.0 * (std::f64::consts::TAU * 50.0 * t).sin(),
            i_s: 0.0,
            v_o: 400.0,
            pwm_active: false,
            stage_fault: false,
        };
        self.counter = Counter::wrapping(seq);
        let f = encode(&s, self.counter, self.base).frame;
        let cf = to_can(&f);
        Ok(self.tx.send(&cf)?)
    }

    fn answer(&mut self, _seq: u64, timeout: Duration) -> Result<bool, BenchError> {
        let id = u32::from(self.base.id(MsgKind::Duty));
        let deadline = vsc_bus::monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            let left = Duration::from_nanos(deadline.saturating_sub(vsc_bus::monotonic_ns()));
            match self.rx.recv_id(id, left) {
                Ok(f) => {
                    // A PWM-off Duty sent on a fault, or a late answer,
                    // carries another sample's counter.
                    if let Ok(Message::Duty(d)) = decode(&from_can(&f), self.base)
                        && d.sample_counter == self.counter
                    {
                        return Ok(true);
                    }
                }
                Err(VcanError::Timeout { .. }) => return Ok(false),
                Err(e) => return Err(e.into()),
            }
        }
    }
}

fn to_can(f: &vsc_proto::Frame) -> CanFrame {
    let len = usize::from(f.len.min(8));
    std_frame(u32::from(f.id), &f.data[..len])
        .unwrap_or_else(|| unreachable!("vsc_proto frames are standard, <= 8 bytes"))
}

fn from_can(f: &CanFrame) -> vsc_proto::Frame {
    let mut data = [0u8; 8];
    let d = f.data();
    let len = d.len().min(8);
    data[..len].copy_from_slice(&d[..len]);
    vsc_proto::Frame {
        id: f.raw_id() as u16,
        len: len as u8,
        data,
    }
}

/// Warm-up (the peer may still be starting: requests are repeated until the
/// first answer), then `o.n` paced round trips.
fn measure<E: Exchange>(ex: &mut E, o: &Opts, n: u64) -> Result<Vec<Duration>, BenchError> {
    let mut seq = 0u64;
    loop {
        ex.send(seq)?;
        if ex.answer(seq, Duration::from_millis(50))? {
            break;
        }
        seq += 1;
        if seq * 50 > STARTUP_TIMEOUT.as_millis() as u64 {
            return Err(BenchError::NoAnswer {
                what: E::WHAT,
                seq,
                timeout: STARTUP_TIMEOUT,
            });
        }
    }
    let mut rtt = Vec::with_capacity(n as usize);
    let mut lost = 0u64;
    let mut next = vsc_bus::monotonic_ns();
    for i in 0..o.warmup + n {
        seq += 1;
        vscd::rt::Clock::new().sleep_until(next);
        let t0 = vsc_bus::monotonic_ns();
        ex.send(seq)?;
        let ok = ex.answer(seq, REPLY_TIMEOUT)?;
        let t1 = vsc_bus::monotonic_ns();
        if i >= o.warmup {
            if ok {
                rtt.push(Duration::from_nanos(t1 - t0));
            } else {
                lost += 1;
            }
        }
        // The next request on the period grid; a late answer skips grid
        // points instead of bunching requests.
        next += o.period_ns;
        if next < t1 {
            next += (t1 - next).div_ceil(o.period_ns) * o.period_ns;
        }
    }
    if lost > 0 {
        return Err(BenchError::Lost {
            what: E::WHAT,
            lost,
            n,
        });
    }
    Ok(rtt)
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

fn line(what: &str, s: &Stats) -> String {
    format!(
        "{what:<10} n={} min {:>7.1}  median {:>7.1}  p99 {:>7.1}  max {:>8.1} us",
        s.n,
        us(s.min),
        us(s.median),
        us(s.p99),
        us(s.max)
    )
}

fn run(o: &Opts) -> Result<String, BenchError> {
    let iface = iface();
    let client_prio = (o.priority - 1).max(1);
    let rt_note = go_realtime(client_prio);
    let exe = std::env::current_exe().map_err(|source| BenchError::Spawn {
        what: "locating this executable".into(),
        source,
    })?;
    let mut report = String::new();
    let _ = writeln!(
        report,
        "rtt_bench on {iface}: {} round trips per peer in {} alternating rounds (echo, \
         vscd), each after {} warm-up; one request per {} us; peers SCHED_FIFO {}, client \
         (the stage) SCHED_FIFO {client_prio}",
        o.n.div_ceil(o.rounds) * o.rounds,
        o.rounds,
        o.warmup,
        o.period_ns / 1000,
        o.priority
    );
    if let Some(w) = &rt_note {
        let _ = writeln!(report, "WARNING: client real-time set-up refused: {w}");
    }

    // Alternating rounds, so a change in the host's load during the run
    // lands on both peers rather than on whichever ran second.
    let per_round = o.n.div_ceil(o.rounds);
    let mut echo_all = Vec::new();
    let mut vscd_all = Vec::new();
    let mut summary = String::new();
    let mut medians = String::new();
    let median_us = |v: &[Duration]| stats(&mut v.to_vec()).map_or(0.0, |s| us(s.median));
    for round in 0..o.rounds {
        let mut cmd = Command::new(&exe);
        cmd.args(["echo", &o.priority.to_string()])
            .stdin(Stdio::null());
        let mut peer = Peer::spawn("echo peer", cmd)?;
        let mut ex = Echo {
            tx: TestSocket::open(&iface, 0x7FF, 0x7FF)?,
            rx: TestSocket::open(&iface, ECHO_ANS_ID, 0x7FF)?,
        };
        let r = measure(&mut ex, o, per_round);
        peer.stop();
        let r = r?;
        let _ = write!(medians, "round {round}: raw echo {:.1}", median_us(&r));
        echo_all.extend(r);

        let Some(vscd) = &o.vscd else {
            let _ = writeln!(medians);
            continue;
        };
        let base = CanBase::new(0x100).unwrap_or_else(|_| unreachable!("0x100 is a valid base"));
        let mut cmd = Command::new(vscd);
        if let Some(c) = &o.vscd_config {
            cmd.arg(c);
        }
        cmd.args(["--interface", &iface, "--timing", "sample", "--priority"])
            .arg(o.priority.to_string())
            .arg("-q")
            .arg("--no-telemetry")
            .stdin(Stdio::null())
            .stdout(Stdio::piped());
        let mut daemon = Peer::spawn("vscd", cmd)?;
        let mut ex = Daemon {
            tx: TestSocket::open(&iface, 0x7FF, 0x7FF)?,
            rx: TestSocket::open(&iface, u32::from(base.id(MsgKind::Duty)), 0x7FF)?,
            base,
            counter: Counter::ZERO,
        };
        let r = measure(&mut ex, o, per_round);
        summary = daemon.stop();
        let r = r?;
        let _ = writeln!(medians, ", vscd {:.1} us median", median_us(&r));
        vscd_all.extend(r);
    }
    let lost = |what| BenchError::Lost {
        what,
        lost: 0,
        n: 0,
    };
    let echo_stats = stats(&mut echo_all).ok_or(lost("raw echo"))?;
    let _ = writeln!(report, "{}", line("raw echo", &echo_stats));
    if o.vscd.is_some() {
        let d = stats(&mut vscd_all).ok_or(lost("vscd"))?;
        let _ = writeln!(report, "{}", line("vscd", &d));
        let ratio = |a: Duration, b: Duration| a.as_secs_f64() / b.as_secs_f64().max(1e-12);
        let _ = writeln!(
            report,
            "ratio vscd / raw echo: median {:.2} (target <= 1.5), p99 {:.2}, max {:.2}",
            ratio(d.median, echo_stats.median),
            ratio(d.p99, echo_stats.p99),
            ratio(d.max, echo_stats.max)
        );
        for l in medians.lines() {
            let _ = writeln!(report, "rtt_bench {l}");
        }
        // The daemon's own view (last round): kernel receive timestamp -> duty sent.
        let mut in_base = false;
        for l in summary.lines() {
            if l.contains("20 kHz current loop") {
                in_base = true;
                let _ = writeln!(report, "vscd (last round) {}", l.trim());
            } else if l.contains("4 kHz") {
                in_base = false;
            } else if in_base && (l.contains("response") || l.contains("execution")) {
                let _ = writeln!(report, "vscd   {}", l.trim());
            }
        }
    }
    if let Some(path) = &o.out {
        std::fs::write(path, &report).map_err(|source| BenchError::Write {
            path: path.display().to_string(),
            source,
        })?;
    }
    Ok(report)
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = if args.first().map(String::as_str) == Some("echo") {
        let prio = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(80);
        echo(prio).map(|()| String::new())
    } else {
        parse(&args).and_then(|o| run(&o))
    };
    match result {
        Ok(r) => {
            print!("{r}");
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("rtt_bench: error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
