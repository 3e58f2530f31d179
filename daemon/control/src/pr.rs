//! Proportional-resonant regulator `Kp + sum_h Kr_h (s cos phi_h - w_h sin phi_h) / (s^2 + w_h^2)`.
//!
//! Each resonator is the two-integrator loop `x1' = Kr e - w x2`,
//! `x2' = w x1` (so `x1 = Kr s/(s^2+w^2) e`, `x2 = Kr w/(s^2+w^2) e`),
//! discretised exactly for a held input (ZOH):
//!
//! ```text
//! x[k+1] = R(w Ts) x[k] + b e[k],   R = [[cos, -sin], [sin, cos]],
//! b = Kr [sin(w Ts), 1 - cos(w Ts)] / w
//! y[k]   = cos(phi) x1[k] - sin(phi) x2[k]
//! ```
//!
//! The homogeneous part is an exact rotation, so the poles are `exp(+-j w Ts)`:
//! the resonant peak is exactly at `w` (no Tustin warping, no prewarping to
//! get right), the gain there is unbounded (limited only by rounding), and the
//! frequency can be changed on line by recomputing `cos, sin, b` without a
//! jump in the state. The output rotation `phi` is a phase lead at the
//! resonance used to compensate the loop's delay (see [`crate::current`]); the
//! ZOH form itself lags the continuous resonator by half a sample at `w`.
//!
//! Anti-windup: [`Resonator::hold`] advances the state without input (the
//! amplitude stays constant instead of growing) and the state amplitude is
//! clamped to a caller-given limit.
//!
//! Invariants: state finite (non-finite errors are not integrated), amplitude
//! `sqrt(x1^2 + x2^2) <= limit`.

#[cfg(not(feature = "std"))]
use crate::math::Float as _;

/// Minimal complex number for the construction-time frequency-response
/// computations (never used on the sample path).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cplx {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

impl Cplx {
    /// `re + j im`.
    pub const fn new(re: f64, im: f64) -> Cplx {
        Cplx { re, im }
    }
    /// `exp(j phi)`.
    pub fn expj(phi: f64) -> Cplx {
        Cplx::new(phi.cos(), phi.sin())
    }
    /// Sum.
    pub fn plus(self, o: Cplx) -> Cplx {
        Cplx::new(self.re + o.re, self.im + o.im)
    }
    /// Difference.
    pub fn minus(self, o: Cplx) -> Cplx {
        Cplx::new(self.re - o.re, self.im - o.im)
    }
    /// Product.
    pub fn times(self, o: Cplx) -> Cplx {
        Cplx::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
    /// Real scaling.
    pub fn scale(self, k: f64) -> Cplx {
        Cplx::new(self.re * k, self.im * k)
    }
    /// Quotient.
    pub fn over(self, o: Cplx) -> Cplx {
        let d = o.re * o.re + o.im * o.im;
        Cplx::new(
            (self.re * o.re + self.im * o.im) / d,
            (self.im * o.re - self.re * o.im) / d,
        )
    }
    /// Modulus.
    pub fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }
    /// Argument \[rad\].
    pub fn arg(self) -> f64 {
        self.im.atan2(self.re)
    }
}

/// Elementary functions for the per-tick paths (PLL phasor rotation, SOGI
/// retuning and phase detector, resonator retuning), exact to rounding.
///
/// The sample path needs `sin`, `cos` and `atan` of small arguments
/// only (a grid-frequency angle per sample, `w Ts` ~ 0.016 rad at 50 Hz /
/// 20 kHz; a phase error of a few degrees). There the truncated Taylor series
/// below are exact to double precision (truncation bounds stated per
/// function, all below 1e-17 relative, i.e. under a tenth of an ulp) and cost
/// a handful of multiplications instead of a libm call; outside the stated
/// range each function falls back to libm, so every finite argument is
/// handled. The tests compare them with libm over and beyond their ranges.
pub(crate) mod fast {
    #[cfg(not(feature = "std"))]
    use crate::math::Float as _;
    /// Upper |a| of the short series of [`versin_sin`].
    pub(crate) const SHORT_RAD: f64 = 1.0 / 32.0;
    /// Upper |a| of the tiny-angle series of [`versin_sin_tiny`] (2^-13).
    pub(crate) const TINY_RAD: f64 = 1.0 / 8192.0;
    /// Upper |a| of the long series of [`versin_sin`].
    pub(crate) const LONG_RAD: f64 = 0.25;
    /// Upper |y / x| (x > 0) of the series of [`atan2_norm`]: 3.58 deg.
    pub(crate) const ATAN_RATIO: f64 = 1.0 / 16.0;
    /// Upper |s| of the short series of [`atan2_norm`] (0.056 deg).
    pub(crate) const ASIN_SHORT: f64 = 1.0 / 1024.0;

    /// `(1 - cos a, sin a)`, the versine without cancellation.
    ///
    /// - `|a| <= 1/32`: versine to a^8, sine to a^7; truncation relative to
    ///   each value below `2 a^8 / 10! < 5e-19` and `a^8 / 9! < 3e-18`;
    /// - `|a| <= 1/4`: versine to a^12, sine to a^11; truncation below
    ///   `2 a^12 / 14! < 2e-18` and `a^12 / 13! < 1e-17`;
    /// - otherwise libm (`1 - cos a = 2 sin^2(a/2)`).
    #[inline]
    pub(crate) fn versin_sin(a: f64) -> (f64, f64) {
        let a2 = a * a;
        if a.abs() <= SHORT_RAD {
            // Estrin's scheme: this runs on the PLL's loop-carried chain.
            let a4 = a2 * a2;
            let vc =
                a2 * ((0.5 - a2 * (1.0 / 24.0)) + a4 * ((1.0 / 720.0) - a2 * (1.0 / 40_320.0)));
            let s = a * ((1.0 - a2 * (1.0 / 6.0)) + a4 * ((1.0 / 120.0) - a2 * (1.0 / 5040.0)));
            (vc, s)
        } else if a.abs() <= LONG_RAD {
            let vc = a2
                * 0.5
                * (1.0
                    - a2 * (1.0 / 12.0)
                        * (1.0
                            - a2 * (1.0 / 30.0)
                                * (1.0
                                    - a2 * (1.0 / 56.0)
                                        * (1.0 - a2 * (1.0 / 90.0) * (1.0 - a2 * (1.0 / 132.0))))));
            let s = a
                * (1.0
                    - a2 * (1.0 / 6.0)
                        * (1.0
                            - a2 * (1.0 / 20.0)
                                * (1.0
                                    - a2 * (1.0 / 42.0)
                                        * (1.0 - a2 * (1.0 / 72.0) * (1.0 - a2 * (1.0 / 110.0))))));
            (vc, s)
        } else {
            let sh = (0.5 * a).sin();
            (2.0 * sh * sh, a.sin())
        }
    }

    /// [`versin_sin`] for an angle that is usually tiny (the PLL's phase
    /// correction per sample, `(Kp + Ki Ts) Ts eps`): for `|a| <= 2^-13` the
    /// versine to a^4 and the sine to a^3, truncation relative to each value
    /// below `a^4 / 360 < 7e-19` and `a^4 / 120 < 2e-18`; otherwise
    /// [`versin_sin`].
    #[inline]
    pub(crate) fn versin_sin_tiny(a: f64) -> (f64, f64) {
        if a.abs() <= TINY_RAD {
            let a2 = a * a;
            (a2 * (0.5 - a2 * (1.0 / 24.0)), a * (1.0 - a2 * (1.0 / 6.0)))
        } else {
            versin_sin(a)
        }
    }

    /// `atan2(y, x)` given `norm = sqrt(x^2 + y^2)`: for `x > 0` and
    /// `|y| <= x / 16` it is `asin(y / norm)` by its series (to s^5 for
    /// `|s| <= 1/1024`, the short chain a locked PLL runs on, else to s^13, all
    /// terms positive, truncation relative to the value below
    /// `0.014 s^14 / (1 - s^2) < 3e-19` for `s <= sin(atan(1/16))`),
    /// evaluated by Estrin's scheme; libm's atan2 otherwise (and for NaN).
    ///
    /// Why the norm: where it is known independently of the direction (the
    /// PLL's Park frame, whose norm is the SOGI amplitude whatever the
    /// estimated angle), `1 / norm` is off the dependency chain through
    /// `y`, which then carries one multiplication instead of the division
    /// of `atan(y / x)`. The result is as exact as `norm` is.
    #[inline]
    pub(crate) fn atan2_norm(y: f64, x: f64, norm: f64) -> f64 {
        if x > 0.0 && y.abs() <= ATAN_RATIO * x {
            let s = y * (1.0 / norm);
            let z = s * s;
            if s.abs() <= ASIN_SHORT {
                // A locked loop's error: to s^5, truncation relative to the
                // value below `(5/112) s^6 < 5e-20`.
                return s + (s * z) * ((1.0 / 6.0) + z * (3.0 / 40.0));
            }
            let z2 = z * z;
            let z4 = z2 * z2;
            let p01 = (1.0 / 6.0) + z * (3.0 / 40.0);
            let p23 = (5.0 / 112.0) + z * (35.0 / 1152.0);
            let p45 = (63.0 / 2816.0) + z * (231.0 / 13312.0);
            let p = p01 + z2 * p23 + z4 * p45;
            // The leading term added last: the sum rounds once, near s.
            s + (s * z) * p
        } else {
            y.atan2(x)
        }
    }
}

/// One resonator, ZOH-exact (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Resonator {
    kr: f64,
    omega: f64,
    ts: f64,
    cos_phi: f64,
    sin_phi: f64,
    rc: f64,
    rs: f64,
    b1: f64,
    b2: f64,
    x1: f64,
    x2: f64,
    limit: f64,
}

impl Resonator {
    /// A resonator at rest: gain `kr` \[1/s times the proportional unit\],
    /// resonant frequency `omega` \[rad/s\], lead `phi` \[rad\], period `ts`.
    /// The amplitude limit starts at `f64::MAX`.
    pub fn new(kr: f64, omega: f64, phi: f64, ts: f64) -> Resonator {
        let mut r = Resonator {
            kr,
            omega: 0.0,
            ts,
            cos_phi: phi.cos(),
            sin_phi: phi.sin(),
            rc: 1.0,
            rs: 0.0,
            b1: 0.0,
            b2: 0.0,
            x1: 0.0,
            x2: 0.0,
            limit: f64::MAX,
        };
        r.set_omega(omega);
        r
    }

    /// Moves the resonance to `omega` \[rad/s\] (> 0, below Nyquist;
    /// otherwise ignored). The state is kept.
    pub fn set_omega(&mut self, omega: f64) {
        let th = omega * self.ts;
        if !(omega.is_finite() && omega > 0.0 && th < core::f64::consts::PI) {
            return;
        }
        self.omega = omega;
        // 1 - cos(th) straight from its series (no cancellation); the
        // retuning runs at the voltage-loop rate, see [`fast`].
        let (vc, sn) = fast::versin_sin(th);
        self.rc = 1.0 - vc;
        self.rs = sn;
        let g = self.kr / omega;
        self.b1 = g * sn;
        self.b2 = g * vc;
    }

    /// Resonant frequency \[rad/s\].
    pub fn omega(&self) -> f64 {
        self.omega
    }

    /// Gain Kr.
    pub fn kr(&self) -> f64 {
        self.kr
    }

    /// Lead angle phi \[rad\].
    pub fn lead(&self) -> f64 {
        self.sin_phi.atan2(self.cos_phi)
    }

    /// Sets the amplitude limit (> 0; otherwise ignored).
    #[inline]
    pub fn set_limit(&mut self, limit: f64) {
        if limit > 0.0 && !limit.is_nan() {
            self.limit = limit;
        }
    }

    /// Output `y[k]` (depends on past errors only).
    #[inline]
    pub fn output(&self) -> f64 {
        self.cos_phi * self.x1 - self.sin_phi * self.x2
    }

    /// Advances the state with the error `e[k]` (non-finite: [`Self::hold`]).
    #[inline]
    pub fn update(&mut self, e: f64) {
        let e = if e.is_finite() { e } else { 0.0 };
        let x1 = self.rc * self.x1 - self.rs * self.x2 + self.b1 * e;
        let x2 = self.rs * self.x1 + self.rc * self.x2 + self.b2 * e;
        self.set_state(x1, x2);
    }

    /// Advances the state without input (anti-windup): the oscillation keeps
    /// its amplitude and phase progression.
    #[inline]
    pub fn hold(&mut self) {
        self.update(0.0);
    }

    #[inline]
    fn set_state(&mut self, x1: f64, x2: f64) {
        if !(x1.is_finite() && x2.is_finite()) {
            return;
        }
        let a2 = x1 * x1 + x2 * x2;
        if a2 > self.limit * self.limit {
            let k = self.limit / a2.sqrt();
            self.x1 = x1 * k;
            self.x2 = x2 * k;
        } else {
            self.x1 = x1;
            self.x2 = x2;
        }
    }

    /// State amplitude `sqrt(x1^2 + x2^2)`.
    pub fn amplitude(&self) -> f64 {
        self.x1.hypot(self.x2)
    }

    /// Clears the state.
    pub fn reset(&mut self) {
        self.x1 = 0.0;
        self.x2 = 0.0;
    }

    /// Discrete frequency response `c^T (zI - R)^-1 b` at `z = exp(j w Ts)`.
    /// Exactly at the pole (`w` equal to the resonant frequency, to the last
    /// bit) the gain is unbounded: returned as `(+inf, 0)`.
    pub fn response(&self, omega: f64) -> Cplx {
        let z = Cplx::expj(omega * self.ts);
        let zc = z.minus(Cplx::new(self.rc, 0.0));
        let det = zc.times(zc).plus(Cplx::new(self.rs * self.rs, 0.0));
        if det.re == 0.0 && det.im == 0.0 {
            return Cplx::new(f64::INFINITY, 0.0);
        }
        let v1 = zc.scale(self.b1).minus(Cplx::new(self.rs * self.b2, 0.0));
        let v2 = Cplx::new(self.rs * self.b1, 0.0).plus(zc.scale(self.b2));
        v1.scale(self.cos_phi)
            .minus(v2.scale(self.sin_phi))
            .over(det)
    }
}

/// Harmonic orders of the resonators of a [`Pr`]: the fundamental, then the
/// optional 3rd, 5th and 7th.
pub const ORDERS: [u32; 4] = [1, 3, 5, 7];

/// PR regulator: proportional gain plus the fundamental resonator and up to
/// three harmonic ones.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pr {
    kp: f64,
    res: [Resonator; 4],
    active: [bool; 4],
    /// Whether any harmonic resonator (index 1..) is active: without, the
    /// sample path touches the fundamental only.
    harmonics: bool,
}

impl Pr {
    /// `kp`, and per order in [`ORDERS`]: gain `kr`, lead `phi`, and whether
    /// it is active (index 0, the fundamental, is always active).
    pub fn new(
        kp: f64,
        omega1: f64,
        kr: [f64; 4],
        phi: [f64; 4],
        active: [bool; 4],
        ts: f64,
    ) -> Pr {
        let mut res = [Resonator::new(0.0, omega1, 0.0, ts); 4];
        for (i, r) in res.iter_mut().enumerate() {
            *r = Resonator::new(kr[i], omega1 * f64::from(ORDERS[i]), phi[i], ts);
        }
        let mut active = active;
        active[0] = true;
        let harmonics = active[1..].iter().any(|&on| on);
        Pr {
            kp,
            res,
            active,
            harmonics,
        }
    }

    /// Proportional gain.
    pub fn kp(&self) -> f64 {
        self.kp
    }

    /// The resonators (inactive ones included; see [`Self::active`]).
    pub fn resonators(&self) -> &[Resonator; 4] {
        &self.res
    }

    /// Which resonators are active.
    pub fn active(&self) -> [bool; 4] {
        self.active
    }

    /// Output for the error `e[k]`: `Kp e[k] + sum y_h[k]` (the resonators'
    /// part depends on past errors only). Does not advance the state.
    #[inline]
    pub fn output(&self, e: f64) -> f64 {
        let [r0, rh @ ..] = &self.res;
        let mut y = self.kp * e + r0.output();
        if self.harmonics {
            for (r, &on) in rh.iter().zip(&self.active[1..]) {
                if on {
                    y += r.output();
                }
            }
        }
        y
    }

    /// Advances the active resonators with `e[k]`, or holds them (`hold`:
    /// anti-windup while the actuator saturates).
    #[inline]
    pub fn advance(&mut self, e: f64, hold: bool) {
        // Holding is advancing with no input (see [`Resonator::hold`]).
        let e = if hold { 0.0 } else { e };
        self.each_active(|r| r.update(e));
    }

    /// `f` on every active resonator, the fundamental first; the harmonics'
    /// flags are read only when one is on.
    #[inline]
    fn each_active(&mut self, mut f: impl FnMut(&mut Resonator)) {
        let [r0, rh @ ..] = &mut self.res;
        f(r0);
        if self.harmonics {
            for (r, &on) in rh.iter_mut().zip(&self.active[1..]) {
                if on {
                    f(r);
                }
            }
        }
    }

    /// Moves the fundamental to `omega1` and the active harmonics to their
    /// multiples. Inactive resonators keep their frequency: they take no part
    /// in the output or the response, and retuning them would cost the
    /// sample path for nothing.
    pub fn set_omega(&mut self, omega1: f64) {
        for ((r, h), on) in self.res.iter_mut().zip(ORDERS).zip(self.active) {
            if on {
                r.set_omega(omega1 * f64::from(h));
            }
        }
    }

    /// Amplitude limit of every active resonator's state (the inactive ones
    /// never advance, so their limit never acts).
    #[inline]
    pub fn set_limit(&mut self, limit: f64) {
        self.each_active(|r| r.set_limit(limit));
    }

    /// Clears every resonator.
    pub fn reset(&mut self) {
        for r in &mut self.res {
            r.reset();
        }
    }

    /// Discrete frequency response of the whole regulator at `omega` \[rad/s\].
    pub fn response(&self, omega: f64) -> Cplx {
        let mut h = Cplx::new(self.kp, 0.0);
        for (r, on) in self.res.iter().zip(self.active) {
            if on {
                h = h.plus(r.response(omega));
            }
        }
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::TAU;

    const TS: f64 = 50e-6;

    fn pr() -> Pr {
        // Paper-sized: Kp ~ 2 pi 1 kHz * 8.2 mH, Kr for a few degrees at 1 kHz.
        Pr::new(
            51.5,
            TAU * 50.0,
            [16_000.0, 8000.0, 8000.0, 8000.0],
            [0.0; 4],
            [true, false, false, false],
            TS,
        )
    }

    /// Relative difference, with `tiny` as the floor of the scale.
    fn rel(a: f64, b: f64, tiny: f64) -> f64 {
        (a - b).abs() / b.abs().max(tiny)
    }

    #[test]
    fn fast_functions_match_libm_to_rounding() {
        // Both series tiers of versin_sin, the libm fallback beyond, and
        // signs: at most 2 ulp (4.5e-16 relative) from libm everywhere.
        let (mut w_s, mut w_vc) = (0.0f64, 0.0f64);
        for k in -40_000..=40_000 {
            let a = f64::from(k) * 1e-5; // +-0.4 rad
            let (vc, sn) = fast::versin_sin(a);
            let sh = (0.5 * a).sin();
            w_s = w_s.max(rel(sn, a.sin(), 1e-300));
            w_vc = w_vc.max(rel(vc, 2.0 * sh * sh, 1e-300));
        }
        assert!(
            w_s < 4.5e-16 && w_vc < 4.5e-16,
            "sin {w_s:e}, versin {w_vc:e}"
        );
        // The tiny tier, across its edge (2^-13) and down to subnormal
        // angles: within an ulp of versin_sin's series, and as close to
        // libm as that series is.
        let (mut t_s, mut t_vc, mut t_lib) = (0.0f64, 0.0f64, 0.0f64);
        for k in -20_000..=20_000 {
            for scale in [1e-8, 1e-20, 1e-310] {
                let a = f64::from(k) * scale * 1e-4 / 1e-8; // +-2e-4 rad at 1e-8
                let (vc, sn) = fast::versin_sin_tiny(a);
                let (vc_ref, sn_ref) = fast::versin_sin(a);
                let sh = (0.5 * a).sin();
                t_s = t_s.max(rel(sn, sn_ref, 1e-300));
                t_lib = t_lib.max(rel(sn, a.sin(), 1e-300));
                if a.abs() > 1e-150 {
                    // (below, a^2 underflows in both: vc = 0 against libm's
                    // subnormal; the absolute error is under 1e-300)
                    t_vc = t_vc.max(rel(vc, vc_ref, 1e-300));
                    t_lib = t_lib.max(rel(vc, 2.0 * sh * sh, 1e-300));
                }
            }
        }
        assert!(
            t_s < 2.3e-16 && t_vc < 2.3e-16 && t_lib < 4.5e-16,
            "tiny tier: sin {t_s:e}, versin {t_vc:e} from the series, {t_lib:e} from libm"
        );
        // atan2 on a grid of directions, across the series' edge (1/16) and
        // far beyond (every quadrant), and for a range of magnitudes.
        let mut w_a = 0.0f64;
        for k in -20_000..=20_000 {
            let phi = f64::from(k) * 1.6e-4; // +-3.2 rad
            for m in [1e-3, 1.0, 325.0] {
                let (y, x) = (m * phi.sin(), m * phi.cos());
                let got = fast::atan2_norm(y, x, x.hypot(y));
                w_a = w_a.max(rel(got, y.atan2(x), 1e-300));
            }
        }
        assert!(w_a < 4.5e-16, "atan2 {w_a:e}");
        let nan = f64::NAN;
        assert!(fast::atan2_norm(nan, 1.0, 1.0).is_nan());
        assert!(fast::atan2_norm(0.0, nan, 1.0).is_nan());
        assert_eq!(fast::atan2_norm(0.0, 1.0, 1.0), 0.0);
    }

    #[test]
    fn gain_at_grid_frequency_is_huge_and_peak_is_exact() {
        let c = pr();
        let w0 = TAU * 50.0;
        let g0 = c.response(w0).abs();
        assert!(g0 >= 1e4, "|PR(j w0)| = {g0}");
        // A hair off the pole the gain is finite and still huge.
        for df in [1e-6, -1e-6, 1e-3, -1e-3] {
            let g = c.response(w0 + TAU * df).abs();
            assert!(g.is_finite() && g >= 1e4, "|PR| at 50 Hz {df:+} Hz = {g}");
        }
        // Scan 49.5..50.5 Hz in 1 mHz steps: the maximum is at 50 Hz.
        let mut best = (0.0, 0.0);
        for i in -500..=500 {
            let f = 50.0 + f64::from(i) * 1e-3;
            let g = c.response(TAU * f).abs();
            if g > best.1 {
                best = (f, g);
            }
        }
        assert!((best.0 - 50.0).abs() < 0.01, "peak at {} Hz", best.0);
        // Pole angle from the coefficients: exactly w0 Ts.
        let r = &c.resonators()[0];
        let f_pole = r.rs.atan2(r.rc) / TS / TAU;
        assert!((f_pole - 50.0).abs() < 1e-9, "pole at {f_pole} Hz");
        // Far from resonance it is a P regulator plus ~ Kr/w in quadrature.
        let g1k = c.response(TAU * 1000.0);
        assert!((g1k.re - 51.5).abs() < 0.5, "{g1k:?}");
        assert!((g1k.im + 16_000.0 / (TAU * 1000.0)).abs() < 0.2, "{g1k:?}");
    }

    #[test]
    fn matches_continuous_resonator_away_from_peak() {
        // ZOH resonator vs Kr s/(s^2+w0^2) times the half-sample lag of the hold.
        let r = Resonator::new(1000.0, TAU * 50.0, 0.0, TS);
        for f in [10.0, 30.0, 80.0, 200.0, 500.0] {
            let w = TAU * f;
            let w0 = TAU * 50.0;
            let cont =
                Cplx::new(0.0, 1000.0 * w / (w0 * w0 - w * w)).times(Cplx::expj(-w * TS / 2.0));
            let d = r.response(w);
            assert!(
                d.minus(cont).abs() < 2e-3 * cont.abs(),
                "{f} Hz: {d:?} vs {cont:?}"
            );
        }
    }

    #[test]
    fn frequency_change_moves_peak_and_keeps_state() {
        let mut c = pr();
        for k in 0..2000 {
            c.advance((TAU * 50.0 * k as f64 * TS).cos(), false);
        }
        let a = c.resonators()[0].amplitude();
        c.set_omega(TAU * 52.0);
        assert_eq!(c.resonators()[0].amplitude(), a);
        let mut best = (0.0, 0.0);
        for i in -500..=500 {
            let f = 52.0 + f64::from(i) * 1e-3;
            let g = c.response(TAU * f).abs();
            if g > best.1 {
                best = (f, g);
            }
        }
        assert!((best.0 - 52.0).abs() < 0.01);
    }

    #[test]
    fn hold_keeps_amplitude_and_limit_clamps() {
        let mut r = Resonator::new(5000.0, TAU * 50.0, 0.3, TS);
        for k in 0..4000 {
            r.update((TAU * 50.0 * k as f64 * TS).sin());
        }
        let a = r.amplitude();
        assert!(a > 1.0);
        for _ in 0..100_000 {
            r.hold();
        }
        assert!((r.amplitude() - a).abs() < 1e-9 * a);
        r.set_limit(0.5 * a);
        r.update(0.0);
        assert!(r.amplitude() <= 0.5 * a * (1.0 + 1e-12));
        r.update(f64::NAN);
        assert!(r.output().is_finite());
    }
}
