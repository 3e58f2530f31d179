//! Discrete PI regulator `Kp (1 + 1/(Ti s))` with output limits and
//! anti-windup.
//!
//! Discretisation: forward-Euler integrator, output evaluated before the
//! integrator is advanced:
//!
//! ```text
//! v[k]   = Kp e[k] + I[k]                 (unsaturated output)
//! y[k]   = clamp(v[k], min, max)
//! I[k+1] = I[k] + Kp Ts / Ti * e[k]       (unless inhibited, see below)
//! ```
//!
//! For a unit error step applied at k = 0 from I = 0 the output at the sample
//! instants is `y[k] = Kp (1 + k Ts / Ti)`, i.e. exactly the continuous step
//! response `Kp (1 + t/Ti)` at `t = k Ts` (the tests check this to 1e-12).
//!
//! Anti-windup: conditional integration (clamping). The integrator is not
//! advanced when the unsaturated output is beyond a limit and the error pushes
//! it further out, or when the caller says a downstream stage is clamped in
//! that direction ([`Pi::step_inhibited`]; the DC-bus LPF uses this). The
//! integrator itself is also kept inside `[min, max]`. Chosen over
//! back-calculation because it has no extra tuning constant, it works
//! unchanged when the saturation is downstream of a filter (back-calculation
//! would need the filter's inverse), and it bounds the recovery: once the error
//! changes sign the output leaves the limit at once, the integrator never holds
//! more than the limit.
//!
//! Invariants: the output is always within `[min, max]`; the state stays finite
//! for any input (a non-finite error is treated as zero: the output is the
//! integrator's, clamped, and the integrator is not advanced).

/// Parameters of a [`Pi`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PiParams {
    /// Proportional gain Kp (> 0, finite).
    pub kp: f64,
    /// Integral time Ti \[s\] (> 0; `f64::INFINITY` gives a P regulator).
    pub ti: f64,
    /// Sampling period Ts \[s\] (> 0).
    pub ts: f64,
    /// Lower output limit.
    pub out_min: f64,
    /// Upper output limit (>= `out_min`).
    pub out_max: f64,
}

/// Discrete PI regulator with conditional-integration anti-windup.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pi {
    p: PiParams,
    /// Kp Ts / Ti.
    ki_ts: f64,
    integral: f64,
    last_e: f64,
    last_out: f64,
    saturated: bool,
}

impl Pi {
    /// A PI at rest (integrator 0). Parameters are sanitised, never rejected
    /// (the callers validate): a non-finite or negative Kp becomes 0, a
    /// non-positive or non-finite Ti disables the integral action, and
    /// `out_max < out_min` collapses the range to `out_min`.
    pub fn new(p: PiParams) -> Pi {
        let p = sanitise(p);
        Pi {
            p,
            ki_ts: ki_ts(&p),
            integral: 0.0,
            last_e: 0.0,
            last_out: 0.0f64.clamp(p.out_min, p.out_max),
            saturated: false,
        }
    }

    /// Parameters in use (after sanitising).
    pub fn params(&self) -> &PiParams {
        &self.p
    }

    /// One sample: returns the clamped output `y[k]` and advances the
    /// integrator (anti-windup on the PI's own limits).
    pub fn step(&mut self, e: f64) -> f64 {
        self.step_inhibited(e, false, false)
    }

    /// One sample with external anti-windup: `hold_up` forbids the integrator
    /// to grow and `hold_down` to shrink (set them when a downstream stage is
    /// clamped at its upper / lower limit).
    pub fn step_inhibited(&mut self, e: f64, hold_up: bool, hold_down: bool) -> f64 {
        let e = if e.is_finite() { e } else { 0.0 };
        let v = self.p.kp * e + self.integral;
        let y = v.clamp(self.p.out_min, self.p.out_max);
        let di = self.ki_ts * e;
        let up_blocked = hold_up || v > self.p.out_max;
        let down_blocked = hold_down || v < self.p.out_min;
        let blocked = (di > 0.0 && up_blocked) || (di < 0.0 && down_blocked);
        if !blocked {
            self.integral = (self.integral + di).clamp(self.p.out_min, self.p.out_max);
        }
        self.saturated = v > self.p.out_max || v < self.p.out_min;
        self.last_e = e;
        self.last_out = y;
        y
    }

    /// Last output.
    pub fn output(&self) -> f64 {
        self.last_out
    }

    /// Integrator state `I[k+1]` (the output's integral part for the next sample).
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Whether the last unsaturated output was beyond a limit.
    pub fn saturated(&self) -> bool {
        self.saturated
    }

    /// Integrator and memory cleared.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.last_e = 0.0;
        self.last_out = 0.0f64.clamp(self.p.out_min, self.p.out_max);
        self.saturated = false;
    }

    /// Sets the integrator (clamped to the limits; non-finite ignored), e.g.
    /// to start at an operating point or for a bumpless transfer.
    pub fn set_integral(&mut self, i: f64) {
        if i.is_finite() {
            self.integral = i.clamp(self.p.out_min, self.p.out_max);
        }
    }

    /// New gains, bumpless: the integrator is shifted so that the last error
    /// gives the same output with the new Kp as it did with the old one.
    pub fn set_gains(&mut self, kp: f64, ti: f64) {
        let old = self.p.kp * self.last_e + self.integral;
        self.p = sanitise(PiParams { kp, ti, ..self.p });
        self.ki_ts = ki_ts(&self.p);
        self.set_integral(old - self.p.kp * self.last_e);
    }

    /// New output limits; the integrator is clamped into them.
    pub fn set_limits(&mut self, out_min: f64, out_max: f64) {
        self.p = sanitise(PiParams {
            out_min,
            out_max,
            ..self.p
        });
        self.integral = self.integral.clamp(self.p.out_min, self.p.out_max);
    }

    /// The error of the last sample (after non-finite filtering).
    pub fn last_error(&self) -> f64 {
        self.last_e
    }
}

fn sanitise(mut p: PiParams) -> PiParams {
    if !(p.kp.is_finite() && p.kp >= 0.0) {
        p.kp = 0.0;
    }
    if !(p.ts.is_finite() && p.ts > 0.0) {
        p.ts = 0.0;
    }
    if !p.out_min.is_finite() {
        p.out_min = if p.out_min > 0.0 { f64::MAX } else { -f64::MAX };
    }
    if !p.out_max.is_finite() {
        p.out_max = if p.out_max < 0.0 { -f64::MAX } else { f64::MAX };
    }
    if p.out_max < p.out_min {
        p.out_max = p.out_min;
    }
    p
}

fn ki_ts(p: &PiParams) -> f64 {
    if p.ti.is_finite() && p.ti > 0.0 {
        p.kp * p.ts / p.ti
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pi(kp: f64, ti: f64, ts: f64, lim: f64) -> Pi {
        Pi::new(PiParams {
            kp,
            ti,
            ts,
            out_min: -lim,
            out_max: lim,
        })
    }

    #[test]
    fn step_response_matches_continuous_at_samples() {
        // Ex. 1 gains: Kp = 0.0679 A/V, Ti = 28.2 ms, Ts = 250 us.
        let (kp, ti, ts) = (0.0679, 0.028_18, 250e-6);
        let mut c = pi(kp, ti, ts, 1e9);
        for k in 0..400 {
            let t = k as f64 * ts;
            let y = c.step(1.0);
            let want = kp * (1.0 + t / ti);
            assert!(
                (y - want).abs() < 1e-12 * want.abs().max(1.0),
                "k={k}: {y} vs {want}"
            );
        }
    }

    #[test]
    fn saturates_and_recovers_at_once() {
        let mut c = pi(2.0, 0.01, 1e-3, 5.0);
        for _ in 0..1000 {
            assert_eq!(c.step(10.0), 5.0);
        }
        // The integrator holds at most the limit: a negative error of 1 brings
        // the output to <= limit - Kp = 3 at the first sample.
        assert!(c.integral() <= 5.0);
        let y = c.step(-1.0);
        assert!(y <= 3.0 + 1e-12, "y = {y}");
    }

    #[test]
    fn bumpless_gain_change() {
        let mut c = pi(1.0, 0.05, 1e-3, 100.0);
        for _ in 0..50 {
            c.step(2.0);
        }
        let before = c.params().kp * c.last_error() + c.integral();
        c.set_gains(3.0, 0.02);
        let after = c.params().kp * c.last_error() + c.integral();
        assert!((before - after).abs() < 1e-12);
    }

    #[test]
    fn nan_error_does_not_poison() {
        let mut c = pi(1.0, 0.01, 1e-3, 10.0);
        c.step(1.0);
        let i = c.integral();
        let y = c.step(f64::NAN);
        assert!(y.is_finite());
        assert_eq!(c.integral(), i);
        assert!(c.step(f64::INFINITY).is_finite());
    }

    proptest! {
        #[test]
        fn output_within_limits(
            kp in 0.01f64..100.0, ti in 1e-4f64..1.0, lim in 0.1f64..100.0,
            es in proptest::collection::vec(-1e3f64..1e3, 1..300),
        ) {
            let mut c = pi(kp, ti, 1e-4, lim);
            for e in es {
                let y = c.step(e);
                prop_assert!((-lim..=lim).contains(&y));
                prop_assert!(c.integral().abs() <= lim);
            }
        }

        #[test]
        fn recovery_after_saturation_is_bounded(
            kp in 0.01f64..10.0, ti in 1e-3f64..0.1, lim in 0.5f64..50.0,
            n_sat in 1usize..5000, mult in 1.5f64..1e3,
        ) {
            let big = mult * lim / kp;
            // Drive hard into the upper limit for n_sat samples. Without
            // anti-windup the integrator would hold ~n_sat * Kp Ts/Ti * big and
            // the output would stay at the limit for about as long as it was
            // driven there. With it the integrator holds at most the limit, so
            // a reversed error takes the output off the limit at the very first
            // sample, whatever n_sat, and a zero error leaves it at I <= lim.
            let ts = 1e-4;
            let mut c = pi(kp, ti, ts, lim);
            for _ in 0..n_sat {
                prop_assert_eq!(c.step(big), lim);
            }
            prop_assert!(c.integral() <= lim);
            let mut z = c;
            prop_assert!(z.step(0.0) <= lim);
            let e_rev = -0.01 * lim / kp;
            prop_assert!(c.step(e_rev) < lim);
        }
    }
}
