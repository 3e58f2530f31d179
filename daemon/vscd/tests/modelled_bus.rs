//! `vscd --emulate` on a modelled CAN bus (`bus.bitrate > 0`): the full
//! topology at 20 kHz on classic CAN at 1 Mbit/s, which the bus-load budget
//! refuses (542.7 % load; 2863 Hz fits), forced through as
//! `--force-bus-budget` does, against the same run on the virtual bus.
//!
//! - Realtime: one Samples and one Duty frame per 50 us period need 270 us
//!   of wire. Samples (the lower id) wins every arbitration, so the stage's
//!   transmit queue grows until it is full, each Samples reaches the daemon
//!   over 100 ms late, and no Duty ever reaches the stage: the run fails.
//! - Lockstep: the stage waits for each answer, so the plant sees no
//!   latency and the control result is bit-identical to the virtual bus;
//!   only the wall time per period grows to at least two frame times.
//!
//! - Realtime at 2 kHz (config/vcan_realtime.toml, 56.7 % of the bus): the
//!   same modelled bus carries it.
//!
//! Only orderings and lower bounds on time are asserted (the machine is
//! noisy), plus counts the model fixes. The runs take turns ([`one_at_a_time`]):
//! a real-time run sharing this 2-core machine with a sibling lockstep run
//! stalls and trips (overcurrent in the ramp, seen twice in a full
//! `cargo test`), which says nothing about the bus model.

use std::path::PathBuf;
use std::process::Command;
use std::sync::{Mutex, MutexGuard};
use std::time::Instant;

use vsc_proto::{Bitrate, DaemonState};
use vscd::emulate::{self, EmulateOptions, EmulateReport};
use vscd::session::Signals;

const CLASSIC_1M: Bitrate = Bitrate::Classic { bps: 1_000_000 };
/// An 8-byte frame at 1 Mbit/s, worst-case stuffing \[ns\].
const FRAME_NS: u64 = 135_000;

/// Runs `vscd --emulate` on `bitrate` for `duration_s` of plant time; the
/// wall time it took.
fn run(bitrate: Bitrate, lockstep: bool, duration_s: f64) -> (EmulateReport, u64) {
    let mut settings = vscd::config::example2().expect("embedded default is valid");
    settings.file.telemetry.enabled = false;
    settings.file.rt.priority = None;
    settings.file.rt.mlockall = false;
    settings.file.daemon.duration_s = Some(duration_s);
    // What `--force-bus-budget` lets through for `bus.bitrate = 1000000`.
    settings.bitrate = bitrate;
    let opts = EmulateOptions {
        lockstep,
        status: false,
        keep_records: 1 << 20,
        ..Default::default()
    };
    let t0 = Instant::now();
    let r = emulate::run(&settings, opts, Signals::default()).expect("runs");
    (r, t0.elapsed().as_nanos() as u64)
}

/// The supervisor got to `running` at some point of the run.
fn reached_running(r: &EmulateReport) -> bool {
    r.run
        .events
        .iter()
        .any(|ev| ev.transition.to == DaemonState::Running)
}

/// Serialises this file's runs (see the module documentation).
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static RUNS: Mutex<()> = Mutex::new(());
    RUNS.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn realtime_20_khz_on_a_modelled_1_mbit_bus_fails_where_the_virtual_bus_runs() {
    let _turn = one_at_a_time();
    let (bad, wall_ns) = run(CLASSIC_1M, false, 0.4);
    // The control run is real time on a shared 2-core machine: a stall can
    // trip it (overcurrent, the stage holding its duty) before it reaches
    // Running. The bus that can carry it is shown by one run of three that
    // starts up; the modelled bus above never does.
    let mut tries = 0;
    let good = loop {
        tries += 1;
        let (good, _) = run(Bitrate::Virtual, false, 0.4);
        if reached_running(&good) || tries == 3 {
            break good;
        }
        println!(
            "virtual: try {tries} tripped before Running: {:?}",
            good.run.events
        );
    };
    let (e, b) = (&bad.emu, &bad.stage_bus);
    println!("modelled 1 Mbit/s: {e:?}\n  stage bus {b:?}");
    println!(
        "virtual: duty ok {} of {} periods, state {:?}",
        good.emu.duty_ok, good.emu.periods, good.run.outcome.state_at_stop
    );

    // The wire carries at most one 135 us frame at a time: no more frames
    // than the run's wall time allows.
    assert!(b.delivered * FRAME_NS <= wall_ns, "{b:?} in {wall_ns} ns");
    // Every frame the stage offered was queued or refused (the emulator
    // counts the same refusals), and the refusals came.
    assert_eq!(b.sent + b.tx_full, e.samples_sent + e.status_sent);
    assert!(b.tx_full > 0 && b.tx_full == e.tx_full, "{b:?} {e:?}");
    // A Samples frame waited over 1000 periods for the wire.
    assert!(b.max_queue_delay_ns >= 1000 * 50_000, "{b:?}");
    // Samples always wins: no Duty reaches the stage (a stall of the
    // stage's thread could let an early one through, not 1 %).
    assert!(e.duty_ok * 100 < e.periods, "{e:?}");
    // Nor does the daemon's heartbeat (DaemonStatus, a higher id still).
    assert!(b.received * 100 < e.periods, "{b:?}");
    // The daemon never gets the continuous samples it needs to start up.
    assert!(!reached_running(&bad), "{:?}", bad.run.events);
    let s = bad.run.summary.as_ref().expect("summary");
    assert!(s.samples_lost > 100, "samples lost {}", s.samples_lost);

    // The control: the same run on the virtual bus answers most periods
    // and starts up (whether it then stays running is up to this machine's
    // stalls: a realtime run can trip overcurrent).
    assert!(good.emu.duty_ok * 2 > good.emu.periods, "{:?}", good.emu);
    assert!(reached_running(&good), "{:?}", good.run.events);
    assert_eq!(good.stage_bus.tx_full, 0);
    // The plain loopback has no wire.
    assert_eq!(
        (good.stage_bus.delivered, good.stage_bus.max_queue_delay_ns),
        (0, 0)
    );
}

#[test]
fn realtime_2_khz_within_the_budget_runs_on_the_modelled_1_mbit_bus() {
    let _turn = one_at_a_time();
    // config/vcan_realtime.toml: design example 2's loops at 2 kHz, 56.7 %
    // of classic 1 Mbit/s; here on the modelled bus instead of vcan.
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/vcan_realtime.toml");
    let text = std::fs::read_to_string(path).expect("vcan_realtime.toml");
    // Ticks on each sample's arrival: the file's free-running timer ticks
    // at a phase of their own, which a 135 us Samples frame can push past
    // the stage's period (every Duty stale, seen to trip overcurrent).
    let text = text
        .replace("\nbitrate = 0\n", "\nbitrate = 1000000\n")
        .replace("timing = \"timer\"", "timing = \"sample\"");
    let mut settings = vscd::config::from_str(&text, "t").expect("2 kHz fits the budget");
    assert_eq!(settings.bitrate, CLASSIC_1M);
    assert!(
        (settings.bus_load.load - 0.567).abs() < 1e-9,
        "{:?}",
        settings.bus_load
    );
    settings.file.telemetry.enabled = false;
    settings.file.rt.priority = None;
    settings.file.rt.mlockall = false;
    settings.file.daemon.duration_s = Some(0.6);
    let opts = EmulateOptions {
        lockstep: false,
        status: false,
        keep_records: 1 << 20,
        ..Default::default()
    };
    let r = emulate::run(&settings, opts, Signals::default()).expect("runs");
    let (e, b) = (&r.emu, &r.stage_bus);
    println!("2 kHz on modelled 1 Mbit/s: {e:?}\n  stage bus {b:?}");
    // Everything the stage offered went over the wire, and (nearly) every
    // period's Duty came back.
    assert_eq!((b.tx_full, e.tx_full, b.rx_overflow), (0, 0, 0));
    assert!(
        b.sent >= e.samples_sent && b.delivered + 2 >= b.sent,
        "{b:?}"
    );
    assert!(e.duty_ok * 10 >= e.periods * 9, "{e:?}");
    // A Samples frame that met a StageStatus or a Duty on the wire waited.
    assert!(b.max_queue_delay_ns > 0, "{b:?}");
    assert_eq!(e.pwm_timeouts, 0);
    // It starts up as on vcan (staying up is, as there, up to the stalls).
    assert!(reached_running(&r), "{:?}", r.run.events);
}

#[test]
fn lockstep_on_a_modelled_1_mbit_bus_only_slows_the_run() {
    let _turn = one_at_a_time();
    let (slow, slow_wall_ns) = run(CLASSIC_1M, true, 0.1);
    let (fast, fast_wall_ns) = run(Bitrate::Virtual, true, 0.1);
    let (a, b) = (&slow.run.records, &fast.run.records);
    assert!(
        a.len() >= 1990 && b.len() >= 1990,
        "{} {}",
        a.len(),
        b.len()
    );
    // The plant and the controller see the same samples and duties (the
    // stage's steps after the daemon stopped are not compared: the
    // shutdown hold is timed on the wall clock).
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        let key = |r: &vscd::r#loop::TickRecord| (r.seq, r.v_s, r.i_s, r.v_o, r.m, r.ip_ref, r.pwm);
        assert_eq!(key(x), key(y), "tick {i}");
    }
    // Each period waited for a Samples and a Duty frame on the wire.
    let per_period = slow_wall_ns / slow.emu.periods;
    println!(
        "lockstep on 1 Mbit/s: {per_period} ns per period ({} periods), virtual {} ns",
        slow.emu.periods,
        fast_wall_ns / fast.emu.periods
    );
    assert!(per_period >= 2 * FRAME_NS, "{per_period} ns per period");
    assert_eq!(slow.stage_bus.delivered, slow.stage_bus.sent);
    assert_eq!(slow.stage_bus.tx_full, 0);
}

#[test]
fn the_cli_forces_the_budget_only_when_asked() {
    let _turn = one_at_a_time();
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let cfg = dir.join("vscd-modelled-bus.toml");
    let example2 = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/example2.toml");
    let text = std::fs::read_to_string(example2).expect("example2.toml")
        + "\n[daemon]\nconnect_s = 0.1\ndisconnect_s = 0.15\nduration_s = 0.2\n[bus]\nbitrate = 1000000\n";
    std::fs::write(&cfg, text).expect("temp config");
    let vscd = |force: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_vscd"));
        c.args(["--emulate", "-q", "--no-telemetry", "--priority", "0"]);
        if force {
            c.arg("--force-bus-budget");
        }
        let out = c.arg(&cfg).output().expect("vscd runs");
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stdout).into_owned(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, _, err) = vscd(false);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("2863 Hz"), "{err}");
    let (code, out, err) = vscd(true);
    assert!(
        err.contains("--force-bus-budget (test only): bus load 542.7 %"),
        "{err}"
    );
    assert!(code == 0 || code == 4, "exit {code}: {err}");
    let line = out
        .lines()
        .find(|l| l.contains("modelled bus:"))
        .unwrap_or_else(|| panic!("no modelled-bus line in\n{out}"));
    let refused: u64 = line
        .split(", ")
        .find_map(|f| f.strip_suffix(" refused (TX full)"))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(refused > 0, "{line}");
}
