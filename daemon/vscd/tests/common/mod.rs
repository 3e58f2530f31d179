//! The lockstep fault harness shared by the protection, fault-injection and
//! soak tests: the daemon's real RT loop and the emulated stage on two
//! threads over the in-process bus, with
//! - a timed `EmuCommand` sequence on the stage's sample clock (load steps,
//!   grid events, injected faults), as `vscd --emulate` plays its sequence;
//! - optional bus impairments ([`vsc_bus::impair`]) on either end;
//! - reset commands to the loop at given sample numbers;
//! - a tap on the stage side that logs every Duty frame the stage received,
//!   with the number of Samples it had sent by then, and the true plant
//!   extremes.
//!
//! Test tooling: it allocates freely (never on the daemon's RT thread).

#![allow(dead_code)]

use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ringbuf::traits::{Consumer, Producer};
use vsc_bus::impair::{ImpairControl, Impaired};
use vsc_bus::{Bus, BusError, Frame, LoopbackBus, RxFrame};
use vsc_control::Controller;
use vsc_emu::sequence::{SeqEvent, Sequencer, StageSide};
use vsc_emu::{EmuClock, EmuConfig, EmuStats, Emulator};
use vsc_plant::Load;
use vsc_proto::{CanBase, DaemonState, Duty, EmuCommand, EmuFault, Faults, Message, MsgKind};
use vscd::config::Settings;
use vscd::r#loop::{Event, Live, LoopOutcome, Queues, RtLoop, Taps, TickRecord};
use vscd::rt::Clock;
use vscd::supervisor::Command;

/// The paper's 960 W load at 400 V.
pub const LOAD_OHM: f64 = 166.67;

/// A Duty frame as the stage received it.
#[derive(Clone, Copy, Debug)]
pub struct SeenDuty {
    /// Samples frames the stage had sent when it arrived.
    pub after_samples: u64,
    /// When it arrived \[ns, CLOCK_MONOTONIC\].
    pub t_ns: u64,
    /// The frame's content.
    pub duty: Duty,
}

/// What a run showed.
#[derive(Debug)]
pub struct Observed {
    /// The daemon's per-tick records.
    pub records: Vec<TickRecord>,
    /// The supervisor's transitions.
    pub events: Vec<Event>,
    /// The loop's statistics.
    pub outcome: LoopOutcome,
    /// The emulator's counters.
    pub emu: EmuStats,
    /// Every Duty the stage received, in order.
    pub duties: Vec<SeenDuty>,
    /// Largest true bus voltage of the plant \[V\].
    pub plant_max_vo: f64,
    /// Largest true |i_s| of the plant \[A\].
    pub plant_max_is: f64,
    /// Wall time of the run.
    pub wall: Duration,
}

impl Observed {
    /// The first transition into Fault.
    pub fn first_trip(&self) -> Option<&Event> {
        self.events
            .iter()
            .find(|e| e.transition.to == DaemonState::Fault && e.transition.from != e.transition.to)
    }

    /// Sample number (0-based, the daemon's) of the first trip.
    pub fn trip_sample(&self) -> Option<u64> {
        self.first_trip().map(|e| e.seq)
    }

    /// The faults the first trip latched.
    pub fn trip_faults(&self) -> Faults {
        self.first_trip()
            .map_or(Faults::NONE, |e| e.transition.cause.faults())
    }

    /// Duty frames with PWM enabled that the stage received after the
    /// daemon's Samples number `seq` had been sent (the answer to `seq`
    /// itself included).
    pub fn enabled_after(&self, seq: u64) -> usize {
        self.duties
            .iter()
            .filter(|d| d.after_samples > seq && d.duty.pwm_enable)
            .count()
    }

    /// Duty frames with PWM enabled that the stage received after the
    /// first trip's time (the trip's own tick included: its Duty is sent
    /// after the transition is stamped).
    pub fn enabled_after_trip_time(&self) -> usize {
        let Some(t) = self.first_trip().map(|e| e.t_ns) else {
            return 0;
        };
        self.duties
            .iter()
            .filter(|d| d.t_ns > t && d.duty.pwm_enable)
            .count()
    }

    /// State after the run's last tick.
    pub fn final_state(&self) -> DaemonState {
        self.outcome.state_at_stop
    }

    /// Bus voltage range the daemon saw in state `state` from sample `from`.
    pub fn vo_range(&self, from: u64) -> (f64, f64) {
        self.records
            .iter()
            .filter(|r| r.seq >= from)
            .fold((f64::MAX, f64::MIN), |(lo, hi), r| {
                (lo.min(r.v_o), hi.max(r.v_o))
            })
    }
}

/// A lockstep run to set up.
pub struct Lockstep {
    /// The daemon's configuration.
    pub settings: Settings,
    /// The stage's command sequence (each command is the whole stage state).
    pub events: Vec<SeqEvent>,
    /// Plant time to run \[s\].
    pub duration_s: f64,
    /// The daemon's CAN timeout \[ns, wall\].
    pub can_timeout_ns: u64,
    /// The stage's PWM watchdog \[ns\].
    pub pwm_timeout_ns: u64,
    /// The stage's wall-clock wait for each answer \[ns\]; `None`: 2 s when
    /// nothing is impaired (every sample is answered, so the wait only
    /// absorbs this machine's stalls and the run is the same on a loaded
    /// machine), else 2 ms (a dropped frame costs the stage that long). The
    /// wait is extended while the daemon has not yet taken and answered a
    /// frame the stage sent (see `Owed`), so a loaded machine does not turn
    /// late answers into lost ones.
    pub answer_wait_ns: Option<u64>,
    /// Impairment of what the stage sends (Samples, StageStatus).
    pub stage_impair: Option<Arc<ImpairControl>>,
    /// Impairment of what the daemon sends (Duty, DaemonStatus).
    pub daemon_impair: Option<Arc<ImpairControl>>,
    /// Reset commands, pushed once the daemon has seen this many samples.
    pub resets_at: Vec<u64>,
    /// Commands (e.g. a remote `Command::Apply`), each pushed once the
    /// daemon has seen this many samples: (sample, command).
    pub commands_at: Vec<(u64, Command)>,
    /// Impairments switched at given stage sample numbers: (sample, action).
    pub impair_at: Vec<(u64, ImpairAction)>,
}

/// A change of an impairment during the run.
#[derive(Clone, Copy, Debug)]
pub enum ImpairAction {
    /// Freeze the stage's transmissions (nothing sent) for this wall time.
    FreezeStageFor(Duration),
    /// Set the daemon-side drop probability \[ppm\].
    DaemonDropPpm(u32),
    /// Set the stage-side CRC corruption probability \[ppm\].
    StageCorruptPpm(u32),
    /// Set the stage-side delay \[ns\].
    StageDelayNs(u64),
    /// Make every send of the daemon block this long \[ns\] (a stalled RT
    /// thread: each tick then overruns its period), from its answer to the
    /// first input the stage sends after the count (never to one before,
    /// however the threads are scheduled).
    DaemonStallNs(u64),
}

/// The embedded default (design example 2, improved scheme) on the normal
/// scheduler, deadline faults off (a shared box is not a real-time one).
pub fn settings(file: Option<&str>) -> Settings {
    let mut s = match file {
        None => vscd::config::example2().expect("embedded default is valid"),
        Some(name) => {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../config")
                .join(name);
            vscd::config::load(Some(&path)).expect("example config is valid")
        }
    };
    s.file.rt.priority = None;
    s.file.rt.mlockall = false;
    s.file.rt.overrun_limit = 0;
    s
}

impl Lockstep {
    /// `settings` for `duration_s` of plant time, no events, long timeouts.
    pub fn new(settings: Settings, duration_s: f64) -> Self {
        Self {
            settings,
            events: Vec::new(),
            duration_s,
            can_timeout_ns: 2_000_000_000,
            pwm_timeout_ns: 2_000_000_000,
            answer_wait_ns: None,
            stage_impair: None,
            daemon_impair: None,
            resets_at: Vec::new(),
            commands_at: Vec::new(),
            impair_at: Vec::new(),
        }
    }

    /// Adds a command at plant time `t_s`.
    pub fn at(mut self, t_s: f64, command: EmuCommand) -> Self {
        self.events.push(SeqEvent { t_s, command });
        self
    }

    /// Runs it (one run at a time in a test binary: the wall-clock CAN
    /// timeouts must not see another run's load).
    pub fn run(self) -> Observed {
        static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
        let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let settings = self.settings;
        let f = &settings.file;
        let base = settings.base;
        // The sequencer's (and `impair_at`'s) axis: Samples (full) or
        // StageReports (split, one per outer period).
        let split = f.rig.topology == vsc_config::Topology::Split;
        let dt = settings.loop_period_ns() as f64 * 1e-9;
        let mut cfg = vscd::session::loop_config(&settings, Some(self.can_timeout_ns));
        cfg.timing = vsc_config::daemon::Timing::Sample;
        let ctl = Controller::new(&f.rig.controller).expect("controller");
        let stop = Arc::new(AtomicBool::new(false));
        let seq = Sequencer::new(self.events, dt, self.duration_s, Arc::clone(&stop));

        let (daemon_end, stage_end) = LoopbackBus::pair(4096);
        let mut emu_cfg = EmuConfig::new(f.rig.plant);
        emu_cfg.vo0_v = f.daemon.vo_init_v;
        emu_cfg.load = Load::Open;
        emu_cfg.base = base;
        emu_cfg.clock = EmuClock::Lockstep;
        emu_cfg.pwm_timeout_ns = self.pwm_timeout_ns;
        if split {
            // The stage firmware's reference watchdog is the PWM watchdog.
            let c = &f.rig.controller;
            let mut p = vsc_stage::StageParams::new(c.inner(), c.voltage_divider)
                .with_ref_timeout_s(self.pwm_timeout_ns as f64 * 1e-9)
                .expect("the harness's PWM timeout is a valid watchdog");
            p.i_trip_a = f.protect.i_max_a;
            emu_cfg.topology = vsc_emu::Topology::Split(p);
        }
        let mut emulator = Emulator::new(&emu_cfg).expect("emulator");
        let unimpaired = self.stage_impair.is_none()
            && self.daemon_impair.is_none()
            && self.impair_at.is_empty();
        emulator.set_answer_wait_ns(self.answer_wait_ns.unwrap_or(if unimpaired {
            2_000_000_000
        } else {
            2_000_000
        }));

        let stage_ctl = self.stage_impair.unwrap_or_default();
        let daemon_ctl = self.daemon_impair.unwrap_or_default();
        let duties = Arc::new(Mutex::new(Vec::with_capacity(1 << 20)));
        let extremes = Arc::new(Mutex::new((0.0f64, 0.0f64)));
        let sent = Arc::new(std::sync::atomic::AtomicU64::new(0));
        // Full topology: commands and resets act after exactly the sample
        // they are due at (see `Tap::gate`); the split topology's seq counts
        // ticks, not reports, and keeps the looser timing.
        let mut due: Vec<(u64, Command)> = self
            .resets_at
            .iter()
            .map(|&s| (s, Command::ResetFault))
            .chain(self.commands_at)
            .collect();
        due.sort_by_key(|r| r.0);
        let gate_for = |next: Option<&(u64, Command)>| match next {
            Some(&(s, _)) if !split => s + 1,
            _ => u64::MAX,
        };
        // Impairments act when the stage has sent exactly their count.
        let mut actions = self.impair_at;
        actions.sort_by_key(|a| a.0);
        let gate_at = |ri: usize, ai: usize| {
            gate_for(due.get(ri)).min(actions.get(ai).map_or(u64::MAX, |a| a.0))
        };
        let gate = Arc::new(std::sync::atomic::AtomicU64::new(gate_at(0, 0)));
        let gate_timeouts = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let input_id = base.id(if split {
            MsgKind::StageReport
        } else {
            MsgKind::Samples
        });
        let owed = Arc::new(Owed::default());
        let stall = Arc::new(Stall::default());
        let emu_stop = Arc::new(AtomicBool::new(false));
        let tap = Tap {
            inner: Impaired::new(
                Passing {
                    inner: stage_end,
                    input_id,
                    owed: Arc::clone(&owed),
                },
                Arc::clone(&stage_ctl),
                0x5EED_0001,
                4096,
            ),
            base,
            sent: Arc::clone(&sent),
            duties: Arc::clone(&duties),
            gate: Arc::clone(&gate),
            gate_timeouts: Arc::clone(&gate_timeouts),
            owed: Arc::clone(&owed),
            stall: Arc::clone(&stall),
            stop: Arc::clone(&emu_stop),
        };
        let emu_stop2 = Arc::clone(&emu_stop);
        let ext2 = Arc::clone(&extremes);
        let stage = std::thread::spawn(move || {
            let side = StageSide::new(tap, base, seq);
            let mut side = if split {
                side.counting(MsgKind::StageReport)
            } else {
                side
            };
            // One period at a time, so the plant's true extremes are seen.
            let mut r = Ok(emulator.stats());
            while !emu_stop2.load(Relaxed) {
                r = emulator.run_periods(&mut side, &emu_stop2, 1);
                let p = emulator.plant().sample();
                let mut e = ext2.lock().expect("not poisoned");
                e.0 = e.0.max(p.v_o);
                e.1 = e.1.max(p.i_s.abs());
                drop(e);
                if r.is_err() {
                    break;
                }
            }
            (r, emulator.stats())
        });

        let daemon_bus = Stalling {
            inner: Impaired::new(daemon_end, Arc::clone(&daemon_ctl), 0x5EED_0002, 4096),
            stall: Arc::clone(&stall),
            input_id,
            owed: Arc::clone(&owed),
            received: 0,
        };
        let live = Arc::new(Live::default());
        let (queues, taps) = Queues::new(1 << 21, 1024, 16);
        let Taps {
            records: mut rec,
            events: mut ev,
            commands: mut cmd,
            ..
        } = taps;
        let live_rt = Arc::clone(&live);
        let stop_rt = Arc::clone(&stop);
        let t0 = Instant::now();
        let rt = std::thread::spawn(move || {
            RtLoop::new(daemon_bus, ctl, cfg, queues, live_rt, Clock::new()).run(&stop_rt)
        });
        let (mut ri, mut ai) = (0, 0);
        let mut thaw_at: Option<Instant> = None;
        let mut records = Vec::new();
        let mut events = Vec::new();
        while !rt.is_finished() {
            let seen = live.seq.load(Relaxed);
            while ri < due.len() && seen >= due[ri].0 {
                cmd.try_push(due[ri].1).expect("room");
                ri += 1;
                gate.store(gate_at(ri, ai), std::sync::atomic::Ordering::Release);
            }
            let stage_sent = sent.load(Relaxed);
            while ai < actions.len() && stage_sent >= actions[ai].0 {
                match actions[ai].1 {
                    ImpairAction::FreezeStageFor(d) => {
                        stage_ctl.set_frozen(true);
                        thaw_at = Some(Instant::now() + d);
                    }
                    ImpairAction::DaemonDropPpm(p) => daemon_ctl.set_drop_ppm(p),
                    ImpairAction::StageCorruptPpm(p) => stage_ctl.set_corrupt_ppm(p),
                    ImpairAction::StageDelayNs(d) => stage_ctl.set_delay_ns(d),
                    ImpairAction::DaemonStallNs(d) => stall.set(d, stage_sent),
                }
                ai += 1;
                gate.store(gate_at(ri, ai), std::sync::atomic::Ordering::Release);
            }
            if thaw_at.is_some_and(|t| Instant::now() >= t) {
                stage_ctl.set_frozen(false);
                thaw_at = None;
            }
            while let Some(r) = rec.try_pop() {
                records.push(r);
            }
            while let Some(e) = ev.try_pop() {
                events.push(e);
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        let outcome = rt.join().expect("RT thread");
        gate.store(u64::MAX, std::sync::atomic::Ordering::Release);
        emu_stop.store(true, Relaxed);
        let (r, emu) = stage.join().expect("stage thread");
        match r {
            Ok(_) | Err(vsc_emu::EmuError::Bus(BusError::Closed)) => {}
            Err(e) => panic!("emulator: {e}"),
        }
        assert_eq!(
            gate_timeouts.load(Relaxed),
            0,
            "the stage waited 10 s at a gate: the daemon never reached a command's seq"
        );
        assert_eq!(
            owed.overdue.load(Relaxed),
            0,
            "the stage waited {OWED_CAP:?} for the daemon to take a frame it was sent"
        );
        while let Some(r) = rec.try_pop() {
            records.push(r);
        }
        while let Some(e) = ev.try_pop() {
            events.push(e);
        }
        let (plant_max_vo, plant_max_is) = *extremes.lock().expect("not poisoned");
        let duties = std::mem::take(&mut *duties.lock().expect("not poisoned"));
        Observed {
            records,
            events,
            outcome,
            emu,
            duties,
            plant_max_vo,
            plant_max_is,
            wall: t0.elapsed(),
        }
    }
}

/// How long the stage waits at most for the daemon to take and answer a
/// frame that reached the bus (a daemon that stopped reading).
const OWED_CAP: Duration = Duration::from_secs(5);

/// Which of the stage's inputs (Samples, or StageReports in the split
/// topology) the daemon still owes a decision on, so that the stage's
/// lockstep wait ends when an answer is known to be lost, not after a
/// wall-clock guess: an answer is owed while a frame that passed the
/// stage's impairments has not been received and finished with by the
/// daemon (it sent after receiving it, or went back to waiting). When
/// nothing is owed and no answer is queued, the answer was dropped (on
/// either side) or the daemon chose not to answer (an E2E reject), and
/// the stage's answer wait only costs its `answer_wait_ns`. On a loaded
/// machine the daemon's answer can take longer than any such wait; before
/// this the stage then moved on and the daemon skipped samples (soak:
/// 53 202 unanswered periods for 23 746 dropped frames, then a PLL trip).
#[derive(Default)]
struct Owed {
    /// Inputs that left the stage's impairment layer onto the bus.
    passed: std::sync::atomic::AtomicU64,
    /// Inputs the daemon has finished with.
    settled: std::sync::atomic::AtomicU64,
    /// Waits that gave up after [`OWED_CAP`].
    overdue: std::sync::atomic::AtomicU64,
}

impl Owed {
    fn owed(&self) -> bool {
        self.passed.load(std::sync::atomic::Ordering::Acquire)
            > self.settled.load(std::sync::atomic::Ordering::Acquire)
    }
}

/// The stage's bus end below its impairments: counts the inputs that reach
/// the bus.
struct Passing<B: Bus> {
    inner: B,
    input_id: u16,
    owed: Arc<Owed>,
}

impl<B: Bus> Bus for Passing<B> {
    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        self.inner.send(f)?;
        if f.id == self.input_id {
            self.owed
                .passed
                .fetch_add(1, std::sync::atomic::Ordering::Release);
        }
        Ok(())
    }

    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        self.inner.recv_until(deadline_ns)
    }

    fn try_recv(&mut self) -> Result<Option<RxFrame>, BusError> {
        self.inner.try_recv()
    }
}

/// An injected stall of the daemon's sends: how long \[ns\] (0: none), and
/// the count of inputs after which it starts (the daemon's answers to
/// inputs up to that count are not stalled).
#[derive(Default)]
struct Stall {
    ns: std::sync::atomic::AtomicU64,
    after_inputs: std::sync::atomic::AtomicU64,
}

impl Stall {
    fn set(&self, ns: u64, after_inputs: u64) {
        self.after_inputs
            .store(after_inputs, std::sync::atomic::Ordering::Release);
        self.ns.store(ns, std::sync::atomic::Ordering::Release);
    }

    fn is_set(&self) -> bool {
        self.ns.load(std::sync::atomic::Ordering::Acquire) > 0
    }

    /// The stall \[ns\] of a send made after `received` inputs.
    fn for_send(&self, received: u64) -> u64 {
        let ns = self.ns.load(std::sync::atomic::Ordering::Acquire);
        let after = self.after_inputs.load(std::sync::atomic::Ordering::Acquire);
        if ns > 0 && received > after { ns } else { 0 }
    }
}

/// The daemon's bus end, whose sends can be made to block (busy-wait, so
/// the stall is at least what was asked on any scheduler), and which tells
/// [`Owed`] what the daemon has received and finished with.
struct Stalling<B: Bus> {
    inner: B,
    stall: Arc<Stall>,
    input_id: u16,
    owed: Arc<Owed>,
    /// Inputs the daemon has received (its thread only).
    received: u64,
}

impl<B: Bus> Stalling<B> {
    fn took(&mut self, r: &Result<Option<RxFrame>, BusError>) {
        if let Ok(Some(rx)) = r
            && rx.frame.id == self.input_id
        {
            self.received += 1;
        }
    }

    /// The daemon is done with everything it has received.
    fn settle(&self) {
        self.owed
            .settled
            .store(self.received, std::sync::atomic::Ordering::Release);
    }
}

impl<B: Bus> Bus for Stalling<B> {
    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        let d = self.stall.for_send(self.received);
        if d > 0 {
            let t0 = vsc_bus::monotonic_ns();
            while vsc_bus::monotonic_ns() - t0 < d {
                std::hint::spin_loop();
            }
        }
        let r = self.inner.send(f);
        // Queued (or dropped) before the stage can see it settled.
        self.settle();
        r
    }

    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        // Back to waiting: whatever it received before is decided.
        self.settle();
        let r = self.inner.recv_until(deadline_ns);
        self.took(&r);
        r
    }

    fn try_recv(&mut self) -> Result<Option<RxFrame>, BusError> {
        let r = self.inner.try_recv();
        self.took(&r);
        r
    }
}

/// The stage's bus end with a log of received Duty frames.
struct Tap<B: Bus> {
    inner: B,
    base: CanBase,
    sent: Arc<std::sync::atomic::AtomicU64>,
    duties: Arc<Mutex<Vec<SeenDuty>>>,
    /// The stage may send this many Samples (reports) and then waits until
    /// the harness raises it: a command due after sample `S` is pushed, and
    /// an impairment due at a count of sent frames applied, while the stage
    /// holds there, so each acts on the same tick in every run, however the
    /// threads are scheduled.
    gate: Arc<std::sync::atomic::AtomicU64>,
    /// Waits on the gate that gave up (a harness that never raised it).
    gate_timeouts: Arc<std::sync::atomic::AtomicU64>,
    /// What the daemon still owes (see [`Owed`]).
    owed: Arc<Owed>,
    /// The daemon's injected send stall: while one is set the stage keeps
    /// its plain answer wait (the stall is what is under test).
    stall: Arc<Stall>,
    /// The emulator's stop.
    stop: Arc<AtomicBool>,
}

impl<B: Bus> Tap<B> {
    fn log(&self, rx: &RxFrame) {
        if rx.frame.id == self.base.id(MsgKind::Duty)
            && let Ok(Message::Duty(d)) = vsc_proto::decode(&rx.frame, self.base)
        {
            self.duties.lock().expect("not poisoned").push(SeenDuty {
                after_samples: self.sent.load(Relaxed),
                t_ns: vsc_bus::monotonic_ns(),
                duty: d,
            });
        }
    }
}

impl<B: Bus> Bus for Tap<B> {
    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        if f.id == self.base.id(MsgKind::Samples) || f.id == self.base.id(MsgKind::StageReport) {
            let n = self.sent.load(Relaxed);
            let t0 = Instant::now();
            while n >= self.gate.load(std::sync::atomic::Ordering::Acquire) {
                if t0.elapsed() > Duration::from_secs(10) {
                    self.gate_timeouts.fetch_add(1, Relaxed);
                    break;
                }
                std::thread::sleep(Duration::from_micros(20));
            }
            self.sent.fetch_add(1, Relaxed);
        }
        self.inner.send(f)
    }

    /// Past `deadline_ns` while the daemon owes a decision on an input
    /// (see [`Owed`]), keeps waiting for it, up to [`OWED_CAP`].
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        let t0 = Instant::now();
        let mut until = deadline_ns;
        loop {
            // Read before receiving: once settled, its answer (if it got
            // through) is already queued.
            let owed = self.owed.owed();
            if let Some(rx) = self.inner.recv_until(until)? {
                self.log(&rx);
                return Ok(Some(rx));
            }
            if !owed || self.stall.is_set() || self.stop.load(Relaxed) {
                return Ok(None);
            }
            if t0.elapsed() > OWED_CAP {
                self.owed.overdue.fetch_add(1, Relaxed);
                return Ok(None);
            }
            until = vsc_bus::monotonic_ns() + 100_000;
        }
    }

    fn try_recv(&mut self) -> Result<Option<RxFrame>, BusError> {
        let r = self.inner.try_recv()?;
        if let Some(rx) = &r {
            self.log(rx);
        }
        Ok(r)
    }
}

/// The stage state with the paper's load connected (or not).
pub fn stage(load: bool) -> EmuCommand {
    EmuCommand {
        load_connect: load,
        load_resistance: LOAD_OHM,
        ..EmuCommand::default()
    }
}

/// `stage(load)` with an injected fault.
pub fn inject(load: bool, fault: EmuFault, param: u16) -> EmuCommand {
    EmuCommand {
        fault,
        fault_param: param,
        ..stage(load)
    }
}
