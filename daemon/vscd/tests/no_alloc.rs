//! The RT loop allocates nothing after start-up: a counting global
//! allocator counts the allocations made on the RT thread while the loop
//! runs 20 000 ticks (1 s of 20 kHz control, the DC-bus loop and the PLL
//! included) against the emulator over the in-process bus, in both timing
//! modes (sample-paced against the lockstep stage, timer-paced against the
//! realtime one).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};

use ringbuf::traits::{Consumer, Observer, Producer};
use vsc_bus::LoopbackBus;
use vsc_config::daemon::Timing;
use vsc_control::Controller;
use vsc_emu::alloc_count::{CountingAlloc, allocations_on_this_thread};
use vsc_emu::{EmuClock, EmuConfig, Emulator};
use vsc_proto::DaemonState;
use vscd::r#loop::{Live, Queues, RtLoop};
use vscd::rt::Clock;
use vscd::supervisor::{Command, ParamUpdate};

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

fn allocs_here() -> u64 {
    allocations_on_this_thread()
}

/// Runs the loop 4 000 ticks (start-up), then 20 000 more, counting the
/// RT thread's allocations in the second stretch.
fn allocations_in_20k_ticks(timing: Timing, clock: EmuClock) -> u64 {
    let mut settings = vscd::config::example2().expect("embedded default is valid");
    settings.file.rt.timing = timing;
    // On a shared, unprivileged box timer ticks overrun in long runs; the
    // deadline fault is another test's subject.
    settings.file.rt.overrun_limit = 0;
    let f = &settings.file;
    let (daemon_end, mut stage_end) = LoopbackBus::pair(1024);
    let mut emu_cfg = EmuConfig::new(f.rig.plant);
    emu_cfg.clock = clock;
    emu_cfg.pwm_timeout_ns = 5_000_000_000;
    emu_cfg.base = settings.base;
    let mut emu = Emulator::new(&emu_cfg).expect("emulator");
    let stop = Arc::new(AtomicBool::new(false));
    let stop_emu = Arc::clone(&stop);
    let stage = std::thread::spawn(move || emu.run(&mut stage_end, &stop_emu));

    let cfg = vscd::session::loop_config(&settings, Some(5_000_000_000));
    // A parameter update applied inside the counted stretch: example 2
    // redesigned for 420 V (the design is made here, outside the RT thread).
    let mut spec = f.rig.design_spec;
    spec.plant.vo_ref = 420.0;
    let design = vsc_control::design::design(&spec).expect("design");
    let update = ParamUpdate {
        vo_ref_v: 420.0,
        q_ref_var: 500.0,
        design: Some(design),
    };
    let ctl = Controller::new(&f.rig.controller).expect("controller");
    let stop_rt = Arc::clone(&stop);
    let rt = std::thread::spawn(move || {
        let (queues, mut taps) = Queues::new(1 << 16, 64, 8);
        let live = Arc::new(Live::default());
        let mut l = RtLoop::new(
            daemon_end,
            ctl,
            cfg,
            queues,
            Arc::clone(&live),
            Clock::new(),
        );
        // Start-up: first receive (registers the thread with the bus), PLL
        // lock and enabling the loops.
        let warm = l.run_ticks(4_000, &stop_rt);
        taps.commands
            .try_push(Command::Apply(update))
            .expect("room");
        let before = allocs_here();
        let ran = l.run_ticks(20_000, &stop_rt);
        let after = allocs_here();
        // (Compared by gains: the design's unused beta/xi is NaN.)
        let now = l.controller().params().dc_bus;
        let applied = (now.kp, now.ti, now.tf, now.plant.vo_ref)
            == (design.kp, design.ti, design.tf, 420.0)
            && l.controller().internals().q_ref == 500.0;
        stop_rt.store(true, Relaxed);
        // Every record carries its tick's timings (the deadline statistics
        // are made from them off the RT thread); every 5th tick is slow.
        let recorded = taps.records.occupied_len();
        let (mut timed, mut slow) = (0, 0);
        while let Some(r) = taps.records.try_pop() {
            timed += usize::from(r.exec_ns > 0 && r.response_ns > 0);
            slow += usize::from(r.slow);
        }
        // The loop (and its bus end) goes back to the caller, so the stage
        // never sees a closed bus while it stops.
        (
            l,
            warm,
            ran,
            before,
            after,
            live.state(),
            recorded,
            live.faults.load(Relaxed),
            applied,
            (timed, slow),
        )
    });
    let (l, warm, ran, before, after, state, recorded, faults, applied, (timed, slow)) =
        rt.join().expect("RT thread");
    assert_eq!(timed, recorded, "every record has its timings");
    assert_eq!(slow, recorded / 5, "the slow group: every 5th tick");
    stop.store(true, Relaxed);
    let stats = stage.join().expect("stage thread").expect("emulator ran");
    drop(l);
    assert_eq!((warm, ran), (4_000, 20_000), "the loop ran every tick");
    assert_eq!(recorded, 24_000, "one record per tick");
    match clock {
        // Deterministic: the PLL locks and the loops run enabled, so the
        // whole Running path (controller, encode, send) was under the counter.
        EmuClock::Lockstep => {
            assert!(applied, "the parameter update reached the controller");
            assert_eq!(
                state,
                DaemonState::Running,
                "the loops were enabled ({faults:#x})"
            );
            assert!(
                stats.duty_ok >= 23_990,
                "the stage got the duties: {stats:?}"
            );
        }
        // Against the free-running stage on a busy 2-core box (cargo test
        // runs these tests side by side) samples are held or superseded and
        // the PLL may not lock within the run: what this variant adds is the
        // timer path (pacer, absolute sleeps, draining the socket, stale
        // ticks), exercised on every tick whatever the state; the Running
        // path is the lockstep variant's.
        EmuClock::Realtime => {
            assert!(stats.duty_ok >= 1_000, "the stage got duties: {stats:?}");
        }
    }
    after - before
}

#[test]
fn sample_paced_loop_does_not_allocate_after_start_up() {
    let n = allocations_in_20k_ticks(Timing::Sample, EmuClock::Lockstep);
    assert_eq!(n, 0, "the RT thread allocated {n} times in 20 000 ticks");
}

#[test]
fn timer_paced_loop_does_not_allocate_after_start_up() {
    let n = allocations_in_20k_ticks(Timing::Timer, EmuClock::Realtime);
    assert_eq!(n, 0, "the RT thread allocated {n} times in 20 000 ticks");
}

#[test]
fn the_counter_counts_this_threads_allocations() {
    let b = allocs_here();
    let v: Vec<u8> = std::hint::black_box(Vec::with_capacity(64));
    assert!(allocs_here() > b && v.capacity() >= 64);
}
