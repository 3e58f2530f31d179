//! Lockstep over the in-process bus reproduces the simulation: example 2's
//! tick (the daemon's controller and supervisor) in a peer thread, the paper's load sequence (960 W connected at
//! 0.8 s, disconnected at 1.6 s) sent as `EmuCommand` frames.
//!
//! Three checks: the `Samples` frames equal, bit for bit, those of the
//! bus-free reference loop with the same wire quantisation; the bus voltage
//! tracks the unquantised `vsc-sim` run closely, start-up included; and it
//! is regulated to
//! 400 V +- 2 % (mean over the loaded window, and after disconnection).

mod common;

use std::sync::atomic::AtomicBool;
use std::thread;

use common::*;
use vsc_bus::LoopbackBus;
use vsc_emu::testing::{PeerConfig, reference_frames, run_controller_peer};
use vsc_emu::{EmuClock, Emulator};

#[test]
fn lockstep_over_loopback_reproduces_the_simulation_and_regulates() {
    let cfg = example2();
    let duration = cfg.scenario.as_ref().expect("scenario").duration_s;
    let n = idx(&cfg, duration) as u64;
    let events = scenario_events(&cfg, n);
    assert_eq!(events.len(), 2, "connect and disconnect");

    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(64);
    let mut peer_cfg = PeerConfig::new(BASE, n);
    peer_cfg.events = events.clone();
    let mut ctl = controller(&cfg);
    let peer = thread::spawn(move || run_controller_peer(&mut peer_bus, &mut ctl, &peer_cfg));

    // A generous watchdog: lockstep must never time out on a loaded machine.
    let mut emu = Emulator::new(&emu_config(&cfg, EmuClock::Lockstep, 2_000_000_000))
        .expect("valid emulator config");
    let stop = AtomicBool::new(false);
    let stats = emu
        .run_periods(&mut emu_bus, &stop, n)
        .expect("loopback does not fail");
    let log = peer.join().expect("peer thread").expect("peer bus ok");

    let wall_s = stats.wall_ns as f64 * 1e-9;
    println!(
        "lockstep loopback: {} periods in {wall_s:.2} s = {:.0} periods/s ({:.1} us/period), \
         max v_o {:.2} V, stats {stats:?}",
        stats.periods,
        stats.periods as f64 / wall_s,
        wall_s * 1e6 / stats.periods as f64,
        stats.max_vo_v
    );
    assert!(
        log.completed,
        "peer saw {} of {n} samples",
        log.frames.len()
    );
    assert_eq!(stats.periods, n);
    assert_eq!(stats.samples_sent, n);
    assert_eq!((stats.duty_ok, stats.duty_bad, stats.stale_duty), (n, 0, 0));
    assert_eq!(stats.pwm_timeouts, 0);
    assert_eq!((stats.commands_applied, stats.commands_rejected), (2, 0));

    // 1. Bit-exact against the bus-free loop with the same quantisation.
    let vo0 = cfg.scenario.as_ref().expect("scenario").vo_init_v;
    let reference = reference_frames(&cfg.plant, vo0, BASE, &mut controller(&cfg), &events, n)
        .expect("valid plant");
    let first_diff = log.frames.iter().zip(&reference).position(|(a, b)| a != b);
    assert_eq!(
        first_diff, None,
        "lockstep frames diverge from the reference"
    );
    assert_eq!(log.frames.len(), reference.len());

    // 2. Close to the unquantised simulation (which vsc-sim runs with the
    // same tick: the start-up through the supervisor included).
    let (report, w) = vsc_sim::run(&cfg).expect("example2 simulates");
    let max_dev = log
        .v_o
        .iter()
        .zip(&w.v_o)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    println!(
        "max |v_o(emu over bus) - v_o(vsc-sim)| = {max_dev:.3} V; sim mean {:.2} V",
        report.vo_mean_v
    );
    assert!(
        max_dev < 0.1,
        "bus run departs from the simulation by {max_dev} V"
    );

    // 3. Regulation: 400 V +- 2 % mean, loaded and after disconnection.
    let loaded = mean(&log.v_o[idx(&cfg, 1.2)..idx(&cfg, 1.6)]);
    let unloaded = mean(&log.v_o[idx(&cfg, 2.2)..idx(&cfg, 2.4)]);
    println!("mean v_o loaded {loaded:.2} V, unloaded {unloaded:.2} V");
    for v in [loaded, unloaded] {
        assert!(
            (v - 400.0).abs() < 8.0,
            "mean v_o {v} V outside 400 V +- 2 %"
        );
    }
    assert!((loaded - report.vo_mean_v).abs() < 0.5);
    // PWM was on by the end (PLL locked, controller enabled).
    assert!(log.pwm_active.last().copied().unwrap_or(false));
    // The load step is visible: the bus dips after connection (paper Table 2
    // gives 23.1 V for example 2).
    let dip = 400.0
        - log.v_o[idx(&cfg, 0.8)..idx(&cfg, 1.2)]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
    println!("dip after the 960 W step: {dip:.1} V");
    assert!((10.0..40.0).contains(&dip), "dip {dip} V");
}
