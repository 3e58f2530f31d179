//! Fault injection by `EmuCommand`: every selector, in lockstep over the
//! loopback bus against example 2's controller in a peer thread, with its
//! observable effect asserted in numbers; and lockstep with withheld frames
//! stays deterministic, never waits for an answer that cannot come, and
//! counts withheld periods toward the PWM watchdog in plant time.
//!
//! Timeline of every run: the PLL locks and the peer enables the PWM at
//! about 45 ms (sample 900); faults start at sample 3000 (0.15 s) or at 3200
//! (a grid peak: the phase advances 2 pi / 400 per sample from 0).

mod common;

use std::sync::atomic::AtomicBool;
use std::thread;

use common::*;
use vsc_bus::LoopbackBus;
use vsc_control::Samples as Truth;
use vsc_emu::testing::{PeerConfig, PeerEvent, PeerLog, reference_frames, run_controller_peer};
use vsc_emu::{EmuClock, EmuError, EmuStats, Emulator, InjectedFaults};
use vsc_proto::{E2eStatus, EmuCommand, EmuFault, Faults, Message, decode};

const MS: u64 = 1_000_000;
/// A watchdog timeout (and answer wait) no round trip reaches on a loaded
/// host, for the runs where the watchdog is not what is tested.
const SLOW_HOST: u64 = 1_000 * MS;

struct Run {
    log: PeerLog,
    stats: EmuStats,
    emu: Emulator,
    /// The plant's true measurements at each period's sampling instant.
    truth: Vec<Truth>,
}

/// Runs `periods` lockstep periods against the controller peer, which
/// expects `peer_samples` decodable `Samples`; `setup` adjusts both sides.
/// The peer latches nothing ([`unlatched`]): what is under test is the
/// stage's side of each fault and its recovery (a daemon would latch the
/// stage's watchdog fault and wait for a reset).
fn run(
    events: Vec<PeerEvent>,
    periods: u64,
    peer_samples: u64,
    pwm_timeout_ns: u64,
    setup: impl FnOnce(&mut PeerConfig, &mut Emulator),
) -> Run {
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(64);
    let mut pc = PeerConfig::new(BASE, peer_samples);
    pc.events = events;
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Lockstep, pwm_timeout_ns))
        .expect("valid emulator");
    setup(&mut pc, &mut emu);
    let mut ctl = unlatched(&cfg);
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl, &pc);
        // Kept open until the emulator is done.
        (log, peer_bus)
    });
    let stop = AtomicBool::new(false);
    let mut truth = Vec::with_capacity(periods as usize);
    for _ in 0..periods {
        truth.push(emu.plant().sample());
        emu.run_periods(&mut emu_bus, &stop, 1)
            .expect("loopback ok");
    }
    let (log, _bus) = peer.join().expect("peer thread");
    let log = log.expect("peer bus ok");
    assert!(
        log.completed,
        "peer saw {} of {peer_samples} samples",
        log.frames.len()
    );
    assert_eq!(log.frames.len() as u64, peer_samples);
    Run {
        stats: emu.stats(),
        log,
        emu,
        truth,
    }
}

fn counter(log: &PeerLog, k: usize) -> u8 {
    log.frames[k].counter()
}

fn stage_fault(log: &PeerLog, k: usize) -> bool {
    matches!(decode(&log.frames[k], BASE), Ok(Message::Samples(s)) if s.stage_fault)
}

fn gap_ms(log: &PeerLog, a: usize, b: usize) -> f64 {
    (log.t_rx_ns[b] - log.t_rx_ns[a]) as f64 * 1e-6
}

fn peak(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

#[test]
fn drop_samples_withholds_frames_holds_the_duty_and_feeds_the_watchdog_in_plant_time() {
    // Peer indices: 10 dropped before peer sample 3000, 25 before 3200.
    let events = vec![
        fault(3000, EmuFault::DropSamples, 10),
        fault(3100, EmuFault::None, 0),
        fault(3200, EmuFault::DropSamples, 25),
    ];
    let r = run(events, 3600, 3565, MS, |_, emu| {
        // A withheld sample must not be waited for: with a 1 s wait per
        // period the 35 drops would cost 35 s.
        emu.set_answer_wait_ns(1_000 * MS);
    });
    let (log, s) = (&r.log, &r.stats);
    println!("drop_samples: {s:?}");
    assert_eq!(s.samples_dropped, 35);
    assert_eq!(s.samples_sent, 3565);
    assert_eq!(s.unanswered_periods, 35);
    // Counters were used up: +11 across each gap (26 = 11 mod 15 aliases).
    assert_eq!(counter(log, 3000), (counter(log, 2999) + 11) % 15);
    assert_eq!(counter(log, 3200), (counter(log, 3199) + 26) % 15);
    assert_eq!(log.e2e_status[3000], E2eStatus::OkSomeLost { lost: 10 });
    assert_eq!(log.e2e.ok_some_lost, 2);
    // 10 withheld periods = 0.5 ms < 1 ms: the duty was held, PWM still on.
    assert!(log.pwm_active[2999] && log.pwm_active[3000]);
    assert!(!stage_fault(log, 2999));
    // 25 withheld = 1.25 ms: the watchdog fired after 20 of them.
    assert!(log.pwm_active[3199]);
    assert!(!log.pwm_active[3200] && stage_fault(log, 3200));
    assert!(log.pwm_active[3201], "the next enabled Duty re-enables");
    assert_eq!(s.pwm_timeouts, 1);
    assert_eq!(s.duty_e2e.timeouts, 1);
    let (g1, g2) = (gap_ms(log, 2999, 3000), gap_ms(log, 3199, 3200));
    println!("drop_samples: wall gap over the drops {g1:.3} / {g2:.3} ms");
    assert!(g1 < 100.0 && g2 < 100.0, "waited for withheld samples");
}

#[test]
fn corrupt_crc_frames_fail_the_peers_e2e_and_unanswered_periods_count_the_answer_wait() {
    // Corrupted frames are not in the peer's log: 5 before logged 3000,
    // 15 before logged 3100.
    let events = vec![
        fault(3000, EmuFault::CorruptCrc, 5),
        fault(3010, EmuFault::None, 0),
        fault(3100, EmuFault::CorruptCrc, 15),
    ];
    // A 20 ms answer wait: long against any round trip on a loaded host, so
    // only the corrupted frames go unanswered; the watchdog at 200 ms.
    let r = run(events, 3400, 3380, 200 * MS, |_, emu| {
        emu.set_answer_wait_ns(20 * MS);
    });
    let (log, s) = (&r.log, &r.stats);
    println!("corrupt_crc: {s:?} peer e2e {:?}", log.e2e);
    assert_eq!(s.samples_corrupted, 20);
    assert_eq!(log.e2e.wrong_crc, 20);
    let crc_fails = log
        .e2e_status
        .iter()
        .filter(|&&st| st == E2eStatus::WrongCrc)
        .count();
    assert_eq!(crc_fails, 20);
    assert_eq!(s.samples_sent, 3400, "corrupted frames are sent");
    assert_eq!(s.unanswered_periods, 20);
    // 5 unanswered x 20 ms = 100 ms < 200 ms: duty held, PWM on, no expiry.
    assert!(log.pwm_active[3000]);
    // 15 x 20 ms: the watchdog fired at the 10th.
    assert!(log.pwm_active[3099] && !log.pwm_active[3100]);
    assert_eq!(s.pwm_timeouts, 1);
    // The stage really waited 20 ms for each.
    let g = gap_ms(log, 2999, 3000);
    println!("corrupt_crc: wall gap over 5 corrupted frames {g:.2} ms");
    assert!((100.0..2_000.0).contains(&g), "{g} ms");
}

#[test]
fn freeze_counter_repeats_the_alive_counter_and_is_not_waited_for() {
    let events = vec![
        fault(3000, EmuFault::FreezeCounter, 4),
        fault(3010, EmuFault::None, 0),
    ];
    let r = run(events, 3200, 3200, MS, |pc, emu| {
        // The peer discards E2E-unusable frames, as the daemon does.
        pc.e2e_discard = true;
        emu.set_answer_wait_ns(1_000 * MS);
    });
    let (log, s) = (&r.log, &r.stats);
    let c = counter(log, 2999);
    for k in 3000..3004 {
        assert_eq!(counter(log, k), c, "frame {k} repeats the counter");
        assert_eq!(log.e2e_status[k], E2eStatus::Repeated);
    }
    assert_eq!(counter(log, 3004), (c + 1) % 15);
    assert_eq!(log.e2e_status[3004], E2eStatus::Ok);
    assert_eq!(log.e2e.repeated, 4);
    assert_eq!(s.samples_repeated, 4);
    assert_eq!(s.unanswered_periods, 4);
    assert_eq!(s.stale_duty, 0);
    // 4 x 50 us < 1 ms: the duty was held.
    assert_eq!(s.pwm_timeouts, 0);
    assert!(log.pwm_active[3004]);
    let g = gap_ms(log, 2999, 3004);
    println!("freeze_counter: wall time over the 4 repeated frames {g:.3} ms");
    assert!(g < 100.0);
}

#[test]
fn delay_samples_holds_each_frame_and_leaves_the_lockstep_trajectory_unchanged() {
    const N: u64 = 3400;
    let events = vec![
        fault(3000, EmuFault::DelaySamples, 2_000),
        fault(3050, EmuFault::None, 0),
    ];
    let r = run(events.clone(), N, N, SLOW_HOST, |_, _| {});
    let (log, s) = (&r.log, &r.stats);
    assert_eq!(s.samples_delayed, 50);
    let delayed: Vec<f64> = (3000..3050).map(|k| gap_ms(log, k - 1, k)).collect();
    let mut normal: Vec<f64> = (2000..2999).map(|k| gap_ms(log, k - 1, k)).collect();
    normal.sort_by(f64::total_cmp);
    let min_delayed = delayed.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "delay_samples 2 ms: period wall time min {min_delayed:.3} ms while delayed, median {:.3} ms before",
        normal[normal.len() / 2]
    );
    assert!(min_delayed >= 2.0, "{min_delayed} ms");
    assert!(normal[normal.len() / 2] < 1.0);
    assert!(gap_ms(log, 3050, 3051) < 2.0, "delay cleared by none");
    // The plant does not move during the hold: same samples as the
    // bus-free reference loop (values; the frames differ in stage_fault).
    let cfg = example2();
    let reference = reference_frames(
        &cfg.plant,
        emu_config(&cfg, EmuClock::Lockstep, MS).vo0_v,
        BASE,
        &mut unlatched(&cfg),
        &events,
        N,
    )
    .expect("reference");
    for (k, (got, want)) in log.frames.iter().zip(&reference).enumerate() {
        let (Ok(Message::Samples(a)), Ok(Message::Samples(b))) =
            (decode(got, BASE), decode(want, BASE))
        else {
            panic!("frame {k} does not decode");
        };
        assert_eq!((a.v_s, a.i_s, a.v_o), (b.v_s, b.i_s, b.v_o), "sample {k}");
    }
}

#[test]
fn bus_off_sends_nothing_for_its_duration_and_the_watchdog_fires_in_plant_time() {
    // 5 ms = 100 periods without Samples or StageStatus.
    let r = run(
        vec![fault(3000, EmuFault::BusOff, 5)],
        3400,
        3300,
        MS,
        |_, emu| emu.set_answer_wait_ns(1_000 * MS),
    );
    let (log, s) = (&r.log, &r.stats);
    let status_due = (3000..3100).filter(|p| p % 200 == 0).count() as u64;
    assert_eq!(s.bus_off_frames, 100 + status_due);
    assert_eq!(s.samples_sent, 3300);
    assert_eq!(s.unanswered_periods, 100);
    assert_eq!(counter(log, 3000), (counter(log, 2999) + 101) % 15);
    // 1 ms of plant time without an answer switched the PWM off.
    assert!(log.pwm_active[2999] && !log.pwm_active[3000]);
    assert!(stage_fault(log, 3000));
    assert!(log.pwm_active[3001]);
    assert_eq!(s.pwm_timeouts, 1);
    assert!(
        r.emu
            .faults()
            .contains(Faults::BUS_OFF | Faults::EMU_INJECTED)
    );
    let g = gap_ms(log, 2999, 3000);
    println!("bus_off 5 ms: wall gap {g:.3} ms, {s:?}");
    assert!(g < 100.0, "waited for withheld samples: {g} ms");
}

#[test]
fn pwm_stuck_keeps_the_duty_applied_whatever_the_controller_says() {
    let stuck = run(
        vec![fault(3000, EmuFault::PwmStuck, 10)],
        3400,
        3400,
        SLOW_HOST,
        |pc, _| pc.disable_from = 3000,
    );
    let normal = run(vec![], 3400, 3400, SLOW_HOST, |pc, _| {
        pc.disable_from = 3000
    });
    // Without the fault the disable answering sample 3000 acts in 3001.
    assert!(normal.log.pwm_active[3000] && !normal.log.pwm_active[3001]);
    // Stuck for 10 ms = 200 periods: switching although told to stop.
    let on = &stuck.log.pwm_active;
    assert!(on[3000..3200].iter().all(|&a| a), "stuck on");
    assert!(on[3200..].iter().all(|&a| !a), "released: the disable acts");
    assert_eq!(stuck.stats.pwm_stuck_periods, 200);
    // The plants differ: the stuck bridge kept modulating.
    let dv = (stuck.truth[3199].v_o - normal.truth[3199].v_o).abs();
    println!("pwm_stuck: v_o differs by {dv:.3} V after 10 ms");
    assert!(dv > 0.1);
}

#[test]
fn grid_loss_removes_the_grid_voltage_for_its_duration() {
    let r = run(
        vec![fault(3000, EmuFault::GridLoss, 20)],
        3800,
        3800,
        SLOW_HOST,
        |_, _| {},
    );
    let v = &r.log.v_s;
    assert!(peak(&v[2600..3000]) > 320.0);
    assert!(
        v[3000..3400].iter().all(|&x| x == 0.0),
        "20 ms = 400 periods at 0 V"
    );
    assert!(r.truth[3000..3400].iter().all(|t| t.v_s == 0.0));
    assert!(v[3400] != 0.0 && peak(&v[3400..3800]) > 320.0, "grid back");
    assert_eq!(r.stats.grid_loss_periods, 400);
    assert_eq!(r.emu.plant().state().grid_scale, 1.0);
}

#[test]
fn stuck_sensor_freezes_one_measurement_while_the_plant_moves_on() {
    let events = vec![
        fault(3000, EmuFault::StuckSensor, 0),
        fault(3100, EmuFault::StuckSensor, 1),
        fault(3150, EmuFault::StuckSensor, 7), // no such sensor: rejected
        fault(3300, EmuFault::None, 0),
    ];
    let r = run(events, 3500, 3500, SLOW_HOST, |_, _| {});
    let (log, t) = (&r.log, &r.truth);
    let q = |x: f64, step: f64| (x / step).round() * step;
    let vs0 = q(t[3000].v_s, 0.02);
    assert!(log.v_s[3000..3300].iter().all(|&v| (v - vs0).abs() < 1e-9));
    let (lo, hi) = t[3000..3300]
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), s| {
            (a.min(s.v_s), b.max(s.v_s))
        });
    assert!(
        hi - lo > 600.0,
        "true v_s swings {lo:.1}..{hi:.1} V meanwhile"
    );
    let is0 = q(t[3100].i_s, 0.002);
    assert!(log.i_s[3100..3300].iter().all(|&i| (i - is0).abs() < 1e-9));
    let (lo, hi) = t[3100..3300]
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), s| {
            (a.min(s.i_s), b.max(s.i_s))
        });
    println!(
        "stuck_sensor: v_s held at {vs0} V, i_s at {is0} A while true i_s spans {lo:.3}..{hi:.3} A"
    );
    // The controller's current loop, blind, lets the true current run away.
    assert!(hi - lo > 20.0, "true i_s moves");
    // v_o was never stuck; after `none` everything follows the plant again.
    for k in (2900..3500).step_by(7) {
        assert!((log.v_o[k] - t[k].v_o).abs() <= 0.01, "v_o {k}");
    }
    for (k, tk) in t.iter().enumerate().take(3500).skip(3300) {
        assert!((log.v_s[k] - tk.v_s).abs() <= 0.01, "v_s {k}");
        // Within the wire's +-65.5 A (a larger current saturates).
        let want = tk.i_s.clamp(-65.536, 65.534);
        assert!((log.i_s[k] - want).abs() <= 0.001, "i_s {k}");
    }
    assert_eq!(r.stats.commands_rejected, 1);
}

#[test]
fn short_circuit_drives_an_overcurrent_within_a_millisecond_with_pwm_off() {
    let cfg = example2();
    let r = run(
        vec![
            fault(3200, EmuFault::ShortCircuit, 0),
            fault(3260, EmuFault::None, 0),
        ],
        3400,
        3400,
        SLOW_HOST,
        |pc, _| pc.disable_from = 3200,
    );
    let (log, t) = (&r.log, &r.truth);
    assert!(log.v_s[3200] > 320.0, "short at a grid peak");
    // First period: di = (v_s - Rs i) Ts / Ls.
    let ts = cfg.plant.sampling_period_s();
    let want = (t[3200].v_s - cfg.plant.rs_ohm * t[3200].i_s) * ts / cfg.plant.ls_h;
    let got = t[3201].i_s - t[3200].i_s;
    assert!(
        (got - want).abs() < 0.01 * want,
        "di {got} A, v_s Ts/Ls {want} A"
    );
    let over = (3200..3221).find(|&k| log.i_s[k] > 30.0);
    println!(
        "short_circuit: i_s {:.2} A at the short, {:.2} A 1 ms later, > 30 A from sample {over:?}",
        log.i_s[3200], log.i_s[3220]
    );
    assert!(over.is_some_and(|k| k <= 3220), "30 A within 1 ms");
    assert!(log.pwm_active[3201..3260].iter().all(|&a| !a), "PWM off");
    // The bus is cut off from the shorted bridge (no load: v_o constant).
    assert!(log.v_o[3201..3260].iter().all(|&v| v == log.v_o[3201]));
    // Short removed: the diodes carry the built-up current into the bus.
    assert!(log.v_o[3262] > log.v_o[3259] + 1.0);
    assert!(!r.emu.plant().state().bridge_short);
}

#[test]
fn negative_grid_sag_is_a_swell() {
    let swell = PeerEvent {
        at_sample: 3000,
        cmd: EmuCommand {
            grid_sag: -0.3,
            ..EmuCommand::default()
        },
    };
    let r = run(vec![swell], 3800, 3800, SLOW_HOST, |_, _| {});
    let nominal = example2().plant.grid.peak_v();
    let before = peak(&r.log.v_s[2600..3000]);
    let after = peak(&r.log.v_s[3400..3800]);
    println!("swell: peak v_s {before:.2} V -> {after:.2} V");
    assert!((before - nominal).abs() < 0.005 * nominal);
    assert!((after - 1.3 * nominal).abs() < 0.005 * nominal);
    assert!((r.emu.plant().state().grid_scale - 1.3).abs() < 1e-12);
}

#[test]
fn none_clears_every_active_fault_and_bad_parameters_are_refused() {
    let cfg = example2();
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Lockstep, MS)).expect("valid");
    for (f, p) in [
        (EmuFault::DropSamples, 3),
        (EmuFault::CorruptCrc, 4),
        (EmuFault::FreezeCounter, 5),
        (EmuFault::DelaySamples, 100),
        (EmuFault::BusOff, 2),
        (EmuFault::OvervoltageTrip, 0),
        (EmuFault::PwmStuck, 3),
        (EmuFault::GridLoss, 4),
        (EmuFault::StuckSensor, 2),
        (EmuFault::ShortCircuit, 0),
    ] {
        emu.inject(f, p).expect("valid parameter");
    }
    let inj = emu.injected();
    assert_eq!(
        (inj.drop_samples, inj.corrupt_crc, inj.freeze_counter),
        (3, 4, 5)
    );
    assert_eq!(inj.delay_ns, 100_000);
    // Milliseconds in 50 us periods.
    assert_eq!(
        (
            inj.bus_off_periods,
            inj.pwm_stuck_periods,
            inj.grid_loss_periods
        ),
        (40, 60, 80)
    );
    assert!(inj.overvoltage_trip && inj.short_circuit);
    assert_eq!(inj.stuck_sensor[2], Some(emu.plant().sample().v_o));
    assert_eq!(emu.plant().state().grid_scale, 0.0);
    assert!(emu.plant().state().bridge_short);
    assert!(
        emu.faults()
            .contains(Faults::EMU_INJECTED | Faults::OVERVOLTAGE | Faults::BUS_OFF)
    );
    assert_eq!(
        emu.inject(EmuFault::StuckSensor, 3),
        Err(EmuError::BadFaultParam {
            fault: EmuFault::StuckSensor,
            param: 3
        })
    );
    emu.inject(EmuFault::None, 0).expect("none");
    assert_eq!(emu.injected(), InjectedFaults::default());
    assert!(emu.faults().is_empty());
    assert_eq!(emu.plant().state().grid_scale, 1.0);
    assert!(!emu.plant().state().bridge_short);
}

#[test]
fn realtime_delay_samples_sends_each_frame_that_much_later() {
    use std::sync::Arc;
    use std::sync::atomic::Ordering;
    const N: u64 = 4_000;
    const K0: usize = 2_000;
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(256);
    let mut pc = PeerConfig::new(BASE, N);
    pc.events = vec![fault(K0 as u64, EmuFault::DelaySamples, 600)];
    let stop = Arc::new(AtomicBool::new(false));
    let stop_peer = Arc::clone(&stop);
    let mut ctl = controller(&cfg);
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl, &pc);
        stop_peer.store(true, Ordering::Relaxed);
        (log, peer_bus)
    });
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Realtime, 50 * MS)).expect("valid");
    let stats = emu.run(&mut emu_bus, &stop).expect("loopback ok");
    let (log, _bus) = peer.join().expect("peer thread");
    let log = log.expect("peer bus ok");
    assert!(log.completed);
    // Lateness of each frame against the sampling grid. Skipped boundaries
    // (overruns, when the host is slow) only ever add to it, so the delay
    // is a lower bound of the shift between neighbouring windows and the
    // delay plus every skipped period an upper one.
    let ts = emu.sampling_period_ns() as i64;
    let late = |k: usize| log.t_rx_ns[k] as i64 - log.t_rx_ns[0] as i64 - k as i64 * ts;
    let median = |r: std::ops::Range<usize>| {
        let mut v: Vec<i64> = r.map(late).collect();
        v.sort_unstable();
        v[v.len() / 2]
    };
    let shift_us = (median(K0 + 20..K0 + 220) - median(K0 - 200..K0)) as f64 * 1e-3;
    println!(
        "realtime delay_samples 600 us: frames {shift_us:.0} us later; overruns {}, delayed {}",
        stats.overruns, stats.samples_delayed
    );
    assert!(stats.samples_delayed >= N - K0 as u64 - 2);
    assert_eq!(stats.delay_overflow, 0);
    let upper = 600.0 + stats.overruns as f64 * ts as f64 * 1e-3 + 500.0;
    assert!(
        shift_us >= 550.0 && shift_us < upper,
        "shift {shift_us} us (overruns {})",
        stats.overruns
    );
}

#[test]
fn lockstep_with_withheld_frames_is_deterministic() {
    let events = || {
        vec![
            fault(3000, EmuFault::DropSamples, 25),
            fault(3100, EmuFault::BusOff, 3),
            fault(3200, EmuFault::FreezeCounter, 3),
            fault(3300, EmuFault::None, 0),
        ]
    };
    let once = || {
        run(events(), 3600, 3515, MS, |_, emu| {
            emu.set_answer_wait_ns(SLOW_HOST)
        })
    };
    let (a, b) = (once(), once());
    assert_eq!(a.log.frames, b.log.frames, "bit-identical Samples");
    assert_eq!(a.truth, b.truth);
    for r in [&a, &b] {
        let s = &r.stats;
        assert_eq!(
            (s.samples_dropped, s.bus_off_frames, s.samples_repeated),
            (25, 60, 3)
        );
        // Two watchdog expiries in plant time (25 and 60 withheld periods,
        // both over 1 ms); the 3 repeated frames (0.15 ms) hold the duty.
        assert_eq!(s.pwm_timeouts, 2);
        assert_eq!(s.unanswered_periods, 25 + 60 + 3);
    }
}
