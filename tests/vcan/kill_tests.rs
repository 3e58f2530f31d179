//! Kill and fault-injection tests over a real vcan interface, with the real
//! binaries as separate processes (`vscd --interface`, `vsc-emu --clock
//! lockstep`) and this test watching the bus on a raw socket:
//!
//! - the daemon killed with SIGKILL: the stage's own PWM watchdog turns its
//!   PWM off within its timeout (`--pwm-timeout-ms`);
//! - the stage killed with SIGKILL: the daemon trips on its CAN timeout
//!   (`bus.can_timeout_periods`), latches it, sends PWM-off Duty frames for
//!   its hold time, and exits 4 (stopped with a latched fault) on SIGTERM;
//! - faults the stage injects (`vsc-emu --inject`): a CRC-corruption burst
//!   trips the daemon's E2E-rate protection, a bus-off silence trips it
//!   (the stage's report or the CAN timeout) without overvoltage; PWM stays
//!   off from the trip on;
//! - two dropped Samples and 100 ms of 500 us delays: ridden through, the
//!   two counted lost;
//! - a bus-off error frame on the interface (as a controller's driver
//!   delivers it through the daemon's error filter): Fault with bus_off,
//!   latched; with `supervisor.bus_off_restarts = 1` one automatic restart,
//!   and the next bus-off stays latched;
//! - the split topology (the stage runs `vsc-stage`; StageReport /
//!   Reference at 2 kHz): the daemon killed -> the stage's reference
//!   watchdog turns PWM off and reports it; the stage killed -> the
//!   daemon's CAN timeout and disabled References for the hold; a bus-off
//!   error frame -> Fault with bus_off, disabled References, and the stage's
//!   PWM off.
//!
//! The binaries come from `VSC_VSCD_BIN` and `VSC_EMU_BIN` (set by the xtask
//! harness, which builds them); without them the tests fail, never skip.
//! Each test uses its own CAN id base so that frames of a process a failed
//! test left behind cannot be mistaken for this one's.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use vsc_bus::{Bus, SocketCanBus, SocketCanOptions, monotonic_ns};
use vsc_config::Topology;
use vsc_proto::{CanBase, DaemonState, DaemonStatus, Faults, Message, decode};
use vsc_vcan_tests::iface;

/// The daemon's CAN timeout in these runs on a quiet guest (scaled by
/// [`Timing`]).
const CAN_TIMEOUT: Duration = Duration::from_millis(100);
/// The stage's PWM watchdog on a quiet guest (scaled by [`Timing`]).
const PWM_TIMEOUT: Duration = Duration::from_millis(50);
/// What a quiet TCG guest adds to a wall-clock bound (scheduling stalls of
/// tens of ms; scaled by [`Timing`]).
const SLACK: Duration = Duration::from_millis(150);
/// The guest stall one unit of [`Timing::scale`] stands for.
const STALL_UNIT: Duration = Duration::from_millis(15);
/// How long [`Timing::probe`] watches the guest. Under a loaded host the
/// longest stalls come every second or two: a 0.4 s probe saw 33-55 ms
/// where the run then met more than 200 ms.
const PROBE_FOR: Duration = Duration::from_millis(2000);

/// What the guest can hold at the start of a test. Under TCG on a busy host
/// the whole guest stalls for tens to hundreds of ms: a 100 ms CAN timeout
/// then trips a healthy start-up. Each test measures the guest's stall
/// first, with the guest as busy as the test will make it (two threads
/// spinning, as the lockstep pair keeps both vCPUs busy: an idle guest's
/// vCPU threads sleep, and a host scheduler wakes sleepers first, so an
/// idle probe sees a few ms where the busy run sees a hundred), as the
/// longest overshoot of 1 ms sleeps over [`PROBE_FOR`], and scales the
/// timeouts it configures and the bounds it asserts by `scale` = that stall
/// in units of [`STALL_UNIT`] (1 on a quiet guest, at most 20), and adds the
/// stall itself to every wall-clock bound: the bound is the configured
/// timeout plus what the guest was seen to stall, never a fixed guess.
#[derive(Clone, Copy, Debug)]
struct Timing {
    stall: Duration,
    scale: u32,
}

impl Timing {
    fn probe() -> Timing {
        let busy = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
        let spinners: Vec<_> = (0..2)
            .map(|_| {
                let busy = std::sync::Arc::clone(&busy);
                std::thread::spawn(move || {
                    while busy.load(std::sync::atomic::Ordering::Relaxed) {
                        std::hint::spin_loop();
                    }
                })
            })
            .collect();
        let mut stall = Duration::ZERO;
        let start = Instant::now();
        while start.elapsed() < PROBE_FOR {
            let t0 = Instant::now();
            std::thread::sleep(Duration::from_millis(1));
            stall = stall.max(t0.elapsed().saturating_sub(Duration::from_millis(1)));
        }
        busy.store(false, std::sync::atomic::Ordering::Relaxed);
        for s in spinners {
            let _ = s.join();
        }
        let units = stall.as_nanos().div_ceil(STALL_UNIT.as_nanos()).max(1);
        let t = Timing {
            stall,
            scale: u32::try_from(units).unwrap_or(u32::MAX).min(20),
        };
        eprintln!(
            "guest stall {:.1} ms: timeouts and bounds x{}",
            stall.as_secs_f64() * 1e3,
            t.scale
        );
        t
    }

    fn can_timeout(&self) -> Duration {
        CAN_TIMEOUT * self.scale
    }

    fn pwm_timeout(&self) -> Duration {
        PWM_TIMEOUT * self.scale
    }

    /// Added to a wall-clock bound.
    fn slack(&self) -> Duration {
        SLACK * self.scale + self.stall
    }
}

/// The stage's PWM (or reference) watchdog of a run.
#[derive(Clone, Copy, Debug)]
enum Watchdog {
    /// [`PWM_TIMEOUT`] scaled by the test's [`Timing`].
    Scaled,
    /// A test whose fault needs its own watchdog and lockstep answer wait
    /// (the ratio of the two is what it tests): both as on a quiet guest,
    /// scaled by the test's [`Timing`].
    Lockstep {
        /// The PWM watchdog on a quiet guest.
        pwm: Duration,
        /// `vsc-emu --answer-wait-ms` on a quiet guest.
        answer_wait: Duration,
    },
}

fn bin(var: &str) -> PathBuf {
    let p = std::env::var_os(var).unwrap_or_else(|| {
        panic!("{var} is not set: run these tests through `cargo xtask vcan`, which builds the binaries")
    });
    let p = PathBuf::from(p);
    assert!(p.is_file(), "{var} = {} is not a file", p.display());
    p
}

/// A child process of this test, killed (by its PID) when dropped.
struct Proc {
    name: &'static str,
    child: Child,
    err: PathBuf,
}

impl Proc {
    fn spawn(name: &'static str, cmd: &mut Command, dir: &Path) -> Proc {
        let err = dir.join(format!("{name}.err"));
        let out = dir.join(format!("{name}.out"));
        let child = cmd
            .stdout(std::fs::File::create(&out).expect("out file"))
            .stderr(std::fs::File::create(&err).expect("err file"))
            .stdin(Stdio::null())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Proc { name, child, err }
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.err).unwrap_or_default()
    }

    /// A signal to this child by its PID (not yet reaped, so not reused).
    fn signal(&self, sig: Signal) {
        let pid = Pid::from_raw(self.child.id() as i32);
        kill(pid, sig).unwrap_or_else(|e| panic!("kill {} {sig}: {e}", self.name));
    }

    /// Waits for exit (at most `limit`); the exit code.
    fn wait(&mut self, limit: Duration) -> i32 {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.child.try_wait().expect("wait") {
                return st.code().unwrap_or(-1);
            }
            assert!(
                t0.elapsed() < limit,
                "{} did not exit within {limit:?}; stderr:\n{}",
                self.name,
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A run directory and the daemon's config: design example 2 on `base`,
/// 100 ms CAN timeout, normal scheduler (the guest has two vCPUs for the
/// daemon, the stage and this test), no deadline fault (a lockstep period
/// under TCG takes longer than the 50 us sampling period).
/// In `topology` (split: the outer loop at 2 kHz, the embedded default's
/// rate, and `vsc-emu` takes the topology from the same file).
fn setup_in(
    test: &str,
    base: u16,
    extra: &str,
    topology: Topology,
    t: &Timing,
) -> (PathBuf, PathBuf) {
    // Under the harness's run directory (kept on the host), else a temp dir.
    let root = std::env::var_os("VSC_RUN_DIR").map_or_else(std::env::temp_dir, PathBuf::from);
    let dir = root.join(format!("kill-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("run dir");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/example2.toml");
    let mut text = std::fs::read_to_string(&example).expect("example2.toml");
    // The same CAN timeout in either topology, counted in the loop's
    // periods (50 us full, 500 us split).
    let mut period_us = 50;
    if topology == Topology::Split {
        text = vscd::config::in_topology(&text, topology, vscd::config::DEFAULT_DIVIDER);
        period_us *= u128::from(vscd::config::DEFAULT_DIVIDER);
    }
    let can_timeout_periods = t.can_timeout().as_micros() / period_us;
    text.push_str(&format!(
        "\n# --- appended by tests/vcan/kill_tests.rs ---\n[daemon]\nstatus_hz = 0.0\n\n[rt]\npriority = 0\nmlockall = false\ntiming = \"sample\"\noverrun_limit = 0\n\n[bus]\nbase_id = {base:#x}\ncan_timeout_periods = {can_timeout_periods}\n{extra}"
    ));
    let cfg = dir.join("vscd.toml");
    std::fs::File::create(&cfg)
        .and_then(|mut f| f.write_all(text.as_bytes()))
        .expect("config");
    (dir, cfg)
}

fn start_vscd(dir: &Path, cfg: &Path) -> Proc {
    let p = Proc::spawn(
        "vscd",
        Command::new(bin("VSC_VSCD_BIN"))
            .arg("--interface")
            .arg(iface())
            .arg(cfg)
            .arg("-q")
            // CAN behaviour only: no zenoh threads in the TCG guest.
            .arg("--no-telemetry"),
        dir,
    );
    // Its socket is bound once it has reported its RT set-up.
    let t0 = Instant::now();
    while p.stderr().is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(60), "vscd did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(200));
    p
}

/// `vsc-emu` in lockstep on `base` with a PWM watchdog of `pwm_timeout`,
/// on the plant (and topology) of `cfg`.
fn start_emu(dir: &Path, cfg: &Path, base: u16, pwm_timeout: Duration, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(bin("VSC_EMU_BIN"));
    cmd.arg("--interface")
        .arg(iface())
        .args(["--clock", "lockstep", "--config"])
        .arg(cfg)
        .args(["--base", &format!("{base:#x}")])
        .args(["--pwm-timeout-ms", &pwm_timeout.as_millis().to_string()])
        .args(extra);
    Proc::spawn("vsc-emu", &mut cmd, dir)
}

/// What the watcher saw, frame by frame.
#[derive(Clone, Copy, Debug)]
enum Seen {
    Samples {
        pwm_active: bool,
        stage_fault: bool,
    },
    Duty {
        pwm_enable: bool,
    },
    Daemon(DaemonStatus),
    /// Split topology: the stage's report.
    Report {
        pwm_active: bool,
        stage_fault: bool,
        ref_timeout: bool,
    },
    /// Split topology: the daemon's reference.
    Reference {
        enable: bool,
    },
}

impl Seen {
    /// The stage reports its PWM switching (either topology).
    fn switching(&self) -> bool {
        matches!(
            self,
            Seen::Samples {
                pwm_active: true,
                ..
            } | Seen::Report {
                pwm_active: true,
                ..
            }
        )
    }

    /// The daemon asks for PWM (either topology).
    fn enabling(&self) -> bool {
        matches!(
            self,
            Seen::Duty { pwm_enable: true } | Seen::Reference { enable: true }
        )
    }
}

struct Watcher {
    bus: SocketCanBus,
    base: CanBase,
}

impl Watcher {
    fn open(base: u16) -> Watcher {
        let bus = SocketCanBus::open(&iface(), &SocketCanOptions::default())
            .unwrap_or_else(|e| panic!("watcher socket on {}: {e}", iface()));
        Watcher {
            bus,
            base: CanBase::new(base).expect("valid base"),
        }
    }

    /// The next frame of this base before `deadline`, with its receive time.
    fn next(&mut self, deadline: Instant) -> Option<(Instant, Seen)> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            let rx = match self.bus.recv_until(monotonic_ns() + left.as_nanos() as u64) {
                Ok(Some(rx)) => rx,
                Ok(None) => return None,
                // The watcher's socket sees the bus-off error frames too.
                Err(vsc_bus::BusError::BusOff) => continue,
                Err(e) => panic!("watcher receive: {e}"),
            };
            let seen = match decode(&rx.frame, self.base) {
                Ok(Message::Samples(s)) => Seen::Samples {
                    pwm_active: s.pwm_active,
                    stage_fault: s.stage_fault,
                },
                Ok(Message::Duty(d)) => Seen::Duty {
                    pwm_enable: d.pwm_enable,
                },
                Ok(Message::DaemonStatus(d)) => Seen::Daemon(d),
                Ok(Message::StageReport(r)) => Seen::Report {
                    pwm_active: r.pwm_active,
                    stage_fault: r.stage_fault,
                    ref_timeout: r.ref_timeout,
                },
                Ok(Message::Reference(r)) => Seen::Reference { enable: r.enable },
                _ => continue,
            };
            return Some((Instant::now(), seen));
        }
    }

    /// Waits (at most `limit`) for a frame `pred` accepts.
    fn until(&mut self, limit: Duration, what: &str, pred: impl FnMut(&Seen) -> bool) -> Instant {
        self.try_until(limit, pred)
            .unwrap_or_else(|| panic!("no {what} within {limit:?}"))
    }

    fn try_until(
        &mut self,
        limit: Duration,
        mut pred: impl FnMut(&Seen) -> bool,
    ) -> Option<Instant> {
        let deadline = Instant::now() + limit;
        while let Some((t, s)) = self.next(deadline) {
            if pred(&s) {
                return Some(t);
            }
        }
        None
    }

    /// Everything until `deadline`.
    fn collect(&mut self, limit: Duration) -> Vec<(Instant, Seen)> {
        let deadline = Instant::now() + limit;
        std::iter::from_fn(|| self.next(deadline)).collect()
    }
}

/// The run directory, the watcher on `base` and both processes: `vscd` on
/// the test's config (`cfg_extra` appended), then `vsc-emu` with its PWM
/// watchdog `pwm_timeout` and `emu_args`.
fn start_pair(
    test: &str,
    base: u16,
    cfg_extra: &str,
    pwm_timeout: Watchdog,
    emu_args: &[&str],
) -> (PathBuf, Watcher, Proc, Proc, Timing) {
    start_pair_in(test, base, cfg_extra, pwm_timeout, emu_args, Topology::Full)
}

/// [`start_pair`] in `topology`; the guest's [`Timing`] is measured first.
fn start_pair_in(
    test: &str,
    base: u16,
    cfg_extra: &str,
    pwm_timeout: Watchdog,
    emu_args: &[&str],
    topology: Topology,
) -> (PathBuf, Watcher, Proc, Proc, Timing) {
    let t = Timing::probe();
    let (dir, cfg) = setup_in(test, base, cfg_extra, topology, &t);
    let w = Watcher::open(base);
    let vscd = start_vscd(&dir, &cfg);
    let mut args: Vec<String> = emu_args.iter().map(|a| a.to_string()).collect();
    let pwm = match pwm_timeout {
        Watchdog::Scaled => t.pwm_timeout(),
        Watchdog::Lockstep { pwm, answer_wait } => {
            let wait = answer_wait * t.scale;
            args.extend(["--answer-wait-ms".into(), wait.as_millis().to_string()]);
            pwm * t.scale
        }
    };
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let emu = start_emu(&dir, &cfg, base, pwm, &args);
    (dir, w, vscd, emu, t)
}

/// Waits until the daemon reports Running and the stage's PWM switches.
fn wait_running(w: &mut Watcher, procs: &[&Proc]) {
    let running = w.try_until(
        Duration::from_secs(90),
        |s| matches!(s, Seen::Daemon(d) if d.state == DaemonState::Running),
    );
    let switching = running.and_then(|_| w.try_until(Duration::from_secs(10), Seen::switching));
    if switching.is_none() {
        let logs: Vec<String> = procs
            .iter()
            .map(|p| format!("--- {} stderr:\n{}", p.name, p.stderr()))
            .collect();
        panic!(
            "the daemon did not reach Running with PWM on (running seen: {})\n{}",
            running.is_some(),
            logs.join("\n")
        );
    }
}

#[test]
fn daemon_killed_the_stage_disables_pwm_within_its_watchdog_timeout() {
    let base = 0x300;
    let (_dir, mut w, mut vscd, mut emu, t) = start_pair("daemon", base, "", Watchdog::Scaled, &[]);
    wait_running(&mut w, &[&vscd, &emu]);

    vscd.signal(Signal::SIGKILL);
    let t_kill = Instant::now();
    // The first Samples frame after the watchdog: PWM off, and the stage
    // flags its fault (PWM_WATCHDOG; StageStatus comes only every 200
    // periods, 10 s of wall time at one 50 ms watchdog wait per period).
    let t_off = w.until(
        t.pwm_timeout() + t.slack() + Duration::from_secs(1),
        "Samples with PWM off",
        |s| {
            matches!(
                s,
                Seen::Samples {
                    pwm_active: false,
                    stage_fault: true
                }
            )
        },
    );
    let took = t_off.saturating_duration_since(t_kill);
    eprintln!(
        "daemon SIGKILL -> stage PWM off: {:.1} ms (watchdog {:?})",
        took.as_secs_f64() * 1e3,
        t.pwm_timeout()
    );
    assert!(
        took <= t.pwm_timeout() + t.slack(),
        "PWM off {took:?} after the kill"
    );
    // And it stays off: nothing answers any more.
    let later = w.collect(Duration::from_millis(300));
    assert!(
        later.iter().all(|(_, s)| !matches!(
            s,
            Seen::Samples {
                pwm_active: true,
                ..
            } | Seen::Duty { .. }
        )),
        "{later:?}"
    );
    assert_eq!(vscd.wait(Duration::from_secs(5)), -1, "vscd was killed");
    emu.signal(Signal::SIGTERM);
    assert_eq!(emu.wait(Duration::from_secs(10)), 0, "{}", emu.stderr());
}

#[test]
fn stage_killed_the_daemon_trips_on_its_can_timeout_and_holds_pwm_off() {
    let base = 0x340;
    let (_dir, mut w, mut vscd, mut emu, t) = start_pair("stage", base, "", Watchdog::Scaled, &[]);
    wait_running(&mut w, &[&vscd, &emu]);

    emu.signal(Signal::SIGKILL);
    let t_kill = Instant::now();
    let frames = w.collect(t.can_timeout() + t.slack() + Duration::from_millis(400));
    let trip = frames
        .iter()
        .find_map(|(t, s)| match s {
            Seen::Daemon(d) if d.state == DaemonState::Fault => Some((*t, d.faults)),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no Fault status after the kill: {frames:?}"));
    let took = trip.0.saturating_duration_since(t_kill);
    eprintln!(
        "stage SIGKILL -> daemon Fault ({}): {:.1} ms (CAN timeout {:?})",
        trip.1.names().collect::<Vec<_>>().join(","),
        took.as_secs_f64() * 1e3,
        t.can_timeout()
    );
    assert!(trip.1.contains(Faults::CAN_TIMEOUT), "{:?}", trip.1);
    assert!(
        took <= t.can_timeout() + t.slack(),
        "tripped {took:?} after the kill"
    );
    // The safe-state hold: PWM-off Duty frames, none enabled after the trip.
    let after: Vec<_> = frames.iter().filter(|(t, _)| *t >= trip.0).collect();
    let duties: Vec<bool> = after
        .iter()
        .filter_map(|(_, s)| match s {
            Seen::Duty { pwm_enable } => Some(*pwm_enable),
            _ => None,
        })
        .collect();
    assert!(
        duties.len() >= 5,
        "{} PWM-off frames in the hold",
        duties.len()
    );
    assert!(duties.iter().all(|on| !on), "enabled PWM after the trip");
    // Still in Fault (latched) while the daemon lives on.
    w.until(
        Duration::from_secs(2),
        "DaemonStatus fault",
        |s| matches!(s, Seen::Daemon(d) if d.state == DaemonState::Fault),
    );
    assert_eq!(emu.wait(Duration::from_secs(5)), -1, "vsc-emu was killed");
    vscd.signal(Signal::SIGTERM);
    let rc = vscd.wait(Duration::from_secs(20));
    assert_eq!(
        rc,
        4,
        "exit code of a stop with a latched fault; stderr:\n{}",
        vscd.stderr()
    );
    assert!(vscd.stderr().contains("can_timeout"), "{}", vscd.stderr());
}

/// Runs the pair with `inject` on the stage (PWM watchdog `pwm_ms`, lockstep
/// answer wait `wait_ms`, both on a quiet guest: scaled by the probed
/// [`Timing`]) and returns the daemon's first Fault status and
/// whether any enabled Duty followed it. The trip must not come before the
/// injection at sample 12 000 (0.6 s): vscd's event log stamps a trip with
/// the newest sample it received, 11 999 for a timeout that the withheld or
/// rejected frames from 12 000 on caused.
fn injected(
    test: &str,
    base: u16,
    cfg_extra: &str,
    inject: &str,
    pwm_ms: u64,
    wait_ms: u64,
) -> (Faults, bool, String) {
    let (_dir, mut w, mut vscd, mut emu, _t) = start_pair(
        test,
        base,
        cfg_extra,
        Watchdog::Lockstep {
            pwm: Duration::from_millis(pwm_ms),
            answer_wait: Duration::from_millis(wait_ms),
        },
        &["--inject", inject],
    );
    let mut tripped = None;
    let mut enabled_after = false;
    let deadline = Instant::now() + Duration::from_secs(90);
    while let Some((_, s)) = w.next(deadline) {
        if let Ok(Some(st)) = emu.child.try_wait() {
            panic!("vsc-emu exited ({st}):\n{}", emu.stderr());
        }
        match s {
            Seen::Daemon(d) if d.state == DaemonState::Fault && tripped.is_none() => {
                tripped = Some(d.faults);
            }
            Seen::Duty { pwm_enable: true } if tripped.is_some() => enabled_after = true,
            _ => {}
        }
        if tripped.is_some() {
            // A few more frames to see that PWM stays off.
            for (_, s) in w.collect(Duration::from_millis(300)) {
                if matches!(s, Seen::Duty { pwm_enable: true }) {
                    enabled_after = true;
                }
            }
            break;
        }
    }
    vscd.signal(Signal::SIGTERM);
    let rc = vscd.wait(Duration::from_secs(20));
    emu.signal(Signal::SIGTERM);
    let _ = emu.wait(Duration::from_secs(10));
    let faults = tripped.unwrap_or_else(|| panic!("{inject}: no trip; vscd:\n{}", vscd.stderr()));
    let err = vscd.stderr();
    assert_eq!(rc, 4, "{inject}: vscd exit code; stderr:\n{err}");
    // "vscd: [t s, sample N] running -> fault (trip) ..."
    let trip_sample: u64 = err
        .lines()
        .find(|l| l.contains("-> fault"))
        .and_then(|l| l.split("sample ").nth(1))
        .and_then(|r| r.split(']').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{inject}: no trip line in\n{err}"));
    assert!(
        trip_sample >= 11_999,
        "{inject}: tripped at sample {trip_sample}, before the fault\n{err}"
    );
    (faults, enabled_after, err)
}

#[test]
fn a_crc_corruption_burst_trips_the_e2e_rate_protection() {
    // 100 corrupted Samples from 0.6 s (after the ramp).
    // The daemon allows 5 errors per 0.1 s window here: under TCG a
    // corrupted (so unanswered) lockstep period takes 2-5 ms of wall time,
    // and 21 of them would come close to the 100 ms CAN timeout, which
    // would then trip first. Stage watchdog 50 ms at 2 ms
    // per unanswered period: 25 corrupted frames in a row gate its PWM,
    // after the daemon's trip on the 6th.
    let (faults, enabled_after, err) = injected(
        "crc",
        0x380,
        "\n[protect]\ne2e_max_errors = 5\n",
        "corrupt_crc:100@0.6",
        50,
        2,
    );
    assert!(faults.contains(Faults::E2E_ERRORS), "{faults:?}\n{err}");
    assert!(!enabled_after, "enabled PWM after the trip");
}

#[test]
fn a_stage_bus_off_trips_the_daemon_without_overvoltage() {
    // The stage stays off the bus for 400 ms of plant time from 0.6 s. It
    // withholds its frames without waiting, gates its PWM after its 2 ms
    // watchdog, and reports the bus-off when it is back: the daemon trips
    // on that report or on its CAN timeout, whichever comes first.
    // Stage watchdog 2 ms: 40 withheld periods (Ts each) of held duty, while
    // a sent but unanswered sample counts the full 500 ms wait: a slow
    // answer under TCG does not fire it (a loaded host stalled the guest
    // past 200 ms in the middle of a run whose probe saw 55 ms).
    let (faults, enabled_after, err) = injected("busoff", 0x3c0, "", "bus_off:400@0.6", 2, 500);
    assert!(
        !faults.is_empty() && (Faults::CAN_TIMEOUT | Faults::STAGE_FAULT).contains(faults),
        "{faults:?}\n{err}"
    );
    assert!(!enabled_after, "enabled PWM after the trip");
}

/// Sends a bus-off error frame on the interface. vcan passes an error frame
/// a raw socket sends to every socket whose error filter accepts it, as a
/// CAN controller's driver would deliver its own.
fn send_bus_off() {
    send_error_frame(libc::CAN_ERR_BUSOFF);
}

/// An error frame with `bits` in its id (CAN_ERR_BUSOFF, CAN_ERR_RESTARTED).
fn send_error_frame(bits: u32) {
    use socketcan::{CanErrorFrame, CanFrame, CanSocket, Socket};
    let sock = CanSocket::open(&iface()).expect("raw socket for the error frame");
    let err = CanErrorFrame::new_error(bits, &[]).expect("an error frame");
    sock.write_frame(&CanFrame::Error(err))
        .expect("vcan accepts the error frame");
}

#[test]
fn a_bus_off_error_frame_latches_and_the_restart_policy_restarts_once() {
    // Latched (default policy): Fault with bus_off, exit 4.
    let base = 0x400;
    let (_dir, mut w, mut vscd, mut emu, _t) =
        start_pair("busoff-latch", base, "", Watchdog::Scaled, &[]);
    wait_running(&mut w, &[&vscd, &emu]);
    send_bus_off();
    let t0 = Instant::now();
    let trip = w.until(Duration::from_secs(2), "DaemonStatus fault (bus_off)", |s| {
        matches!(s, Seen::Daemon(d) if d.state == DaemonState::Fault && d.faults.contains(Faults::BUS_OFF))
    });
    eprintln!(
        "bus-off error frame -> daemon Fault: {:.1} ms",
        trip.saturating_duration_since(t0).as_secs_f64() * 1e3
    );
    // Still latched a second later, PWM off.
    let later = w.collect(Duration::from_secs(1));
    assert!(
        later
            .iter()
            .all(|(_, s)| !matches!(s, Seen::Duty { pwm_enable: true })),
        "enabled PWM after the bus-off"
    );
    assert!(
        later
            .iter()
            .any(|(_, s)| matches!(s, Seen::Daemon(d) if d.state == DaemonState::Fault)),
        "still in Fault"
    );
    vscd.signal(Signal::SIGTERM);
    assert_eq!(vscd.wait(Duration::from_secs(20)), 4, "{}", vscd.stderr());
    emu.signal(Signal::SIGTERM);
    let _ = emu.wait(Duration::from_secs(10));

    // bus_off_restarts = 1 after 0.05 s of healthy ticks: back to Running,
    // and a second bus-off stays latched.
    let base = 0x440;
    let (_dir, mut w, mut vscd, mut emu, _t) = start_pair(
        "busoff-restart",
        base,
        "\n[supervisor]\nbus_off_restarts = 1\nrestart_delay_s = 0.05\n",
        Watchdog::Scaled,
        &[],
    );
    wait_running(&mut w, &[&vscd, &emu]);
    send_bus_off();
    w.until(Duration::from_secs(2), "DaemonStatus fault (bus_off)", |s| {
        matches!(s, Seen::Daemon(d) if d.state == DaemonState::Fault && d.faults.contains(Faults::BUS_OFF))
    });
    wait_running(&mut w, &[&vscd, &emu]);
    // The controller's restart (what the kernel reports after restart-ms),
    // then a second bus-off.
    send_error_frame(libc::CAN_ERR_RESTARTED);
    std::thread::sleep(Duration::from_millis(50));
    send_bus_off();
    w.until(
        Duration::from_secs(2),
        "the second bus-off",
        |s| matches!(s, Seen::Daemon(d) if d.state == DaemonState::Fault),
    );
    let later = w.collect(Duration::from_secs(2));
    assert!(
        later
            .iter()
            .all(|(_, s)| !matches!(s, Seen::Daemon(d) if d.state != DaemonState::Fault)),
        "the second bus-off must stay latched"
    );
    vscd.signal(Signal::SIGTERM);
    assert_eq!(vscd.wait(Duration::from_secs(20)), 4, "{}", vscd.stderr());
    let err = vscd.stderr();
    assert_eq!(err.matches("(auto_restart)").count(), 1, "{err}");
    emu.signal(Signal::SIGTERM);
    let _ = emu.wait(Duration::from_secs(10));
}

#[test]
fn dropped_and_delayed_samples_over_vcan_are_ridden_through() {
    // Two Samples withheld at 0.6 s (a gap the E2E check accepts, counted
    // lost) and 500 us of delay on every frame from 0.7 s to 0.8 s: the
    // daemon keeps running with PWM on, and counts the two lost samples.
    let base = 0x480;
    let (dir, mut w, mut vscd, mut emu, _t) = start_pair(
        "drop-delay",
        base,
        "",
        Watchdog::Scaled,
        &[
            "--inject",
            "drop_samples:2@0.6",
            "--inject",
            "delay_samples:500@0.7",
            "--inject",
            "none@0.8",
        ],
    );
    wait_running(&mut w, &[&vscd, &emu]);
    // Up to 1.0 s of plant time (20 000 Samples), watching for a trip.
    let mut samples = 0u64;
    let mut tripped = None;
    let deadline = Instant::now() + Duration::from_secs(120);
    while samples < 20_000 {
        let Some((_, s)) = w.next(deadline) else {
            panic!("only {samples} Samples within 120 s");
        };
        match s {
            Seen::Samples { .. } => samples += 1,
            Seen::Daemon(d) if d.state == DaemonState::Fault => tripped = Some(d.faults),
            _ => {}
        }
    }
    assert_eq!(tripped, None, "{}", vscd.stderr());
    vscd.signal(Signal::SIGTERM);
    let rc = vscd.wait(Duration::from_secs(20));
    let out = std::fs::read_to_string(dir.join("vscd.out")).unwrap_or_default();
    assert_eq!(rc, 0, "{out}\n{}", vscd.stderr());
    assert!(out.contains(" 2 lost"), "{out}");
    assert!(out.contains("stop came in running"), "{out}");
    emu.signal(Signal::SIGTERM);
    let _ = emu.wait(Duration::from_secs(10));
}

/// Waits for the split pair's run: Running, and a StageReport with PWM on.
fn split_pair(test: &str, base: u16) -> (PathBuf, Watcher, Proc, Proc, Timing) {
    let (dir, mut w, vscd, emu, t) =
        start_pair_in(test, base, "", Watchdog::Scaled, &[], Topology::Split);
    wait_running(&mut w, &[&vscd, &emu]);
    (dir, w, vscd, emu, t)
}

#[test]
fn split_daemon_killed_the_stage_reference_watchdog_disables_pwm() {
    let (_dir, mut w, mut vscd, mut emu, t) = split_pair("split-daemon", 0x4c0);
    vscd.signal(Signal::SIGKILL);
    let t_kill = Instant::now();
    // The stage's next reports: PWM off and the watchdog's flag
    // (`stage_fault` is the overcurrent latch's).
    let t_off = w.until(
        t.pwm_timeout() + t.slack() + Duration::from_secs(1),
        "a StageReport with PWM off by the reference watchdog",
        |s| {
            matches!(
                s,
                Seen::Report {
                    pwm_active: false,
                    ref_timeout: true,
                    stage_fault: false,
                }
            )
        },
    );
    let took = t_off.saturating_duration_since(t_kill);
    eprintln!(
        "split: daemon SIGKILL -> stage PWM off (ref watchdog): {:.1} ms (watchdog {:?})",
        took.as_secs_f64() * 1e3,
        t.pwm_timeout()
    );
    assert!(
        took <= t.pwm_timeout() + t.slack(),
        "PWM off {took:?} after the kill"
    );
    // It stays off: reports keep coming, none switching, no Reference.
    let later = w.collect(Duration::from_millis(300));
    assert!(
        later.iter().any(|(_, s)| matches!(s, Seen::Report { .. })),
        "the stage keeps reporting: {later:?}"
    );
    assert!(
        later
            .iter()
            .all(|(_, s)| !s.switching() && !matches!(s, Seen::Reference { .. })),
        "{later:?}"
    );
    assert_eq!(vscd.wait(Duration::from_secs(5)), -1, "vscd was killed");
    emu.signal(Signal::SIGTERM);
    assert_eq!(emu.wait(Duration::from_secs(10)), 0, "{}", emu.stderr());
}

#[test]
fn split_stage_killed_the_daemon_trips_on_its_can_timeout() {
    let (_dir, mut w, mut vscd, mut emu, t) = split_pair("split-stage", 0x500);
    emu.signal(Signal::SIGKILL);
    let t_kill = Instant::now();
    let frames = w.collect(t.can_timeout() + t.slack() + Duration::from_millis(400));
    let (t_trip, faults) = frames
        .iter()
        .find_map(|(t, s)| match s {
            Seen::Daemon(d) if d.state == DaemonState::Fault => Some((*t, d.faults)),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no Fault status after the kill: {frames:?}"));
    let took = t_trip.saturating_duration_since(t_kill);
    eprintln!(
        "split: stage SIGKILL -> daemon Fault ({}): {:.1} ms (CAN timeout {:?})",
        faults.names().collect::<Vec<_>>().join(","),
        took.as_secs_f64() * 1e3,
        t.can_timeout()
    );
    assert!(faults.contains(Faults::CAN_TIMEOUT), "{faults:?}");
    assert!(
        took <= t.can_timeout() + t.slack(),
        "tripped {took:?} after the kill"
    );
    // The hold: disabled References only, from the trip on.
    let refs: Vec<bool> = frames
        .iter()
        .filter(|(t, _)| *t >= t_trip)
        .filter_map(|(_, s)| match s {
            Seen::Reference { enable } => Some(*enable),
            _ => None,
        })
        .collect();
    assert!(!refs.is_empty(), "no Reference in the hold: {frames:?}");
    assert!(
        refs.iter().all(|on| !on),
        "an enabling Reference after the trip"
    );
    assert_eq!(emu.wait(Duration::from_secs(5)), -1, "vsc-emu was killed");
    vscd.signal(Signal::SIGTERM);
    let rc = vscd.wait(Duration::from_secs(20));
    assert_eq!(
        rc,
        4,
        "a stop with a latched fault; stderr:\n{}",
        vscd.stderr()
    );
    assert!(vscd.stderr().contains("can_timeout"), "{}", vscd.stderr());
}

#[test]
fn split_bus_off_latches_and_the_stage_pwm_goes_off() {
    let (_dir, mut w, mut vscd, mut emu, t) = split_pair("split-busoff", 0x540);
    send_bus_off();
    let t0 = Instant::now();
    let trip = w.until(Duration::from_secs(2), "DaemonStatus fault (bus_off)", |s| {
        matches!(s, Seen::Daemon(d) if d.state == DaemonState::Fault && d.faults.contains(Faults::BUS_OFF))
    });
    // Then the stage's PWM off (disabled References, or, on a bus that is
    // really off, its reference watchdog): within the watchdog and slack.
    let off = w.until(
        t.pwm_timeout() + t.slack(),
        "a StageReport with PWM off",
        |s| {
            matches!(
                s,
                Seen::Report {
                    pwm_active: false,
                    ..
                }
            )
        },
    );
    eprintln!(
        "split: bus-off error frame -> daemon Fault {:.1} ms, stage PWM off {:.1} ms",
        trip.saturating_duration_since(t0).as_secs_f64() * 1e3,
        off.saturating_duration_since(t0).as_secs_f64() * 1e3
    );
    let later = w.collect(Duration::from_secs(1));
    assert!(
        later.iter().all(|(_, s)| !s.enabling() && !s.switching()),
        "PWM asked for or switching after the bus-off: {later:?}"
    );
    vscd.signal(Signal::SIGTERM);
    assert_eq!(vscd.wait(Duration::from_secs(20)), 4, "{}", vscd.stderr());
    emu.signal(Signal::SIGTERM);
    let _ = emu.wait(Duration::from_secs(10));
}
