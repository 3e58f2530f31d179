//! The PWM watchdog and the E2E check on `Duty`: when the controller stops
//! answering, the stage switches its PWM off by itself within the timeout,
//! says so, counts it, and switches back on with the next valid enabled
//! `Duty`; corrupted `Duty` frames are counted and ignored.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;

use common::*;
use vsc_bus::{FaultFilter, LoopbackBus};
use vsc_emu::testing::{PeerConfig, run_controller_peer};
use vsc_emu::{EmuClock, Emulator};
use vsc_proto::{Faults, Message, MsgKind, decode};

const MS: u64 = 1_000_000;

fn stage_fault(f: &vsc_bus::Frame) -> bool {
    matches!(decode(f, BASE), Ok(Message::Samples(s)) if s.stage_fault)
}

#[test]
fn lockstep_watchdog_disables_pwm_within_the_timeout_and_recovers() {
    const STOP_AT: u64 = 5_000; // 0.25 s: PLL locked, PWM on
    const RESUME_AT: u64 = STOP_AT + 5;
    const N: u64 = STOP_AT + 300;
    const TIMEOUT: u64 = 100 * MS;
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(64);
    let mut peer_cfg = PeerConfig::new(BASE, N);
    peer_cfg.answer_below = STOP_AT;
    peer_cfg.resume_at = RESUME_AT;
    // It recovers on the next enabled Duty: a peer that latches nothing.
    let mut ctl = unlatched(&cfg);
    let peer = thread::spawn(move || run_controller_peer(&mut peer_bus, &mut ctl, &peer_cfg));
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Lockstep, TIMEOUT)).expect("valid");
    let stats = emu
        .run_periods(&mut emu_bus, &AtomicBool::new(false), N)
        .expect("loopback ok");
    let log = peer.join().expect("peer thread").expect("peer bus ok");
    assert!(log.completed);

    let k = STOP_AT as usize;
    assert!(log.pwm_active[k], "PWM was on when the answers stopped");
    assert!(!stage_fault(&log.frames[k]));
    // Samples k was not answered: the next one comes after the watchdog
    // wait, with the PWM off and the stage fault flag set.
    let latency_ns = log.t_rx_ns[k + 1] - log.t_rx_ns[k];
    println!(
        "lockstep watchdog: PWM off {:.2} ms after the unanswered sample (timeout {} ms)",
        latency_ns as f64 * 1e-6,
        TIMEOUT / MS
    );
    assert!(latency_ns >= TIMEOUT, "{latency_ns} ns: before the timeout");
    assert!(
        latency_ns < TIMEOUT + 50 * MS,
        "{latency_ns} ns: far past the timeout"
    );
    for j in k + 1..=RESUME_AT as usize {
        assert!(!log.pwm_active[j], "sample {j}: PWM should be off");
        assert!(stage_fault(&log.frames[j]), "sample {j}: fault flag");
    }
    // The answer to sample RESUME_AT re-enables it for the next period.
    assert!(log.pwm_active[RESUME_AT as usize + 1]);
    assert!(!stage_fault(&log.frames[RESUME_AT as usize + 1]));
    assert_eq!(stats.pwm_timeouts, 1, "one outage, counted once");
    assert_eq!(stats.duty_e2e.timeouts, 1);
    assert!(
        emu.faults().is_empty(),
        "watchdog fault cleared: {:?}",
        emu.faults()
    );
    // The bus survived the 6-period diode interval.
    let v = *log.v_o.last().expect("samples");
    assert!((v - 400.0).abs() < 20.0, "v_o {v} V");
}

#[test]
fn corrupted_duty_frames_are_counted_and_ignored() {
    const N: u64 = 4_000;
    const TIMEOUT: u64 = 50 * MS;
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(64);
    // Every 200th Duty gets a wrong CRC (deterministic).
    peer_bus.set_tx_faults(FaultFilter {
        only_id: Some(BASE.id(MsgKind::Duty)),
        corrupt_crc_fraction: 1.0 / 200.0,
        ..FaultFilter::default()
    });
    let mut ctl = controller(&cfg);
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl, &PeerConfig::new(BASE, N));
        // Returned (kept open): the last Duty is a corrupted one, and the
        // emulator's wait for its answer must end by the watchdog, not Closed.
        (log, peer_bus)
    });
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Lockstep, TIMEOUT)).expect("valid");
    let stats = emu
        .run_periods(&mut emu_bus, &AtomicBool::new(false), N)
        .expect("loopback ok");
    let (log, peer_bus) = peer.join().expect("peer thread");
    let peer_stats = peer_bus.stats();
    let log = log.expect("peer bus ok");
    assert!(log.completed);

    let corrupted = peer_stats.corrupted;
    assert_eq!(corrupted, N / 200);
    assert_eq!(stats.duty_bad, corrupted);
    assert_eq!(stats.duty_e2e.wrong_crc, corrupted);
    assert_eq!(stats.duty_ok, N - corrupted);
    // In lockstep a missing answer is a watchdog expiry, which also times
    // the E2E receiver out: the next good frame restarts it as Initial.
    assert_eq!(stats.duty_e2e.timeouts, corrupted);
    // (The very last Duty, number N - 1, is a corrupted one with no successor.)
    let last_is_hit = u64::from((N - 1) % 200 == 199);
    assert_eq!(stats.duty_e2e.initial, 1 + corrupted - last_is_hit);
    // Duty number j (answering sample j) is corrupted when j % 200 == 199;
    // the stage then runs period j + 1 with the PWM off. Counted as a
    // watchdog expiry when the PWM had been on.
    let hits: Vec<usize> = (0..N as usize - 1).filter(|j| j % 200 == 199).collect();
    for &j in &hits {
        assert!(
            !log.pwm_active[j + 1],
            "period {} after the bad Duty {j}",
            j + 1
        );
    }
    // The last Duty (N - 1) is a hit too, with the PWM on by then.
    let expected = hits.iter().filter(|&&j| log.pwm_active[j]).count() as u64
        + last_is_hit * u64::from(log.pwm_active[N as usize - 1]);
    assert!(expected > 0, "some corruption happened with the PWM on");
    assert_eq!(stats.pwm_timeouts, expected);
    println!("corrupt CRC: {corrupted} bad Duty frames, {expected} with PWM on, stats {stats:?}");
}

#[test]
fn realtime_clock_keeps_rate_and_watchdog_fires_within_timeout() {
    const STOP_AT: u64 = 6_000; // 0.3 s
    const N: u64 = STOP_AT + 2_000;
    const TIMEOUT: u64 = 50 * MS;
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(256);
    let mut peer_cfg = PeerConfig::new(BASE, N);
    peer_cfg.answer_below = STOP_AT;
    let stop = Arc::new(AtomicBool::new(false));
    let stop_peer = Arc::clone(&stop);
    // A peer that latches nothing: on a loaded host the realtime emulator
    // skips periods and runs on stale duty, and the daemon's protections
    // would switch the PWM off before the answers stop (overvoltage, once
    // in a full run on 2 shared cores), which is not the watchdog.
    let mut ctl = unlatched(&cfg);
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl, &peer_cfg);
        stop_peer.store(true, Ordering::Relaxed);
        // Kept open until the emulator has stopped (else its sends fail Closed).
        (log, peer_bus)
    });
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Realtime, TIMEOUT)).expect("valid");
    let stats = emu.run(&mut emu_bus, &stop).expect("loopback ok");
    let (log, _peer_bus) = peer.join().expect("peer thread");
    let log = log.expect("peer bus ok");
    assert!(log.completed, "peer saw {} samples", log.frames.len());

    let ts = emu.sampling_period_ns();
    let wall_periods = stats.wall_ns as f64 / ts as f64;
    let paced = (stats.periods + stats.overruns) as f64;
    println!(
        "realtime: {} periods + {} skipped in {:.3} s ({wall_periods:.0} periods of wall time), \
         stale duty {}, stats {stats:?}",
        stats.periods,
        stats.overruns,
        stats.wall_ns as f64 * 1e-9,
        stats.stale_duty
    );
    // The absolute clock neither drifts nor bunches: run + skipped periods
    // account for the wall time.
    assert!((paced - wall_periods).abs() < 0.01 * wall_periods + 5.0);
    let k = STOP_AT as usize;
    assert!(
        log.pwm_active[..k].iter().any(|&a| a),
        "PWM came on while answered"
    );
    // First sample after the last answer with the PWM off.
    let off = (k..log.pwm_active.len())
        .find(|&j| !log.pwm_active[j])
        .expect("the watchdog switched the PWM off");
    let latency = log.t_rx_ns[off] - log.t_rx_ns[k - 1];
    println!(
        "realtime watchdog: PWM off {:.2} ms after the last answered sample (timeout {} ms)",
        latency as f64 * 1e-6,
        TIMEOUT / MS
    );
    assert!(latency >= TIMEOUT, "{latency} ns: before the timeout");
    assert!(
        latency < TIMEOUT + 50 * MS,
        "{latency} ns: far past the timeout"
    );
    assert!(stats.pwm_timeouts >= 1);
    assert!(emu.faults().contains(Faults::PWM_WATCHDOG));
    assert!(log.pwm_active[off..].iter().all(|&a| !a), "latched off");
}
