//! The real-time loop, in the configured topology:
//! - full: Samples frame in -> E2E check + decode -> [`Controller::step`] ->
//!   Duty encode -> send, at the base rate (20 kHz); the DC-bus loop runs
//!   inside the controller every Nth tick (the slow rate group, 4 kHz);
//! - split: StageReport frame in (the stage runs the PLL and the current
//!   loop) -> E2E check + decode -> [`OuterLoop::step`] on the reported v_o
//!   and V1 -> Reference (i_p,ref, i_q,ref, enable) encode -> send, at the
//!   outer rate (every tick is a DC-bus loop tick). The supervisor sees what
//!   the stage reports: v_o, V1, frequency, lock, the peak |i_s| of the
//!   report period, its trip and watchdog flags.
//!
//! Timing modes ([`Timing`]):
//! - `sample`: each fresh Samples frame triggers a tick; its deadlines run
//!   from the frame's receive timestamp. A sample that is already more than
//!   a period old when the thread gets to it is superseded by any newer one
//!   waiting (counted stale), so a stall is skipped, not bunched.
//! - `timer`: the thread wakes at absolute times on the period grid
//!   ([`Pacer`]), drains the socket and ticks on the newest sample: when no
//!   new one has arrived the last is held (a stale tick, counted), so the
//!   controller's discrete time stays the daemon's clock; older samples
//!   superseded in the same period are counted stale too.
//!
//! States and protections are the [`Supervisor`]'s (pure, stepped on every
//! tick after the controller): Init -> WaitGrid -> Ramp -> Run, and Fault,
//! latched until a [`Command::ResetFault`]. The loop adds what only it can
//! see: the CAN timeout (no fresh sample for `can_timeout_periods`, checked
//! on every wake-up, not only on ticks) and bus-off. A tick whose sample
//! trips a protection already sends PWM off. On entry to Fault, and on
//! stop, the loop sends PWM-off Duty frames at least once per period for
//! `safe_hold_ns`, whether samples arrive or not; on stop it keeps answering
//! samples (PWM off) for that time, then sends a `shutdown` DaemonStatus.
//!
//! Commands arrive through an SPSC ring and are applied at a voltage-loop
//! tick boundary (before the tick whose DC-bus loop runs).
//!
//! RT rules, after [`RtLoop::new`]: no allocation, no locks, no formatting
//! or logging, no syscalls but the bus and the clock. Records and
//! transitions go to preallocated SPSC rings (`ringbuf`) drained by a
//! non-RT thread; the live figures are relaxed atomics in [`Live`].

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering::Relaxed};

use ringbuf::traits::{Consumer, Producer};
use ringbuf::{HeapCons, HeapProd};
use vsc_bus::{Bus, BusError, RxFrame};
use vsc_control::Controller;
use vsc_proto::{
    CanBase, Counter, DaemonState, DaemonStatus, Duty, E2eConfig, E2eReceiver, E2eStatus, Faults,
    Message, MsgKind, Reference, decode, encode,
};

use crate::rt::Clock;
/// One tick's record (fixed size, `Copy`), what the RT loop hands over.
pub use vsc_proto::TickRecord;
use vsc_tick::deadline::{DeadlineMonitor, Group, Pacer, TickTimes};
use vsc_tick::params::{Timing, Topology};
use vsc_tick::supervisor::{Command, Limits, Supervisor, Transition};
use vsc_tick::tick::{Answer, Input, Tick};

/// A supervisor transition with the loop's time and sample number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Event {
    /// When \[ns, CLOCK_MONOTONIC\].
    pub t_ns: u64,
    /// Sample sequence number at the time.
    pub seq: u64,
    /// What happened.
    pub transition: Transition,
}

/// The RT loop's ends of its queues.
pub struct Queues {
    /// Per-tick records out.
    pub records: HeapProd<TickRecord>,
    /// Supervisor transitions out.
    pub events: HeapProd<Event>,
    /// Commands in.
    pub commands: HeapCons<Command>,
}

/// The other (non-RT) ends of the loop's queues.
pub struct Taps {
    /// Per-tick records.
    pub records: HeapCons<TickRecord>,
    /// Supervisor transitions.
    pub events: HeapCons<Event>,
    /// Commands to the loop.
    pub commands: HeapProd<Command>,
}

impl Queues {
    /// Allocates the rings (capacities in items).
    pub fn new(records: usize, events: usize, commands: usize) -> (Queues, Taps) {
        use ringbuf::HeapRb;
        use ringbuf::traits::Split;
        let (rp, rc) = HeapRb::<TickRecord>::new(records).split();
        let (ep, ec) = HeapRb::<Event>::new(events).split();
        let (cp, cc) = HeapRb::<Command>::new(commands).split();
        (
            Queues {
                records: rp,
                events: ep,
                commands: cc,
            },
            Taps {
                records: rc,
                events: ec,
                commands: cp,
            },
        )
    }
}

/// Live figures for the status line: written by the RT thread with relaxed
/// stores, read by anyone.
#[derive(Debug, Default)]
pub struct Live {
    /// Ticks run.
    pub ticks: AtomicU64,
    /// Loop iterations (ticks and waits): advances while the RT thread is
    /// alive, with or without samples (the systemd watchdog follows it).
    pub heartbeat: AtomicU64,
    /// Latest sample receive time \[ns\].
    pub t_ns: AtomicU64,
    /// Latest sample sequence number.
    pub seq: AtomicU64,
    /// Bus voltage averaged over ~10 ms (f64 bits).
    pub vo_avg: AtomicU64,
    /// i_p,ref (f64 bits).
    pub ip_ref: AtomicU64,
    /// Daemon state (wire value).
    pub state: AtomicU8,
    /// Largest response time so far \[ns\].
    pub response_max_ns: AtomicU64,
    /// Largest wake latency so far \[ns\].
    pub wake_max_ns: AtomicU64,
    /// Overrunning ticks.
    pub overruns: AtomicU64,
    /// Periods skipped after overruns.
    pub missed_periods: AtomicU64,
    /// Largest execution time so far \[ns\].
    pub exec_max_ns: AtomicU64,
    /// Transitions lost because the event ring was full.
    pub events_dropped: AtomicU64,
    /// Stale samples.
    pub stale: AtomicU64,
    /// Records lost because the ring was full.
    pub records_dropped: AtomicU64,
    /// E2E-rejected or undecodable frames.
    pub rx_errors: AtomicU64,
    /// Bus errors on send or receive.
    pub bus_errors: AtomicU64,
    /// Active faults (bits of [`Faults`]).
    pub faults: AtomicU64,
}

impl Live {
    /// f64 from its bits.
    pub fn f(a: &AtomicU64) -> f64 {
        f64::from_bits(a.load(Relaxed))
    }

    /// The state.
    pub fn state(&self) -> DaemonState {
        DaemonState::from_raw(self.state.load(Relaxed)).unwrap_or_default()
    }
}

/// Settings of the loop.
#[derive(Clone, Copy, Debug)]
pub struct LoopConfig {
    /// CAN id base.
    pub base: CanBase,
    /// Pacing.
    pub timing: Timing,
    /// Sampling period \[ns\].
    pub period_ns: u64,
    /// Longest gap between fresh samples before a CAN timeout \[ns\].
    pub timeout_ns: u64,
    /// Consecutive overrunning ticks that make a fault (0 = never).
    pub overrun_limit: u32,
    /// Largest accepted alive-counter jump (1 = no sample may be lost).
    pub max_delta: u8,
    /// Voltage-loop divider (which ticks are in the slow group).
    pub voltage_divider: u32,
    /// Grid nominal frequency \[Hz\] (for the status average window).
    pub grid_freq_hz: f64,
    /// Supervisor thresholds.
    pub limits: Limits,
    /// PWM-off hold after a trip and on stop \[ns\].
    pub safe_hold_ns: u64,
    /// Where the loops run; in split mode `period_ns` is the outer period
    /// and `voltage_divider` 1.
    pub topology: Topology,
}

/// Why the loop ended abnormally.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LoopError {
    /// The bus failed for good.
    #[error("CAN bus failed: {0}")]
    Bus(BusError),
}

/// What the loop leaves behind when it stops.
#[derive(Clone, Debug)]
pub struct LoopOutcome {
    /// Deadline statistics.
    pub monitor: Box<DeadlineMonitor>,
    /// Ticks run.
    pub ticks: u64,
    /// E2E receiver counters of the Samples stream.
    pub e2e: vsc_proto::E2eCounters,
    /// Frames that failed to decode after passing E2E.
    pub decode_errors: u64,
    /// Bus errors (send or receive).
    pub bus_errors: u64,
    /// Error frames the CAN controller reported (SocketCAN error filter).
    pub error_frames: u64,
    /// Records lost (ring full).
    pub records_dropped: u64,
    /// Faults seen during the run (union).
    pub faults_seen: Faults,
    /// Latched faults when the stop came.
    pub latched_at_stop: Faults,
    /// State when the stop came (what the run was doing).
    pub state_at_stop: DaemonState,
    /// State after the safe stop (`Shutdown`).
    pub state_after_stop: DaemonState,
    /// PWM enabled in the last Duty / Reference sent before the stop came.
    pub pwm_before_stop: bool,
    /// PWM enabled in the last Duty / Reference sent (the safe stop's
    /// last frame is PWM off, unless the bus failed first).
    pub pwm_at_stop: bool,
    /// Transitions lost because the event ring was full.
    pub events_dropped: u64,
    /// PWM-off Duty frames sent by the safe-state hold (outside ticks).
    pub hold_frames: u64,
    /// Parameter updates applied (`Command::Apply`).
    pub updates_applied: u64,
    /// The bus error that ended the loop, if one did.
    pub error: Option<LoopError>,
}

/// Period of the DaemonStatus heartbeat \[ns\] (100 Hz).
pub const STATUS_PERIOD_NS: u64 = 10_000_000;

/// Consecutive bus errors after which the loop gives up (a closed peer is
/// immediate).
const MAX_BUS_ERRORS_IN_A_ROW: u32 = 1000;

/// The loop's state; everything is allocated in [`RtLoop::new`].
pub struct RtLoop<B: Bus> {
    bus: B,
    /// Controller + supervisor + deadline accounting.
    tick: Tick,
    cfg: LoopConfig,
    clock: Clock,
    e2e: E2eReceiver,
    rec: HeapProd<TickRecord>,
    events: HeapProd<Event>,
    commands: HeapCons<Command>,
    live: Arc<Live>,
    faults_seen: Faults,
    events_dropped: u64,
    hold_until_ns: u64,
    next_hold_ns: u64,
    hold_frames: u64,
    /// PWM enable of the last Duty / Reference the bus took.
    pwm_sent: bool,
    seq: u64,
    started: bool,
    last_counter: Counter,
    tx_duty: Counter,
    tx_status: Counter,
    next_status_ns: u64,
    vo_avg: f64,
    avg_alpha: f64,
    decode_errors: u64,
    bus_errors: u64,
    bus_errors_in_a_row: u32,
    records_dropped: u64,
    newest: Option<(RxFrame, Input)>,
    pacer: Option<Pacer>,
    held: Option<(RxFrame, Input)>,
    /// The frame kind that triggers a tick.
    input_kind: MsgKind,
}

impl<B: Bus> RtLoop<B> {
    /// Builds the loop (allocates the monitor; nothing after this does). In
    /// the split topology the DC-bus loop is built from `ctl`'s parameters
    /// (the design, Vo_ref, Q_ref, limits) and `ctl` itself does not run.
    pub fn new(
        bus: B,
        ctl: Controller,
        cfg: LoopConfig,
        queues: Queues,
        live: Arc<Live>,
        clock: Clock,
    ) -> Self {
        let e2e_cfg = E2eConfig::new(cfg.max_delta.clamp(1, 14), cfg.timeout_ns.max(1))
            .unwrap_or_else(|_| unreachable!("max_delta clamped to 1..=14, timeout > 0"));
        let now = clock.now_ns();
        let period_s = cfg.period_ns as f64 * 1e-9;
        // ~ a half grid cycle time constant, like the summary's moving average.
        let tau = 0.5 / cfg.grid_freq_hz.max(1.0);
        let input_kind = match cfg.topology {
            Topology::Full => MsgKind::Samples,
            Topology::Split => MsgKind::StageReport,
        };
        Self {
            bus,
            tick: Tick::new(
                ctl,
                cfg.limits,
                cfg.topology,
                cfg.voltage_divider,
                cfg.period_ns,
            ),
            cfg,
            clock,
            e2e: E2eReceiver::new(input_kind, e2e_cfg, now),
            rec: queues.records,
            events: queues.events,
            commands: queues.commands,
            live,
            faults_seen: Faults::NONE,
            events_dropped: 0,
            hold_until_ns: 0,
            next_hold_ns: 0,
            hold_frames: 0,
            pwm_sent: false,
            seq: 0,
            started: false,
            last_counter: Counter::ZERO,
            tx_duty: Counter::ZERO,
            tx_status: Counter::ZERO,
            next_status_ns: now,
            vo_avg: 0.0,
            avg_alpha: (period_s / tau).min(1.0),
            decode_errors: 0,
            bus_errors: 0,
            bus_errors_in_a_row: 0,
            records_dropped: 0,
            newest: None,
            pacer: None,
            held: None,
            input_kind,
        }
    }

    /// The controller (for inspection in tests).
    pub fn controller(&self) -> &Controller {
        self.tick.controller()
    }

    /// Runs until `stop` is set or the bus fails; then holds the safe state
    /// (see the module documentation) and returns the statistics.
    pub fn run(mut self, stop: &AtomicBool) -> LoopOutcome {
        self.publish_state();
        let error = match self.cfg.timing {
            Timing::Sample => self.run_sample(stop),
            Timing::Timer => self.run_timer(stop),
        };
        let state_at_stop = self.tick.state();
        let latched_at_stop = self.tick.latched();
        let pwm_before_stop = self.pwm_sent;
        self.shutdown(error.is_none());
        LoopOutcome {
            latched_at_stop,
            state_at_stop,
            state_after_stop: self.tick.state(),
            pwm_before_stop,
            pwm_at_stop: self.pwm_sent,
            events_dropped: self.events_dropped,
            hold_frames: self.hold_frames,
            updates_applied: self.tick.updates_applied(),
            monitor: Box::new(self.tick.monitor().clone()),
            ticks: self.tick.ticks(),
            e2e: *self.e2e.counters(),
            decode_errors: self.decode_errors,
            bus_errors: self.bus_errors,
            error_frames: self.bus.error_frames(),
            records_dropped: self.records_dropped,
            faults_seen: self.faults_seen,
            error,
        }
    }

    /// Runs until `n` more control ticks have run (or `stop`, or a bus
    /// failure), in the configured timing mode; returns the ticks run. For
    /// tests and benchmarks that look at the loop between ticks.
    pub fn run_ticks(&mut self, n: u64, stop: &AtomicBool) -> u64 {
        let start = self.tick.ticks();
        while self.tick.ticks() - start < n && !stop.load(Relaxed) {
            let r = match self.cfg.timing {
                Timing::Sample => self.sample_step(),
                Timing::Timer => self.timer_step(),
            };
            if r.is_err() {
                break;
            }
        }
        self.tick.ticks() - start
    }

    /// The live figures this loop publishes.
    pub fn live(&self) -> &Arc<Live> {
        &self.live
    }

    /// The deadline monitor so far.
    pub fn monitor(&self) -> &DeadlineMonitor {
        self.tick.monitor()
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        self.tick.supervisor()
    }

    fn run_sample(&mut self, stop: &AtomicBool) -> Option<LoopError> {
        while !stop.load(Relaxed) {
            if let Err(e) = self.sample_step() {
                return Some(e);
            }
        }
        None
    }

    /// Waits (at most 1 ms, so `stop` is seen) for a frame; ticks on a fresh sample.
    fn sample_step(&mut self) -> Result<(), LoopError> {
        self.live.heartbeat.fetch_add(1, Relaxed);
        let now = self.clock.now_ns();
        let mut wait = self.cfg.timeout_ns.min(1_000_000);
        if now < self.hold_until_ns {
            wait = wait.min(self.cfg.period_ns);
        }
        match self.bus.recv_until(now + wait) {
            Ok(Some(rx)) => {
                self.bus_ok();
                self.on_frame(rx);
                if let Some((mut rx, mut s)) = self.newest.take() {
                    let start = self.clock.now_ns();
                    if start.saturating_sub(rx.t_rx_ns) > self.cfg.period_ns {
                        // Late already: use the newest waiting sample instead.
                        self.drain();
                        if let Some(newer) = self.newest.take() {
                            self.tick.monitor_mut().stale(1);
                            (rx, s) = newer;
                        }
                    }
                    let t = self.tick(&rx, &s, rx.t_rx_ns, start);
                    let missed = self.tick.monitor().missed_in_sample_mode(&t);
                    self.account(&t, missed);
                }
            }
            Ok(None) => {}
            Err(e) => self.bus_err(e)?,
        }
        self.check_timeout();
        self.service_periodic();
        Ok(())
    }

    fn run_timer(&mut self, stop: &AtomicBool) -> Option<LoopError> {
        while !stop.load(Relaxed) {
            if let Err(e) = self.timer_step() {
                return Some(e);
            }
        }
        None
    }

    /// Sleeps to the next period boundary, drains the bus and ticks on the
    /// newest fresh sample (or counts a stale tick).
    fn timer_step(&mut self) -> Result<(), LoopError> {
        self.live.heartbeat.fetch_add(1, Relaxed);
        let period = self.cfg.period_ns;
        let mut pacer = match self.pacer {
            Some(p) => p,
            None => Pacer::new(self.clock.now_ns() + period, period),
        };
        let due = pacer.next_ns();
        self.clock.sleep_until(due);
        let start = self.clock.now_ns();
        let drained = self.drain_checked();
        let fresh = self.newest.take();
        if fresh.is_none() && self.started {
            // No new sample this period: the controller still runs on its
            // clock, on the newest sample it has (held).
            self.tick.monitor_mut().stale(1);
            self.live
                .stale
                .store(self.tick.monitor().stale_samples, Relaxed);
        }
        match fresh.or(self.held) {
            Some((rx, s)) => {
                self.held = Some((rx, s));
                let t = self.tick(&rx, &s, due, start);
                let missed = pacer.advance(t.end_ns);
                self.account(&t, missed);
            }
            None => {
                pacer.advance(self.clock.now_ns());
            }
        }
        self.pacer = Some(pacer);
        self.check_timeout();
        self.service_periodic();
        drained
    }

    /// Receives everything waiting, keeping the newest fresh sample.
    fn drain(&mut self) {
        let _ = self.drain_checked();
    }

    fn drain_checked(&mut self) -> Result<(), LoopError> {
        loop {
            match self.bus.try_recv() {
                Ok(Some(rx)) => {
                    self.bus_ok();
                    if self.newest.is_some() && self.is_input(&rx) {
                        // The previous fresh one is superseded.
                        self.tick.monitor_mut().stale(1);
                    }
                    self.on_frame(rx);
                }
                Ok(None) => return Ok(()),
                Err(e) => return self.bus_err(e),
            }
        }
    }

    /// E2E check and decode; a fresh sample becomes `self.newest`.
    fn on_frame(&mut self, rx: RxFrame) {
        if !self.is_input(&rx) {
            // StageStatus and others: not used by the loop (yet); the
            // supervisor side would read them.
            return;
        }
        let status = self.e2e.check(&rx.frame, rx.t_rx_ns);
        if !status.is_usable() {
            self.live.rx_errors.fetch_add(1, Relaxed);
            let total = self.e2e.counters().errors();
            if let Some(t) = self.tick.rx_errors(total) {
                self.on_transition(t);
            }
            return;
        }
        let s = match decode(&rx.frame, self.cfg.base) {
            Ok(Message::Samples(s)) if !self.tick.is_split() => Input::Samples(s),
            Ok(Message::StageReport(r)) if self.tick.is_split() => Input::Report(r),
            _ => {
                self.decode_errors += 1;
                self.live.rx_errors.fetch_add(1, Relaxed);
                return;
            }
        };
        // A usable status: the E2E check has read this frame's counter.
        let counter = self.e2e.last_counter().unwrap_or(Counter::ZERO);
        match status {
            E2eStatus::Initial if !self.started => self.seq = 0,
            _ => self.seq += u64::from(counter.delta_from(self.last_counter).max(1)),
        }
        self.started = true;
        self.last_counter = counter;
        self.newest = Some((rx, s));
    }

    /// One control tick on `input`; `due` is when it should have started.
    fn tick(&mut self, rx: &RxFrame, input: &Input, due: u64, start: u64) -> TickTimes {
        if self.tick.at_voltage_boundary() {
            // A voltage-loop tick boundary: commands act here.
            while let Some(c) = self.commands.try_pop() {
                if let Some(t) = self.tick.command(c) {
                    self.on_transition(t);
                }
            }
        }
        let step = self.tick.step(input, self.e2e.counters().errors());
        if let Some(t) = step.transition {
            self.on_transition(t);
        }
        let mut rec = step.record;
        let pwm = step.answer.pwm();
        // `rx` is the newest usable input (fresh, or held with none newer):
        // its counter is the one `on_frame` kept.
        let counter = self.last_counter;
        let f = match step.answer {
            Answer::Duty(d) => encode(&d.to_wire(counter), self.tx_duty, self.cfg.base).frame,
            Answer::Reference {
                ip_ref,
                iq_ref,
                enable,
            } => {
                let r = Reference {
                    report_counter: counter,
                    ip_ref,
                    iq_ref,
                    enable,
                };
                encode(&r, self.tx_duty, self.cfg.base).frame
            }
        };
        self.tx_duty = self.tx_duty.next();
        match self.bus.send(&f) {
            Ok(()) => {
                self.pwm_sent = pwm;
                self.bus_ok();
            }
            Err(e) => {
                let _ = self.bus_err(e);
            }
        }
        let sent = self.clock.now_ns();
        // The hold only fills periods without a tick's answer.
        self.next_hold_ns = sent.saturating_add(self.cfg.period_ns);
        rec.seq = self.seq;
        rec.t_ns = rx.t_rx_ns;
        let ticks = self.tick.ticks();

        let v_o = input.v_o();
        self.vo_avg = if ticks == 1 {
            v_o
        } else {
            self.vo_avg + self.avg_alpha * (v_o - self.vo_avg)
        };
        let l = &self.live;
        l.ticks.store(ticks, Relaxed);
        l.t_ns.store(rx.t_rx_ns, Relaxed);
        l.seq.store(self.seq, Relaxed);
        l.vo_avg.store(self.vo_avg.to_bits(), Relaxed);
        l.ip_ref.store(rec.ip_ref.to_bits(), Relaxed);
        let times = TickTimes {
            due_ns: due,
            start_ns: start,
            t_rx_ns: rx.t_rx_ns,
            sent_ns: sent,
            end_ns: self.clock.now_ns(),
        };
        // The timings travel with the record: the histograms and
        // percentiles are the non-RT side's work.
        let sat = |ns: u64| u32::try_from(ns).unwrap_or(u32::MAX);
        rec.wake_ns = sat(times.wake_ns());
        rec.exec_ns = sat(times.exec_ns());
        rec.response_ns = sat(times.response_ns());
        if self.tick.state() != DaemonState::Shutdown && self.rec.try_push(rec).is_err() {
            self.records_dropped += 1;
            self.live
                .records_dropped
                .store(self.records_dropped, Relaxed);
        }
        times
    }

    fn account(&mut self, t: &TickTimes, missed: u64) {
        self.tick.account(t, missed);
        let m = self.tick.monitor();
        let base = m.group(Group::Base);
        let l = &self.live;
        l.response_max_ns.store(base.response.max_ns, Relaxed);
        l.wake_max_ns.store(base.wake.max_ns, Relaxed);
        l.overruns.store(base.overruns, Relaxed);
        l.missed_periods.store(base.missed_periods, Relaxed);
        l.exec_max_ns.store(base.exec.max_ns, Relaxed);
        l.stale.store(m.stale_samples, Relaxed);
    }

    fn check_timeout(&mut self) {
        if !self.started {
            return;
        }
        let now = self.clock.now_ns();
        if self.e2e.check_timeout(now) {
            self.trip(Faults::CAN_TIMEOUT);
        }
    }

    /// A trip the loop detected itself (CAN timeout, bus-off).
    fn trip(&mut self, f: Faults) {
        if let Some(t) = self.tick.trip(f) {
            self.on_transition(t);
        }
    }

    /// Publishes a transition; entering Fault (or Stop) starts the hold.
    fn on_transition(&mut self, t: Transition) {
        let now = self.clock.now_ns();
        self.faults_seen.insert(t.latched);
        if t.from != t.to && matches!(t.to, DaemonState::Fault | DaemonState::Shutdown) {
            // The tick has halted the law; the loop sends PWM off now.
            self.hold_until_ns = now.saturating_add(self.cfg.safe_hold_ns);
            // PWM off at once, not at the next sample.
            self.send_pwm_off();
            self.hold_frames += 1;
            self.next_hold_ns = now.saturating_add(self.cfg.period_ns);
        }
        let ev = Event {
            t_ns: now,
            seq: self.seq,
            transition: t,
        };
        if self.events.try_push(ev).is_err() {
            self.events_dropped += 1;
            self.live.events_dropped.store(self.events_dropped, Relaxed);
        }
        self.publish_state();
        // The stage and the rig learn of a state change at once.
        if t.from != t.to && t.to != DaemonState::Shutdown {
            self.send_status();
            self.next_status_ns = now.saturating_add(STATUS_PERIOD_NS);
        }
    }

    fn publish_state(&self) {
        self.live.state.store(self.tick.state().raw(), Relaxed);
        self.live
            .faults
            .store(u64::from(self.tick.latched().bits()), Relaxed);
    }

    /// The DaemonStatus heartbeat every [`STATUS_PERIOD_NS`], ticks or not
    /// (in Shutdown the one `shutdown` status goes out at the end of the
    /// hold: a stage may stop on it); then, during the hold, a PWM-off Duty
    /// in every period that had no tick.
    fn service_periodic(&mut self) {
        let now = self.clock.now_ns();
        if now >= self.next_status_ns && self.tick.state() != DaemonState::Shutdown {
            self.send_status();
            self.next_status_ns = now.saturating_add(STATUS_PERIOD_NS);
        }
        if now < self.hold_until_ns && now >= self.next_hold_ns {
            self.send_pwm_off();
            self.hold_frames += 1;
            self.next_hold_ns = now.saturating_add(self.cfg.period_ns);
        }
    }

    fn send_pwm_off(&mut self) {
        let f = if self.tick.is_split() {
            let r = Reference {
                report_counter: self.last_counter,
                ip_ref: 0.0,
                iq_ref: 0.0,
                enable: false,
            };
            encode(&r, self.tx_duty, self.cfg.base).frame
        } else {
            let duty = Duty {
                modulation: 0.0,
                pwm_enable: false,
                sample_counter: self.last_counter,
            };
            encode(&duty, self.tx_duty, self.cfg.base).frame
        };
        self.tx_duty = self.tx_duty.next();
        match self.bus.send(&f) {
            Ok(()) => self.pwm_sent = false,
            Err(_) => self.bus_errors += 1,
        }
    }

    fn send_status(&mut self) {
        let st = DaemonStatus {
            state: self.tick.state(),
            faults: self.tick.latched(),
            sample_rx_errors: self.e2e.counters().errors() as u16,
            deadline_misses: self.tick.monitor().group(Group::Base).missed_periods as u16,
        };
        let f = encode(&st, self.tx_status, self.cfg.base).frame;
        self.tx_status = self.tx_status.next();
        if self.bus.send(&f).is_err() {
            self.bus_errors += 1;
        }
    }

    /// Stop: PWM off, then `safe_hold_ns` of answering samples with PWM
    /// off and PWM-off frames every period (when the bus still works), then
    /// the `shutdown` status.
    fn shutdown(&mut self, bus_alive: bool) {
        if let Some(t) = self.tick.stop() {
            self.on_transition(t);
        }
        while bus_alive && self.clock.now_ns() < self.hold_until_ns {
            let r = match self.cfg.timing {
                Timing::Sample => self.sample_step(),
                Timing::Timer => self.timer_step(),
            };
            if r.is_err() {
                break;
            }
        }
        self.send_pwm_off();
        self.send_status();
    }

    fn bus_ok(&mut self) {
        self.bus_errors_in_a_row = 0;
    }

    fn bus_err(&mut self, e: BusError) -> Result<(), LoopError> {
        self.bus_errors += 1;
        self.bus_errors_in_a_row += 1;
        self.live.bus_errors.store(self.bus_errors, Relaxed);
        match e {
            BusError::Closed | BusError::NoSuchInterface(_) | BusError::InterfaceDown(_) => {
                Err(LoopError::Bus(e))
            }
            BusError::BusOff => {
                self.trip(Faults::BUS_OFF);
                Ok(())
            }
            _ if self.bus_errors_in_a_row >= MAX_BUS_ERRORS_IN_A_ROW => Err(LoopError::Bus(e)),
            _ => Ok(()),
        }
    }
}

impl<B: Bus> RtLoop<B> {
    /// Whether `rx` is the topology's tick input (Samples or StageReport).
    fn is_input(&self, rx: &RxFrame) -> bool {
        rx.frame.id == self.cfg.base.id(self.input_kind)
    }
}
