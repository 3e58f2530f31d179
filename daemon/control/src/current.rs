//! Grid-current controller: PR regulator with grid-voltage feedforward,
//! producing the modulation index.
//!
//! Plant (averaged bridge): `Ls di/dt = v_s - Rs i - v_bridge`,
//! `v_bridge = m v_o`. The regulator commands
//!
//! ```text
//! u = v_s (feedforward, if enabled) - PR(i_ref - i_s),   m = clamp(u / v_o, -1, 1)
//! ```
//!
//! so that `Ls di/dt = PR(e) - Rs i` (the sign makes a positive error raise
//! di/dt). `v_o` is floored at [`VO_FLOOR`] volts before the division.
//!
//! Timing assumed by the design: the duty computed from the samples of period
//! k is applied during period k+1 (one period of transport delay plus the
//! PWM's hold, 1.5 Ts in effect). With that delay a crossover design
//! `Kp = 2 pi f_bw Ls` gives a closed-loop -3 dB bandwidth of about 2.2 f_bw
//! (2237 Hz for 1 kHz; phase margin ~60 deg, |T| peaks before rolling off;
//! the test `design_numbers` measures it). So `bandwidth_hz` is taken to mean what the paper's "current loop bandwidth" means to the outer
//! loop, the closed-loop -3 dB frequency, and [`design_kp`] finds the Kp
//! giving exactly that for the complete sampled loop (PR with its resonators,
//! plant, delay; bisection on `|T(e^{j w_bw Ts})| = 1/sqrt 2`). At 1 kHz,
//! 8.2 mH, 0.68 ohm, 20 kHz this is Kp = 30.5 ohm (0.59 x 2 pi f_bw Ls).
//! |T| peaks at 1.06 (110 Hz) with the fundamental resonator only, 1.36 just
//! above the 7th resonator (366 Hz) with all three.
//!
//! Resonant gains: `Kr_h = Kp tan(delta_h) (w_bw^2 - w_h^2) / w_bw`, so that each
//! resonator's quadrature contribution at the bandwidth frequency is
//! `tan(delta_h)` of Kp: it costs about `delta_h` of phase there. delta = 3 deg
//! for the fundamental, 1.5 deg for each of the 3rd, 5th, 7th (total <= 7.5 deg).
//! At 1 kHz: Kr_1 = 1.0e4, Kr_3,5,7 = 4.9e3, 4.7e3, 4.4e3 (ohm/s). The
//! fundamental's error decays with a time constant of about `2 Kp / Kr_1` = 6 ms.
//!
//! Phase leads: each resonator's closed-loop pole pair leaves the unit circle
//! at `p - rho P(p)` where `rho` is its residue and `P = G / (1 + C_others G)`
//! the rest of the loop seen at its frequency. The lead `phi_h = theta_h/2 -
//! arg P(e^{j theta_h})` (`theta_h = w_h Ts`; the half sample compensates the
//! ZOH resonator's own lag) makes that shift point straight to the origin:
//! the fastest, best-damped decay, and tolerant of +-90 deg of model error.
//! Computed at construction for the nominal plant and grid frequency; kept when
//! the resonant frequency follows the PLL.
//!
//! Frequency adaptation: [`CurrentLoop::set_grid_omega`] moves every
//! resonator (fundamental and harmonics) to the given grid frequency, clamped
//! to +-20 % of nominal. The controller calls it at the voltage-loop rate with
//! the PLL's (smooth) frequency while the PLL is locked, the nominal otherwise.
//!
//! Anti-windup: while |u / v_o| > 1 the resonators are advanced without input
//! (amplitude held), and their state amplitude is clamped to `2 v_o`.
//!
//! Non-finite inputs: the step outputs m = 0 and leaves the state untouched.

#[cfg(not(feature = "std"))]
use crate::math::Float as _;

use crate::TAU;
use crate::controller::{ControlError, CurrentLoopParams};
use crate::pr::{Cplx, ORDERS, Pr};

/// Floor of `v_o` in `m = u / v_o` \[V\].
pub const VO_FLOOR: f64 = 1.0;

/// Phase cost at the bandwidth frequency of each resonator \[deg\]: fundamental,
/// 3rd, 5th, 7th.
pub const PHASE_COST_DEG: [f64; 4] = [3.0, 1.5, 1.5, 1.5];

/// The plant as the regulator sees it, sampled: `G(z) = b0 / (z (z - a))`,
/// `a = exp(-Rs Ts / Ls)`, `b0 = (1 - a) / Rs` (-> `Ts / Ls` for Rs = 0), the
/// extra `1/z` being the one-period computation delay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampledRl {
    /// Pole `a`.
    pub a: f64,
    /// Gain `b0` \[A/V per sample\].
    pub b0: f64,
    /// Sampling period \[s\].
    pub ts: f64,
}

impl SampledRl {
    /// Exact ZOH discretisation of `1/(Ls s + Rs)` plus one period of delay.
    pub fn new(ls: f64, rs: f64, ts: f64) -> SampledRl {
        let x = rs * ts / ls;
        let a = (-x).exp();
        // (1 - a)/Rs = Ts/Ls * (1 - e^-x)/x, well conditioned for small Rs.
        let b0 = if x > 1e-12 {
            -(-x).exp_m1() / x * ts / ls
        } else {
            ts / ls
        };
        SampledRl { a, b0, ts }
    }

    /// `G(e^{j w Ts})`.
    pub fn response(&self, omega: f64) -> Cplx {
        let z = Cplx::expj(omega * self.ts);
        Cplx::new(self.b0, 0.0).over(z.times(z.minus(Cplx::new(self.a, 0.0))))
    }
}

/// The whole regulator for a given Kp: resonant gains from
/// [`PHASE_COST_DEG`], leads from the sampled plant (see the module doc).
pub fn build_pr(p: &CurrentLoopParams, ts: f64, kp: f64) -> Pr {
    let plant = SampledRl::new(p.ls_h, p.rs_ohm, ts);
    let w_bw = TAU * p.bandwidth_hz;
    let w1 = TAU * p.grid_freq_hz;
    let active = [true, p.harmonics[0], p.harmonics[1], p.harmonics[2]];
    let mut kr = [0.0; 4];
    for (k, (&h, &cost)) in kr.iter_mut().zip(ORDERS.iter().zip(PHASE_COST_DEG.iter())) {
        let wh = w1 * f64::from(h);
        *k = kp * cost.to_radians().tan() * (w_bw * w_bw - wh * wh) / w_bw;
    }
    let mut pr = Pr::new(kp, w1, kr, [0.0; 4], active, ts);
    // The leads depend on each other through C_others: a few fixed-point
    // passes converge (the coupling is weak).
    for _ in 0..4 {
        let mut phi = [0.0; 4];
        for (i, (ph, &h)) in phi.iter_mut().zip(ORDERS.iter()).enumerate() {
            if !active.get(i).copied().unwrap_or(false) {
                continue;
            }
            let wh = w1 * f64::from(h);
            let mut c = Cplx::new(kp, 0.0);
            for (j, (r, &on)) in pr.resonators().iter().zip(active.iter()).enumerate() {
                if j != i && on {
                    c = c.plus(r.response(wh));
                }
            }
            let g = plant.response(wh);
            let pw = g.over(Cplx::new(1.0, 0.0).plus(c.times(g)));
            *ph = 0.5 * wh * ts - pw.arg();
        }
        pr = Pr::new(kp, w1, kr, phi, active, ts);
    }
    pr
}

/// The complementary sensitivity `|T| = |C G / (1 + C G)|` of the sampled
/// loop at `f_hz`.
pub fn closed_loop_gain(pr: &Pr, plant: &SampledRl, f_hz: f64) -> f64 {
    let w = TAU * f_hz;
    let l = pr.response(w).times(plant.response(w));
    l.over(Cplx::new(1.0, 0.0).plus(l)).abs()
}

/// The Kp \[ohm\] for which the complete sampled loop (PR with its
/// resonators, plant, one period of delay) has its closed-loop -3 dB point
/// at `p.bandwidth_hz` (see the module doc): bisection, at construction only.
/// Falls back to the crossover design `2 pi f_bw Ls` if no Kp below it
/// reaches 1/sqrt 2 (not the case for f_bw <= fs/10).
pub fn design_kp(p: &CurrentLoopParams, ts: f64) -> f64 {
    let plant = SampledRl::new(p.ls_h, p.rs_ohm, ts);
    let t_abs = |kp: f64| closed_loop_gain(&build_pr(p, ts, kp), &plant, p.bandwidth_hz);
    let target = core::f64::consts::FRAC_1_SQRT_2;
    let w = TAU * p.bandwidth_hz;
    let (mut lo, mut hi) = (0.01 * w * p.ls_h, w * p.ls_h);
    if t_abs(hi) < target {
        return hi;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if t_abs(mid) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The grid-current controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurrentLoop {
    pr: Pr,
    feedforward: bool,
    omega_nom: f64,
    plant: SampledRl,
    u: f64,
    m: f64,
    saturated: bool,
}

impl CurrentLoop {
    /// Designs the regulator for `p` at sampling period `ts` (see the module
    /// doc for Kp, Kr and the leads) and checks `p`.
    pub fn new(p: &CurrentLoopParams, ts: f64) -> Result<CurrentLoop, ControlError> {
        validate(p, ts)?;
        let plant = SampledRl::new(p.ls_h, p.rs_ohm, ts);
        let pr = build_pr(p, ts, design_kp(p, ts));
        let w1 = TAU * p.grid_freq_hz;
        Ok(CurrentLoop {
            pr,
            feedforward: p.feedforward,
            omega_nom: w1,
            plant,
            u: 0.0,
            m: 0.0,
            saturated: false,
        })
    }

    /// One sample: reference and measured current \[A\], grid and bus voltage
    /// \[V\] in; modulation index for the next period out.
    #[inline]
    pub fn step(&mut self, i_ref: f64, i_s: f64, v_s: f64, v_o: f64) -> f64 {
        if !(i_s.is_finite() && v_s.is_finite() && v_o.is_finite()) {
            self.u = 0.0;
            self.m = 0.0;
            return 0.0;
        }
        self.step_sampled(i_ref, i_s, v_s, v_o)
    }

    /// [`Self::step`] for samples `i_s`, `v_s`, `v_o` the caller has already
    /// found finite (the controller checks them once per tick); a non-finite
    /// `i_ref` is still refused the same way.
    #[inline]
    pub(crate) fn step_sampled(&mut self, i_ref: f64, i_s: f64, v_s: f64, v_o: f64) -> f64 {
        debug_assert!(i_s.is_finite() && v_s.is_finite() && v_o.is_finite());
        if !i_ref.is_finite() {
            self.u = 0.0;
            self.m = 0.0;
            return 0.0;
        }
        let e = i_ref - i_s;
        let vo = v_o.max(VO_FLOOR);
        let ff = if self.feedforward { v_s } else { 0.0 };
        let u = ff - self.pr.output(e);
        let m = u / vo;
        self.saturated = !(-1.0..=1.0).contains(&m);
        self.pr.set_limit(2.0 * vo);
        self.pr.advance(e, self.saturated);
        self.u = u;
        self.m = m.clamp(-1.0, 1.0);
        self.m
    }

    /// Moves the resonators to the grid frequency `omega` \[rad/s\], clamped to
    /// +-20 % of nominal (non-finite: nominal).
    pub fn set_grid_omega(&mut self, omega: f64) {
        let w = if omega.is_finite() {
            omega.clamp(0.8 * self.omega_nom, 1.2 * self.omega_nom)
        } else {
            self.omega_nom
        };
        self.pr.set_omega(w);
    }

    /// Nominal grid frequency \[rad/s\].
    pub fn omega_nominal(&self) -> f64 {
        self.omega_nom
    }

    /// Commanded bridge voltage before saturation \[V\].
    #[inline]
    pub fn u(&self) -> f64 {
        self.u
    }

    /// Last modulation index.
    pub fn m(&self) -> f64 {
        self.m
    }

    /// Whether the last step saturated.
    pub fn saturated(&self) -> bool {
        self.saturated
    }

    /// The regulator.
    pub fn pr(&self) -> &Pr {
        &self.pr
    }

    /// The sampled plant model the design used.
    pub fn plant_model(&self) -> &SampledRl {
        &self.plant
    }

    /// Resonators cleared, outputs zeroed.
    pub fn reset(&mut self) {
        self.pr.reset();
        self.u = 0.0;
        self.m = 0.0;
        self.saturated = false;
    }
}

fn validate(p: &CurrentLoopParams, ts: f64) -> Result<(), ControlError> {
    let err = |name, value, range| Err(ControlError::OutOfRange { name, value, range });
    if !(p.ls_h.is_finite() && p.ls_h > 0.0) {
        return err("current.ls_h", p.ls_h, "> 0, finite");
    }
    if !(p.rs_ohm.is_finite() && p.rs_ohm >= 0.0) {
        return err("current.rs_ohm", p.rs_ohm, ">= 0, finite");
    }
    let fs = 1.0 / ts;
    let h_max = [7.0, 5.0, 3.0]
        .into_iter()
        .zip([p.harmonics[2], p.harmonics[1], p.harmonics[0]])
        .find(|&(_, on)| on)
        .map_or(1.0, |(h, _)| h);
    if !(p.grid_freq_hz.is_finite()
        && p.grid_freq_hz > 0.0
        && h_max * p.grid_freq_hz * 1.2 < fs / 4.0)
    {
        return err(
            "current.grid_freq_hz",
            p.grid_freq_hz,
            "> 0, with 1.2 x the highest resonant frequency below f_sample/4",
        );
    }
    if !(p.bandwidth_hz.is_finite() && p.bandwidth_hz <= fs / 10.0) {
        return err(
            "current.bandwidth_hz",
            p.bandwidth_hz,
            "<= f_sample_hz / 10",
        );
    }
    if p.bandwidth_hz < 2.0 * h_max * p.grid_freq_hz {
        return err(
            "current.bandwidth_hz",
            p.bandwidth_hz,
            ">= 2 x the highest resonant frequency (grid_freq_hz x 1, 3, 5 or 7)",
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 50e-6;
    const LS: f64 = 8.2e-3;
    const RS: f64 = 0.68;

    fn params(harmonics: [bool; 3]) -> CurrentLoopParams {
        CurrentLoopParams {
            ls_h: LS,
            rs_ohm: RS,
            bandwidth_hz: 1000.0,
            grid_freq_hz: 50.0,
            harmonics,
            feedforward: true,
        }
    }

    /// Grid `sum V_h cos(h w t + ph_h)` driving the RL plant.
    #[derive(Clone, Copy)]
    struct Grid {
        comps: [(f64, f64, f64); 4], // (order, amplitude, phase)
        w: f64,
    }

    impl Grid {
        fn v(&self, t: f64) -> f64 {
            self.comps
                .iter()
                .map(|&(h, a, ph)| a * (h * self.w * t + ph).cos())
                .sum()
        }
    }

    /// Exact discrete RL plant (`ls`, `rs` may differ from the design's):
    /// the bridge voltage is held over each period, the grid voltage is a sum
    /// of sinusoids (the response to those is the sinusoidal steady state
    /// plus a decaying exponential, exactly).
    struct RlPlant {
        i: f64,
        a: f64,
        ls: f64,
        rs: f64,
        grid: Grid,
    }

    impl RlPlant {
        fn new(grid: Grid) -> RlPlant {
            RlPlant::with(grid, LS, RS)
        }
        fn with(grid: Grid, ls: f64, rs: f64) -> RlPlant {
            RlPlant {
                i: 0.0,
                a: (-rs * TS / ls).exp(),
                ls,
                rs,
                grid,
            }
        }
        /// Sinusoidal steady-state current of `Ls di/dt + Rs i = v_s` at t.
        fn i_part(&self, t: f64) -> f64 {
            let w = self.grid.w;
            self.grid
                .comps
                .iter()
                .map(|&(h, a, ph)| {
                    let z = Cplx::new(self.rs, h * w * self.ls);
                    a / z.abs() * (h * w * t + ph - z.arg()).cos()
                })
                .sum()
        }
        /// Advances from t to t + TS with the bridge at `vb`.
        fn step(&mut self, t: f64, vb: f64) {
            let ip0 = self.i_part(t) - vb / self.rs;
            let ip1 = self.i_part(t + TS) - vb / self.rs;
            self.i = self.a * (self.i - ip0) + ip1;
        }
    }

    fn grid(distorted: bool) -> Grid {
        let v1 = 325.27;
        let w = TAU * 50.0;
        let k = if distorted { 1.0 } else { 0.0 };
        Grid {
            comps: [
                (1.0, v1, 0.3),
                (3.0, k * 0.015 * v1, 1.0),
                (5.0, k * 0.02 * v1, -0.5),
                (7.0, k * 0.015 * v1, 2.0),
            ],
            w,
        }
    }

    /// Runs the loop `n` periods with reference `iref(t)`; the duty of period
    /// k is applied during k+1. Returns the per-sample errors and the max |m|.
    fn run(
        c: &mut CurrentLoop,
        plant: &mut RlPlant,
        n: usize,
        vo: f64,
        mut iref: impl FnMut(f64) -> f64,
        mut on_sample: impl FnMut(usize, f64, f64, f64),
    ) {
        let mut m_prev = 0.0;
        for k in 0..n {
            let t = k as f64 * TS;
            let r = iref(t);
            let i = plant.i;
            let m = c.step(r, i, plant.grid.v(t), vo);
            plant.step(t, m_prev * vo);
            m_prev = m;
            on_sample(k, t, r, i);
        }
    }

    #[test]
    fn design_numbers() {
        let c = CurrentLoop::new(&params([true; 3]), TS).unwrap();
        let kp = c.pr().kp();
        // 0.5-0.8 of the crossover design (see module doc); print for the report.
        let ratio = kp / (TAU * 1000.0 * LS);
        assert!((0.5..0.8).contains(&ratio), "Kp = {kp}, ratio {ratio}");
        // The resonators' phase cost at 1 kHz: 7.5 deg budget, +-1 deg.
        let w = TAU * 1000.0;
        let cost = (c.pr().response(w).arg() - 0.0).to_degrees();
        assert!((-8.5..=-6.5).contains(&cost), "phase cost {cost}");
        for r in c.pr().resonators() {
            eprintln!(
                "Kr {:.1} at {:.0} Hz, lead {:.2} deg",
                r.kr(),
                r.omega() / TAU,
                r.lead().to_degrees()
            );
        }
        eprintln!("Kp = {kp:.3} ohm ({ratio:.3} x w_bw Ls)");
        // Why not the crossover design Kp = w_bw Ls: with the 1.5-sample delay
        // its closed-loop -3 dB point is far above the 1 kHz asked for.
        let naive = build_pr(&params([false; 3]), TS, TAU * 1000.0 * LS);
        let f3 = (100..5000)
            .map(|i| i as f64)
            .find(|&f| {
                closed_loop_gain(&naive, c.plant_model(), f) < core::f64::consts::FRAC_1_SQRT_2
            })
            .unwrap_or(0.0);
        eprintln!("crossover design Kp = w_bw Ls: closed-loop -3 dB at {f3} Hz");
        assert!(f3 > 1500.0, "{f3}");
        for h in [[false; 3], [true; 3]] {
            let c = CurrentLoop::new(&params(h), TS).unwrap();
            let mut pk = (0.0, 0.0);
            for i in 0..3000 {
                let f = 20.0 + i as f64;
                let g = closed_loop_gain(c.pr(), c.plant_model(), f);
                if g > pk.1 {
                    pk = (f, g);
                }
            }
            eprintln!("harmonics {h:?}: peak |T| {:.3} at {} Hz", pk.1, pk.0);
            // Peaking: mild with the fundamental only; next to the 7th
            // resonator (just above 350 Hz) with all three.
            let lim = if h[2] { 1.45 } else { 1.1 };
            assert!(pk.1 < lim, "peak |T| {} at {} Hz", pk.1, pk.0);
        }
    }

    #[test]
    fn tracks_50hz_sinusoid() {
        for harmonics in [[false; 3], [true; 3]] {
            let mut c = CurrentLoop::new(&params(harmonics), TS).unwrap();
            let mut plant = RlPlant::new(grid(false));
            let n = (0.4 / TS) as usize;
            let mut max_err_last: f64 = 0.0;
            let w = TAU * 50.0;
            run(
                &mut c,
                &mut plant,
                n,
                400.0,
                |t| 8.0 * (w * t).cos(),
                |k, _, r, i| {
                    if k >= n - 400 {
                        max_err_last = max_err_last.max((r - i).abs());
                    }
                },
            );
            eprintln!(
                "tracking, harmonics {harmonics:?}: max |e| over the last cycle {max_err_last:.5} A"
            );
            assert!(
                max_err_last < 0.01 * 8.0,
                "harmonics {harmonics:?}: steady-state error {max_err_last} A"
            );
        }
    }

    #[test]
    fn harmonic_resonators_stable_and_reject_grid_harmonics() {
        // Distorted grid (3rd 1.5 %, 5th 2 %, 7th 1.5 %), feedforward on and
        // off (off: the harmonics reach the current only through the loop),
        // and the real inductance 25 % below / above the design value. With
        // all resonators the start-up transient must die out: the error over
        // the last 0.1 s of 2 s below 1 % of the amplitude and below 1 % of
        // the first 50 ms' error.
        for (ff, ls) in [
            (false, LS),
            (true, LS),
            (true, 0.75 * LS),
            (false, 1.25 * LS),
        ] {
            let mut p = params([true; 3]);
            p.feedforward = ff;
            let mut c = CurrentLoop::new(&p, TS).unwrap();
            let mut plant = RlPlant::with(grid(true), ls, RS);
            let n = (2.0 / TS) as usize;
            let w = TAU * 50.0;
            let (mut e_early, mut e_late): (f64, f64) = (0.0, 0.0);
            run(
                &mut c,
                &mut plant,
                n,
                400.0,
                |t| 8.0 * (w * t).cos(),
                |k, _, r, i| {
                    let e = (r - i).abs();
                    if k < 1000 {
                        e_early = e_early.max(e);
                    }
                    if k >= n - 2000 {
                        e_late = e_late.max(e);
                    }
                },
            );
            eprintln!(
                "distorted grid, ff {ff}, Ls {:.2} mH: max |e| first 50 ms {e_early:.3} A, last 0.1 s {e_late:.2e} A",
                ls * 1e3
            );
            assert!(e_late < 0.01 * 8.0, "ff {ff}: late error {e_late} A");
            assert!(
                e_late < 0.01 * e_early,
                "ff {ff}: error does not decay {e_early} -> {e_late}"
            );
        }
    }

    #[test]
    fn closed_loop_bandwidth_by_sweep() {
        // Sweep 200 Hz .. 3 kHz (multiples of 50 Hz so a 20 ms window holds
        // whole cycles), v_s = 0, measure the fundamental of i / i_ref.
        let mut gains = [(0.0, 0.0); 57];
        for (idx, g) in gains.iter_mut().enumerate() {
            let f = 200.0 + 50.0 * idx as f64;
            let mut c = CurrentLoop::new(&params([true; 3]), TS).unwrap();
            let mut plant = RlPlant::new(Grid {
                comps: [(1.0, 0.0, 0.0); 4],
                w: TAU * 50.0,
            });
            let w = TAU * f;
            let n_settle = 1600;
            let n_win = 400;
            let (mut sc, mut ss) = (0.0, 0.0);
            run(
                &mut c,
                &mut plant,
                n_settle + n_win,
                400.0,
                |t| (w * t).cos(),
                |k, t, _, i| {
                    if k >= n_settle {
                        sc += i * (w * t).cos();
                        ss += i * (w * t).sin();
                    }
                },
            );
            let amp = 2.0 * sc.hypot(ss) / n_win as f64;
            *g = (f, amp);
        }
        let f3db = gains
            .windows(2)
            .find(|w| {
                w[0].1 >= core::f64::consts::FRAC_1_SQRT_2
                    && w[1].1 < core::f64::consts::FRAC_1_SQRT_2
            })
            .map(|w| {
                let (f0, g0) = w[0];
                let (f1, g1) = w[1];
                f0 + (f1 - f0) * (g0 - core::f64::consts::FRAC_1_SQRT_2) / (g0 - g1)
            })
            .expect("no -3 dB crossing in the sweep");
        let peak = gains.iter().map(|g| g.1).fold(0.0, f64::max);
        for (f, g) in gains.iter().step_by(4) {
            eprintln!("{f:6.0} Hz |T| = {g:.3}");
        }
        eprintln!("closed-loop -3 dB at {f3db:.0} Hz, peak |T| = {peak:.3}");
        assert!((700.0..=1500.0).contains(&f3db), "f_-3dB = {f3db} Hz");
        assert!(
            (f3db - 1000.0).abs() < 100.0,
            "design target 1 kHz: {f3db} Hz"
        );
        assert!(peak < 1.45, "resonance peaking {peak}");
    }

    #[test]
    fn saturation_keeps_resonators_bounded() {
        // v_o far too low for the reference: m saturates all the time.
        let mut c = CurrentLoop::new(&params([true; 3]), TS).unwrap();
        let mut plant = RlPlant::new(grid(false));
        let w = TAU * 50.0;
        run(
            &mut c,
            &mut plant,
            40_000,
            100.0,
            |t| 30.0 * (w * t).cos(),
            |_, _, _, _| {},
        );
        for r in c.pr().resonators() {
            assert!(r.amplitude() <= 200.0 * (1.0 + 1e-12), "{}", r.amplitude());
        }
        assert!(c.m().abs() <= 1.0);
        assert!(c.saturated());
    }

    #[test]
    fn nan_sample_outputs_zero_and_keeps_state() {
        let mut c = CurrentLoop::new(&params([false; 3]), TS).unwrap();
        for k in 0..100 {
            c.step((k as f64).sin(), 0.0, 100.0, 400.0);
        }
        let before = *c.pr();
        assert_eq!(c.step(f64::NAN, 0.0, 100.0, 400.0), 0.0);
        assert_eq!(c.step(1.0, 0.0, 100.0, f64::INFINITY), 0.0);
        assert_eq!(*c.pr(), before);
        assert!(c.step(1.0, 0.0, 100.0, 0.0).abs() <= 1.0);
    }

    #[test]
    fn rejects_bad_params() {
        let mut p = params([true; 3]);
        p.bandwidth_hz = 500.0; // below 2 x 350 Hz
        assert!(matches!(
            CurrentLoop::new(&p, TS),
            Err(ControlError::OutOfRange {
                name: "current.bandwidth_hz",
                ..
            })
        ));
        let mut p = params([false; 3]);
        p.ls_h = 0.0;
        assert!(CurrentLoop::new(&p, TS).is_err());
    }
}
