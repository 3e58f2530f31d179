//! End-of-run report: the control figures of the recorded run (bus-voltage
//! deviation and settling at the load steps, line-current harmonics in
//! steady state) computed with the simulation's own metrics
//! (`vsc_sim::metrics`), and the deadline statistics of the RT loop.
//!
//! Definitions are the simulation's: deviation and settling on the
//! half-cycle moving average of v_o, band +-0.5 % of Vo_ref, each step
//! measured until the next one; harmonics (`vsc_control::spectrum`) over a
//! whole number of grid cycles ending at the disconnection (at most
//! [`WINDOW_CYCLES`], at most the second half of the time the load was
//! on), or the last
//! [`WINDOW_CYCLES`] cycles of the run when there was no disconnection.
//! Records are taken as uniformly spaced by the sampling period (a lost
//! sample is interpolated between its neighbours).
//!
//! Rule: the figures are computed streaming, one record at a time, by
//! [`SummaryStream`] on the hub thread, with bounded state whatever the
//! run's length (the daemon's memory is locked: it must not grow with an
//! 8 h run): the half-cycle moving average, the tracker of the step being
//! measured (its extreme and the last sample outside the band), and a ring
//! of the newest [`WINDOW_CYCLES`] grid cycles of v_o and i_s, from which
//! the window is taken when the disconnection arrives (or at the end).
//! The values are those of the batch computation over the whole record
//! bit for bit (tested against it).
//!
//! What it means for a long rig run: the figures are of the whole run. The
//! first connection and the first disconnection after it are measured (a
//! step is measured until the next step, so a connection that is never
//! followed by another step is judged until the stop: its settling is the
//! last time the average left the band during the whole run); without a
//! disconnection the steady-state window is the last [`WINDOW_CYCLES`]
//! grid cycles before the stop. The deadline statistics and the counters
//! cover every tick. A rig run without `--stage-sequence` has no steps:
//! its summary is the counters, the deadlines and the final window.

use std::collections::VecDeque;
use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};

use vsc_control::spectrum::{Spectrum, spectrum};
use vsc_sim::metrics::{self, HarmonicFigures, MovingAverage, StepMetrics, StepTracker};

use crate::deadline::{DeadlineMonitor, Group, GroupStats, Stat};
use crate::r#loop::{LoopOutcome, TickRecord};
use crate::timing::{DeadlineStats, GroupHistograms, Histogram};

/// The settling band: +-0.5 % of Vo_ref (the one definition, vsc-control's).
pub use vsc_control::feasibility::SETTLING_BAND;

/// A load step the sequence applied, at sample sequence number `seq`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepEvent {
    /// Sample sequence number from which the step acts.
    pub seq: u64,
    /// True for a connection, false for a disconnection.
    pub connect: bool,
}

/// The load steps of a run, in order, as the summary stream learns them:
/// each slot's kind is fixed, its sample number is known once the step is
/// applied (`u64::MAX` until then). Emulated runs share the sequencer's
/// slots ([`vsc_emu::sequence::Sequencer::applied`]), a rig run with
/// `--stage-sequence` knows them from the configuration.
#[derive(Clone, Debug, Default)]
pub struct StepSchedule {
    applied: Arc<Vec<AtomicU64>>,
    connect: Vec<bool>,
}

impl StepSchedule {
    /// No load steps.
    pub fn none() -> Self {
        Self::default()
    }

    /// Steps known in advance.
    pub fn fixed(steps: &[StepEvent]) -> Self {
        Self {
            applied: Arc::new(steps.iter().map(|s| AtomicU64::new(s.seq)).collect()),
            connect: steps.iter().map(|s| s.connect).collect(),
        }
    }

    /// Steps applied while the run goes: slot `i` is a connection when
    /// `connect[i]`, and acts from sample `applied[i]` once that is set.
    pub fn live(applied: Arc<Vec<AtomicU64>>, connect: Vec<bool>) -> Self {
        debug_assert_eq!(applied.len(), connect.len());
        Self { applied, connect }
    }

    fn len(&self) -> usize {
        self.connect.len().min(self.applied.len())
    }

    fn seq(&self, slot: usize) -> Option<u64> {
        let s = self.applied.get(slot)?.load(Relaxed);
        (s != u64::MAX).then_some(s)
    }

    /// The steps applied so far.
    pub fn applied(&self) -> Vec<StepEvent> {
        (0..self.len())
            .filter_map(|i| {
                self.seq(i).map(|seq| StepEvent {
                    seq,
                    connect: self.connect[i],
                })
            })
            .collect()
    }
}

/// What the summary stream measures against.
#[derive(Clone, Debug)]
pub struct StreamPlan {
    /// Period of the records' sample grid \[s\].
    pub dt: f64,
    /// Nominal grid frequency \[Hz\].
    pub f_grid_hz: f64,
    /// DC-bus reference \[V\] before the first record (then each step is
    /// judged against the reference in use when it came, as the records
    /// carry it: a remote set of Vo_ref moves the band with it).
    pub vo_ref_v: f64,
    /// The records hold the sampled line current (full topology); in the
    /// split one they hold the stage's per-report peak, so no harmonics.
    pub line_current: bool,
    /// The load steps.
    pub steps: StepSchedule,
}

/// Grid cycles of the harmonics window at most.
pub const WINDOW_CYCLES: usize = 20;

/// The control figures of a run, as [`SummaryStream::finish`] leaves them.
#[derive(Clone, Debug, Default)]
pub struct ControlFigures {
    /// Period of the sample grid \[s\] (the plan's).
    pub dt: f64,
    /// Samples on the uniform grid (records plus interpolated gaps).
    pub samples: u64,
    /// Records taken.
    pub records: u64,
    /// Sample number of the first record.
    pub first_seq: u64,
    /// First load connection.
    pub connect: Option<StepMetrics>,
    /// First disconnection after it.
    pub disconnect: Option<StepMetrics>,
    /// Steady-state window \[s\] (sample time).
    pub window_s: Option<[f64; 2]>,
    /// Line-current harmonics in the window.
    pub harmonics: Option<Spectrum>,
    /// Mean v_o in the window \[V\].
    pub vo_mean_v: Option<f64>,
    /// Steps whose sample number became known only after their sample had
    /// passed (measured from the sample at which they were seen).
    pub late_steps: u64,
    /// The ticks' timing histograms (the records taken).
    pub timing: DeadlineStats,
}

/// The steady-state window's figures.
type WindowFigures = (Option<[f64; 2]>, Option<Spectrum>, Option<f64>);

/// The summary's statistics computed one record at a time with bounded
/// state (see the module documentation): the half-cycle moving average of
/// v_o, the tracker of the step being measured, and the newest
/// [`WINDOW_CYCLES`] grid cycles of v_o and i_s.
#[derive(Clone, Debug)]
pub struct SummaryStream {
    plan: StreamPlan,
    per_cycle: usize,
    first: Option<u64>,
    /// The last record taken: (seq, v_o, i_s).
    prev: Option<(u64, f64, f64)>,
    n: usize,
    records: u64,
    avg: MovingAverage,
    ring_vo: VecDeque<f64>,
    ring_is: VecDeque<f64>,
    ring_cap: usize,
    /// Next step slot to start.
    next_slot: usize,
    /// The slot being measured, its tracker.
    active: Option<(usize, StepTracker)>,
    /// Start index of each slot that started.
    starts: Vec<Option<usize>>,
    /// Figures of each slot that ended.
    done: Vec<Option<StepMetrics>>,
    conn_slot: Option<usize>,
    disc_slot: Option<usize>,
    window: Option<WindowFigures>,
    late_steps: u64,
    timing: DeadlineStats,
    /// The DC-bus reference in use, from the newest record.
    vo_ref_in_use: f64,
}

impl SummaryStream {
    /// An empty stream.
    pub fn new(plan: StreamPlan) -> Self {
        let half_cycle = (0.5 / (plan.f_grid_hz * plan.dt)).round() as usize;
        let per_cycle = (1.0 / (plan.f_grid_hz * plan.dt)).round() as usize;
        let ring_cap = (WINDOW_CYCLES * per_cycle).max(1);
        let slots = plan.steps.len();
        let conn_slot = plan.steps.connect.iter().position(|&c| c);
        let disc_slot = conn_slot.and_then(|c| (c + 1..slots).find(|&j| !plan.steps.connect[j]));
        Self {
            per_cycle,
            first: None,
            prev: None,
            n: 0,
            records: 0,
            avg: MovingAverage::new(half_cycle),
            ring_vo: VecDeque::with_capacity(ring_cap),
            ring_is: VecDeque::with_capacity(ring_cap),
            ring_cap,
            next_slot: 0,
            active: None,
            starts: vec![None; slots],
            done: vec![None; slots],
            conn_slot,
            disc_slot,
            window: None,
            late_steps: 0,
            timing: DeadlineStats::default(),
            vo_ref_in_use: plan.vo_ref_v,
            plan,
        }
    }

    /// Takes one record (in the order the loop made them). Samples the
    /// loop did not use (superseded, lost) are interpolated linearly
    /// between their neighbours, so time stays aligned; a record not newer
    /// than the last one is counted but not used.
    pub fn push(&mut self, r: &TickRecord) {
        self.records += 1;
        self.timing.push(r);
        if r.vo_ref.is_finite() && r.vo_ref > 0.0 {
            self.vo_ref_in_use = r.vo_ref;
        }
        self.first.get_or_insert(r.seq);
        if let Some((ps, pv, pi)) = self.prev {
            if r.seq <= ps {
                return;
            }
            let gap = r.seq - ps;
            for j in 1..gap {
                let w = j as f64 / gap as f64;
                self.sample(pv + w * (r.v_o - pv), pi + w * (r.i_s - pi));
            }
        }
        self.sample(r.v_o, r.i_s);
        self.prev = Some((r.seq, r.v_o, r.i_s));
    }

    /// The timing histograms so far (the hub's `deadline` messages).
    pub fn timing(&self) -> &DeadlineStats {
        &self.timing
    }

    /// Samples held, whatever the run's length: the moving average's
    /// window and the two rings' capacity.
    pub fn retained_samples(&self) -> usize {
        self.avg.window() + self.ring_vo.capacity() + self.ring_is.capacity()
    }

    fn sample(&mut self, v_o: f64, i_s: f64) {
        let i = self.n;
        self.start_steps(i);
        let a = self.avg.push(v_o);
        if let Some((_, t)) = self.active.as_mut() {
            t.push(i, a);
        }
        if self.ring_vo.len() == self.ring_cap {
            self.ring_vo.pop_front();
            self.ring_is.pop_front();
        }
        self.ring_vo.push_back(v_o);
        self.ring_is.push_back(i_s);
        self.n += 1;
    }

    /// Starts every step that acts from sample index `i`.
    fn start_steps(&mut self, i: usize) {
        let first = self.first.unwrap_or(0);
        while self.next_slot < self.plan.steps.len() {
            let Some(seq) = self.plan.steps.seq(self.next_slot) else {
                break;
            };
            let start = seq.saturating_sub(first);
            if start > i as u64 {
                break;
            }
            if start < i as u64 {
                self.late_steps += 1;
            }
            let slot = self.next_slot;
            self.end_active(i);
            if Some(slot) == self.disc_slot
                && let Some(ic) = self.conn_slot.and_then(|c| self.starts[c])
            {
                let cycles = (i.saturating_sub(ic) / 2) / self.per_cycle.max(1);
                self.window = Some(self.window_at(i, cycles));
            }
            self.starts[slot] = Some(i);
            self.active = Some((slot, StepTracker::new(i, self.vo_ref_in_use, SETTLING_BAND)));
            self.next_slot += 1;
        }
    }

    fn end_active(&mut self, to: usize) {
        if let Some((slot, t)) = self.active.take() {
            let mut m = t.finish(to, self.plan.dt);
            if let Some(seq) = self.plan.steps.seq(slot) {
                m.t_s = seq as f64 * self.plan.dt;
            }
            self.done[slot] = Some(m);
        }
    }

    /// The window of `max_cycles` (at most [`WINDOW_CYCLES`]) whole cycles
    /// ending at sample index `end`, which is the newest sample + 1.
    fn window_at(&self, end: usize, max_cycles: usize) -> WindowFigures {
        let cycles = max_cycles.min(WINDOW_CYCLES);
        if cycles < 1 || self.per_cycle == 0 {
            return (None, None, None);
        }
        let len = cycles * self.per_cycle;
        let skip = self.ring_vo.len() - len;
        let v_o: Vec<f64> = self.ring_vo.iter().skip(skip).copied().collect();
        let first = self.first.unwrap_or(0) as usize;
        let dt = self.plan.dt;
        (
            Some([(first + end - len) as f64 * dt, (first + end) as f64 * dt]),
            self.plan
                .line_current
                .then(|| {
                    let i_s: Vec<f64> = self.ring_is.iter().skip(skip).copied().collect();
                    spectrum(&i_s, self.per_cycle as f64)
                })
                .flatten(),
            Some(metrics::mean(&v_o)),
        )
    }

    /// The figures of the run so far (the step being measured ends at the
    /// newest sample; without a disconnection the window is the newest
    /// whole cycles).
    pub fn finish(mut self) -> ControlFigures {
        let n = self.n;
        self.end_active(n);
        let window = match self.window.take() {
            Some(w) => w,
            None => {
                let pc = self.per_cycle.max(1);
                let disc_applied = self.disc_slot.and_then(|d| self.plan.steps.seq(d));
                let conn_applied = self.conn_slot.and_then(|c| self.plan.steps.seq(c));
                let max_cycles = match (conn_applied, disc_applied) {
                    (Some(_), Some(_)) => {
                        // The disconnection was applied but not reached:
                        // the window ends with the record.
                        let ic = self.conn_slot.and_then(|c| self.starts[c]).unwrap_or(n);
                        (n.saturating_sub(ic) / 2) / pc
                    }
                    _ => n / pc,
                };
                self.window_at(n, max_cycles)
            }
        };
        let (window_s, harmonics, vo_mean_v) = window;
        ControlFigures {
            dt: self.plan.dt,
            samples: n as u64,
            records: self.records,
            first_seq: self.first.unwrap_or(0),
            connect: self.conn_slot.and_then(|c| self.done[c]),
            disconnect: self.disc_slot.and_then(|d| self.done[d]),
            window_s,
            harmonics,
            vo_mean_v,
            late_steps: self.late_steps,
            timing: self.timing,
        }
    }
}

/// min / mean / p99 / max of one timing quantity \[us\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimingFigures {
    /// Samples.
    pub count: u64,
    /// Smallest \[us\].
    pub min_us: f64,
    /// Mean \[us\].
    pub mean_us: f64,
    /// 99th percentile from the 1 us histogram \[us\] (the max when it is in
    /// the overflow bin).
    pub p99_us: f64,
    /// Largest \[us\].
    pub max_us: f64,
}

impl TimingFigures {
    /// min / mean / max over every tick (the RT loop's `s`), p99 from the
    /// histogram of the recorded ticks (`h`).
    fn of(s: &Stat, h: &Histogram) -> Self {
        Self {
            count: s.count,
            min_us: s.min().unwrap_or(0) as f64 / 1e3,
            mean_us: s.mean_ns() / 1e3,
            p99_us: match h.percentile_us(0.99) {
                Some(Ok(us)) | Some(Err(us)) => us as f64,
                None => 0.0,
            },
            max_us: s.max_ns as f64 / 1e3,
        }
    }
}

/// Deadline figures of one rate group.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupFigures {
    /// Wake-up latency.
    pub wake: TimingFigures,
    /// Execution time.
    pub exec: TimingFigures,
    /// Sample received -> duty sent.
    pub response: TimingFigures,
    /// Overrunning ticks.
    pub overruns: u64,
    /// Periods skipped.
    pub missed_periods: u64,
    /// Longest run of consecutive overruns.
    pub max_consecutive_overruns: u64,
}

impl GroupFigures {
    fn of(g: &GroupStats, h: &GroupHistograms) -> Self {
        Self {
            wake: TimingFigures::of(&g.wake, &h.wake),
            exec: TimingFigures::of(&g.exec, &h.exec),
            response: TimingFigures::of(&g.response, &h.response),
            overruns: g.overruns,
            missed_periods: g.missed_periods,
            max_consecutive_overruns: g.max_consecutive_overruns,
        }
    }
}

/// The end-of-run report.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Configuration name.
    pub name: String,
    /// Recorded time \[s\] (sample grid, first to last recorded sample).
    pub recorded_s: f64,
    /// Ticks recorded.
    pub recorded_ticks: u64,
    /// Ticks run.
    pub ticks: u64,
    /// First load connection.
    pub connect: Option<StepMetrics>,
    /// First disconnection after it.
    pub disconnect: Option<StepMetrics>,
    /// Steady-state window of the harmonics \[s\] (sample time).
    pub window_s: Option<[f64; 2]>,
    /// Line-current harmonics in the window.
    pub harmonics: Option<Spectrum>,
    /// Mean v_o in the window \[V\].
    pub vo_mean_v: Option<f64>,
    /// Rate of the base group (sampling, current loop) \[Hz\].
    pub base_hz: f64,
    /// Rate of the slow group (DC-bus loop) \[Hz\].
    pub slow_hz: f64,
    /// Split topology: the daemon ran only the DC-bus loop, on the stage's
    /// reports (no line-current samples, one rate group).
    pub split: bool,
    /// The base group (every tick).
    pub base: GroupFigures,
    /// The slow group (ticks in which the DC-bus loop ran).
    pub slow: GroupFigures,
    /// Stale samples.
    pub stale_samples: u64,
    /// E2E-rejected Samples frames.
    pub e2e_errors: u64,
    /// Of them, Samples frames with a wrong CRC.
    pub e2e_wrong_crc: u64,
    /// Samples reported lost by the alive counter.
    pub samples_lost: u64,
    /// Bus errors.
    pub bus_errors: u64,
    /// CAN error frames reported by the controller.
    pub error_frames: u64,
    /// Records lost (ring full).
    pub records_dropped: u64,
    /// Faults seen (DBC names).
    pub faults: Vec<&'static str>,
    /// Supervisor state after the stop (DBC label): `shutdown` once the
    /// safe stop ran, the last transition's target.
    pub state_at_stop: &'static str,
    /// Supervisor state when the stop came (`running`, `fault`, ...): what
    /// the run was doing; exit code 4 keys on `fault` here.
    pub state_before_stop: &'static str,
    /// PWM enabled in the last Duty (or reference) the loop sent before
    /// the stop came.
    pub pwm_before_stop: bool,
    /// PWM enabled in the last Duty (or reference) the loop sent: false
    /// after the safe stop's hold.
    pub pwm_at_stop: bool,
    /// Faults latched when the stop came (DBC names).
    pub latched_at_stop: Vec<&'static str>,
    /// PWM-off Duty frames of the safe-state holds (after a trip and at the
    /// stop), outside the ticks' own answers.
    pub hold_frames: u64,
    /// The supervisor's transitions, in order.
    pub transitions: Vec<TransitionFigures>,
    /// How the RT thread was scheduled (one line).
    pub rt: String,
    /// Load steps seen only after their sample had passed (measured from
    /// there; expected 0).
    pub late_steps: u64,
    /// Telemetry counters (None: telemetry not configured).
    pub telemetry: Option<TelemetryFigures>,
    /// The MCAP recording (None: not configured).
    pub recording: Option<RecordingFigures>,
}

/// Telemetry counters of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TelemetryFigures {
    /// Sample batches put.
    pub sample_batches: u64,
    /// Records in those batches.
    pub sample_records: u64,
    /// State messages put.
    pub states: u64,
    /// Deadline messages put.
    pub deadlines: u64,
    /// Events put.
    pub events: u64,
    /// Params queries answered.
    pub queries: u64,
    /// Failed puts or replies.
    pub errors: u64,
    /// Messages dropped at the hub's queue to the publisher.
    pub dropped: u64,
    /// Why telemetry was off although configured.
    pub error: Option<String>,
}

/// The MCAP recording of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingFigures {
    /// The files, in order.
    pub files: Vec<String>,
    /// Messages written (all channels).
    pub messages: u64,
    /// Tick records written.
    pub samples: u64,
    /// Items the recorder refused (queue full).
    pub dropped_items: u64,
    /// Ticks in them.
    pub dropped_ticks: u64,
    /// Bytes of all files.
    pub bytes: u64,
    /// Why the recording failed (during the run or at its end).
    pub error: Option<String>,
    /// The failure, when the recording failed (`error` is its message).
    pub failed: Option<RecordingFailed>,
    /// `record.required`: a failure makes the run's exit code 5.
    pub required: bool,
}

/// When a recording failed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingFailed {
    /// The newest sample's number when the hub saw it.
    pub seq: u64,
    /// Its time on the sample grid \[s\].
    pub t_s: f64,
    /// The supervisor's state then (the failure does not change it).
    pub state: &'static str,
}

/// One supervisor transition in the summary.
#[derive(Clone, Debug, PartialEq)]
pub struct TransitionFigures {
    /// Sample number of the newest sample at the time.
    pub seq: u64,
    /// Its time on the sample grid \[s\].
    pub t_s: f64,
    /// State before (DBC label).
    pub from: &'static str,
    /// State after.
    pub to: &'static str,
    /// Cause (`Cause::label`).
    pub cause: &'static str,
    /// Fault bits of the cause (trip, refused reset).
    pub faults: Vec<&'static str>,
}

/// Inputs of [`summarize`] besides the loop's outcome.
#[derive(Clone, Copy, Debug)]
pub struct RunFacts<'a> {
    /// Configuration name.
    pub name: &'a str,
    /// RT set-up line.
    pub rt: &'a str,
    /// The DC-bus loop runs every this many ticks.
    pub voltage_divider: u32,
    /// The supervisor's transitions.
    pub events: &'a [crate::r#loop::Event],
    /// Split topology (one rate group, no line current).
    pub split: bool,
}

/// The report of a run: the stream's control figures, the loop's outcome.
pub fn summarize(c: &ControlFigures, out: &LoopOutcome, f: &RunFacts<'_>) -> Summary {
    let dt = c.dt;
    let m: &DeadlineMonitor = &out.monitor;
    Summary {
        name: f.name.to_string(),
        recorded_s: c.samples as f64 * dt,
        recorded_ticks: c.records,
        ticks: out.ticks,
        connect: c.connect,
        disconnect: c.disconnect,
        window_s: c.window_s,
        harmonics: c.harmonics,
        vo_mean_v: c.vo_mean_v,
        late_steps: c.late_steps,
        base: GroupFigures::of(m.group(Group::Base), &c.timing.base),
        slow: GroupFigures::of(m.group(Group::Slow), &c.timing.slow),
        stale_samples: m.stale_samples,
        e2e_errors: out.e2e.errors(),
        e2e_wrong_crc: out.e2e.wrong_crc,
        samples_lost: out.e2e.lost,
        bus_errors: out.bus_errors,
        error_frames: out.error_frames,
        records_dropped: out.records_dropped,
        faults: out.faults_seen.names().collect(),
        state_at_stop: out.state_after_stop.label(),
        state_before_stop: out.state_at_stop.label(),
        pwm_before_stop: out.pwm_before_stop,
        pwm_at_stop: out.pwm_at_stop,
        latched_at_stop: out.latched_at_stop.names().collect(),
        hold_frames: out.hold_frames,
        transitions: f
            .events
            .iter()
            .map(|e| TransitionFigures {
                seq: e.seq,
                t_s: e.seq as f64 * dt,
                from: e.transition.from.label(),
                to: e.transition.to.label(),
                cause: e.transition.cause.label(),
                faults: e.transition.cause.faults().names().collect(),
            })
            .collect(),
        rt: f.rt.to_string(),
        base_hz: 1.0 / dt,
        slow_hz: 1.0 / (dt * f64::from(f.voltage_divider.max(1))),
        split: f.split,
        telemetry: None,
        recording: None,
    }
}

fn step_line(f: &mut fmt::Formatter<'_>, what: &str, s: &Option<StepMetrics>) -> fmt::Result {
    match s {
        Some(m) => {
            let settle = match m.settling_s {
                Some(t) => format!("{:.1} ms", t * 1e3),
                None => "not settled".to_string(),
            };
            writeln!(
                f,
                "  {what:<11} at {:>6.3} s: deviation {:>6.2} V ({:+.2} V), settling (+-0.5 %) {settle}",
                m.t_s, m.deviation_v, m.extreme_v
            )
        }
        None => writeln!(f, "  {what:<11}: not in this run"),
    }
}

fn timing_line(f: &mut fmt::Formatter<'_>, what: &str, t: &TimingFigures) -> fmt::Result {
    writeln!(
        f,
        "    {what:<13} min {:>8.1}  mean {:>8.1}  p99 {:>7.0}  max {:>9.1} us",
        t.min_us, t.mean_us, t.p99_us, t.max_us
    )
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "vscd summary: {} — {:.3} s recorded, {} ticks",
            self.name, self.recorded_s, self.recorded_ticks
        )?;
        if self.ticks > self.recorded_ticks {
            // Ticks of the shutdown hold (PWM off) are not recorded; a
            // record lost in the RT ring is counted below.
            write!(
                f,
                " (of {} run; the rest: the shutdown hold, PWM off, and records dropped)",
                self.ticks
            )?;
        }
        writeln!(f)?;
        writeln!(f, "  control (half-cycle average of v_o):")?;
        step_line(f, "connect", &self.connect)?;
        step_line(f, "disconnect", &self.disconnect)?;
        match (&self.harmonics, self.window_s, self.vo_mean_v) {
            (Some(h), Some([a, b]), Some(vo)) => writeln!(
                f,
                "  steady state {a:.3}-{b:.3} s: {}  I1 {:.2} A peak  mean v_o {vo:.2} V",
                HarmonicFigures::from(h).orders_text(2),
                h.fundamental_peak
            )?,
            (None, Some([a, b]), Some(vo)) => writeln!(
                f,
                "  steady state {a:.3}-{b:.3} s: mean v_o {vo:.2} V (line current not seen by the daemon: the stage samples it in the split topology)"
            )?,
            _ => writeln!(f, "  steady state: not enough recorded for one grid cycle")?,
        }
        writeln!(f, "  deadlines ({}):", self.rt)?;
        // In the split topology every tick is a DC-bus loop tick: one group.
        let groups: &[(f64, &str, &GroupFigures)] = if self.split {
            &[(self.slow_hz, "DC-bus loop", &self.slow)]
        } else {
            &[
                (self.base_hz, "current loop", &self.base),
                (self.slow_hz, "DC-bus loop ticks", &self.slow),
            ]
        };
        for &(hz, name, g) in groups {
            writeln!(
                f,
                "   {} kHz {name}: {} ticks, {} overruns, {} missed periods (longest run {})",
                hz / 1000.0,
                g.response.count,
                g.overruns,
                g.missed_periods,
                g.max_consecutive_overruns
            )?;
            timing_line(f, "wake latency", &g.wake)?;
            timing_line(f, "execution", &g.exec)?;
            timing_line(f, "response", &g.response)?;
        }
        writeln!(
            f,
            "  samples: {} stale, {} lost, {} E2E errors ({} wrong CRC); {} bus errors, {} CAN error frames; {} records dropped; faults: {}",
            self.stale_samples,
            self.samples_lost,
            self.e2e_errors,
            self.e2e_wrong_crc,
            self.bus_errors,
            self.error_frames,
            self.records_dropped,
            if self.faults.is_empty() {
                "none".to_string()
            } else {
                self.faults.join(", ")
            }
        )?;
        let path: Vec<String> = self
            .transitions
            .iter()
            .map(|t| {
                let mut s = format!("{} ({}", t.to, t.cause);
                if !t.faults.is_empty() {
                    s.push_str(&format!(": {}", t.faults.join(",")));
                }
                s.push_str(&format!(", {:.3} s)", t.t_s));
                s
            })
            .collect();
        let on = |p: bool| if p { "on" } else { "off" };
        writeln!(
            f,
            "  supervisor: {}; stop came in {} (PWM {}), at stop {} (PWM {}), latched {}; {} PWM-off hold frames",
            path.join(" -> "),
            self.state_before_stop,
            on(self.pwm_before_stop),
            self.state_at_stop,
            on(self.pwm_at_stop),
            if self.latched_at_stop.is_empty() {
                "none".to_string()
            } else {
                self.latched_at_stop.join(", ")
            },
            self.hold_frames
        )?;
        if self.late_steps > 0 {
            writeln!(
                f,
                "  {} load step(s) seen after their sample: measured from there",
                self.late_steps
            )?;
        }
        Ok(())
    }
}

/// A JSON number, or `null` for NaN and infinities (JSON has neither).
fn jnum(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "null".to_string()
    }
}

/// A JSON string literal.
fn jstr(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn jstep(s: &Option<StepMetrics>) -> String {
    match s {
        Some(m) => format!(
            "{{\"t_s\":{},\"deviation_v\":{},\"extreme_v\":{},\"settling_s\":{}}}",
            jnum(m.t_s),
            jnum(m.deviation_v),
            jnum(m.extreme_v),
            m.settling_s.map_or("null".to_string(), jnum)
        ),
        None => "null".to_string(),
    }
}

fn jtiming(t: &TimingFigures) -> String {
    format!(
        "{{\"count\":{},\"min_us\":{},\"mean_us\":{},\"p99_us\":{},\"max_us\":{}}}",
        t.count,
        jnum(t.min_us),
        jnum(t.mean_us),
        jnum(t.p99_us),
        jnum(t.max_us)
    )
}

fn jgroup(g: &GroupFigures) -> String {
    format!(
        "{{\"wake\":{},\"exec\":{},\"response\":{},\"overruns\":{},\"missed_periods\":{},\"max_consecutive_overruns\":{}}}",
        jtiming(&g.wake),
        jtiming(&g.exec),
        jtiming(&g.response),
        g.overruns,
        g.missed_periods,
        g.max_consecutive_overruns
    )
}

fn jopt(s: &Option<String>) -> String {
    s.as_deref().map_or("null".to_string(), jstr)
}

fn jtelemetry(t: &Option<TelemetryFigures>) -> String {
    match t {
        Some(t) => format!(
            "{{\"sample_batches\":{},\"sample_records\":{},\"states\":{},\"deadlines\":{},\"events\":{},\"queries\":{},\"errors\":{},\"dropped\":{},\"error\":{}}}",
            t.sample_batches,
            t.sample_records,
            t.states,
            t.deadlines,
            t.events,
            t.queries,
            t.errors,
            t.dropped,
            jopt(&t.error)
        ),
        None => "null".to_string(),
    }
}

fn jrecording(r: &Option<RecordingFigures>) -> String {
    match r {
        Some(r) => format!(
            "{{\"files\":[{}],\"messages\":{},\"samples\":{},\"dropped_items\":{},\"dropped_ticks\":{},\"bytes\":{},\"error\":{},\"failed\":{},\"required\":{}}}",
            r.files
                .iter()
                .map(|f| jstr(f))
                .collect::<Vec<_>>()
                .join(","),
            r.messages,
            r.samples,
            r.dropped_items,
            r.dropped_ticks,
            r.bytes,
            jopt(&r.error),
            r.failed.as_ref().map_or("null".to_string(), |f| format!(
                "{{\"seq\":{},\"t_s\":{},\"state\":{}}}",
                f.seq,
                jnum(f.t_s),
                jstr(f.state)
            )),
            r.required
        ),
        None => "null".to_string(),
    }
}

impl Summary {
    /// The report as one JSON object (`vscd --json FILE`), for scripts and
    /// tests: the same figures as the text, keys named as the fields,
    /// harmonics as every report names them ([`HarmonicFigures`]:
    /// `i3_percent`, `thd_percent`, `i1_peak_a`, ...); absent figures are
    /// `null`.
    pub fn to_json(&self) -> String {
        let harmonics = self
            .harmonics
            .as_ref()
            .and_then(|h| serde_json::to_string(&HarmonicFigures::from(h)).ok())
            .unwrap_or_else(|| "null".to_string());
        let window = match self.window_s {
            Some([a, b]) => format!("[{},{}]", jnum(a), jnum(b)),
            None => "null".to_string(),
        };
        let faults: Vec<String> = self.faults.iter().map(|f| jstr(f)).collect();
        let latched: Vec<String> = self.latched_at_stop.iter().map(|f| jstr(f)).collect();
        let transitions: Vec<String> = self
            .transitions
            .iter()
            .map(|t| {
                let faults: Vec<String> = t.faults.iter().map(|f| jstr(f)).collect();
                format!(
                    "{{\"seq\":{},\"t_s\":{},\"from\":{},\"to\":{},\"cause\":{},\"faults\":[{}]}}",
                    t.seq,
                    jnum(t.t_s),
                    jstr(t.from),
                    jstr(t.to),
                    jstr(t.cause),
                    faults.join(",")
                )
            })
            .collect();
        format!(
            "{{\"name\":{},\"recorded_s\":{},\"recorded_ticks\":{},\"ticks\":{},\"connect\":{},\"disconnect\":{},\"window_s\":{window},\"harmonics\":{harmonics},\"vo_mean_v\":{},\"base\":{},\"slow\":{},\"stale_samples\":{},\"e2e_errors\":{},\"e2e_wrong_crc\":{},\"samples_lost\":{},\"bus_errors\":{},\"error_frames\":{},\"records_dropped\":{},\"faults\":[{}],\"state_at_stop\":{},\"state_before_stop\":{},\"pwm_before_stop\":{},\"pwm_at_stop\":{},\"latched_at_stop\":[{}],\"hold_frames\":{},\"transitions\":[{}],\"rt\":{},\"late_steps\":{},\"telemetry\":{},\"recording\":{}}}",
            jstr(&self.name),
            jnum(self.recorded_s),
            self.recorded_ticks,
            self.ticks,
            jstep(&self.connect),
            jstep(&self.disconnect),
            self.vo_mean_v.map_or("null".to_string(), jnum),
            jgroup(&self.base),
            jgroup(&self.slow),
            self.stale_samples,
            self.e2e_errors,
            self.e2e_wrong_crc,
            self.samples_lost,
            self.bus_errors,
            self.error_frames,
            self.records_dropped,
            faults.join(","),
            jstr(self.state_at_stop),
            jstr(self.state_before_stop),
            self.pwm_before_stop,
            self.pwm_at_stop,
            latched.join(","),
            self.hold_frames,
            transitions.join(","),
            jstr(&self.rt),
            self.late_steps,
            jtelemetry(&self.telemetry),
            jrecording(&self.recording)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsc_proto::{DaemonState, E2eCounters, Faults};

    fn outcome(ticks: u64) -> LoopOutcome {
        LoopOutcome {
            monitor: Box::new(DeadlineMonitor::new(50_000)),
            ticks,
            e2e: E2eCounters::default(),
            decode_errors: 0,
            bus_errors: 0,
            error_frames: 0,
            records_dropped: 0,
            faults_seen: Faults::NONE,
            latched_at_stop: Faults::NONE,
            state_at_stop: DaemonState::Running,
            state_after_stop: DaemonState::Shutdown,
            pwm_before_stop: true,
            pwm_at_stop: false,
            events_dropped: 0,
            hold_frames: 0,
            updates_applied: 0,
            error: None,
        }
    }

    fn plan(dt: f64, steps: &[StepEvent], line_current: bool) -> StreamPlan {
        StreamPlan {
            dt,
            f_grid_hz: 50.0,
            vo_ref_v: 400.0,
            line_current,
            steps: StepSchedule::fixed(steps),
        }
    }

    fn stream(records: &[TickRecord], plan: StreamPlan) -> ControlFigures {
        let mut s = SummaryStream::new(plan);
        for r in records {
            s.push(r);
        }
        s.finish()
    }

    const PAPER_STEPS: [StepEvent; 2] = [
        StepEvent {
            seq: 4000,
            connect: true,
        },
        StepEvent {
            seq: 20_000,
            connect: false,
        },
    ];

    /// 20 kHz, 50 Hz; v_o dips 10 V * exp(-t / 20 ms) at the connection
    /// (seq 4000) and rises 6 V * exp(-t / 30 ms) at the disconnection
    /// (seq 20 000); i_s has a 2 % third harmonic.
    fn synthetic(n: u64) -> Vec<TickRecord> {
        let dt = 5e-5;
        (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let th = core::f64::consts::TAU * 50.0 * t;
                let mut v = 400.0 + 2.0 * (2.0 * th).sin();
                if k >= 4000 {
                    v -= 10.0 * (-(t - 0.2) / 0.02).exp();
                }
                if k >= 20_000 {
                    v += 6.0 * (-(t - 1.0) / 0.03).exp();
                }
                TickRecord {
                    seq: k,
                    v_o: v,
                    i_s: 6.0 * th.cos() + 0.12 * (3.0 * th).cos() + 0.03 * (5.0 * th).sin(),
                    ..TickRecord::default()
                }
            })
            .collect()
    }

    #[test]
    fn a_synthetic_step_and_harmonics_are_measured_on_the_stream() {
        let dt = 5e-5;
        let n = 24_000u64;
        let c = stream(&synthetic(n), plan(dt, &PAPER_STEPS, true));
        let s = summarize(
            &c,
            &outcome(n),
            &RunFacts {
                name: "t",
                rt: "test",
                voltage_divider: 5,
                events: &[],
                split: false,
            },
        );
        let m = s.connect.expect("connect measured");
        // The half-cycle average of the dip peaks below 10 V.
        assert!(m.deviation_v > 5.0 && m.deviation_v < 10.0, "{m:?}");
        assert!(m.extreme_v < 0.0);
        assert!((m.t_s - 0.2).abs() < 1e-12, "{m:?}");
        let d = s.disconnect.expect("disconnect measured");
        assert!(d.extreme_v > 2.0 && d.extreme_v < 6.0, "{d:?}");
        let h = s.harmonics.as_ref().expect("window found");
        assert!((h.pct(3) - 2.0).abs() < 1e-6, "{}", h.pct(3));
        assert!((h.pct(5) - 0.5).abs() < 1e-6, "{}", h.pct(5));
        // 20 cycles ending at the disconnection at 1.0 s.
        let [a, b] = s.window_s.expect("window");
        assert!((a - 0.6).abs() < 1e-9 && (b - 1.0).abs() < 1e-9, "{a} {b}");
        assert!(
            (s.vo_mean_v.unwrap() - 400.0).abs() < 1e-6,
            "{:?}",
            s.vo_mean_v
        );
        assert!((s.recorded_s - 1.2).abs() < 1e-12);
        assert_eq!(s.late_steps, 0);
        assert!(s.to_string().contains("%I3 2.00"), "{s}");
        let j = s.to_json();
        let v: serde_json::Value = serde_json::from_str(&j).expect("JSON");
        assert!(
            (v["harmonics"]["i3_percent"].as_f64().unwrap() - 2.0).abs() < 1e-6,
            "{j}"
        );
        assert_eq!(v["harmonics"]["percent"].as_array().map(Vec::len), Some(41));
        assert!(j.contains("\"name\":\"t\""), "{j}");
        assert!(j.contains("\"disconnect\":{\"t_s\":"), "{j}");
        assert_eq!(jstr("a\"b\\\n"), "\"a\\\"b\\\\\\u000a\"");
        assert_eq!(jnum(f64::NAN), "null");
    }

    /// The batch computation the summary used before it streamed (the
    /// whole record kept, gaps interpolated, `metrics` over the arrays):
    /// the reference the stream must equal bit for bit.
    fn batch(records: &[TickRecord], p: &StreamPlan) -> ControlFigures {
        let dt = p.dt;
        let steps = p.steps.applied();
        let first = records[0].seq;
        let (mut v_o, mut i_s) = (Vec::new(), Vec::new());
        let mut prev: Option<&TickRecord> = None;
        for r in records {
            if let Some(q) = prev {
                if r.seq <= q.seq {
                    continue;
                }
                let gap = r.seq - q.seq;
                for j in 1..gap {
                    let w = j as f64 / gap as f64;
                    v_o.push(q.v_o + w * (r.v_o - q.v_o));
                    i_s.push(q.i_s + w * (r.i_s - q.i_s));
                }
            }
            v_o.push(r.v_o);
            i_s.push(r.i_s);
            prev = Some(r);
        }
        let half = (0.5 / (p.f_grid_hz * dt)).round() as usize;
        let pc = (1.0 / (p.f_grid_hz * dt)).round() as usize;
        let avg = metrics::moving_average(&v_o, half);
        let n = v_o.len();
        let index_of = |seq: u64| (seq.saturating_sub(first) as usize).min(n);
        let conn = steps.iter().position(|s| s.connect);
        let step_at = |i: usize| {
            let from = index_of(steps[i].seq);
            let to = steps.get(i + 1).map_or(n, |s| index_of(s.seq));
            let mut m = metrics::step_metrics(&avg, dt, from, to, p.vo_ref_v, SETTLING_BAND);
            m.t_s = steps[i].seq as f64 * dt;
            m
        };
        let connect = conn.filter(|&i| index_of(steps[i].seq) < n).map(step_at);
        let disc = conn.and_then(|c| (c + 1..steps.len()).find(|&j| !steps[j].connect));
        let disconnect = disc.filter(|&j| index_of(steps[j].seq) < n).map(step_at);
        let (end, max_cycles) = match (conn, disc) {
            (Some(c), Some(d)) => {
                let (ic, id) = (index_of(steps[c].seq), index_of(steps[d].seq));
                (id, (id.saturating_sub(ic) / 2) / pc)
            }
            _ => (n, n / pc),
        };
        let cycles = max_cycles.min(WINDOW_CYCLES);
        let start = end - cycles * pc;
        ControlFigures {
            dt,
            samples: n as u64,
            records: records.len() as u64,
            first_seq: first,
            connect,
            disconnect,
            window_s: (cycles > 0).then(|| {
                [
                    (first as usize + start) as f64 * dt,
                    (first as usize + end) as f64 * dt,
                ]
            }),
            harmonics: (cycles > 0 && p.line_current)
                .then(|| spectrum(&i_s[start..end], pc as f64))
                .flatten(),
            vo_mean_v: (cycles > 0).then(|| metrics::mean(&v_o[start..end])),
            late_steps: 0,
            timing: records.iter().fold(DeadlineStats::default(), |mut t, r| {
                t.push(r);
                t
            }),
        }
    }

    fn same(a: &ControlFigures, b: &ControlFigures) {
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }

    #[test]
    fn settling_follows_a_remote_vo_ref_set() {
        // The synthetic run shifted to 420 V, the records saying so (a
        // remote `vo_ref_v = 420` before the steps): the band is +-2.1 V
        // around 420 V, not around the configured 400 V (where v_o would
        // never be inside it).
        let dt = 5e-5;
        let at_420: Vec<TickRecord> = synthetic(24_000)
            .into_iter()
            .map(|r| TickRecord {
                v_o: r.v_o + 20.0,
                vo_ref: 420.0,
                ..r
            })
            .collect();
        let at_400 = stream(&synthetic(24_000), plan(dt, &PAPER_STEPS, true));
        let c = stream(&at_420, plan(dt, &PAPER_STEPS, true));
        let (conn, conn_400) = (
            c.connect.expect("connect"),
            at_400.connect.expect("connect"),
        );
        // 10 V * exp(-t / 20 ms) leaves a 2.1 V band (0.525 %) a little
        // earlier than the 2.0 V one at 400 V, and settles at all.
        let s = conn.settling_s.expect("settled against 420 V");
        let s400 = conn_400.settling_s.expect("settled");
        assert!(s > 0.02 && s <= s400, "{s} vs {s400} at 400 V");
        assert!((conn.deviation_v - conn_400.deviation_v).abs() < 1e-9);
    }

    #[test]
    fn the_stream_equals_the_batch_computation_bit_for_bit() {
        let dt = 5e-5;
        let mut records = synthetic(26_000);
        // Not starting at 0, lost and superseded samples, a repeat.
        records.drain(..1500);
        records.retain(|r| r.seq % 997 != 3 && !(9000..9040).contains(&r.seq));
        records.insert(5000, records[4999]);
        for steps in [
            &PAPER_STEPS[..],
            &PAPER_STEPS[..1],
            &[],
            // A disconnection applied after the last record.
            &[
                PAPER_STEPS[0],
                StepEvent {
                    seq: 90_000,
                    connect: false,
                },
            ],
            // Connection before the first record, two steps on one sample.
            &[
                StepEvent {
                    seq: 10,
                    connect: true,
                },
                StepEvent {
                    seq: 12_000,
                    connect: false,
                },
                StepEvent {
                    seq: 12_000,
                    connect: true,
                },
            ],
        ] {
            for line_current in [true, false] {
                let p = plan(dt, steps, line_current);
                let c = stream(&records, p.clone());
                same(&c, &batch(&records, &p));
                if steps.len() == 2 && steps[1].seq == 20_000 {
                    // Not two empty reports alike: everything was measured.
                    assert!(c.connect.is_some() && c.disconnect.is_some(), "{c:?}");
                    assert_eq!(c.harmonics.is_some(), line_current, "{c:?}");
                }
            }
        }
        // Short runs: under a cycle, under the window.
        for len in [1usize, 150, 399, 400, 5000] {
            let p = plan(dt, &PAPER_STEPS, true);
            same(
                &stream(&records[..len], p.clone()),
                &batch(&records[..len], &p),
            );
        }
    }

    #[test]
    fn the_stream_holds_the_same_state_after_any_number_of_ticks() {
        // 20 kHz, 50 Hz: 200 (average) + 2 x 8000 (20 cycles) samples,
        // whether the run is a second or ten minutes long.
        let mut s = SummaryStream::new(plan(5e-5, &PAPER_STEPS, true));
        let bound = 200 + 2 * WINDOW_CYCLES * 400;
        let mut r = TickRecord::default();
        for k in 0..12_000_000u64 {
            r.seq = k;
            r.v_o = 400.0 + (k % 400) as f64 * 1e-3;
            r.i_s = (k % 400) as f64;
            s.push(&r);
            if k == 20_000 || k == 12_000_000 - 1 {
                assert!(s.retained_samples() <= bound, "{}", s.retained_samples());
                assert!(s.ring_vo.len() <= s.ring_cap && s.ring_is.len() <= s.ring_cap);
            }
        }
        let c = s.finish();
        assert_eq!(c.samples, 12_000_000);
        assert!(c.connect.is_some() && c.disconnect.is_some());
    }

    #[test]
    fn a_step_learned_late_is_counted() {
        let applied = Arc::new(vec![AtomicU64::new(u64::MAX)]);
        let mut p = plan(5e-5, &[], true);
        p.steps = StepSchedule::live(Arc::clone(&applied), vec![true]);
        let mut s = SummaryStream::new(p);
        let records = synthetic(6000);
        for r in &records[..5000] {
            s.push(r);
        }
        // Applied at sample 4000, learned at sample 5000.
        applied[0].store(4000, Relaxed);
        for r in &records[5000..] {
            s.push(r);
        }
        let c = s.finish();
        assert_eq!(c.late_steps, 1);
        assert!(c.connect.is_some());
    }

    #[test]
    fn the_json_says_how_the_run_stopped_and_what_it_published() {
        let c = stream(&synthetic(2000), plan(5e-5, &[], true));
        let mut s = summarize(
            &c,
            &outcome(2000),
            &RunFacts {
                name: "t",
                rt: "test",
                voltage_divider: 5,
                events: &[],
                split: false,
            },
        );
        s.telemetry = Some(TelemetryFigures {
            sample_batches: 7,
            dropped: 2,
            ..TelemetryFigures::default()
        });
        s.recording = Some(RecordingFigures {
            error: Some("No space left".into()),
            failed: Some(RecordingFailed {
                seq: 1200,
                t_s: 0.06,
                state: "running",
            }),
            required: true,
            ..RecordingFigures::default()
        });
        let j = s.to_json();
        for key in [
            "\"state_at_stop\":\"shutdown\"",
            "\"state_before_stop\":\"running\"",
            "\"pwm_before_stop\":true",
            "\"pwm_at_stop\":false",
            "\"telemetry\":{\"sample_batches\":7,",
            "\"dropped\":2,\"error\":null}",
            "\"recording\":{\"files\":[],",
            "\"error\":\"No space left\",\"failed\":{\"seq\":1200,\"t_s\":0.06,\"state\":\"running\"},\"required\":true}",
        ] {
            assert!(j.contains(key), "{key} not in {j}");
        }
        let t = s.to_string();
        assert!(
            t.contains("stop came in running (PWM on), at stop shutdown (PWM off)"),
            "{t}"
        );
    }
}
