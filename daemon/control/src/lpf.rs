//! First-order low-pass filter `1/(Tf s + 1)`, discretised exactly for a
//! piecewise-constant input (zero-order-hold equivalent):
//!
//! ```text
//! y[k]   = x_state[k]                       (returned by `step`)
//! x_state[k+1] = a x_state[k] + (1 - a) u[k],   a = exp(-Ts/Tf)
//! ```
//!
//! For a unit step applied at k = 0 from rest, `y[k] = 1 - a^k =
//! 1 - exp(-k Ts / Tf)`: the continuous step response at the sample instants,
//! exactly. The price is that the output does not depend on the current input
//! (one sample of transport, which is what the held input physically costs);
//! at the DC-bus loop's 4 kHz this is 250 us against a 12 ms time constant.
//! `Tf = 0` makes the filter a pass-through (`y[k] = u[k]`).
//!
//! Invariants: the output is a convex combination of past inputs and the
//! initial state, so it stays between them (monotone toward a step, never
//! overshooting it); a non-finite input is ignored (the state is held).

#[cfg(not(feature = "std"))]
use crate::math::Float as _;

/// First-order low-pass filter, ZOH-exact.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lpf {
    a: f64,
    tf: f64,
    ts: f64,
    state: f64,
}

impl Lpf {
    /// A filter at rest (state 0). `tf <= 0` or non-finite gives a
    /// pass-through; `ts` must be > 0 (otherwise the filter holds).
    pub fn new(tf: f64, ts: f64) -> Lpf {
        let mut f = Lpf {
            a: 0.0,
            tf: 0.0,
            ts,
            state: 0.0,
        };
        f.set_tf(tf);
        f
    }

    /// New time constant, keeping the state (the output stays continuous).
    pub fn set_tf(&mut self, tf: f64) {
        if tf.is_finite() && tf > 0.0 {
            self.tf = tf;
            self.a = if self.ts.is_finite() && self.ts > 0.0 {
                (-self.ts / tf).exp()
            } else {
                1.0
            };
        } else {
            self.tf = 0.0;
            self.a = 0.0;
        }
    }

    /// The time constant in use (0: pass-through).
    pub fn tf(&self) -> f64 {
        self.tf
    }

    /// The pole `a = exp(-Ts/Tf)`.
    pub fn pole(&self) -> f64 {
        self.a
    }

    /// Whether the filter is a pass-through.
    pub fn is_pass_through(&self) -> bool {
        self.tf == 0.0
    }

    /// One sample: returns `y[k]` and advances the state with `u[k]`.
    pub fn step(&mut self, u: f64) -> f64 {
        if self.is_pass_through() {
            if u.is_finite() {
                self.state = u;
            }
            return self.state;
        }
        let y = self.state;
        if u.is_finite() {
            // Mathematically between y and u; the clamp removes the last-bit
            // rounding that could step past the input.
            let next = self.a * y + (1.0 - self.a) * u;
            self.state = next.clamp(y.min(u), y.max(u));
        }
        y
    }

    /// The current output (the value the next `step` returns for a filter,
    /// the last input for a pass-through).
    pub fn output(&self) -> f64 {
        self.state
    }

    /// Sets the state (non-finite ignored).
    pub fn set_state(&mut self, y: f64) {
        if y.is_finite() {
            self.state = y;
        }
    }

    /// Clears the state to 0.
    pub fn reset(&mut self) {
        self.state = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn step_response_is_exact_at_samples() {
        // Ex. 2 filter: Tf = 5.1 ms at the 4 kHz voltage-loop rate.
        let (tf, ts) = (5.099e-3, 250e-6);
        let mut f = Lpf::new(tf, ts);
        for k in 0..200 {
            let y = f.step(1.0);
            let want = 1.0 - (-(k as f64) * ts / tf).exp();
            assert!((y - want).abs() < 1e-12, "k={k}: {y} vs {want}");
        }
        // 63.2 % at t = Tf (within one sample's rise).
        let mut f = Lpf::new(1e-3, 1e-5);
        let mut y = 0.0;
        for _ in 0..=100 {
            y = f.step(1.0);
        }
        assert!((y - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    }

    #[test]
    fn zero_tf_is_pass_through() {
        let mut f = Lpf::new(0.0, 1e-4);
        assert_eq!(f.step(3.5), 3.5);
        assert_eq!(f.step(-1.0), -1.0);
        assert_eq!(f.step(f64::NAN), -1.0);
    }

    #[test]
    fn nan_input_holds_state() {
        let mut f = Lpf::new(1e-3, 1e-4);
        f.step(1.0);
        let s = f.output();
        f.step(f64::NAN);
        assert_eq!(f.output(), s);
    }

    proptest! {
        #[test]
        fn monotone_toward_step_and_bounded(
            tf in 1e-5f64..1.0, ts in 1e-6f64..1e-2,
            y0 in -100.0f64..100.0, target in -100.0f64..100.0,
        ) {
            let mut f = Lpf::new(tf, ts);
            f.set_state(y0);
            let mut prev = f.step(target);
            prop_assert_eq!(prev, y0);
            let (lo, hi) = if y0 <= target { (y0, target) } else { (target, y0) };
            for _ in 0..500 {
                let y = f.step(target);
                prop_assert!(y >= lo && y <= hi);
                if y0 <= target {
                    prop_assert!(y >= prev);
                } else {
                    prop_assert!(y <= prev);
                }
                prev = y;
            }
        }
    }
}
