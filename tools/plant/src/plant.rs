//! The emulated power stage: grid, line reactor, full bridge, DC bus, load.
//!
//! State equations (rectifier convention, `i_s > 0` = power from the grid):
//!
//! ```text
//! Ls di_s/dt = v_s - Rs i_s - q v_o        Co dv_o/dt = q i_s - i_load(v_o)
//! ```
//!
//! with the bridge's switching function `q`:
//! - PWM enabled, [`Fidelity::Switched`]: unipolar PWM, leg A compares `m`
//!   and leg B `-m` with a symmetric triangular carrier at `f_sw` whose peaks
//!   are at `t = k / f_sw` and valleys half-way between. Then `q = sign(m)`
//!   while `|carrier| < |m|` and 0 otherwise: in every half carrier period
//!   (sampling period `Ts = 1/(2 f_sw)`) one pulse of width `|m| Ts` centred on
//!   the half period, so the ripple is at `2 f_sw` and the samples taken at
//!   the carrier peaks and valleys (the half-period boundaries) see the
//!   ripple-free current. The pulse edges `Ts (1 -+ |m|)/2` are computed in
//!   closed form and the ODE is integrated between them.
//! - PWM enabled, [`Fidelity::Averaged`]: `q = m`.
//! - AC-side bridge short ([`Event::BridgeShort`], either fidelity, PWM
//!   enabled or not): `q = 0`, so `Ls di_s/dt = v_s - Rs i_s` and the bus
//!   only feeds the load.
//! - PWM disabled (either fidelity): a diode bridge. `q = sign(i_s)` while
//!   current flows; a conduction interval starts when `|v_s|` exceeds `v_o`
//!   (located by linear interpolation inside the substep) and ends when
//!   `i_s` returns to zero (located by Illinois regula falsi and clamped to
//!   exactly 0). Between intervals `i_s = 0` (discontinuous conduction).
//!
//! Integration: classical RK4 on `(i_s, v_o)` plus the three energy
//! integrals (`int v_s i_s`, `int Rs i_s^2`, `int v_o i_load`), so the energy
//! balance holds to the integrator's truncation error (the integrals can be
//! switched off, [`Plant::set_energy_accounting`], for callers that do not
//! report energy; the state trajectory is the same). Substeps never cross
//! a switching instant, an event or a commutation; their length is at most
//! `max_substep_s` and at most 0.1 of the shortest time constant of the
//! circuit (`Ls/Rs`, `sqrt(Ls Co)`, `R_load Co`).
//!
//! A substep of one whole sampling period `Ts` with the bridge at a fixed
//! `q` and a linear load (the averaged model's every step, the switched
//! model's `m = 0` periods) takes the same RK4 step in closed form: the
//! system is `x' = J x + u(t)` with `J` constant over the step, so RK4's
//! step is one affine map, `x1 = P(M) x0 + (Ts/6)(Q0(M) u0 + Q1(M) u1 + u2)`
//! with `M = Ts J` and RK4's polynomials `P`, `Q0`, `Q1`. Cayley-Hamilton
//! reduces each to `sigma I + tau M`, whose coefficients are polynomials in
//! `det M = d0 + bg q^2` with constants fixed per load
//! (`Plant::affine_ts`): about 40 floating-point operations and a short
//! dependency chain instead of four stages in series. It is RK4's step
//! (the stage form agrees to < 1e-14 relative, tested), so its error is
//! RK4's: order 4, and over one period, against a 1000-substep reference
//! with the exact sinusoidal grid, below 1e-7 A and 1e-6 V for `|q| <= 1`,
//! `|i_s| <= 30 A`, `v_o` in 250..410 V, open, 166.67 ohm and 1 ohm loads
//! (measured 5.4e-8 A, 5.7e-7 V, the 1 ohm load the worst; tested). The
//! energy integrals, when on, still come from the stages.
//!
//! Time is kept as (half carrier periods, offset in the half period), so the
//! sampling instants stay exact multiples of `Ts` however long the run.
//! Nothing in [`Plant::step`] allocates, locks or performs I/O.

use vsc_control::{Duty, Samples};

use crate::grid::Grid;
use crate::load::{Load, LoadModel};
use crate::schedule::{Event, Schedule};
use vsc_config::plant::{Fidelity, PlantParams};
use vsc_config::plant::{PlantError, require};

mod rk4;
mod substeps;

use substeps::AffineTs;

/// Relative tolerance (of a sampling period) for time boundaries.
const TIME_EPS_REL: f64 = 1e-9;
/// Fraction of the shortest circuit time constant one substep may span.
const STIFFNESS_FRACTION: f64 = 0.1;
/// |i_s| \[A\] at which a diode turn-off is considered located.
const TURN_OFF_TOL_A: f64 = 1e-10;

/// Energy bookkeeping since construction \[J\]. With ideal switches the
/// bridge is lossless, so `grid_j = resistive_j + load_j + (inductor_j +
/// capacitor_j - initial_stored_j)` up to integration error.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyAccount {
    /// `int v_s i_s dt`: energy taken from the grid.
    pub grid_j: f64,
    /// `int Rs i_s^2 dt`: loss in the line resistance.
    pub resistive_j: f64,
    /// `int v_o i_load dt`: energy delivered to the load.
    pub load_j: f64,
    /// `Ls i_s^2 / 2` now.
    pub inductor_j: f64,
    /// `Co v_o^2 / 2` now.
    pub capacitor_j: f64,
    /// `Ls i_s^2 / 2 + Co v_o^2 / 2` at construction.
    pub initial_stored_j: f64,
}

impl EnergyAccount {
    /// Grid energy not accounted for by losses, load and stored energy \[J\].
    pub fn residual_j(&self) -> f64 {
        self.grid_j
            - self.resistive_j
            - self.load_j
            - (self.inductor_j + self.capacitor_j - self.initial_stored_j)
    }
}

/// Ground truth of the plant at the present instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantState {
    /// Plant time \[s\].
    pub t_s: f64,
    /// Grid fundamental phase in [0, 2 pi) \[rad\]; `v_s` peaks at 0.
    pub theta_rad: f64,
    /// Present grid frequency \[Hz\].
    pub f_hz: f64,
    /// Present grid amplitude factor (1 = nominal).
    pub grid_scale: f64,
    /// Grid voltage \[V\].
    pub v_s: f64,
    /// Line current \[A\].
    pub i_s: f64,
    /// DC-bus voltage \[V\].
    pub v_o: f64,
    /// Present load.
    pub load: Load,
    /// The bridge's AC terminals are shorted ([`Event::BridgeShort`]).
    pub bridge_short: bool,
    /// Energy counters.
    pub energy: EnergyAccount,
}

/// What drives the bridge during one segment.
#[derive(Clone, Copy, Debug)]
enum Bridge {
    /// Switches active: `v_b = q v_o`.
    Q(f64),
    /// PWM off: diodes only.
    Diode,
}

/// The integrated state.
#[derive(Clone, Copy, Debug)]
struct X {
    i: f64,
    v: f64,
    eg: f64,
    er: f64,
    el: f64,
}

/// The emulated power stage. See the module documentation for the model.
#[derive(Clone, Debug)]
pub struct Plant {
    params: PlantParams,
    rs: f64,
    inv_ls: f64,
    inv_co: f64,
    ts: f64,
    eps_t: f64,
    inv_h_max: f64,
    load: Load,
    load_model: LoadModel,
    grid: Grid,
    x: X,
    vs: f64,
    initial_stored_j: f64,
    half_periods: u64,
    tau: f64,
    schedule: Vec<(f64, Event)>,
    next_event: usize,
    /// AC-side bridge short ([`Event::BridgeShort`]).
    shorted: bool,
    /// Whether the three energy integrals are maintained (see
    /// [`Plant::set_energy_accounting`]).
    energy: bool,
    /// The constants of the one-period map [`Plant::affine_ts`] for the
    /// present linear load (see [`AffineTs`]).
    aff: AffineTs,
    /// The averaged fast path of [`Plant::step`] may be taken: averaged
    /// fidelity, no bridge short, no scheduled event pending, a linear load,
    /// no energy integrals and `h_max >= Ts` (kept by [`Plant::update_fast`]).
    fast: bool,
}

impl Plant {
    /// A plant at t = 0 with `i_s = 0`, `v_o = vo0` (in [0, 2000] V), the
    /// given load, and `schedule` to be applied as plant time passes
    /// (entries at t = 0 are applied here).
    pub fn new(
        p: &PlantParams,
        vo0: f64,
        load: Load,
        schedule: Schedule,
    ) -> Result<Plant, PlantError> {
        p.validate()?;
        load.validate()?;
        require((0.0..=2000.0).contains(&vo0), "vo0", vo0, "[0, 2000] V")?;
        let ts = p.sampling_period_s();
        let grid = Grid::new(&p.grid, ts);
        let mut plant = Plant {
            params: *p,
            rs: p.rs_ohm,
            inv_ls: 1.0 / p.ls_h,
            inv_co: 1.0 / p.co_f,
            ts,
            eps_t: TIME_EPS_REL * ts,
            inv_h_max: 1.0 / p.max_substep_s,
            load,
            load_model: load.into(),
            vs: grid.v_now(),
            grid,
            x: X {
                i: 0.0,
                v: vo0,
                eg: 0.0,
                er: 0.0,
                el: 0.0,
            },
            initial_stored_j: 0.5 * p.co_f * vo0 * vo0,
            half_periods: 0,
            tau: 0.0,
            schedule: schedule.entries().to_vec(),
            next_event: 0,
            shorted: false,
            energy: true,
            aff: AffineTs::default(),
            fast: false,
        };
        plant.update_h_max();
        plant.apply_due();
        Ok(plant)
    }

    /// The parameters the plant was built with.
    pub fn params(&self) -> &PlantParams {
        &self.params
    }

    /// Plant time \[s\].
    pub fn time(&self) -> f64 {
        self.half_periods as f64 * self.ts + self.tau
    }

    /// Offset of the present instant from the last carrier peak or valley
    /// \[s\]; 0 at a sampling instant.
    pub fn carrier_offset_s(&self) -> f64 {
        self.tau
    }

    /// The measurements at the present instant (what the ADCs would read).
    #[inline]
    pub fn sample(&self) -> Samples {
        Samples {
            v_s: self.vs,
            i_s: self.x.i,
            v_o: self.x.v,
        }
    }

    /// The load connected now.
    pub fn load(&self) -> Load {
        self.load
    }

    /// Ground-truth state.
    pub fn state(&self) -> PlantState {
        PlantState {
            t_s: self.time(),
            theta_rad: self.grid.theta(),
            f_hz: self.grid.f_hz(),
            grid_scale: self.grid.scale(),
            v_s: self.vs,
            i_s: self.x.i,
            v_o: self.x.v,
            load: self.load,
            bridge_short: self.shorted,
            energy: EnergyAccount {
                grid_j: self.x.eg,
                resistive_j: self.x.er,
                load_j: self.x.el,
                inductor_j: 0.5 * self.params.ls_h * self.x.i * self.x.i,
                capacitor_j: 0.5 * self.params.co_f * self.x.v * self.x.v,
                initial_stored_j: self.initial_stored_j,
            },
        }
    }

    /// Switches the energy integrals (`grid_j`, `resistive_j`, `load_j` of
    /// [`PlantState::energy`]) on or off; on after [`Plant::new`].
    ///
    /// Off, they hold their values while the state moves on (the stored
    /// energies `inductor_j`, `capacitor_j` stay current), so the balance no
    /// longer closes; `i_s` and `v_o` are the same either way, bit for bit
    /// (the integrals never feed back into the state). For callers that do
    /// not report energy: it saves a third of the averaged model's step.
    pub fn set_energy_accounting(&mut self, on: bool) {
        self.energy = on;
        self.update_fast();
    }

    /// Whether the energy integrals are maintained.
    pub fn energy_accounting(&self) -> bool {
        self.energy
    }

    /// Applies a command now (the emulator's immediate commands); the
    /// event is validated first and the plant is unchanged on error.
    pub fn apply(&mut self, ev: Event) -> Result<(), PlantError> {
        ev.validate()?;
        self.apply_valid(ev);
        Ok(())
    }

    /// Advances the plant by `dt` \[s\] with `duty` held.
    ///
    /// Normally `dt` is the sampling period `1/(2 f_sw)` and the plant sits
    /// at a carrier peak or valley before and after, which makes the switched
    /// model regular-sampled, double-update PWM; other `dt` are accepted and
    /// then `duty.m` is simply compared with the carrier over `[t, t + dt)`.
    /// The duty acts from the present instant: a controller's computation
    /// delay is the caller's to model (hold the duty back one step).
    /// `m` is clamped to [-1, 1] (non-finite `m` counts as 0); when
    /// `duty.enable` is false `m` is ignored and the bridge is a diode
    /// rectifier. Scheduled events due inside the step are applied at their
    /// exact time. A `dt` that is not finite and positive, or shorter than
    /// the 1e-9-of-a-sampling-period time tolerance, does nothing.
    #[inline]
    pub fn step(&mut self, duty: Duty, dt: f64) {
        let m = if duty.m.is_finite() {
            duty.m.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        // The test below only passes with no event pending, when
        // `apply_due` would have nothing to do; the general path calls it.
        // `dt == ts` is finite and positive.
        if duty.enable && self.fast && self.tau == 0.0 && dt == self.ts {
            // The averaged model's whole step is one segment and, with no
            // event pending and h_max >= Ts, one substep of length Ts:
            // exactly what the loop below does in this case (the same
            // `affine_ts`; `fast` excludes the energy integrals), without
            // its bookkeeping.
            self.substep_q_ts_state(m);
            self.half_periods += 1;
            return;
        }
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        self.step_general(duty.enable, m, dt);
    }

    /// [`Plant::step`] in general: segments, substeps, events. Kept out of
    /// line so the averaged fast path inlines into the caller's loop.
    #[inline(never)]
    fn step_general(&mut self, enable: bool, m: f64, dt: f64) {
        self.apply_due();
        let mut left = dt;
        while left > self.eps_t {
            let (bridge, seg_end) = self.segment(enable, m);
            let mut h = seg_end - self.tau;
            let mut end_tau = seg_end;
            if h > left {
                h = left;
                end_tau = self.tau + left;
            }
            if let Some(&(te, _)) = self.schedule.get(self.next_event) {
                // apply_due left only events later than now + eps_t.
                let to_event = te - self.time();
                if to_event < h {
                    h = to_event;
                    end_tau = self.tau + to_event;
                }
            }
            self.integrate(h, bridge);
            self.tau = end_tau;
            left -= h;
            if self.tau >= self.ts - self.eps_t {
                self.tau = 0.0;
                self.half_periods += 1;
            }
            self.apply_due();
        }
    }

    /// The bridge state at the present carrier offset and where it ends
    /// (as an offset within the half carrier period).
    #[inline]
    fn segment(&self, enable: bool, m: f64) -> (Bridge, f64) {
        if self.shorted {
            return (Bridge::Q(0.0), self.ts);
        }
        if !enable {
            return (Bridge::Diode, self.ts);
        }
        match self.params.fidelity {
            Fidelity::Averaged => (Bridge::Q(m), self.ts),
            Fidelity::Switched => {
                if m == 0.0 {
                    return (Bridge::Q(0.0), self.ts);
                }
                let a = m.abs();
                let p0 = 0.5 * self.ts * (1.0 - a);
                let p1 = 0.5 * self.ts * (1.0 + a);
                if self.tau < p0 - self.eps_t {
                    (Bridge::Q(0.0), p0)
                } else if self.tau < p1 - self.eps_t {
                    (Bridge::Q(m.signum()), p1)
                } else {
                    (Bridge::Q(0.0), self.ts)
                }
            }
        }
    }

    fn apply_due(&mut self) {
        while let Some(&(te, ev)) = self.schedule.get(self.next_event) {
            if te > self.time() + self.eps_t {
                break;
            }
            self.apply_valid(ev);
            self.next_event += 1;
            self.update_fast();
        }
    }

    fn apply_valid(&mut self, ev: Event) {
        match ev {
            Event::SetLoad(load) => {
                self.load = load;
                self.load_model = load.into();
                self.update_h_max();
            }
            Event::GridScale(k) => {
                self.grid.set_scale(k);
                self.vs = self.grid.v_now();
            }
            Event::GridFreq(f) => {
                self.grid.set_f_hz(f);
                self.vs = self.grid.v_now();
            }
            Event::BridgeShort(on) => {
                self.shorted = on;
                self.update_fast();
            }
        }
    }

    /// Recomputes [`Plant::fast`] (after a change of the load, the short or
    /// the pending events).
    fn update_fast(&mut self) {
        self.fast = !self.shorted
            && !self.energy
            && self.params.fidelity == Fidelity::Averaged
            && self.next_event >= self.schedule.len()
            && !matches!(self.load_model, LoadModel::ConstantPower { .. })
            && self.ts * self.inv_h_max * (1.0 - 1e-12) <= 1.0;
    }

    fn update_h_max(&mut self) {
        let p = &self.params;
        let mut tc = (p.ls_h * p.co_f).sqrt();
        if p.rs_ohm > 0.0 {
            tc = tc.min(p.ls_h / p.rs_ohm);
        }
        tc = tc.min(self.load.min_incremental_ohm() * p.co_f);
        self.inv_h_max = 1.0 / p.max_substep_s.min(STIFFNESS_FRACTION * tc);
        let g = match self.load_model {
            LoadModel::Conductance(g) => g,
            LoadModel::Open | LoadModel::ConstantPower { .. } => 0.0,
        };
        self.aff = AffineTs::new(self.ts, self.rs, self.inv_ls, self.inv_co, g);
        self.update_fast();
    }

    /// Integrates one segment of constant bridge configuration.
    #[inline]
    fn integrate(&mut self, h: f64, bridge: Bridge) {
        // The margin keeps an h that is a whole multiple of h_max from
        // rounding up to one more substep. The common case, a segment no
        // longer than h_max, skips the `ceil` (a libm call on baseline x86-64).
        let r = (h * self.inv_h_max) * (1.0 - 1e-12);
        let n = if r <= 1.0 { 1.0 } else { r.ceil() };
        let hs = if n == 1.0 { h } else { h / n };
        for _ in 0..(n as u64) {
            match bridge {
                Bridge::Q(q) => self.substep_q(hs, q),
                Bridge::Diode => self.substep_diode(hs),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOCAL_ERROR_BOUND_A: f64 = 1e-7;
    const LOCAL_ERROR_BOUND_V: f64 = 1e-6;

    /// An averaged Table 1 plant at `v_o = vo`, `i_s = i0`, grid phase
    /// `phase`, with `load`, energy accounting `energy`.
    fn plant(i0: f64, vo: f64, phase: f64, load: Load, energy: bool) -> Plant {
        let mut p = PlantParams::table1();
        p.fidelity = Fidelity::Averaged;
        p.grid.phase0_rad = phase;
        let mut pl = Plant::new(&p, vo, load, Schedule::empty()).expect("valid");
        pl.x.i = i0;
        pl.set_energy_accounting(energy);
        pl
    }

    /// The cases the tests sweep: duty, start current, bus voltage, grid
    /// phase, load.
    fn cases() -> Vec<(f64, f64, f64, f64, Load)> {
        let mut v = Vec::new();
        for (k, load) in [
            Load::Open,
            Load::Resistor { ohm: 166.67 },
            Load::Short { ohm: 1.0 },
        ]
        .into_iter()
        .enumerate()
        {
            for iq in -4..=4 {
                for ii in [-30.0, -6.0, 0.0, 7.5, 30.0] {
                    let q = 0.25 * f64::from(iq);
                    let phase = 0.7 * f64::from(iq) + 0.3 * k as f64 + 0.01 * ii;
                    let vo = 250.0 + 20.0 * f64::from(iq + 4);
                    v.push((q, ii, vo, phase, load));
                }
            }
        }
        v
    }

    #[test]
    fn closed_form_equals_rk4_stages() {
        // The affine map against the stage form of the same RK4 step.
        let mut worst: f64 = 0.0;
        for (q, i0, vo, phase, load) in cases() {
            let pl = plant(i0, vo, phase, load, true);
            let mut a = pl.clone();
            a.substep_q_ts(q);
            let g = match pl.load_model {
                LoadModel::Conductance(g) => g,
                _ => 0.0,
            };
            let mut grid = pl.grid.clone();
            grid.prepare(pl.ts);
            let (vs1, vs2) = grid.v_ahead_cached();
            let r = pl.rk4_linear(pl.ts, q, g, pl.vs, vs1, vs2);
            let di = (a.x.i - r.i).abs() / (1.0 + r.i.abs());
            let dv = (a.x.v - r.v).abs() / r.v.abs();
            worst = worst.max(di).max(dv);
            // Energy integrals are RK4's stages, unchanged.
            assert_eq!((a.x.eg, a.x.er, a.x.el), (r.eg, r.er, r.el));
        }
        assert!(worst < 1e-14, "relative difference {worst:e}");
    }

    /// One period of `x' = J x + [v_s(t) / Ls, 0]` with the exact sinusoid
    /// by RK4 with `n` substeps.
    fn reference(pl: &Plant, q: f64, n: u32) -> (f64, f64) {
        let p = pl.params;
        let g = match pl.load_model {
            LoadModel::Conductance(g) => g,
            _ => 0.0,
        };
        let (w, amp, th0) = (
            core::f64::consts::TAU * p.grid.f_hz,
            p.grid.peak_v(),
            pl.grid.theta(),
        );
        let f = |t: f64, i: f64, v: f64| {
            let vs = amp * (th0 + w * t).cos();
            (
                (vs - p.rs_ohm * i - q * v) / p.ls_h,
                (q * i - g * v) / p.co_f,
            )
        };
        let h = pl.ts / f64::from(n);
        let (mut i, mut v) = (pl.x.i, pl.x.v);
        for k in 0..n {
            let t = f64::from(k) * h;
            let k1 = f(t, i, v);
            let k2 = f(t + 0.5 * h, i + 0.5 * h * k1.0, v + 0.5 * h * k1.1);
            let k3 = f(t + 0.5 * h, i + 0.5 * h * k2.0, v + 0.5 * h * k2.1);
            let k4 = f(t + h, i + h * k3.0, v + h * k3.1);
            i += h / 6.0 * (k1.0 + 2.0 * (k2.0 + k3.0) + k4.0);
            v += h / 6.0 * (k1.1 + 2.0 * (k2.1 + k3.1) + k4.1);
        }
        (i, v)
    }

    #[test]
    fn one_period_error_is_within_the_bound() {
        // Against a 1000-substep reference (its own error ~1e-12 of this
        // one's): the local error of one period stays below the bound the
        // module documentation states.
        let (mut wi, mut wv): (f64, f64) = (0.0, 0.0);
        for (q, i0, vo, phase, load) in cases() {
            let mut pl = plant(i0, vo, phase, load, false);
            let want = reference(&pl, q, 1000);
            pl.step(Duty { m: q, enable: true }, pl.ts);
            wi = wi.max((pl.x.i - want.0).abs());
            wv = wv.max((pl.x.v - want.1).abs());
        }
        eprintln!("one-period error: i {wi:e} A, v {wv:e} V");
        assert!(wi < LOCAL_ERROR_BOUND_A, "i error {wi:e} A");
        assert!(wv < LOCAL_ERROR_BOUND_V, "v error {wv:e} V");
    }
}
