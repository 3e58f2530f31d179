//! The RT path allocates nothing after start-up: `Emulator::run` over the
//! loopback bus (Samples, StageStatus, Duty, an EmuCommand, the watchdog),
//! in both clocks, is watched by a counting global allocator that counts
//! only on the emulator's thread.

// A global allocator is an `unsafe impl`; it only forwards to `System`.
#![allow(unsafe_code)]

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::AtomicBool;
use std::thread;

use common::*;
use vsc_bus::LoopbackBus;
use vsc_emu::testing::{PeerConfig, PeerEvent, run_controller_peer};
use vsc_emu::{EmuClock, Emulator};

thread_local! {
    static TRACK: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

fn note() {
    // try_with: the allocator may run during thread teardown.
    let _ = TRACK.try_with(|t| {
        if t.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        }
    });
}

// SAFETY: every method forwards its arguments unchanged to `System`, which
// upholds the `GlobalAlloc` contract; the counting touches only
// const-initialised thread-locals without destructors (no allocation, no
// re-entrancy).
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: the caller's `layout` contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: as `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: `ptr`/`layout` came from this allocator, i.e. from `System`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr`/`layout` came from this allocator, i.e. from `System`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

fn allocations_during(clock: EmuClock) -> (u64, vsc_emu::EmuStats) {
    const WARMUP: u64 = 10;
    const N: u64 = 3_000;
    let cfg = example2();
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(256);
    let mut pc = PeerConfig::new(BASE, N);
    pc.events = vec![PeerEvent {
        at_sample: 1_500,
        cmd: load_cmd(true),
    }];
    // A gap in the answers exercises the watchdog too: longer than the
    // timeout in plant time (realtime), or any gap (lockstep, where the
    // timeout is long so that a slow machine cannot add expiries).
    let (timeout_ns, gap) = match clock {
        EmuClock::Realtime => (2_000_000, 60),
        EmuClock::Lockstep => (50_000_000, 2),
    };
    pc.answer_below = 2_000;
    pc.resume_at = 2_000 + gap;
    let mut ctl = controller(&cfg);
    let peer = thread::spawn(move || {
        let log = run_controller_peer(&mut peer_bus, &mut ctl, &pc);
        (log, peer_bus)
    });
    let mut emu = Emulator::new(&emu_config(&cfg, clock, timeout_ns)).expect("valid");
    let stop = AtomicBool::new(false);
    // Start-up: the first periods register this thread with the bus.
    emu.run_periods(&mut emu_bus, &stop, WARMUP).expect("ok");
    TRACK.with(|t| t.set(true));
    let stats = emu
        .run_periods(&mut emu_bus, &stop, N - WARMUP)
        .expect("ok");
    TRACK.with(|t| t.set(false));
    let n = COUNT.with(|c| c.get());
    let (log, _bus) = peer.join().expect("peer thread");
    assert!(log.expect("peer ok").frames.len() as u64 >= N - 1);
    (n, stats)
}

#[test]
fn lockstep_run_does_not_allocate() {
    let (n, stats) = allocations_during(EmuClock::Lockstep);
    let ok = stats.commands_applied == 1 && stats.status_sent > 0 && stats.pwm_timeouts >= 1;
    assert!(
        ok,
        "the run exercised commands, status and the watchdog: {stats:?}"
    );
    assert_eq!(n, 0, "allocations on the emulator thread during run");
}

#[test]
fn realtime_run_does_not_allocate() {
    let (n, stats) = allocations_during(EmuClock::Realtime);
    let ok = stats.commands_applied == 1 && stats.status_sent > 0 && stats.pwm_timeouts >= 1;
    assert!(
        ok,
        "the run exercised commands, status and the watchdog: {stats:?}"
    );
    assert_eq!(n, 0, "allocations on the emulator thread during run");
}
