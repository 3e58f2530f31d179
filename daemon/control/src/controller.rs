//! The whole control cascade at its rates: PLL and current loop every tick
//! (20 kHz), DC-bus voltage loop every `voltage_divider`-th tick (4 kHz).
//!
//! Order inside [`Controller::step`] (one base-rate tick k):
//! 1. sample check: a non-finite `v_s`, `i_s` or `v_o` makes the tick a fault:
//!    `Duty { m: 0, enable: false }` for this period, no loop state is
//!    touched (the PLL coasts), the fault is counted ([`Controller::bad_samples`]);
//! 2. PLL update with `v_s`;
//! 3. if `k % voltage_divider == 0`: pending set-points and design applied,
//!    DC-bus loop on `e_v = Vo_ref - v_o` -> `i_p,ref`;
//!    `i_q,ref = 2 Q_ref / V1` (V1 from the PLL, floored at 0.1 V1_nom,
//!    `|i_q,ref| <= ip_limit`); the resonators moved to the PLL frequency if
//!    locked, else to nominal;
//! 4. `i_s,ref = i_p,ref cos(theta) - i_q,ref sin(theta)` (paper eq. 2b):
//!    with `v_s = V1 cos(theta)`, `Q_ref > 0` makes the current lead the
//!    voltage, i.e. the converter delivers reactive power to the grid
//!    (capacitive), `Q = V1 i_q / 2`;
//! 5. PR current loop -> `u` -> `m = clamp(u / v_o, -1, 1)`.
//!
//! The duty returned is meant for the next sampling period (the power stage
//! applies it during period k+1); the current-loop design assumes exactly
//! that delay.
//!
//! Disabled (`set_enabled(false)`, the initial state): the PLL runs, both
//! loops are held reset, the output is `Duty { m: 0, enable: false }`. The
//! loops run whether or not the PLL is locked: enabling only once
//! `internals().locked` is the supervisor's job.
//!
//! Real-time: `step` allocates nothing, takes no lock, does no I/O and has no
//! panicking path (no unwrap, no indexing).

use thiserror::Error;

use crate::current::CurrentLoop;
use crate::dc_bus::{self, DcBus, DcBusDesign};
use crate::inner::{CurrentRefs, InnerLoops, InnerParams};
use crate::outer::{OuterLoop, OuterParams};
use crate::pll::Pll;
use crate::{Duty, Samples};

/// Parameters of the grid-current loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurrentLoopParams {
    /// Line reactor inductance Ls \[H\] (> 0).
    pub ls_h: f64,
    /// Line reactor resistance Rs \[ohm\] (>= 0).
    pub rs_ohm: f64,
    /// Closed-loop -3 dB bandwidth \[Hz\] (see [`crate::current`]).
    pub bandwidth_hz: f64,
    /// Grid frequency the resonators are designed for \[Hz\].
    pub grid_freq_hz: f64,
    /// Harmonic resonators: 3rd, 5th, 7th.
    pub harmonics: [bool; 3],
    /// Grid-voltage feedforward.
    pub feedforward: bool,
}

/// Parameters of the PLL.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PllParams {
    /// Nominal grid frequency \[Hz\].
    pub grid_freq_hz: f64,
    /// Nominal peak fundamental grid voltage \[V\].
    pub v1_nominal: f64,
}

/// Everything the controller needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerParams {
    /// Base rate \[Hz\] (20 000): current loop and PLL.
    pub f_sample_hz: f64,
    /// The DC-bus loop runs every `voltage_divider`-th tick (5: 4 kHz).
    pub voltage_divider: u32,
    /// DC-bus controller design.
    pub dc_bus: DcBusDesign,
    /// Initial DC-bus voltage reference \[V\].
    pub vo_ref_v: f64,
    /// Initial reactive power reference \[var\] (> 0: delivered to the grid).
    pub q_ref_var: f64,
    /// Clamp of `|i_p,ref|` (and of `|i_q,ref|`) \[A\].
    pub ip_limit_a: f64,
    /// Current loop.
    pub current: CurrentLoopParams,
    /// PLL.
    pub pll: PllParams,
}

/// A snapshot of the controller's signals after the last tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Internals {
    /// Index of the last tick processed (0 for the first).
    pub tick: u64,
    /// Active current reference \[A\].
    pub ip_ref: f64,
    /// Reactive current reference \[A\].
    pub iq_ref: f64,
    /// Instantaneous line-current reference \[A\].
    pub is_ref: f64,
    /// PLL phase \[rad\].
    pub theta: f64,
    /// PLL frequency \[rad/s\].
    pub omega: f64,
    /// PLL fundamental amplitude \[V\].
    pub v1: f64,
    /// PLL lock flag.
    pub locked: bool,
    /// Commanded bridge voltage before saturation \[V\].
    pub u: f64,
    /// Modulation index sent.
    pub m: f64,
    /// Loops enabled.
    pub enabled: bool,
    /// DC-bus voltage reference in use \[V\].
    pub vo_ref: f64,
    /// Reactive power reference in use \[var\].
    pub q_ref: f64,
}

impl Internals {
    /// The snapshot of the two halves after tick `tick`, with `refs` the
    /// references the current loop used (the one place it is assembled).
    pub(crate) fn of(tick: u64, inner: &InnerLoops, refs: CurrentRefs, outer: &OuterLoop) -> Self {
        let pll = inner.pll();
        Internals {
            tick,
            ip_ref: refs.ip_ref,
            iq_ref: refs.iq_ref,
            is_ref: inner.is_ref(),
            theta: pll.theta(),
            omega: pll.omega(),
            v1: pll.v1(),
            locked: pll.locked(),
            u: inner.u(),
            m: inner.m(),
            enabled: inner.last_enabled(),
            vo_ref: outer.vo_ref(),
            q_ref: outer.q_ref(),
        }
    }
}

/// Why controller parameters were rejected.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum ControlError {
    /// A parameter is outside its accepted range.
    #[error("{name} = {value} is out of range: accepted {range}")]
    OutOfRange {
        /// Parameter name (as in the controller's parameters).
        name: &'static str,
        /// The value given.
        value: f64,
        /// Human-readable accepted range.
        range: &'static str,
    },
}

/// The control cascade of the full topology: [`InnerLoops`] (PLL, current
/// loop) every tick and [`OuterLoop`] (DC-bus loop) every
/// `voltage_divider`-th tick, in one process.
#[derive(Clone, Debug, PartialEq)]
pub struct Controller {
    params: ControllerParams,
    inner: InnerLoops,
    outer: OuterLoop,
    tick: u64,
    /// `tick % voltage_divider`, kept by counting (no division per tick).
    tick_phase: u32,
    /// The last tick ran the DC-bus loop.
    last_voltage_tick: bool,
    enabled: bool,
}

fn out_of_range(name: &'static str, value: f64, range: &'static str) -> ControlError {
    ControlError::OutOfRange { name, value, range }
}

impl ControllerParams {
    /// The inner loops' share: the resonators retune at the voltage-loop
    /// ticks.
    pub fn inner(&self) -> InnerParams {
        InnerParams {
            f_sample_hz: self.f_sample_hz,
            retune_divider: self.voltage_divider,
            current: self.current,
            pll: self.pll,
        }
    }

    /// The outer loop's share, at `voltage_divider` sampling periods.
    pub fn outer(&self) -> OuterParams {
        OuterParams {
            ts_s: 1.0 / self.f_sample_hz * f64::from(self.voltage_divider),
            dc_bus: self.dc_bus,
            vo_ref_v: self.vo_ref_v,
            q_ref_var: self.q_ref_var,
            ip_limit_a: self.ip_limit_a,
            v1_nominal: self.pll.v1_nominal,
        }
    }
}

impl Controller {
    /// Validates every field and builds a disabled controller (PLL in cold
    /// start, loops at rest).
    pub fn new(p: &ControllerParams) -> Result<Controller, ControlError> {
        if !(p.f_sample_hz.is_finite() && (1e3..=1e6).contains(&p.f_sample_hz)) {
            return Err(out_of_range("f_sample_hz", p.f_sample_hz, "1e3 ..= 1e6"));
        }
        if !(1..=1000).contains(&p.voltage_divider) {
            return Err(out_of_range(
                "voltage_divider",
                f64::from(p.voltage_divider),
                "1 ..= 1000",
            ));
        }
        if !(p.vo_ref_v.is_finite() && p.vo_ref_v > 0.0) {
            return Err(out_of_range("vo_ref_v", p.vo_ref_v, "> 0, finite"));
        }
        if !p.q_ref_var.is_finite() {
            return Err(out_of_range("q_ref_var", p.q_ref_var, "finite"));
        }
        if !(p.ip_limit_a.is_finite() && p.ip_limit_a > 0.0) {
            return Err(out_of_range("ip_limit_a", p.ip_limit_a, "> 0, finite"));
        }
        // Same order of checks as always: the DC-bus design, then the
        // current loop, then the PLL.
        dc_bus::validate_design(&p.dc_bus)?;
        let inner = InnerLoops::new(&p.inner())?;
        let outer = OuterLoop::new(&p.outer())?;
        Ok(Controller {
            params: *p,
            inner,
            outer,
            tick: 0,
            tick_phase: 0,
            last_voltage_tick: false,
            enabled: false,
        })
    }

    /// One base-rate tick: samples in, duty for the next period out.
    #[inline]
    pub fn step(&mut self, s: &Samples) -> Duty {
        self.tick = self.tick.wrapping_add(1);
        let voltage_tick = self.tick_phase == 0;
        self.last_voltage_tick = voltage_tick;
        self.tick_phase += 1;
        if self.tick_phase >= self.params.voltage_divider {
            self.tick_phase = 0;
        }

        let ok = self.inner.sense(s, voltage_tick);
        if voltage_tick && self.outer.apply_pending() {
            self.params.dc_bus = *self.outer.design();
        }
        if ok && !self.enabled {
            self.outer.hold_reset();
        } else if ok && voltage_tick {
            self.outer
                .set_grid_freq(self.inner.pll().omega() / crate::TAU);
            self.outer.step(s.v_o, self.inner.pll().v1());
        }
        self.inner.actuate(s, ok, self.outer.refs())
    }

    /// Integrators and filters of both loops cleared; the PLL is kept.
    pub fn reset(&mut self) {
        self.inner.reset();
        self.outer.hold_reset();
    }

    /// Enables or disables the loops. Disabled: the PLL runs, the loops are
    /// held reset, `Duty { m: 0, enable: false }`. Enabling starts the loops
    /// from rest.
    pub fn set_enabled(&mut self, on: bool) {
        if on && !self.enabled {
            self.outer.hold_reset();
        }
        self.inner.set_enabled(on);
        self.enabled = on;
    }

    /// New DC-bus voltage reference \[V\], applied at the next voltage-loop
    /// tick. Non-finite or non-positive values are ignored (the supervisor
    /// validates commands).
    pub fn set_vo_ref(&mut self, v: f64) {
        self.outer.set_vo_ref(v);
    }

    /// The DC-bus voltage reference in use \[V\].
    pub fn vo_ref(&self) -> f64 {
        self.outer.vo_ref()
    }

    /// New reactive power reference \[var\], applied at the next voltage-loop
    /// tick. Non-finite values are ignored.
    pub fn set_q_ref(&mut self, q: f64) {
        self.outer.set_q_ref(q);
    }

    /// New DC-bus design, applied bumplessly at the next voltage-loop tick
    /// (see [`DcBus::set_design`]). An invalid design is ignored.
    pub fn set_dc_bus_design(&mut self, d: &DcBusDesign) {
        self.outer.set_dc_bus_design(d);
    }

    /// The signals after the last tick (before the first: the references
    /// and zeros).
    #[inline]
    pub fn internals(&self) -> Internals {
        if self.tick == 0 {
            return Internals {
                vo_ref: self.outer.vo_ref(),
                q_ref: self.outer.q_ref(),
                ..Internals::default()
            };
        }
        Internals::of(self.tick - 1, &self.inner, self.outer.refs(), &self.outer)
    }

    /// The tick that ran last was a voltage-loop tick (the DC-bus loop's
    /// rate group; false before the first).
    pub fn last_was_voltage_tick(&self) -> bool {
        self.last_voltage_tick
    }

    /// `internals().tick` without building the snapshot: the number of the
    /// tick that ran last (0 before the first).
    pub fn last_tick(&self) -> u64 {
        self.tick.saturating_sub(1)
    }

    /// The parameters (with the DC-bus design currently applied).
    pub fn params(&self) -> &ControllerParams {
        &self.params
    }

    /// Ticks whose samples were not finite (each gave `m = 0`, PWM off).
    pub fn bad_samples(&self) -> u64 {
        self.inner.bad_samples()
    }

    /// The PLL (for inspection).
    pub fn pll(&self) -> &Pll {
        self.inner.pll()
    }

    /// The current loop (for inspection).
    pub fn current_loop(&self) -> &CurrentLoop {
        self.inner.current_loop()
    }

    /// The DC-bus loop (for inspection).
    pub fn dc_bus(&self) -> &DcBus {
        self.outer.dc_bus()
    }

    /// The inner loops (PLL, current loop).
    pub fn inner(&self) -> &InnerLoops {
        &self.inner
    }

    /// The outer loop (DC-bus loop).
    pub fn outer(&self) -> &OuterLoop {
        &self.outer
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TAU;
    use crate::design::{DcBusPlant, Scheme};

    use crate::testing::{AveragedRig as Rig, CO, FS, LS, R_LOAD, RS, TS, V1, VO};

    fn plant() -> DcBusPlant {
        DcBusPlant {
            v1_peak: V1,
            vo_ref: VO,
            co: CO,
            grid_freq_hz: 50.0,
        }
    }

    /// Design example 2 (improved, beta = 5.8284, w_n = 2 pi 12.93), eqs. 22/27.
    fn ex2() -> DcBusDesign {
        let (beta, wn) = (5.8284f64, TAU * 12.93);
        let tf = 1.0 / (beta.sqrt() * wn);
        DcBusDesign {
            scheme: Scheme::Improved,
            plant: plant(),
            phase_margin_deg: 45.0,
            beta,
            xi: f64::NAN,
            omega_n: wn,
            kp: 1.0 / (beta.sqrt() * tf) * 2.0 * VO * CO / V1,
            ti: beta * tf,
            tf,
            notch_q: f64::NAN,
        }
    }

    /// Design example 1 (conventional, xi = 0.42045, w_n = 2 pi 4.75), eqs. 12-13.
    fn ex1() -> DcBusDesign {
        let (xi, wn) = (0.42045, TAU * 4.75);
        DcBusDesign {
            scheme: Scheme::Conventional,
            plant: plant(),
            phase_margin_deg: 45.0,
            beta: f64::NAN,
            xi,
            omega_n: wn,
            kp: 2.0 * xi * wn * 2.0 * VO * CO / V1,
            ti: 2.0 * xi / wn,
            notch_q: f64::NAN,
            tf: 0.0,
        }
    }

    fn params(q_ref: f64) -> ControllerParams {
        ControllerParams {
            f_sample_hz: FS,
            voltage_divider: 5,
            dc_bus: ex2(),
            vo_ref_v: VO,
            q_ref_var: q_ref,
            ip_limit_a: 15.0,
            current: CurrentLoopParams {
                ls_h: LS,
                rs_ohm: RS,
                bandwidth_hz: 1000.0,
                grid_freq_hz: 50.0,
                harmonics: [false; 3],
                feedforward: true,
            },
            pll: PllParams {
                grid_freq_hz: 50.0,
                v1_nominal: V1,
            },
        }
    }

    /// Steady-state figures over the last `window` seconds of a run.
    struct Measured {
        vo_mean: f64,
        /// Fundamental of i_s projected on cos / -sin of the grid phase \[A\].
        ip: f64,
        iq: f64,
    }

    /// PLL warm-up with the loops disabled (plant frozen at v_o = 400 V,
    /// i = 0), then `run_s` seconds enabled with the load.
    fn run(ctl: &mut Controller, run_s: f64, window_s: f64, phase0: f64) -> Measured {
        let mut rig = Rig::new(phase0);
        for _ in 0..2000 {
            let d = ctl.step(&rig.samples());
            assert_eq!(
                d,
                Duty {
                    m: 0.0,
                    enable: false
                }
            );
            rig.t += TS;
        }
        assert!(ctl.internals().locked, "PLL locked within 100 ms");
        ctl.set_enabled(true);
        let n = (run_s * FS) as usize;
        let n_win = (window_s * FS) as usize;
        let mut m_prev = 0.0;
        let (mut vo_sum, mut sc, mut ss) = (0.0, 0.0, 0.0);
        for k in 0..n {
            let s = rig.samples();
            let d = ctl.step(&s);
            assert!(d.enable && d.m.abs() <= 1.0);
            if k >= n - n_win {
                let th = TAU * 50.0 * rig.t + phase0;
                vo_sum += s.v_o;
                sc += s.i_s * th.cos();
                ss += s.i_s * th.sin();
            }
            // The duty of period k is applied during period k+1.
            rig.advance(m_prev);
            m_prev = d.m;
        }
        Measured {
            vo_mean: vo_sum / n_win as f64,
            ip: 2.0 * sc / n_win as f64,
            iq: -2.0 * ss / n_win as f64,
        }
    }

    #[test]
    fn cascade_regulates_bus_at_unity_power_factor() {
        let mut ctl = Controller::new(&params(0.0)).unwrap();
        let m = run(&mut ctl, 1.5, 0.2, 1.1);
        let phase = m.iq.atan2(m.ip).to_degrees();
        let p = V1 * m.ip / 2.0;
        eprintln!(
            "v_o mean {:.2} V, i_p {:.3} A, i_q {:.4} A, phase {phase:.3} deg, P {p:.0} W",
            m.vo_mean, m.ip, m.iq
        );
        assert!(
            (m.vo_mean - VO).abs() < 0.005 * VO,
            "v_o mean {}",
            m.vo_mean
        );
        assert!(phase.abs() < 2.0, "phase {phase} deg");
        // Power balance: the load's 960 W plus the copper loss.
        let p_load = VO * VO / R_LOAD;
        let p_cu = RS * m.ip * m.ip / 2.0;
        assert!((p - p_load - p_cu).abs() < 0.02 * p_load, "P = {p} W");
        let st = ctl.internals();
        assert!(st.locked && st.enabled);
        assert_eq!(st.tick, 2000 + 30_000 - 1);
    }

    #[test]
    fn internals_describe_the_last_tick() {
        let mut ctl = Controller::new(&params(0.0)).unwrap();
        let st = ctl.internals();
        assert_eq!((st.tick, ctl.last_tick()), (0, 0));
        assert_eq!((st.vo_ref, st.q_ref), (VO, 0.0));
        assert!(!st.enabled && !st.locked);
        assert_eq!((st.omega, st.theta, st.u, st.m), (0.0, 0.0, 0.0, 0.0));
        let s = Samples {
            v_s: V1,
            i_s: 1.0,
            v_o: VO,
        };
        for _ in 0..3 {
            ctl.step(&s);
        }
        let st = ctl.internals();
        assert_eq!((st.tick, ctl.last_tick()), (2, 2));
        assert!((st.omega / TAU - 50.0).abs() < 1e-9, "{}", st.omega);
        // Enabling shows from the next tick on, which then runs the loops.
        ctl.set_enabled(true);
        assert!(!ctl.internals().enabled);
        let d = ctl.step(&s);
        let st = ctl.internals();
        assert!(st.enabled && d.enable);
        assert_eq!(st.tick, 3);
        assert_eq!(st.m, d.m);
        assert!(st.u != 0.0 && st.u == ctl.current_loop().u());
        // A bad sample: no duty, and no bridge voltage reported for it.
        let d = ctl.step(&Samples { v_s: f64::NAN, ..s });
        let st = ctl.internals();
        assert!(!d.enable && st.enabled);
        assert_eq!((st.u, st.m, st.tick), (0.0, 0.0, 4));
    }

    #[test]
    fn cascade_delivers_reactive_power() {
        let mut ctl = Controller::new(&params(1000.0)).unwrap();
        let m = run(&mut ctl, 1.5, 0.2, -2.0);
        let q = V1 * m.iq / 2.0;
        eprintln!(
            "Q = {q:.1} var (i_q {:.3} A, i_p {:.3} A, v_o {:.2} V)",
            m.iq, m.ip, m.vo_mean
        );
        assert!((q - 1000.0).abs() < 50.0, "Q = {q} var");
        assert!((m.vo_mean - VO).abs() < 0.005 * VO);
    }

    #[test]
    fn setpoints_apply_at_voltage_tick_and_design_switch_is_bumpless() {
        let mut ctl = Controller::new(&params(0.0)).unwrap();
        let _ = run(&mut ctl, 0.8, 0.1, 0.0);
        // The rig is gone; drive the controller with a steady sample and look
        // at the set-point timing only.
        let s = Samples {
            v_s: 0.0,
            i_s: 0.0,
            v_o: VO,
        };
        while ctl.internals().tick % 5 != 3 {
            ctl.step(&s);
        }
        ctl.set_q_ref(500.0);
        ctl.set_vo_ref(380.0);
        ctl.step(&s); // tick % 5 == 4: not yet
        assert_eq!(ctl.internals().q_ref, 0.0);
        assert_eq!(ctl.internals().vo_ref, VO);
        ctl.step(&s); // tick % 5 == 0: applied
        assert_eq!(ctl.internals().q_ref, 500.0);
        assert_eq!(ctl.internals().vo_ref, 380.0);
        ctl.set_vo_ref(f64::NAN);
        ctl.set_q_ref(f64::INFINITY);
        for _ in 0..5 {
            ctl.step(&s);
        }
        assert_eq!(ctl.internals().vo_ref, 380.0);
        assert_eq!(ctl.internals().q_ref, 500.0);

        // Bumpless: switch ex2 -> ex1 with a steady error; i_p,ref moves by
        // at most one sample of integration.
        let s = Samples {
            v_s: 0.0,
            i_s: 0.0,
            v_o: 379.0,
        };
        for _ in 0..500 {
            ctl.step(&s);
        }
        let before = ctl.internals().ip_ref;
        ctl.set_dc_bus_design(&ex1());
        for _ in 0..5 {
            ctl.step(&s);
        }
        let after = ctl.internals().ip_ref;
        assert_eq!(ctl.params().dc_bus.scheme, Scheme::Conventional);
        assert!((after - before).abs() < 0.05, "{before} -> {after}");
    }

    #[test]
    fn disable_reset_and_bad_samples() {
        let mut ctl = Controller::new(&params(0.0)).unwrap();
        let s = Samples {
            v_s: 100.0,
            i_s: 1.0,
            v_o: 390.0,
        };
        ctl.set_enabled(true);
        for _ in 0..100 {
            assert!(ctl.step(&s).enable);
        }
        assert!(ctl.internals().ip_ref > 0.0);
        let bad = Samples { v_o: f64::NAN, ..s };
        assert_eq!(
            ctl.step(&bad),
            Duty {
                m: 0.0,
                enable: false
            }
        );
        assert_eq!(ctl.bad_samples(), 1);
        let st = ctl.internals();
        assert!(st.ip_ref.is_finite() && st.theta.is_finite() && st.u == 0.0);
        let d = ctl.step(&s);
        assert!(d.enable && d.m.is_finite());
        ctl.set_enabled(false);
        assert_eq!(
            ctl.step(&s),
            Duty {
                m: 0.0,
                enable: false
            }
        );
        assert_eq!(ctl.internals().ip_ref, 0.0);
        assert!(!ctl.internals().enabled);
        ctl.set_enabled(true);
        ctl.reset();
        assert_eq!(ctl.current_loop().pr().resonators()[0].amplitude(), 0.0);
    }

    #[test]
    fn validation_names_the_field() {
        type Case = (fn(&mut ControllerParams), &'static str);
        let cases: [Case; 8] = [
            (|p| p.f_sample_hz = 0.0, "f_sample_hz"),
            (|p| p.voltage_divider = 0, "voltage_divider"),
            (|p| p.vo_ref_v = -1.0, "vo_ref_v"),
            (|p| p.ip_limit_a = f64::NAN, "ip_limit_a"),
            (|p| p.dc_bus.ti = 0.0, "dc_bus.ti"),
            (|p| p.current.ls_h = 0.0, "current.ls_h"),
            (|p| p.pll.v1_nominal = 0.0, "pll.v1_nominal"),
            (|p| p.q_ref_var = f64::INFINITY, "q_ref_var"),
        ];
        for (f, want) in cases {
            let mut p = params(0.0);
            f(&mut p);
            match Controller::new(&p) {
                Err(ControlError::OutOfRange { name, .. }) => assert_eq!(name, want),
                other => panic!("{want}: {other:?}"),
            }
        }
        assert!(Controller::new(&params(0.0)).is_ok());
    }
}
