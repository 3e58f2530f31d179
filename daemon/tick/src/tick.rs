//! One control tick, as a pure core: [`Tick`] owns the control law (the
//! full cascade, or the split topology's DC-bus loop), the [`Supervisor`]
//! and the deadline accounting, and [`Tick::step`] turns one decoded
//! input (the stage's samples or report) into the answer to send and the
//! tick's record. No I/O, no clock, no allocation after [`Tick::new`]: the
//! RT loop (`vsc-rt`) adds the bus, the time stamps and the rings.
//!
//! Order inside a tick (the daemon's, unchanged):
//! 1. at a voltage-loop tick boundary the caller hands in the pending
//!    commands ([`Tick::command`]): parameter sets act on the law, then on
//!    the supervisor;
//! 2. [`Tick::step`]: the law on the input, the supervisor on what the
//!    tick observed (its verdict enables, resets and sets Vo_ref on the
//!    law), the answer with PWM only when both allow it;
//! 3. after the send the caller reports the tick's times
//!    ([`Tick::account`]): overruns feed the next tick's observation.

use vsc_control::{Controller, CurrentRefs, Duty, OuterLoop};
use vsc_proto::{DaemonState, Faults, StageReport, TickRecord};

use crate::deadline::{DeadlineMonitor, TickTimes};
use crate::params::Topology;
use crate::supervisor::{Command, Limits, Observation, Supervisor, Transition};

/// The decoded frame a tick runs on.
#[derive(Clone, Copy, Debug)]
pub enum Input {
    /// Full topology: the stage's samples.
    Samples(vsc_proto::Samples),
    /// Split topology: the stage's report.
    Report(StageReport),
}

impl Input {
    /// The bus voltage the input carries \[V\].
    pub fn v_o(&self) -> f64 {
        match self {
            Input::Samples(s) => s.v_o,
            Input::Report(r) => r.v_o,
        }
    }
}

/// What the tick answers (the caller adds the counters and encodes it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Answer {
    /// Full topology: the modulation index (0 with PWM off) and the enable.
    Duty(Duty),
    /// Split topology: the current references (0 with PWM off) and the
    /// enable.
    Reference {
        /// i_p,ref \[A\].
        ip_ref: f64,
        /// i_q,ref \[A\].
        iq_ref: f64,
        /// PWM enabled.
        enable: bool,
    },
}

impl Answer {
    /// PWM enabled in the answer.
    pub fn pwm(&self) -> bool {
        match *self {
            Answer::Duty(d) => d.enable,
            Answer::Reference { enable, .. } => enable,
        }
    }
}

/// The result of one [`Tick::step`].
#[derive(Clone, Copy, Debug)]
pub struct Step {
    /// What to send.
    pub answer: Answer,
    /// The record: samples, internals, state and faults after the tick
    /// (`seq`, `t_ns` and the timings are the caller's to fill).
    pub record: TickRecord,
    /// The supervisor's transition on this tick, if any.
    pub transition: Option<Transition>,
}

/// The split topology's share: the DC-bus loop and whether the supervisor
/// lets it run.
#[derive(Clone, Debug)]
struct SplitLaw {
    outer: OuterLoop,
    enabled: bool,
}

/// The law a tick runs.
// One per loop, built once and never moved on the RT path: the variants'
// sizes do not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
enum Law {
    /// Every loop: the controller on the samples.
    Full(Controller),
    /// The DC-bus loop on the stage's reports (`ctl` kept for its
    /// parameters, it does not run).
    Split(Controller, SplitLaw),
}

/// Controller + supervisor + deadline accounting of the RT loop.
#[derive(Clone, Debug)]
pub struct Tick {
    law: Law,
    sup: Supervisor,
    monitor: DeadlineMonitor,
    consecutive_overruns: u64,
    divider: u64,
    /// `ticks % divider`.
    phase: u64,
    ticks: u64,
    updates_applied: u64,
}

impl Tick {
    /// The tick of `topology` (in split the DC-bus loop is built from
    /// `ctl`'s parameters: the design, Vo_ref, Q_ref, limits; `ctl` itself
    /// does not run). `voltage_divider`: which ticks are voltage-loop
    /// boundaries (1 in split); `period_ns`: the tick period.
    pub fn new(
        ctl: Controller,
        limits: Limits,
        topology: Topology,
        voltage_divider: u32,
        period_ns: u64,
    ) -> Self {
        let law = match topology {
            Topology::Full => Law::Full(ctl),
            Topology::Split => {
                // The parameters were validated with the controller's.
                let outer = OuterLoop::new(&ctl.params().outer())
                    .unwrap_or_else(|_| unreachable!("validated with the controller"));
                Law::Split(
                    ctl,
                    SplitLaw {
                        outer,
                        enabled: false,
                    },
                )
            }
        };
        Self {
            law,
            sup: Supervisor::new(limits),
            monitor: DeadlineMonitor::new(period_ns),
            consecutive_overruns: 0,
            divider: u64::from(voltage_divider.max(1)),
            phase: 0,
            ticks: 0,
            updates_applied: 0,
        }
    }

    /// The split topology (StageReport in, Reference out).
    pub fn is_split(&self) -> bool {
        matches!(self.law, Law::Split(..))
    }

    /// Ticks run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Parameter sets applied.
    pub fn updates_applied(&self) -> u64 {
        self.updates_applied
    }

    /// The next tick starts a voltage-loop period: commands act there.
    pub fn at_voltage_boundary(&self) -> bool {
        self.phase == 0
    }

    /// The tick that just ran was in the slow (DC-bus loop) group: every
    /// `voltage_divider`-th controller tick (every tick in split).
    pub fn was_slow(&self) -> bool {
        match &self.law {
            Law::Full(c) => c.last_was_voltage_tick(),
            Law::Split(..) => true,
        }
    }

    /// The controller (full: the one running; split: its parameters).
    pub fn controller(&self) -> &Controller {
        match &self.law {
            Law::Full(c) | Law::Split(c, _) => c,
        }
    }

    /// The supervisor.
    pub fn supervisor(&self) -> &Supervisor {
        &self.sup
    }

    /// The deadline monitor.
    pub fn monitor(&self) -> &DeadlineMonitor {
        &self.monitor
    }

    /// The deadline monitor, to count stale samples.
    pub fn monitor_mut(&mut self) -> &mut DeadlineMonitor {
        &mut self.monitor
    }

    /// The deadline monitor, taken at the end of a run.
    pub fn into_monitor(self) -> DeadlineMonitor {
        self.monitor
    }

    /// One command, at a voltage-loop boundary: a parameter set acts on
    /// the law at once (the whole set, before this tick's DC-bus loop),
    /// then the supervisor takes the command.
    pub fn command(&mut self, c: Command) -> Option<Transition> {
        if let Command::Apply(u) = c {
            match &mut self.law {
                Law::Full(ctl) => {
                    ctl.set_q_ref(u.q_ref_var);
                    if let Some(d) = u.design {
                        ctl.set_dc_bus_design(&d);
                    }
                }
                Law::Split(_, law) => {
                    law.outer.set_q_ref(u.q_ref_var);
                    if let Some(d) = u.design {
                        law.outer.set_dc_bus_design(&d);
                    }
                }
            }
            self.updates_applied += 1;
        }
        let t = self.sup.command(c);
        self.halt_on(t)
    }

    /// A trip the loop detected itself (CAN timeout, bus-off).
    pub fn trip(&mut self, f: Faults) -> Option<Transition> {
        let t = self.sup.trip(f);
        self.halt_on(t)
    }

    /// The input stream's E2E error total changed (checked on every
    /// rejected frame: with every frame bad no tick runs).
    pub fn rx_errors(&mut self, total: u64) -> Option<Transition> {
        let t = self.sup.rx_errors(total);
        self.halt_on(t)
    }

    /// Stop: the supervisor's Shutdown.
    pub fn stop(&mut self) -> Option<Transition> {
        let t = self.sup.stop();
        self.halt_on(t)
    }

    /// A transition into Fault or Shutdown halts the law (every way the
    /// supervisor can get there goes through here).
    fn halt_on(&mut self, t: Option<Transition>) -> Option<Transition> {
        if let Some(t) = t
            && t.from != t.to
            && matches!(t.to, DaemonState::Fault | DaemonState::Shutdown)
        {
            self.halt();
        }
        t
    }

    /// The law off and at rest (done by the tick on entry to Fault or
    /// Shutdown).
    fn halt(&mut self) {
        match &mut self.law {
            Law::Full(ctl) => {
                ctl.set_enabled(false);
                ctl.reset();
            }
            Law::Split(_, law) => {
                law.enabled = false;
                law.outer.hold_reset();
            }
        }
    }

    /// One tick on `input` (the topology's kind); `e2e_errors`: the input
    /// stream's error total.
    pub fn step(&mut self, input: &Input, e2e_errors: u64) -> Step {
        let overruns = self.consecutive_overruns;
        let (mut rec, obs, law_on, m, refs) = match (input, &mut self.law) {
            (Input::Report(r), Law::Split(_, law)) => step_split(law, r, e2e_errors, overruns),
            (Input::Samples(s), Law::Full(ctl)) => step_full(ctl, s, e2e_errors, overruns),
            // The loop decodes only the topology's input kind.
            _ => unreachable!("an input of the other topology"),
        };
        let v = self.sup.on_tick(&obs);
        match &mut self.law {
            Law::Full(ctl) => {
                if v.reset_controller {
                    ctl.reset();
                }
                ctl.set_enabled(v.enable);
                ctl.set_vo_ref(v.vo_ref);
            }
            Law::Split(_, law) => {
                if v.reset_controller || (v.enable && !law.enabled) {
                    law.outer.hold_reset();
                }
                law.enabled = v.enable;
                law.outer.set_vo_ref(v.vo_ref);
            }
        }
        let pwm = law_on && v.pwm;
        let answer = match input {
            Input::Samples(_) => Answer::Duty(if pwm {
                Duty { m, enable: true }
            } else {
                Duty::OFF
            }),
            Input::Report(_) => Answer::Reference {
                ip_ref: if pwm { refs.ip_ref } else { 0.0 },
                iq_ref: if pwm { refs.iq_ref } else { 0.0 },
                enable: pwm,
            },
        };
        if let Answer::Duty(d) = answer {
            rec.m = d.m;
        }
        rec.faults = self.sup.latched().bits();
        rec.state = self.sup.state().raw();
        rec.pwm = pwm;
        self.ticks += 1;
        // `ticks % divider`, counted (no division per tick).
        self.phase += 1;
        if self.phase >= self.divider {
            self.phase = 0;
        }
        rec.slow = self.was_slow();
        Step {
            answer,
            record: rec,
            transition: self.halt_on(v.transition),
        }
    }

    /// The times of the tick that just ran; `missed` the periods skipped
    /// after it. Updates the run of consecutive overruns the next tick's
    /// observation carries.
    pub fn account(&mut self, t: &TickTimes, missed: u64) {
        let slow = self.was_slow();
        self.consecutive_overruns = self.monitor.record(t, slow, missed);
    }

    /// The state now.
    pub fn state(&self) -> DaemonState {
        self.sup.state()
    }

    /// The latched faults now.
    pub fn latched(&self) -> Faults {
        self.sup.latched()
    }

    /// The DC-bus reference in use \[V\] (the supervisor's ramp).
    pub fn vo_ref(&self) -> f64 {
        match &self.law {
            Law::Full(c) => c.vo_ref(),
            Law::Split(_, law) => law.outer.vo_ref(),
        }
    }
}

/// The full topology's control step: the controller on the samples. Returns
/// the record (identity fields filled by the caller), the supervisor's
/// observation, whether the controller ran enabled, the modulation and the
/// references.
fn step_full(
    ctl: &mut Controller,
    s: &vsc_proto::Samples,
    e2e_errors: u64,
    consecutive_overruns: u64,
) -> (TickRecord, Observation, bool, f64, CurrentRefs) {
    let d = ctl.step(&s.into());
    let st = ctl.internals();
    let obs = Observation {
        v_s: s.v_s,
        is_ref: st.is_ref,
        ip_ref: st.ip_ref,
        v_o: s.v_o,
        i_s: s.i_s,
        pll_locked: st.locked,
        v1: st.v1,
        f_hz: st.omega / core::f64::consts::TAU,
        stage_fault: s.stage_fault,
        e2e_errors,
        consecutive_overruns,
    };
    let rec = TickRecord {
        v_s: s.v_s,
        i_s: s.i_s,
        v_o: s.v_o,
        ip_ref: st.ip_ref,
        iq_ref: st.iq_ref,
        theta: st.theta,
        omega: st.omega,
        v1: st.v1,
        m: 0.0,
        vo_ref: st.vo_ref,
        q_ref: st.q_ref,
        // Identity, state and timings: filled by the tick and the loop.
        ..TickRecord::default()
    };
    let refs = CurrentRefs {
        ip_ref: st.ip_ref,
        iq_ref: st.iq_ref,
    };
    (rec, obs, d.enable, d.m, refs)
}

/// The split topology's control step: the DC-bus loop on the stage's report
/// (when the supervisor lets it run; else held at rest).
///
/// What the supervisor can judge here is what the stage reports: v_s is not
/// seen (0: the frozen-v_s check is off, the stage's PLL judges the grid
/// through V1, frequency and lock), i_s is the report period's peak |i_s|
/// (overcurrent), and the frozen-i_s check is off (`is_ref` 0: a peak
/// quantised to 0.1 A can legitimately repeat; the stage trips on its own
/// tick). A stage trip or a fired reference watchdog is a stage fault.
fn step_split(
    law: &mut SplitLaw,
    r: &StageReport,
    e2e_errors: u64,
    consecutive_overruns: u64,
) -> (TickRecord, Observation, bool, f64, CurrentRefs) {
    law.outer.apply_pending();
    let refs = if law.enabled {
        law.outer.set_grid_freq(r.grid_freq_hz);
        law.outer.step(r.v_o, r.v1)
    } else {
        law.outer.hold_reset();
        CurrentRefs::default()
    };
    let obs = Observation {
        v_s: 0.0,
        is_ref: 0.0,
        ip_ref: refs.ip_ref,
        v_o: r.v_o,
        i_s: r.is_peak,
        pll_locked: r.pll_locked,
        v1: r.v1,
        f_hz: r.grid_freq_hz,
        stage_fault: r.stage_fault || r.ref_timeout,
        e2e_errors,
        consecutive_overruns,
    };
    let rec = TickRecord {
        v_s: 0.0,
        i_s: r.is_peak,
        v_o: r.v_o,
        ip_ref: refs.ip_ref,
        iq_ref: refs.iq_ref,
        theta: 0.0,
        omega: r.grid_freq_hz * core::f64::consts::TAU,
        v1: r.v1,
        m: 0.0,
        vo_ref: law.outer.vo_ref(),
        q_ref: law.outer.q_ref(),
        ..TickRecord::default()
    };
    (rec, obs, law.enabled, 0.0, refs)
}
