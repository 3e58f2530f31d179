//! The supervisor: the daemon's state machine and its protections, as a
//! pure core (no I/O, no clock, no allocation) stepped once per control tick
//! by the RT loop.
//!
//! ```text
//!  Init --first sample--> WaitGrid --PLL locked, grid in range, v_o >= precharge--> Ramp
//!  Ramp --Vo_ref reached its setpoint--> Run
//!  WaitGrid | Ramp | Run --any protection--> Fault (latched)
//!  Fault --ResetFault command, no trip condition present--> WaitGrid
//!  any --Stop command / shutdown--> Stop
//! ```
//!
//! - **WaitGrid**: PWM off, the PLL runs; the bus precharges through the
//!   diodes to the rectified peak.
//! - **Ramp**: PWM on; Vo_ref starts at the rectified peak (the PLL's V1,
//!   at most the setpoint) and rises at `ramp_v_per_s` to the setpoint.
//! - **Run**: closed-loop control at the setpoint.
//! - **Fault**: PWM off; the fault bits that tripped stay latched, the
//!   controller is reset (integrators cleared) on entry, so a restart after
//!   a reset starts from rest. Only [`Command::ResetFault`] leaves Fault, and
//!   only when no trip condition is present at that tick (else the reset is
//!   refused and recorded). The one exception is the bus-off restart
//!   policy: with `bus_off_restarts > 0`, a Fault whose only latched bits are
//!   bus-off (and the CAN timeout it causes) restarts by itself after
//!   `restart_delay_s` of healthy ticks, at most that many times.
//!
//! Protections (thresholds in [`ProtectParams`]):
//! - overvoltage `v_o > vo_max_v` and overcurrent `|i_s| > i_max_a` in every
//!   state: they trip on the tick whose sample shows them, and that tick's
//!   Duty already has PWM off ([`Verdict::pwm`]);
//! - undervoltage `v_o < vo_min_v` in Ramp and Run;
//! - grid amplitude (PLL V1) or frequency outside its window in Ramp and
//!   Run for longer than `ride_through_s`; PLL unlocked for longer than
//!   `pll_unlock_s`;
//! - a fault reported by the stage (`Samples.stage_fault`) in Ramp and Run;
//! - a frozen measurement in Ramp and Run (sensor fault): v_s bit-identical
//!   for `stuck_s` away from 0 (a live grid never is; at 0 it is a lost
//!   grid, for the PLL and the grid window); i_s identical for
//!   `stuck_current_s` while |i_s,ref| exceeded [`MOVING_CURRENT_A`] on
//!   every tick of that time (a 50 Hz current of 1 A peak stays within one
//!   2 mA step for about 8 ticks at its crest; a blind current loop winds
//!   up within milliseconds, so this window is short); v_o identical while
//!   |i_p,ref| did (power through the bus makes a ripple at twice the grid
//!   frequency). Both windows start at the first tick of the demand and a
//!   tick without one resets them: a valid command never trips them on
//!   the tick it is applied. At no load i_s and v_o may legitimately sit
//!   still for a long time, so they are only judged while current flows;
//! - more than `e2e_max_errors` E2E errors in a window of
//!   `e2e_window_periods` ticks, checked on every tick and on every rejected
//!   frame ([`Supervisor::rx_errors`]: with every frame bad no tick runs);
//! - `overrun_limit` consecutive deadline overruns;
//! - CAN timeout and bus-off, detected by the loop ([`Supervisor::trip`]).
//!
//! Every transition is returned as a [`Transition`] with its cause, for the
//! loop to timestamp and publish.

use crate::params::{ProtectParams, SupervisorParams};
use vsc_proto::{DaemonState, Faults};

/// Reference current above which i_s and v_o must move \[A\].
pub const MOVING_CURRENT_A: f64 = 1.0;

/// Detects a measurement frozen for a window while it must move.
///
/// The window counts only ticks of an uninterrupted demand: its first tick
/// is the reference the following ones are compared with, a tick without
/// demand resets it. A signal that sat still while nothing was demanded (at
/// no load i_s and v_o may, for minutes) therefore gets the whole window to
/// move once a demand arrives: a valid command never trips it on the tick
/// it is applied.
#[derive(Clone, Copy, Debug, Default)]
struct Frozen {
    /// The value at the previous demanded tick.
    last: f64,
    /// Consecutive demanded ticks identical to `last` after the first one.
    same: u64,
    /// The previous tick had a demand (`last` is its value).
    demanded: bool,
}

impl Frozen {
    /// `must_move` says whether a live signal changes at this tick's
    /// conditions; returns whether it has stayed identical for `window`
    /// ticks since the first tick of the present demand.
    fn step(&mut self, x: f64, must_move: bool, window: u64) -> bool {
        if !must_move {
            self.demanded = false;
            self.same = 0;
            return false;
        }
        if self.demanded && x.to_bits() == self.last.to_bits() {
            self.same += 1;
        } else {
            self.last = x;
            self.same = 0;
        }
        self.demanded = true;
        window > 0 && self.same >= window
    }
}

/// What the loop observed on one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    /// Grid voltage \[V\].
    pub v_s: f64,
    /// Line-current reference of the current loop \[A\].
    pub is_ref: f64,
    /// Active-current reference of the DC-bus loop \[A\].
    pub ip_ref: f64,
    /// Bus voltage \[V\].
    pub v_o: f64,
    /// Line current \[A\].
    pub i_s: f64,
    /// The PLL reports lock.
    pub pll_locked: bool,
    /// Grid amplitude from the PLL \[V, peak\].
    pub v1: f64,
    /// Grid frequency from the PLL \[Hz\].
    pub f_hz: f64,
    /// The stage reports a fault of its own.
    pub stage_fault: bool,
    /// E2E errors on the Samples stream so far (cumulative).
    pub e2e_errors: u64,
    /// Consecutive overrunning ticks up to this one.
    pub consecutive_overruns: u64,
}

/// Commands from outside the RT loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// Clear a latched fault (refused while a trip condition is present).
    ResetFault,
    /// Stop: PWM off for good.
    Stop,
    /// A new parameter set, validated outside the loop, applied as a whole
    /// at one voltage-loop tick boundary (double-buffered: the complete set
    /// travels in the command).
    Apply(ParamUpdate),
}

/// A complete, validated parameter set for [`Command::Apply`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamUpdate {
    /// The set Vo_ref (`control.vo_ref_v`) \[V\]: the reference in use slews to it at `ramp_v_per_s`.
    pub vo_ref_v: f64,
    /// Reactive power reference \[var\].
    pub q_ref_var: f64,
    /// A new DC-bus design (scheme and gains), if it changed.
    pub design: Option<vsc_control::design::DcBusDesign>,
}

/// Why a transition happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cause {
    /// The first sample arrived.
    Start,
    /// PLL locked, grid in range and the bus precharged.
    GridReady,
    /// Vo_ref reached its setpoint.
    RampDone,
    /// Protections tripped (the bits newly latched).
    Trip(Faults),
    /// A reset command cleared the latched faults.
    Reset,
    /// A reset command was refused: these trip conditions are still present.
    ResetRefused(Faults),
    /// The bus-off restart policy cleared the fault.
    AutoRestart,
    /// Stop command or shutdown.
    Stop,
}

impl Cause {
    /// A short name for logs and JSON.
    pub fn label(self) -> &'static str {
        match self {
            Cause::Start => "start",
            Cause::GridReady => "grid_ready",
            Cause::RampDone => "ramp_done",
            Cause::Trip(_) => "trip",
            Cause::Reset => "reset",
            Cause::ResetRefused(_) => "reset_refused",
            Cause::AutoRestart => "auto_restart",
            Cause::Stop => "stop",
        }
    }

    /// The fault bits the cause carries (trip, refused reset).
    pub fn faults(self) -> Faults {
        match self {
            Cause::Trip(f) | Cause::ResetRefused(f) => f,
            _ => Faults::NONE,
        }
    }
}

/// One recorded transition (a refused reset has `from == to`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transition {
    /// Supervisor tick it happened on.
    pub tick: u64,
    /// State before.
    pub from: DaemonState,
    /// State after.
    pub to: DaemonState,
    /// Why.
    pub cause: Cause,
    /// Latched faults after the transition.
    pub latched: Faults,
}

/// What the loop must do on this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Verdict {
    /// The state after this tick.
    pub state: DaemonState,
    /// PWM may be enabled on this tick's Duty.
    pub pwm: bool,
    /// The controller loops should run (enabled).
    pub enable: bool,
    /// Vo_ref for the controller \[V\].
    pub vo_ref: f64,
    /// The controller must be reset now (entry to Fault).
    pub reset_controller: bool,
    /// The transition on this tick, if any.
    pub transition: Option<Transition>,
}

/// Thresholds in ticks and volts, from the validated configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Protections.
    pub protect: ProtectParams,
    /// Start-up and restart policy.
    pub supervisor: SupervisorParams,
    /// The set Vo_ref (`control.vo_ref_v`) \[V\].
    pub vo_ref_v: f64,
    /// Nominal grid peak \[V\] (a v_s below 5 % of it is no grid, not a
    /// frozen sensor).
    pub v1_nominal: f64,
    /// Sampling period \[s\].
    pub dt: f64,
    /// Consecutive overruns that trip (0 = never).
    pub overrun_limit: u32,
}

/// The state machine (see the module documentation).
#[derive(Clone, Debug)]
pub struct Supervisor {
    lim: Limits,
    state: DaemonState,
    latched: Faults,
    tick: u64,
    vo_ref: f64,
    ramp_step: f64,
    grid_bad_ticks: u64,
    grid_bad_limit: u64,
    unlocked_ticks: u64,
    unlocked_limit: u64,
    /// Ticks of the newest `e2e_max_errors + 1` E2E errors (a ring).
    err_ticks: Box<[u64]>,
    err_head: usize,
    err_count: usize,
    last_errors: u64,
    restarts_left: u32,
    healthy_ticks: u64,
    restart_ticks: u64,
    pending_reset: bool,
    stuck_window: u64,
    stuck_current_window: u64,
    frozen: [Frozen; 3],
}

fn ticks_of(s: f64, dt: f64) -> u64 {
    (s / dt).round().max(0.0) as u64
}

impl Supervisor {
    /// A supervisor in Init.
    pub fn new(lim: Limits) -> Self {
        Self {
            lim,
            state: DaemonState::Init,
            latched: Faults::NONE,
            tick: 0,
            vo_ref: lim.vo_ref_v,
            ramp_step: lim.supervisor.ramp_v_per_s * lim.dt,
            grid_bad_ticks: 0,
            grid_bad_limit: ticks_of(lim.protect.ride_through_s, lim.dt),
            unlocked_ticks: 0,
            unlocked_limit: ticks_of(lim.protect.pll_unlock_s, lim.dt),
            err_ticks: vec![0; lim.protect.e2e_max_errors as usize + 1].into_boxed_slice(),
            err_head: 0,
            err_count: 0,
            last_errors: 0,
            restarts_left: lim.supervisor.bus_off_restarts,
            healthy_ticks: 0,
            restart_ticks: ticks_of(lim.supervisor.restart_delay_s, lim.dt),
            pending_reset: false,
            stuck_window: ticks_of(lim.protect.stuck_s, lim.dt),
            stuck_current_window: ticks_of(lim.protect.stuck_current_s, lim.dt),
            frozen: [Frozen::default(); 3],
        }
    }

    /// The present state.
    pub fn state(&self) -> DaemonState {
        self.state
    }

    /// The latched fault bits.
    pub fn latched(&self) -> Faults {
        self.latched
    }

    /// The Vo_ref the supervisor commands \[V\].
    pub fn vo_ref(&self) -> f64 {
        self.vo_ref
    }

    /// PWM may be on in the present state.
    pub fn pwm_allowed(&self) -> bool {
        matches!(self.state, DaemonState::Ramp | DaemonState::Running)
    }

    fn go(&mut self, to: DaemonState, cause: Cause) -> Transition {
        let from = self.state;
        self.state = to;
        Transition {
            tick: self.tick,
            from,
            to,
            cause,
            latched: self.latched,
        }
    }

    /// Latches `f` and enters Fault (from any state but Stop); returns the
    /// transition, or `None` when nothing new was latched.
    pub fn trip(&mut self, f: Faults) -> Option<Transition> {
        if self.state == DaemonState::Shutdown || f.is_empty() {
            return None;
        }
        let new = Faults::from_bits_truncate(f.bits() & !self.latched.bits());
        if new.is_empty() && self.state == DaemonState::Fault {
            return None;
        }
        self.latched.insert(f);
        self.healthy_ticks = 0;
        Some(self.go(DaemonState::Fault, Cause::Trip(new)))
    }

    /// A command; `ResetFault` acts at the next tick (where the trip
    /// conditions are checked), `Stop` at once.
    pub fn command(&mut self, c: Command) -> Option<Transition> {
        match c {
            Command::ResetFault => {
                self.pending_reset = self.state == DaemonState::Fault;
                None
            }
            Command::Stop => self.stop(),
            Command::Apply(u) => {
                if u.vo_ref_v.is_finite() && u.vo_ref_v > 0.0 {
                    self.lim.vo_ref_v = u.vo_ref_v;
                }
                None
            }
        }
    }

    /// Enters Stop (shutdown); PWM stays off for good.
    pub fn stop(&mut self) -> Option<Transition> {
        (self.state != DaemonState::Shutdown).then(|| self.go(DaemonState::Shutdown, Cause::Stop))
    }

    /// The trip conditions present on this observation, for `state`.
    fn conditions(&mut self, o: &Observation, active: bool) -> Faults {
        let p = &self.lim.protect;
        let mut f = Faults::NONE;
        // NaN compares false: a non-finite sample must trip, not pass.
        if o.v_o.is_nan() || o.v_o > p.vo_max_v {
            f.insert(Faults::OVERVOLTAGE);
        }
        if o.i_s.is_nan() || o.i_s.abs() > p.i_max_a {
            f.insert(Faults::OVERCURRENT);
        }
        if active {
            if o.v_o < p.vo_min_v {
                f.insert(Faults::UNDERVOLTAGE);
            }
            if o.stage_fault {
                f.insert(Faults::STAGE_FAULT);
            }
            let (w, wi) = (self.stuck_window, self.stuck_current_window);
            let [fv_s, fi_s, fv_o] = &mut self.frozen;
            // A v_s near 0 is a lost grid (the PLL and the grid window
            // judge it), not a sensor frozen at a live value.
            let grid_live = o.v_s.abs() > 0.05 * self.lim.v1_nominal;
            let stuck = fv_s.step(o.v_s, grid_live, w)
                | fi_s.step(o.i_s, o.is_ref.abs() > MOVING_CURRENT_A, wi)
                | fv_o.step(o.v_o, o.ip_ref.abs() > MOVING_CURRENT_A, w);
            if stuck {
                f.insert(Faults::SENSOR_FAULT);
            }
            let grid_ok = o.pll_locked
                && (p.grid_v_min_v..=p.grid_v_max_v).contains(&o.v1)
                && (p.grid_f_min_hz..=p.grid_f_max_hz).contains(&o.f_hz);
            self.grid_bad_ticks = if grid_ok { 0 } else { self.grid_bad_ticks + 1 };
            if self.grid_bad_ticks > self.grid_bad_limit && o.pll_locked {
                f.insert(Faults::GRID_FAULT);
            }
            self.unlocked_ticks = if o.pll_locked {
                0
            } else {
                self.unlocked_ticks + 1
            };
            if self.unlocked_ticks > self.unlocked_limit {
                f.insert(Faults::PLL_UNLOCKED);
            }
        } else {
            self.grid_bad_ticks = 0;
            self.unlocked_ticks = 0;
            self.frozen = [Frozen::default(); 3];
        }
        if self.e2e_window(o.e2e_errors) {
            f.insert(Faults::E2E_ERRORS);
        }
        let lim = u64::from(self.lim.overrun_limit);
        if lim > 0 && o.consecutive_overruns >= lim {
            f.insert(Faults::DEADLINE_OVERRUN);
        }
        f
    }

    /// More than `e2e_max_errors` errors within any `e2e_window_periods`
    /// ticks (an exact sliding window over the newest max + 1 errors);
    /// `total` is the cumulative count.
    fn e2e_window(&mut self, total: u64) -> bool {
        let window = u64::from(self.lim.protect.e2e_window_periods);
        let cap = self.err_ticks.len();
        let new = total.saturating_sub(self.last_errors);
        self.last_errors = total;
        for _ in 0..new.min(cap as u64) {
            self.err_ticks[self.err_head] = self.tick;
            self.err_head = (self.err_head + 1) % cap;
            self.err_count = (self.err_count + 1).min(cap);
        }
        // With the ring full, err_head is the oldest of the newest max + 1.
        self.err_count == cap && self.tick - self.err_ticks[self.err_head] < window
    }

    /// A rejected frame between ticks (`total` E2E errors so far): when
    /// every frame is bad no tick runs, yet the error rate must trip. The
    /// window is in ticks, so errors without ticks between them all fall in
    /// one window.
    pub fn rx_errors(&mut self, total: u64) -> Option<Transition> {
        if self.e2e_window(total) {
            self.trip(Faults::E2E_ERRORS)
        } else {
            None
        }
    }

    fn grid_ready(&self, o: &Observation) -> bool {
        let p = &self.lim.protect;
        o.pll_locked
            && o.v_o >= self.lim.supervisor.precharge_v
            && (p.grid_v_min_v..=p.grid_v_max_v).contains(&o.v1)
            && (p.grid_f_min_hz..=p.grid_f_max_hz).contains(&o.f_hz)
            && !o.stage_fault
    }

    /// One tick: protections, then the state machine.
    pub fn on_tick(&mut self, o: &Observation) -> Verdict {
        self.tick += 1;
        let mut reset_controller = false;
        let active = matches!(self.state, DaemonState::Ramp | DaemonState::Running);
        let present = self.conditions(o, active);
        let mut transition = None;
        match self.state {
            DaemonState::Init | DaemonState::Standby => {
                reset_controller = true;
                transition = Some(self.go(DaemonState::WaitGrid, Cause::Start));
            }
            DaemonState::Shutdown => {}
            DaemonState::Fault => {
                if self.pending_reset {
                    self.pending_reset = false;
                    // Latched bits whose condition is level-checked here
                    // must be gone; event-like ones (timeouts, bus-off) are
                    // cleared by the reset.
                    let mut still = present;
                    if o.stage_fault {
                        still.insert(Faults::STAGE_FAULT);
                    }
                    transition = Some(if still.is_empty() {
                        self.latched = Faults::NONE;
                        self.vo_ref = self.lim.vo_ref_v;
                        self.go(DaemonState::WaitGrid, Cause::Reset)
                    } else {
                        self.go(DaemonState::Fault, Cause::ResetRefused(still))
                    });
                } else if self.restarts_left > 0 && self.bus_off_only() {
                    self.healthy_ticks = if present.is_empty() {
                        self.healthy_ticks + 1
                    } else {
                        0
                    };
                    if self.healthy_ticks >= self.restart_ticks {
                        self.restarts_left -= 1;
                        self.latched = Faults::NONE;
                        self.healthy_ticks = 0;
                        self.vo_ref = self.lim.vo_ref_v;
                        transition = Some(self.go(DaemonState::WaitGrid, Cause::AutoRestart));
                    }
                }
                if !present.is_empty() && self.state == DaemonState::Fault {
                    // New conditions while latched are latched too (no
                    // transition record: the state does not change).
                    self.latched.insert(present);
                }
            }
            _ if !present.is_empty() => {
                reset_controller = true;
                transition = self.trip(present);
            }
            DaemonState::WaitGrid => {
                if self.grid_ready(o) {
                    self.vo_ref = o.v1.clamp(0.0, self.lim.vo_ref_v);
                    transition = Some(self.go(DaemonState::Ramp, Cause::GridReady));
                }
            }
            DaemonState::Ramp => {
                self.vo_ref = (self.vo_ref + self.ramp_step).min(self.lim.vo_ref_v);
                if self.vo_ref >= self.lim.vo_ref_v {
                    transition = Some(self.go(DaemonState::Running, Cause::RampDone));
                }
            }
            DaemonState::Running => {
                // A new setpoint is approached at the ramp rate, both ways.
                let d = self.lim.vo_ref_v - self.vo_ref;
                self.vo_ref += d.clamp(-self.ramp_step, self.ramp_step);
            }
        }
        if transition.is_some_and(|t| t.to == DaemonState::Fault && t.from != DaemonState::Fault) {
            reset_controller = true;
        }
        let pwm = self.pwm_allowed();
        Verdict {
            state: self.state,
            pwm,
            enable: pwm,
            vo_ref: self.vo_ref,
            reset_controller,
            transition,
        }
    }

    fn bus_off_only(&self) -> bool {
        self.latched.contains(Faults::BUS_OFF)
            && Faults::from_bits_truncate(
                self.latched.bits() & !(Faults::BUS_OFF | Faults::CAN_TIMEOUT).bits(),
            )
            .is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 50e-6;
    const PEAK: f64 = 325.27;

    fn limits() -> Limits {
        Limits {
            protect: ProtectParams {
                vo_max_v: 480.0,
                vo_min_v: 260.0,
                i_max_a: 25.0,
                grid_v_min_v: 0.85 * PEAK,
                grid_v_max_v: 1.15 * PEAK,
                grid_f_min_hz: 47.0,
                grid_f_max_hz: 53.0,
                ride_through_s: 1.0,
                pll_unlock_s: 0.1,
                e2e_max_errors: 20,
                e2e_window_periods: 2000,
                stuck_s: 0.02,
                stuck_current_s: 0.002,
            },
            supervisor: SupervisorParams {
                precharge_v: 0.9 * PEAK,
                ramp_v_per_s: 1000.0,
                safe_hold_s: 0.05,
                bus_off_restarts: 0,
                restart_delay_s: 0.5,
            },
            vo_ref_v: 400.0,
            v1_nominal: PEAK,
            dt: DT,
            overrun_limit: 10,
        }
    }

    /// A healthy tick; v_s moves with the tick count so it is never frozen.
    fn healthy(v_o: f64) -> Observation {
        static K: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let k = K.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Observation {
            v_s: (k % 1000) as f64,
            v_o,
            i_s: 5.0,
            pll_locked: true,
            v1: PEAK,
            f_hz: 50.0,
            ..Observation::default()
        }
    }

    /// Steps until `state` or `max` ticks; returns the ticks taken. The
    /// grid voltage moves from tick to tick (a live grid), the rest is `o`.
    fn until(s: &mut Supervisor, o: &Observation, state: DaemonState, max: u64) -> u64 {
        until_as_is(s, o, state, max, true)
    }

    fn until_as_is(
        s: &mut Supervisor,
        o: &Observation,
        state: DaemonState,
        max: u64,
        live_grid: bool,
    ) -> u64 {
        for k in 1..=max {
            let mut o = *o;
            if live_grid {
                o.v_s += (k % 7) as f64;
            }
            if s.on_tick(&o).state == state {
                return k;
            }
        }
        panic!("{state:?} not reached in {max} ticks (at {:?})", s.state());
    }

    /// `o` with the grid voltage of tick `k` (moving).
    fn live(o: &Observation, k: u64) -> Observation {
        Observation {
            v_s: o.v_s + (k % 7) as f64,
            ..*o
        }
    }

    fn running() -> Supervisor {
        let mut s = Supervisor::new(limits());
        until(&mut s, &healthy(PEAK), DaemonState::Ramp, 3);
        until(&mut s, &healthy(PEAK), DaemonState::Running, 10_000);
        s
    }

    #[test]
    fn start_up_waits_for_the_grid_then_ramps_at_the_configured_rate() {
        let mut s = Supervisor::new(limits());
        let v = s.on_tick(&healthy(100.0));
        assert_eq!(v.state, DaemonState::WaitGrid);
        assert!(!v.pwm);
        // Not precharged, or not locked: stays.
        for _ in 0..100 {
            assert_eq!(s.on_tick(&healthy(250.0)).state, DaemonState::WaitGrid);
        }
        let unlocked = Observation {
            pll_locked: false,
            ..healthy(PEAK)
        };
        assert_eq!(s.on_tick(&unlocked).state, DaemonState::WaitGrid);
        let v = s.on_tick(&healthy(PEAK));
        assert_eq!(v.state, DaemonState::Ramp);
        assert!(v.pwm && v.enable);
        assert!((v.vo_ref - PEAK).abs() < 1e-9);
        // (400 - 325.27) V at 1000 V/s = 74.73 ms = 1494.6 ticks.
        let n = until(&mut s, &healthy(PEAK), DaemonState::Running, 10_000);
        assert_eq!(n, 1495);
        assert_eq!(s.vo_ref(), 400.0);
    }

    #[test]
    fn a_new_setpoint_in_running_is_reached_at_the_ramp_rate_both_ways() {
        let mut s = running();
        let apply = |v: f64| {
            Command::Apply(ParamUpdate {
                vo_ref_v: v,
                q_ref_var: 0.0,
                design: None,
            })
        };
        assert_eq!(s.command(apply(420.0)), None);
        // 20 V at 1000 V/s = 20 ms = 400 ticks, 0.05 V per tick.
        let mut k = 0;
        while s.vo_ref() < 420.0 - 1e-9 {
            let v = s.on_tick(&healthy(400.0));
            assert_eq!(v.state, DaemonState::Running);
            k += 1;
            assert!(k <= 401, "still at {} V", s.vo_ref());
        }
        assert_eq!(k, 400);
        s.on_tick(&healthy(420.0));
        assert!((s.vo_ref() - 420.0).abs() < 1e-9);
        // Down to 380 V: 800 ticks.
        s.command(apply(380.0));
        let mut k = 0;
        while s.vo_ref() > 380.0 + 1e-9 {
            s.on_tick(&healthy(400.0));
            k += 1;
            assert!(k <= 801);
        }
        assert_eq!(k, 800);
        // A nonsense setpoint is ignored.
        s.command(apply(f64::NAN));
        s.on_tick(&healthy(380.0));
        assert!((s.vo_ref() - 380.0).abs() < 1e-9);
    }

    #[test]
    fn overvoltage_and_overcurrent_trip_on_the_same_tick_and_latch() {
        for (o, f) in [
            (healthy(480.5), Faults::OVERVOLTAGE),
            (
                Observation {
                    i_s: -25.1,
                    ..healthy(400.0)
                },
                Faults::OVERCURRENT,
            ),
            (healthy(f64::NAN), Faults::OVERVOLTAGE),
        ] {
            let mut s = running();
            let v = s.on_tick(&o);
            assert_eq!(v.state, DaemonState::Fault);
            assert!(!v.pwm && v.reset_controller);
            assert_eq!(v.transition.map(|t| t.cause), Some(Cause::Trip(f)));
            // Healthy again: still latched, PWM off.
            for _ in 0..1000 {
                let v = s.on_tick(&healthy(400.0));
                assert!(!v.pwm && v.state == DaemonState::Fault);
            }
            assert_eq!(s.latched(), f);
        }
    }

    #[test]
    fn overvoltage_trips_in_wait_grid_too_but_undervoltage_does_not() {
        let mut s = Supervisor::new(limits());
        assert_eq!(s.on_tick(&healthy(0.0)).state, DaemonState::WaitGrid);
        assert_eq!(s.on_tick(&healthy(10.0)).state, DaemonState::WaitGrid);
        assert_eq!(s.on_tick(&healthy(500.0)).state, DaemonState::Fault);
        let mut s = running();
        assert_eq!(s.on_tick(&healthy(259.0)).state, DaemonState::Fault);
        assert_eq!(s.latched(), Faults::UNDERVOLTAGE);
    }

    #[test]
    fn reset_is_refused_while_the_condition_lasts_and_restarts_from_wait_grid() {
        let mut s = running();
        s.on_tick(&healthy(490.0));
        s.command(Command::ResetFault);
        let v = s.on_tick(&healthy(485.0));
        assert_eq!(v.state, DaemonState::Fault);
        assert_eq!(
            v.transition.map(|t| t.cause),
            Some(Cause::ResetRefused(Faults::OVERVOLTAGE))
        );
        // Without a command nothing happens however long it is healthy.
        for _ in 0..100_000 {
            assert_eq!(s.on_tick(&healthy(400.0)).state, DaemonState::Fault);
        }
        s.command(Command::ResetFault);
        let v = s.on_tick(&healthy(400.0));
        assert_eq!(v.state, DaemonState::WaitGrid);
        assert_eq!(v.transition.map(|t| t.cause), Some(Cause::Reset));
        assert!(s.latched().is_empty());
        // A reset outside Fault is ignored (not remembered for later).
        let mut s = running();
        s.command(Command::ResetFault);
        s.on_tick(&healthy(500.0));
        assert_eq!(s.on_tick(&healthy(400.0)).state, DaemonState::Fault);
    }

    #[test]
    fn grid_out_of_range_rides_through_then_trips() {
        let lim = limits();
        let sag = Observation {
            v1: 0.7 * PEAK,
            ..healthy(400.0)
        };
        // 500 ms of a 30 % sag: no trip.
        let mut s = running();
        for k in 0..ticks_of(0.5, DT) {
            assert_eq!(s.on_tick(&live(&sag, k)).state, DaemonState::Running);
        }
        for _ in 0..100 {
            assert_eq!(s.on_tick(&healthy(400.0)).state, DaemonState::Running);
        }
        // A sustained one trips just after ride_through_s.
        let mut s = running();
        let n = until(&mut s, &sag, DaemonState::Fault, 100_000);
        assert_eq!(n as f64 * DT, lim.protect.ride_through_s + DT);
        assert_eq!(s.latched(), Faults::GRID_FAULT);
        // Frequency too.
        let mut s = running();
        let off = Observation {
            f_hz: 53.5,
            ..healthy(400.0)
        };
        until(&mut s, &off, DaemonState::Fault, 100_000);
        assert_eq!(s.latched(), Faults::GRID_FAULT);
    }

    #[test]
    fn pll_unlock_trips_after_its_ride_through() {
        let mut s = running();
        let o = Observation {
            pll_locked: false,
            ..healthy(400.0)
        };
        let n = until(&mut s, &o, DaemonState::Fault, 100_000);
        assert_eq!(n, ticks_of(0.1, DT) + 1);
        assert_eq!(s.latched(), Faults::PLL_UNLOCKED);
    }

    #[test]
    fn e2e_errors_above_the_window_limit_trip() {
        let mut s = running();
        let mut o = healthy(400.0);
        // 20 errors per 2000-tick window is allowed, window after window.
        for k in 0..20_000u64 {
            o.e2e_errors = k / 100;
            assert_eq!(
                s.on_tick(&live(&o, k)).state,
                DaemonState::Running,
                "tick {k}"
            );
        }
        // 2000 quiet ticks, then 21 within 2000 ticks is too many, wherever
        // they fall: one every 95 ticks trips on the 21st, 20 x 95 = 1900
        // ticks after the first.
        for k in 0..2000 {
            assert_eq!(s.on_tick(&live(&o, k)).state, DaemonState::Running);
        }
        let base = o.e2e_errors;
        let mut tripped_at = None;
        for k in 1..=4000u64 {
            o.e2e_errors = base + k.div_ceil(95);
            if s.on_tick(&live(&o, k)).state == DaemonState::Fault {
                tripped_at = Some(k);
                break;
            }
        }
        assert_eq!(tripped_at, Some(20 * 95 + 1));
        assert_eq!(s.latched(), Faults::E2E_ERRORS);
        // Every frame bad, so no ticks: the 21st rejected frame trips.
        let mut s = running();
        let mut t = None;
        for k in 1..=30u64 {
            if let Some(tr) = s.rx_errors(k) {
                t = Some((k, tr.cause));
                break;
            }
        }
        assert_eq!(t, Some((21, Cause::Trip(Faults::E2E_ERRORS))));
    }

    #[test]
    fn consecutive_overruns_trip_at_the_limit() {
        let mut s = running();
        let mut o = healthy(400.0);
        o.consecutive_overruns = 9;
        assert_eq!(s.on_tick(&o).state, DaemonState::Running);
        o.consecutive_overruns = 10;
        assert_eq!(s.on_tick(&o).state, DaemonState::Fault);
        assert_eq!(s.latched(), Faults::DEADLINE_OVERRUN);
    }

    #[test]
    fn external_trips_latch_and_bus_off_restarts_only_by_policy() {
        let mut s = running();
        let t = s.trip(Faults::CAN_TIMEOUT).expect("transition");
        assert_eq!((t.from, t.to), (DaemonState::Running, DaemonState::Fault));
        assert_eq!(s.trip(Faults::CAN_TIMEOUT), None, "already latched");
        for _ in 0..100_000 {
            assert_eq!(s.on_tick(&healthy(400.0)).state, DaemonState::Fault);
        }
        // Policy: 1 restart after 0.5 s healthy.
        let mut lim = limits();
        lim.supervisor.bus_off_restarts = 1;
        let mut s = Supervisor::new(lim);
        until(&mut s, &healthy(PEAK), DaemonState::Running, 10_000);
        s.trip(Faults::BUS_OFF | Faults::CAN_TIMEOUT);
        let n = until(&mut s, &healthy(400.0), DaemonState::WaitGrid, 100_000);
        assert_eq!(n, ticks_of(0.5, DT));
        until(&mut s, &healthy(PEAK), DaemonState::Running, 10_000);
        // The second bus-off stays latched.
        s.trip(Faults::BUS_OFF);
        for _ in 0..100_000 {
            assert_eq!(s.on_tick(&healthy(400.0)).state, DaemonState::Fault);
        }
        // A bus-off together with an overvoltage is not restarted.
        let mut s = Supervisor::new(lim);
        until(&mut s, &healthy(PEAK), DaemonState::Running, 10_000);
        s.trip(Faults::BUS_OFF | Faults::OVERVOLTAGE);
        for _ in 0..100_000 {
            assert_eq!(s.on_tick(&healthy(400.0)).state, DaemonState::Fault);
        }
    }

    #[test]
    fn a_frozen_measurement_is_a_sensor_fault_only_where_it_must_move() {
        // v_s frozen: trips after stuck_s = 400 ticks.
        let mut s = running();
        let o = Observation {
            v_s: 123.0,
            ..healthy(400.0)
        };
        let n = until_as_is(&mut s, &o, DaemonState::Fault, 10_000, false);
        assert_eq!(n, 401);
        assert_eq!(s.latched(), Faults::SENSOR_FAULT);
        // i_s and v_o frozen at no load (references ~0): legitimate.
        let mut s = running();
        for _ in 0..100_000 {
            let o = Observation {
                i_s: 0.0,
                is_ref: 0.2,
                ip_ref: 0.1,
                ..healthy(400.0)
            };
            assert_eq!(s.on_tick(&o).state, DaemonState::Running);
        }
        // i_s frozen while the reference asks for 6 A: a sensor fault
        // after stuck_current_s = 40 ticks.
        let o = Observation {
            i_s: 2.5,
            is_ref: 6.0,
            ip_ref: 6.0,
            ..healthy(401.0)
        };
        let n = until(&mut s, &o, DaemonState::Fault, 10_000);
        assert_eq!(n, 41);
        assert_eq!(s.latched(), Faults::SENSOR_FAULT);
    }

    /// Ticks of the i_s window of [`limits`] (`stuck_current_s` / dt).
    const I_WINDOW: u64 = 40;

    #[test]
    fn a_demand_gets_the_whole_window_whatever_came_before() {
        // Issue 13: i_s sat still at no load, then a remote q_ref_var made
        // |i_s,ref| > 1 A; the window was already full on that tick. Each
        // history ends with i_s at 0.0 A, the value it keeps after it.
        let still = |is_ref: f64| Observation {
            i_s: 0.0,
            is_ref,
            ..healthy(400.0)
        };
        let histories: [(&str, Vec<f64>); 5] = [
            ("nothing", vec![]),
            ("one still tick", vec![0.2]),
            ("a still window", vec![0.2; I_WINDOW as usize]),
            ("100 000 still ticks", vec![0.0; 100_000]),
            (
                // Demands one tick short of the window, each ended by a
                // tick without: every one resets the count.
                "short demands",
                (0..50)
                    .flat_map(|_| std::iter::repeat_n(3.0, I_WINDOW as usize - 1).chain([0.5]))
                    .collect(),
            ),
        ];
        for (name, history) in histories {
            let mut s = running();
            for &r in &history {
                assert_eq!(s.on_tick(&still(r)).state, DaemonState::Running, "{name}");
            }
            // A demand of 3 A: i_s stays at 0.0 for the whole window, no trip.
            for k in 1..=I_WINDOW {
                let v = s.on_tick(&still(3.0));
                assert_eq!(
                    v.state,
                    DaemonState::Running,
                    "{name}: tick {k} of the demand"
                );
            }
            // Still frozen one tick later: now it is a sensor fault.
            assert_eq!(s.on_tick(&still(3.0)).state, DaemonState::Fault, "{name}");
            assert_eq!(s.latched(), Faults::SENSOR_FAULT, "{name}");
        }
        // v_o likewise, with its window of stuck_s = 400 ticks and i_p,ref.
        let mut s = running();
        let o = |ip_ref: f64| Observation {
            v_o: 399.5,
            ip_ref,
            ..healthy(400.0)
        };
        for _ in 0..100_000 {
            assert_eq!(s.on_tick(&o(0.0)).state, DaemonState::Running);
        }
        for k in 1..=400 {
            assert_eq!(s.on_tick(&o(2.4)).state, DaemonState::Running, "tick {k}");
        }
        assert_eq!(s.on_tick(&o(2.4)).state, DaemonState::Fault);
    }

    #[test]
    fn a_frozen_current_under_a_demand_trips_within_the_window_and_a_tick() {
        // A 50 Hz reference of 6 A peak from its crest; i_s frozen at its
        // value of the tick before the demand (after 100 000 still ticks).
        let mut s = running();
        let frozen = |is_ref: f64| Observation {
            i_s: 0.25,
            is_ref,
            ..healthy(400.0)
        };
        for _ in 0..100_000 {
            s.on_tick(&frozen(0.1));
        }
        let mut tripped_at = None;
        for k in 1..=1000u64 {
            let phase = core::f64::consts::TAU * 50.0 * DT * (k - 1) as f64;
            if s.on_tick(&frozen(6.0 * phase.cos())).state == DaemonState::Fault {
                tripped_at = Some(k);
                break;
            }
        }
        let k = tripped_at.expect("a frozen i_s under a demand trips");
        // The demand's first tick is k = 1: the trip comes on tick 41,
        // 2.05 ms after it, within stuck_current_s (2 ms) + one tick.
        assert_eq!(k, I_WINDOW + 1);
        assert!(
            k as f64 * DT <= 0.002 + DT + 1e-12,
            "{} ms",
            k as f64 * DT * 1e3
        );
        assert_eq!(s.latched(), Faults::SENSOR_FAULT);
    }

    #[test]
    fn stop_is_final() {
        let mut s = running();
        let t = s.command(Command::Stop).expect("transition");
        assert_eq!(t.to, DaemonState::Shutdown);
        assert_eq!(s.trip(Faults::OVERVOLTAGE), None);
        s.command(Command::ResetFault);
        for _ in 0..10 {
            let v = s.on_tick(&healthy(400.0));
            assert!(!v.pwm && v.state == DaemonState::Shutdown);
        }
    }
}
