//! The RT path allocates nothing after start-up: `Emulator::run` over the
//! loopback bus (Samples, StageStatus, Duty, EmuCommands with injected
//! faults: a dropped and delayed samples, a stuck sensor, a short; the
//! watchdog), in both clocks, is watched by a counting global allocator that counts
//! only on the emulator's thread. The split topology's lockstep run (the
//! stage's tick, StageReports with a dropped and delayed ones, References,
//! the stage's overcurrent trip) too.

mod common;

use std::sync::atomic::AtomicBool;
use std::thread;

use common::*;
use vsc_bus::LoopbackBus;
use vsc_emu::alloc_count::{CountingAlloc, allocations_on_this_thread};
use vsc_emu::testing::{
    OuterPeerConfig, PeerConfig, PeerEvent, run_controller_peer, run_outer_peer,
};
use vsc_emu::{EmuClock, Emulator, StageParams, Topology};
use vsc_proto::EmuFault;

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn allocations_during(clock: EmuClock) -> (u64, vsc_emu::EmuStats) {
    const WARMUP: u64 = 10;
    const N: u64 = 3_000;
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(256);
    // One Samples is dropped, so the peer sees N - 1.
    let mut pc = PeerConfig::new(BASE, N - 1);
    pc.events = vec![
        fault(1_000, EmuFault::DropSamples, 1),
        fault(1_050, EmuFault::DelaySamples, 100),
        fault(1_100, EmuFault::StuckSensor, 1),
        fault(1_150, EmuFault::ShortCircuit, 0),
        fault(1_152, EmuFault::GridLoss, 1),
        fault(1_200, EmuFault::None, 0),
        PeerEvent {
            at_sample: 1_500,
            cmd: load_cmd(true),
        },
    ];
    // A gap in the answers exercises the watchdog too: longer than the
    // timeout in plant time (realtime), or any gap (lockstep, where the
    // timeout is long so that a slow machine cannot add expiries).
    let (timeout_ns, gap) = match clock {
        EmuClock::Realtime => (2_000_000, 60),
        EmuClock::Lockstep => (50_000_000, 2),
    };
    pc.answer_below = 2_000;
    pc.resume_at = 2_000 + gap;
    // The stage's watchdog fires and recovers: a peer that latches nothing.
    let mut ctl = unlatched(&cfg);
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl, &pc);
        (log, peer_bus)
    });
    let mut emu = Emulator::new(&emu_config(&cfg, clock, timeout_ns)).expect("valid");
    let stop = AtomicBool::new(false);
    // Start-up: the first periods register this thread with the bus.
    emu.run_periods(&mut emu_bus, &stop, WARMUP).expect("ok");
    let before = allocations_on_this_thread();
    let stats = emu
        .run_periods(&mut emu_bus, &stop, N - WARMUP)
        .expect("ok");
    let n = allocations_on_this_thread() - before;
    let (log, _bus) = peer.join().expect("peer thread");
    assert!(log.expect("peer ok").frames.len() as u64 >= N - 2);
    (n, stats)
}

/// The run took the fault paths (commands, a drop, delays, status, the
/// watchdog), with `delayed` Samples held back, and allocated nothing.
fn assert_exercised_without_allocating(clock: EmuClock, delayed: std::ops::RangeInclusive<u64>) {
    let (n, stats) = allocations_during(clock);
    let ok = stats.commands_applied == 7
        && stats.samples_dropped == 1
        && delayed.contains(&stats.samples_delayed)
        && stats.status_sent > 0
        && stats.pwm_timeouts >= 1;
    assert!(
        ok,
        "the run exercised commands, status and the watchdog: {stats:?}"
    );
    assert_eq!(n, 0, "allocations on the emulator thread during run");
}

#[test]
fn lockstep_run_does_not_allocate() {
    assert_exercised_without_allocating(EmuClock::Lockstep, 149..=152);
}

#[test]
fn realtime_run_does_not_allocate() {
    // Realtime skips overrun periods on a loaded box (seen: 123), so the
    // count of delayed frames varies; the path ran either way.
    assert_exercised_without_allocating(EmuClock::Realtime, 100..=u64::MAX);
}

#[test]
fn split_lockstep_run_does_not_allocate() {
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(256);
    let mut outer = split_tick(&cfg);
    let mut pc = OuterPeerConfig::new(BASE, 10_000);
    pc.idle_timeout_ns = 300_000_000;
    let peer = thread::spawn(move || {
        let log = run_outer_peer(&mut peer_bus, &mut outer, &pc);
        (log, peer_bus)
    });
    let mut e = emu_config(&cfg, EmuClock::Lockstep, 2_000_000_000);
    e.topology = Topology::Split(StageParams::new(cfg.controller.inner(), 5));
    let mut emu = Emulator::new(&e).expect("valid");
    let stop = AtomicBool::new(false);
    emu.run_periods(&mut emu_bus, &stop, 10).expect("ok");
    emu.inject(EmuFault::DropSamples, 1).expect("valid");
    emu.inject(EmuFault::DelaySamples, 100).expect("valid");
    let before = allocations_on_this_thread();
    emu.run_periods(&mut emu_bus, &stop, 2_000).expect("ok");
    let mut n = allocations_on_this_thread() - before;
    emu.inject(EmuFault::None, 0).expect("valid");
    emu.inject(EmuFault::ShortCircuit, 0).expect("valid");
    let before = allocations_on_this_thread();
    let stats = emu.run_periods(&mut emu_bus, &stop, 1_000).expect("ok");
    n += allocations_on_this_thread() - before;
    let (log, _bus) = peer.join().expect("peer thread");
    let log = log.expect("peer ok");
    assert_eq!(log.reports.len(), 602 - 1, "one report dropped");
    assert_eq!(stats.samples_dropped, 1);
    assert_eq!(stats.samples_delayed, 400 - 1);
    assert!(stats.status_sent > 0);
    assert_eq!(stats.stage.overcurrent_trips, 1);
    assert_eq!(
        n, 0,
        "allocations on the emulator thread during the split run"
    );
}
