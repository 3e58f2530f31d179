//! Single-phase SOGI-PLL: grid phase theta, frequency omega, fundamental
//! amplitude V1 and a lock flag.
//!
//! Convention: `v_s = V1 cos(theta)`; `theta` is the phase of the grid-voltage
//! cosine at the sample instant just processed, wrapped to (-pi, pi].
//!
//! Structure:
//! 1. SOGI (second-order generalised integrator, gain k = sqrt 2) makes the
//!    in-phase `v_alpha ~ V1 cos(theta)` and quadrature `v_beta ~ V1 sin(theta)`
//!    signals. Discretised by Tustin with the frequency prewarped
//!    (`tan(w Ts / 2)`), so the band-pass peak and the exact 90 deg shift sit
//!    at `w`; `w` follows the loop's smooth frequency estimate (adaptive SOGI)
//!    one sample late: the SOGI step of sample k uses the estimate after
//!    sample k - 2. The estimate moves by far less than 0.01 rad/s per
//!    sample, so the delay is invisible in the filter; it takes the retune
//!    (series and a division) off the loop's sample-to-sample dependency
//!    chain, where it would otherwise sit in series with the phase detector.
//! 2. Park-frame phase detector `eps = atan2(v_q, v_d)` with the estimated
//!    angle: amplitude-independent (a sag does not change the loop gain) and
//!    linear over +-180 deg (no false lock, no slow pull-in).
//! 3. Loop filter PI: `w = w_nom + Kp eps + w_i`, `w_i += Ki Ts eps`,
//!    `theta += w Ts`. Kp = 2 zeta w_n, Ki = w_n^2 with w_n = 2 pi 25 Hz and
//!    zeta = 1.3 (overdamped: the frequency-adaptive SOGI feeds the loop's
//!    frequency back into the phase it measures, which costs damping; at
//!    zeta = 0.7 a 2 Hz step rings by 0.6 Hz): settling ~50 ms, and the 100-400 Hz ripple that grid
//!    harmonics leave in eps is attenuated ~5x or more. The SOGI is a
//!    pre-filter of the phase, not inside this loop, so it does not eat its
//!    phase margin.
//! 4. Cold start: the loop starts once the SOGI has seen a voltage above 10 %
//!    of nominal for three of its time constants (`3 x 2/(k w)`, ~14 ms at
//!    50 Hz); theta is then initialised to `atan2(v_beta, v_alpha)`, so the
//!    loop begins with a few degrees of error instead of up to 180.
//!
//! Outputs: `omega` is `w_nom + w_i`, the integrator's smooth frequency
//! estimate (without the `Kp eps` ripple); theta integrates the full `w`.
//! `V1` is the half-cycle moving average of `sqrt(v_alpha^2 + v_beta^2)`: a
//! window of `fs / (2 f_nom)` samples nulls every even multiple of the grid
//! frequency, which is where odd grid harmonics land in the amplitude. The
//! average is kept in a fixed array of [`MAF_MAX`] samples (no allocation).
//!
//! Lock criterion, with hysteresis in level and in time, on `err_f` = |eps|
//! low-pass filtered (5 ms):
//! - lock when `err_f < 3 deg`, `V1 > 0.5 V1_nom` and `|f - f_nom| < 5 Hz` have
//!   held continuously for half a grid cycle;
//! - unlock at once when `err_f > 10 deg`, `V1 < 0.3 V1_nom` or
//!   `|f - f_nom| > 7.5 Hz`.
//!
//! A 30 % sag keeps the lock (the phase detector is amplitude-independent);
//! +-2 Hz steps keep it too (the phase error peaks at ~3 deg).
//!
//! A non-finite sample is skipped: the SOGI and the integrator hold, theta
//! coasts at the current frequency.
//!
//! Cost of a sample (it runs every tick): no libm call in steady state.
//! - `(cos, sin)` of the estimated angle is a unit phasor rotated each sample
//!   by `exp(j w Ts)`, from the series of [`fast::versin_sin`] (exact to
//!   rounding for `|w Ts| <= 1/4`, libm beyond). Each rotation adds at most a
//!   few ulp of magnitude and phase error, so the phasor is re-derived from
//!   `theta` by `sin_cos` every [`RESYNC_TICKS`] samples, which bounds the
//!   drift to < 1e-12 (tested); between resyncs `sin_cos()` and `theta()`
//!   agree to that bound, not to the last bit.
//! - the phase detector's atan2 is, for errors up to 3.6 deg, the series of
//!   `asin(v_q / V)` with `V = sqrt(v_alpha^2 + v_beta^2)` (equal to atan2
//!   to rounding and the phasor's drift, see [`fast::atan2_norm`]): `1 / V` is off
//!   the loop's chain, the division of `v_q / v_d` would be on it; libm
//!   beyond;
//! - the SOGI's prewarped Tustin step is solved in closed form and written
//!   with `sin` and `1 - cos` of `w Ts` (the same series) instead of
//!   `tan(w Ts / 2)`: one division per retune instead of a `tan` and two
//!   divisions per sample;
//! - theta is wrapped by adding or subtracting 2 pi (no `fmod`);
//! - the loop's step of theta, `w Ts = (w0 + (Kp + Ki Ts) eps) Ts` with
//!   `w0 = w_nom + w_i` before the sample's update, is split in two
//!   rotations of the phasor (when neither clamp of the loop acts): by
//!   `w0 Ts`, which does not wait for eps, and by `(Kp + Ki Ts) Ts eps`.
//!   The same step to rounding. The next sample's Park transform takes the
//!   phasor as "before the last rotation, then that rotation" (the first
//!   part known a sample early), so between one sample's phase error and
//!   the next there are one short series, one rotation and the phase
//!   detector's series.

#[cfg(not(feature = "std"))]
use crate::math::Float as _;

use crate::TAU;
use crate::controller::{ControlError, PllParams};
use crate::pr::fast;

/// Capacity of the V1 moving-average window \[samples\].
pub const MAF_MAX: usize = 2048;

/// Samples between two re-derivations of the rotated phasor from `theta`
/// (50 ms at 20 kHz).
pub const RESYNC_TICKS: u32 = 1000;

const SOGI_K: f64 = core::f64::consts::SQRT_2;
const PLL_FN_HZ: f64 = 25.0;
const PLL_ZETA: f64 = 1.3;
const ERR_FILTER_S: f64 = 5e-3;
const LOCK_ERR_RAD: f64 = 3.0 * core::f64::consts::PI / 180.0;
const UNLOCK_ERR_RAD: f64 = 10.0 * core::f64::consts::PI / 180.0;

/// Single-phase SOGI-PLL.
#[derive(Clone, Debug, PartialEq)]
pub struct Pll {
    ts: f64,
    omega_nom: f64,
    v1_nom: f64,
    kp: f64,
    ki: f64,
    /// `(Kp + Ki Ts) Ts`: the step of theta per radian of phase error.
    g_ts: f64,
    // SOGI
    va: f64,
    vb: f64,
    v_prev: f64,
    sogi_omega: f64,
    /// The Tustin step for `sogi_omega`: `sin(w Ts)`, `cos(w Ts)`,
    /// `(k/2) sin(w Ts)`, `(k/2)(1 - cos(w Ts))` and `1 / (1 + (k/2) sin(w Ts))`
    /// (see [`Pll::set_sogi_omega`]).
    sogi_c: [f64; 5],
    // loop
    started: bool,
    start_count: u32,
    start_n: u32,
    theta_hat: f64,
    /// `cos`, `sin` of `theta_hat`, rotated each sample (see the module doc).
    cos_hat: f64,
    sin_hat: f64,
    /// `(cos_hat, sin_hat)` is always [`Pll::rotated`]`(pre, rot)`: the
    /// phasor before the last rotation and that rotation's `(1 - cos, sin)`
    /// (`(0, 0)` after a resync), for the Park transform of the next sample.
    pre: (f64, f64),
    rot: (f64, f64),
    since_sync: u32,
    theta_out: f64,
    /// cos and sin of `theta_out`, computed once per step for the Park
    /// transform and reused by the controller's current reference.
    cos_out: f64,
    sin_out: f64,
    omega_i: f64,
    // V1 moving average
    maf: [f64; MAF_MAX],
    maf_n: usize,
    maf_idx: usize,
    maf_fill: usize,
    maf_sum: f64,
    /// `1 / maf_n`.
    maf_inv_n: f64,
    v1: f64,
    // lock
    err_f: f64,
    err_a: f64,
    lock_count: u32,
    lock_n: u32,
    locked: bool,
    /// Lock and unlock limits of `|omega - omega_nom|` \[rad/s\] (5 and 7.5 Hz).
    df_lock: f64,
    df_unlock: f64,
    lim: Limits,
}

/// Products of the parameters the sample path uses, formed once (the same
/// operations as written out in the step, so the same values).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Limits {
    /// `Ki Ts`.
    ki_ts: f64,
    /// `1 - err_a`.
    err_b: f64,
    /// Clamp of the integrator, `+-0.25 w_nom`.
    wi_lo: f64,
    wi_hi: f64,
    /// Clamp of the loop's frequency, `[0.5, 1.5] w_nom`.
    w_lo: f64,
    w_hi: f64,
    /// Start (0.1), hold (0.05), lock (0.5) and unlock (0.3) levels of V1_nom.
    v_start: f64,
    v_hold: f64,
    v_lock: f64,
    v_unlock: f64,
}

impl Pll {
    /// A PLL in cold start for `p`, sampled every `ts` seconds.
    pub fn new(p: &PllParams, ts: f64) -> Result<Pll, ControlError> {
        let fs = 1.0 / ts;
        if !(p.grid_freq_hz.is_finite() && p.grid_freq_hz > 0.0 && p.grid_freq_hz < fs / 20.0) {
            return Err(ControlError::OutOfRange {
                name: "pll.grid_freq_hz",
                value: p.grid_freq_hz,
                range: "> 0 and < f_sample_hz / 20",
            });
        }
        let maf_n = (fs / (2.0 * p.grid_freq_hz)).round();
        if maf_n > MAF_MAX as f64 {
            return Err(ControlError::OutOfRange {
                name: "pll.grid_freq_hz",
                value: p.grid_freq_hz,
                range: ">= f_sample_hz / 4096 (the V1 half-cycle window holds 2048 samples)",
            });
        }
        if !(p.v1_nominal.is_finite() && p.v1_nominal > 0.0) {
            return Err(ControlError::OutOfRange {
                name: "pll.v1_nominal",
                value: p.v1_nominal,
                range: "> 0, finite",
            });
        }
        let omega_nom = TAU * p.grid_freq_hz;
        let wn = TAU * PLL_FN_HZ;
        let start_s = 3.0 * 2.0 / (SOGI_K * omega_nom);
        let mut pll = Pll {
            ts,
            omega_nom,
            v1_nom: p.v1_nominal,
            kp: 2.0 * PLL_ZETA * wn,
            ki: wn * wn,
            g_ts: (2.0 * PLL_ZETA * wn + wn * wn * ts) * ts,
            va: 0.0,
            vb: 0.0,
            v_prev: 0.0,
            sogi_omega: 0.0,
            sogi_c: [0.0, 1.0, 0.0, 0.0, 1.0],
            started: false,
            start_count: 0,
            start_n: (start_s / ts).ceil() as u32,
            theta_hat: 0.0,
            cos_hat: 1.0,
            sin_hat: 0.0,
            pre: (1.0, 0.0),
            rot: (0.0, 0.0),
            since_sync: 0,
            theta_out: 0.0,
            cos_out: 1.0,
            sin_out: 0.0,
            omega_i: 0.0,
            maf: [0.0; MAF_MAX],
            maf_n: (maf_n as usize).max(1),
            maf_idx: 0,
            maf_fill: 0,
            maf_sum: 0.0,
            maf_inv_n: 1.0 / maf_n.max(1.0),
            v1: 0.0,
            err_f: core::f64::consts::PI,
            err_a: (-ts / ERR_FILTER_S).exp(),
            lock_count: 0,
            lock_n: (0.5 / p.grid_freq_hz / ts).round() as u32,
            locked: false,
            df_lock: 5.0 * TAU,
            df_unlock: 7.5 * TAU,
            lim: Limits {
                ki_ts: wn * wn * ts,
                err_b: 1.0 - (-ts / ERR_FILTER_S).exp(),
                wi_lo: -0.25 * omega_nom,
                wi_hi: 0.25 * omega_nom,
                w_lo: 0.5 * omega_nom,
                w_hi: 1.5 * omega_nom,
                v_start: 0.1 * p.v1_nominal,
                v_hold: 0.05 * p.v1_nominal,
                v_lock: 0.5 * p.v1_nominal,
                v_unlock: 0.3 * p.v1_nominal,
            },
        };
        pll.set_sogi_omega(omega_nom);
        Ok(pll)
    }

    /// Retunes the SOGI to `w`: the Tustin step of [`Pll::sogi`] (prewarp
    /// `p = tan(x)`, `x = w Ts / 2`) solved once into a matrix.
    ///
    /// Its entries are ratios of polynomials in p over `det = 1 + k p + p^2`;
    /// multiplied through by `cos^2 x` they become functions of `2x = w Ts`:
    /// `det cos^2 x = 1 + (k/2) sin 2x`, `(1 -+ k p - p^2) cos^2 x =
    /// cos 2x -+ (k/2) sin 2x`, `2 p cos^2 x = sin 2x`, `k p cos^2 x =
    /// (k/2) sin 2x`, `k p^2 cos^2 x = (k/2)(1 - cos 2x)`. So the retune needs
    /// `sin` and `1 - cos` of `w Ts` ([`fast::versin_sin`]) and one division,
    /// which [`Pll::sogi_step`] applies after the numerators (the division
    /// runs beside them rather than before them on the loop's chain).
    #[inline]
    fn set_sogi_omega(&mut self, w: f64) {
        if w != self.sogi_omega {
            let (vc, sn) = fast::versin_sin(w * self.ts);
            self.set_sogi_with(w, vc, sn);
        }
    }

    /// [`Pll::set_sogi_omega`] given `(vc, sn) = fast::versin_sin(w * ts)`,
    /// which the sample path has already computed for the phasor.
    #[inline]
    fn set_sogi_with(&mut self, w: f64, vc: f64, sn: f64) {
        if w != self.sogi_omega {
            self.sogi_omega = w;
            let hk = 0.5 * SOGI_K;
            let ks = hk * sn;
            self.sogi_c = [sn, 1.0 - vc, ks, hk * vc, 1.0 / (1.0 + ks)];
        }
    }

    /// The SOGI state after one Tustin step from `(va, vb)` with input sum
    /// `u = v[k] + v[k-1]`.
    #[inline(always)]
    fn sogi_step(&self, va: f64, vb: f64, u: f64) -> (f64, f64) {
        let [sn, c, ks, kvc, inv] = self.sogi_c;
        (
            ((c - ks) * va - sn * vb + ks * u) * inv,
            (sn * va + (c + ks) * vb + kvc * u) * inv,
        )
    }

    /// `(cos, sin)` of `theta_hat` from scratch.
    fn resync(&mut self) {
        (self.sin_hat, self.cos_hat) = self.theta_hat.sin_cos();
        self.since_sync = 0;
        self.pre = (self.cos_hat, self.sin_hat);
        self.rot = (0.0, 0.0);
    }

    /// The phasor `pre` turned by `rot = (1 - cos, sin)` of an angle,
    /// which is how the phasor is always made (see [`Pll::pre`]).
    #[inline(always)]
    fn rotated(pre: (f64, f64), rot: (f64, f64)) -> (f64, f64) {
        // z exp(j a) = z - z (1 - cos a) + j z sin a: small corrections
        // added to the phasor, the most accurate form.
        let ((c, s), (vc, sn)) = (pre, rot);
        (c - (c * vc + s * sn), s + (c * sn - s * vc))
    }

    /// `theta_hat += w Ts` (wrapped), its phasor rotated along.
    #[inline]
    fn advance(&mut self, w: f64) {
        let a = w * self.ts;
        let (vc, sn) = fast::versin_sin(a);
        self.advance_by(a, vc, sn);
    }

    /// [`Pll::advance`] by the angle `a` with `(vc, sn) = versin_sin(a)`.
    #[inline]
    fn advance_by(&mut self, a: f64, vc: f64, sn: f64) {
        self.theta_hat = wrap(self.theta_hat + a);
        self.since_sync += 1;
        if self.since_sync >= RESYNC_TICKS {
            self.resync();
        } else {
            self.pre = (self.cos_hat, self.sin_hat);
            self.rot = (vc, sn);
            (self.cos_hat, self.sin_hat) = Self::rotated(self.pre, self.rot);
        }
    }

    /// Processes one grid-voltage sample \[V\].
    #[inline]
    pub fn step(&mut self, v_s: f64) {
        if !v_s.is_finite() {
            self.theta_out = self.theta_hat;
            (self.sin_out, self.cos_out) = (self.sin_hat, self.cos_hat);
            self.advance(self.omega());
            return;
        }
        self.sogi(v_s);
        // sqrt of the sum of squares: the SOGI states are bounded (no
        // overflow to guard against), and hypot costs a fifth of a tick.
        let amp = (self.va * self.va + self.vb * self.vb).sqrt();
        self.average(amp);

        if !self.started {
            if amp > self.lim.v_start {
                self.start_count += 1;
            } else {
                self.start_count = 0;
            }
            if self.start_count >= self.start_n {
                self.started = true;
                self.theta_hat = self.vb.atan2(self.va);
                self.resync();
            }
        }

        let w0 = self.omega_nom + self.omega_i;
        let (s, c) = (self.sin_hat, self.cos_hat);
        self.theta_out = self.theta_hat;
        (self.sin_out, self.cos_out) = (s, c);
        let a0 = w0 * self.ts;
        let (vc0, sn0) = fast::versin_sin(a0);
        if self.started {
            // The step of theta is `(w0 + g eps) Ts`, w0 the frequency before
            // this sample's correction (see the module doc): the phasor is
            // turned by `w0 Ts` while eps is being computed, by `g eps Ts`
            // once it is known.
            let (c0, s0) = Self::rotated((c, s), (vc0, sn0));
            // Park with the phasor `pre` turned by `rot`: `y` with `pre`
            // first (it was known a sample ago), turned by `rot` after;
            // so the last rotation (by the previous sample's g eps Ts)
            // enters once, not through the phasor and the transform.
            let (pc, ps) = self.pre;
            let (rvc, rsn) = self.rot;
            let (yr, yi) = (self.va * pc + self.vb * ps, self.vb * pc - self.va * ps);
            let vd = yr - (yr * rvc - yi * rsn);
            let vq = yi - (yi * rvc + yr * rsn);
            // Hold the loop (eps = 0, theta coasts) when the amplitude is below
            // 5 % of nominal (the phase is noise) or has just collapsed below
            // half its half-cycle average (grid loss: the SOGI's decaying,
            // non-oscillating free response would drag the frequency away).
            let hold = amp < self.lim.v_hold || amp < 0.5 * self.v1;
            let eps = if hold {
                0.0
            } else {
                // |(vd, vq)| = amp: the rotation by the unit phasor keeps
                // it, to the phasor's < 1e-12 drift.
                fast::atan2_norm(vq, vd, amp)
            };
            let wi = self.omega_i + self.lim.ki_ts * eps;
            self.omega_i = wi.clamp(self.lim.wi_lo, self.lim.wi_hi);
            let w = self.omega_nom + self.omega_i + self.kp * eps;
            let w_c = w.clamp(self.lim.w_lo, self.lim.w_hi);
            self.err_f = self.err_a * self.err_f + self.lim.err_b * eps.abs();
            if wi == self.omega_i && w == w_c {
                let b = self.g_ts * eps;
                self.theta_hat = wrap(self.theta_hat + (a0 + b));
                self.since_sync += 1;
                if self.since_sync >= RESYNC_TICKS {
                    self.resync();
                } else {
                    self.pre = (c0, s0);
                    self.rot = fast::versin_sin_tiny(b);
                    (self.cos_hat, self.sin_hat) = Self::rotated(self.pre, self.rot);
                }
            } else {
                // A clamp acts: w is not w0 + g eps.
                self.advance(w_c);
            }
        } else {
            self.advance_by(a0, vc0, sn0);
        }
        // The SOGI's next step runs at w0, the estimate one sample old (see
        // the module doc), whose series the phasor rotation computed.
        self.set_sogi_with(w0, vc0, sn0);
        self.update_lock();
    }

    /// Tustin step of the SOGI `v_a' = k w (v - v_a) - w v_b`, `v_b' = w v_a`.
    ///
    /// With `p = tan(w Ts / 2)`, `u = v[k] + v[k-1]` the trapezoidal rule
    /// gives `(I - pM) x[k] = (I + pM) x[k-1] + k p [u, 0]` with
    /// `M = [[-k, -1], [1, 0]]`; solved in closed form (det `1 + k p + p^2`),
    /// the step is [`Pll::sogi_step`] with the coefficients
    /// [`Pll::set_sogi_omega`] keeps.
    #[inline]
    fn sogi(&mut self, v: f64) {
        let (va, vb) = self.sogi_step(self.va, self.vb, v + self.v_prev);
        // Both finite unless the sum is not (an overflow only beyond 1e308,
        // far past any grid voltage): one test instead of two.
        if (va + vb).is_finite() {
            self.va = va;
            self.vb = vb;
            self.v_prev = v;
        }
    }

    #[inline]
    fn average(&mut self, x: f64) {
        let n = self.maf_n;
        // maf_idx < maf_n <= MAF_MAX: kept below.
        let idx = self.maf_idx;
        let old = match self.maf.get_mut(idx) {
            Some(slot) => core::mem::replace(slot, x),
            None => 0.0,
        };
        let next = idx + 1;
        if self.maf_fill >= n {
            self.maf_sum += x - old;
            if next < n {
                // The steady state: the window full, not at its end.
                self.maf_idx = next;
                self.v1 = self.maf_sum * self.maf_inv_n;
                return;
            }
        } else {
            self.maf_fill += 1;
            self.maf_sum += x;
        }
        self.maf_idx = if next >= n { 0 } else { next };
        if self.maf_idx == 0 {
            // Once per window: recompute the sum, so rounding cannot drift.
            self.maf_sum = self.maf.iter().take(n).sum();
        }
        self.v1 = if self.maf_fill >= n {
            self.maf_sum * self.maf_inv_n
        } else {
            self.maf_sum / self.maf_fill.max(1) as f64
        };
    }

    #[inline]
    fn update_lock(&mut self) {
        let dw = (self.omega() - self.omega_nom).abs();
        // Locked, only the unlock test matters; unlocked, only the lock test.
        if self.locked {
            let bad = !self.started
                || self.err_f > UNLOCK_ERR_RAD
                || self.v1 < self.lim.v_unlock
                || dw > self.df_unlock;
            if bad {
                self.locked = false;
                self.lock_count = 0;
            }
            return;
        }
        let good = self.started
            && self.err_f < LOCK_ERR_RAD
            && self.v1 > self.lim.v_lock
            && dw < self.df_lock;
        if good {
            self.lock_count = self.lock_count.saturating_add(1);
            if self.lock_count >= self.lock_n {
                self.locked = true;
            }
        } else {
            self.lock_count = 0;
        }
    }

    /// Grid phase at the last sample \[rad\], in (-pi, pi].
    #[inline]
    pub fn theta(&self) -> f64 {
        self.theta_out
    }

    /// `(sin theta, cos theta)` of [`Self::theta`], already computed.
    #[inline]
    pub fn sin_cos(&self) -> (f64, f64) {
        (self.sin_out, self.cos_out)
    }

    /// Grid angular frequency estimate \[rad/s\] (smooth: the loop integrator).
    #[inline]
    pub fn omega(&self) -> f64 {
        self.omega_nom + self.omega_i
    }

    /// Nominal angular frequency \[rad/s\].
    #[inline]
    pub fn omega_nominal(&self) -> f64 {
        self.omega_nom
    }

    /// Peak fundamental voltage estimate \[V\].
    #[inline]
    pub fn v1(&self) -> f64 {
        self.v1
    }

    /// Nominal V1 \[V\].
    #[inline]
    pub fn v1_nominal(&self) -> f64 {
        self.v1_nom
    }

    /// Lock flag (see the module doc for the criterion).
    #[inline]
    pub fn locked(&self) -> bool {
        self.locked
    }

    /// Filtered |phase error| \[rad\] the lock criterion uses.
    pub fn phase_error(&self) -> f64 {
        self.err_f
    }

    /// In-phase and quadrature SOGI outputs \[V\].
    pub fn alpha_beta(&self) -> (f64, f64) {
        (self.va, self.vb)
    }

    /// Back to cold start.
    pub fn reset(&mut self) {
        let keep = (self.ts, self.omega_nom, self.v1_nom);
        let p = PllParams {
            grid_freq_hz: keep.1 / TAU,
            v1_nominal: keep.2,
        };
        if let Ok(fresh) = Pll::new(&p, keep.0) {
            *self = fresh;
        }
    }
}

/// `x` wrapped to (-pi, pi]: by one turn when that suffices (theta moves by
/// a fraction of a turn per sample), `rem_euclid` otherwise.
fn wrap(x: f64) -> f64 {
    use core::f64::consts::PI;
    if x > PI {
        let y = x - TAU;
        if y > -PI && y <= PI {
            return y;
        }
    } else if x <= -PI {
        let y = x + TAU;
        if y > -PI && y <= PI {
            return y;
        }
    } else {
        return x;
    }
    let y = x.rem_euclid(TAU);
    if y > PI { y - TAU } else { y }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TS: f64 = 50e-6;
    const V1: f64 = 325.27;

    fn pll() -> Pll {
        Pll::new(
            &PllParams {
                grid_freq_hz: 50.0,
                v1_nominal: V1,
            },
            TS,
        )
        .unwrap()
    }

    /// A grid with a phase-continuous fundamental and optional harmonics
    /// `(order, relative amplitude, phase)`.
    struct Grid {
        theta: f64,
        f: f64,
        amp: f64,
        harm: [(f64, f64, f64); 3],
    }

    impl Grid {
        fn new(phase0: f64) -> Grid {
            Grid {
                theta: phase0,
                f: 50.0,
                amp: V1,
                harm: [(3.0, 0.0, 0.0); 3],
            }
        }
        fn sample(&self) -> f64 {
            let mut v = self.amp * self.theta.cos();
            for (h, a, ph) in self.harm {
                v += a * V1 * (h * self.theta + ph).cos();
            }
            v
        }
        fn advance(&mut self) {
            self.theta = wrap(self.theta + TAU * self.f * TS);
        }
    }

    fn theta_err(p: &Pll, g: &Grid) -> f64 {
        wrap(p.theta() - g.theta)
    }

    /// Steps PLL and grid n samples, calling `f` after each PLL step.
    fn run(p: &mut Pll, g: &mut Grid, n: usize, mut f: impl FnMut(usize, &Pll, &Grid)) {
        for k in 0..n {
            p.step(g.sample());
            f(k, p, g);
            g.advance();
        }
    }

    #[test]
    fn locks_within_three_cycles_from_any_phase() {
        for i in 0..12 {
            let phase0 = -3.0 + 0.5 * f64::from(i);
            let mut p = pll();
            let mut g = Grid::new(phase0);
            let mut lock_at = None;
            run(&mut p, &mut g, 1200, |k, p, _| {
                if p.locked() && lock_at.is_none() {
                    lock_at = Some(k);
                }
            });
            let k = lock_at.unwrap_or_else(|| panic!("no lock in 60 ms from {phase0} rad"));
            eprintln!(
                "phase0 {phase0:+.1} rad: locked at {:.2} ms",
                k as f64 * TS * 1e3
            );
            assert!(k as f64 * TS <= 0.060, "lock at {} ms", k as f64 * TS * 1e3);
            // Once locked it stays locked and is accurate.
            let mut max_err: f64 = 0.0;
            run(&mut p, &mut g, 2000, |_, p, g| {
                assert!(p.locked());
                max_err = max_err.max(theta_err(p, g).abs());
            });
            assert!(
                max_err.to_degrees() < 1.0,
                "theta error {} deg",
                max_err.to_degrees()
            );
            assert!((p.v1() - V1).abs() < 0.005 * V1);
            assert!((p.omega() / TAU - 50.0).abs() < 0.05);
        }
    }

    #[test]
    fn rotated_phasor_stays_on_theta() {
        // Through a lock, a frequency step and several resyncs, with
        // harmonics in the phase error: the phasor the PLL hands out is
        // cos/sin of its theta to 1e-12.
        let mut p = pll();
        let mut g = Grid::new(2.9);
        g.harm = [(3.0, 0.015, 0.4), (5.0, 0.02, -1.1), (7.0, 0.015, 2.5)];
        let mut worst = 0.0f64;
        let n = 6 * RESYNC_TICKS as usize;
        let mut check = |_: usize, p: &Pll, _: &Grid| {
            let (s, c) = p.sin_cos();
            let (s0, c0) = p.theta().sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        };
        run(&mut p, &mut g, n, &mut check);
        g.f = 51.5;
        run(&mut p, &mut g, n, &mut check);
        assert!(p.locked());
        assert!(worst < 1e-12, "phasor drift {worst:e}");
    }

    #[test]
    fn sogi_matrix_equals_the_tan_form() {
        // The Tustin step as first written (p = tan(w Ts / 2), two
        // divisions by det) against the sin / versine matrix, from 0.5 to
        // 1.5 x nominal, at rates that take each branch of versin_sin.
        for ts in [TS, 2e-4, 1e-3] {
            let mut p = pll();
            p.ts = ts;
            for i in 0..=100 {
                let w = TAU * 50.0 * (0.5 + 0.01 * f64::from(i));
                p.set_sogi_omega(w);
                let (va, vb, u) = (123.4, -287.6, 301.2);
                let pp = (0.5 * w * ts).tan();
                let kp = SOGI_K * pp;
                let det = 1.0 + kp + pp * pp;
                let r1 = (1.0 - kp) * va - pp * vb + kp * u;
                let r2 = pp * va + vb;
                let want = ((r1 - pp * r2) / det, (pp * r1 + (1.0 + kp) * r2) / det);
                let got = p.sogi_step(va, vb, u);
                let err = (got.0 - want.0).abs().max((got.1 - want.1).abs());
                assert!(err < 1e-12, "w {w}, ts {ts}: {got:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn wrap_is_the_principal_value() {
        use core::f64::consts::PI;
        for x in [
            0.0, 1.0, -1.0, PI, -PI, 3.5, -3.5, 7.0, -7.0, 9.5, -9.5, 100.0, -1e6,
        ] {
            let y = wrap(x);
            assert!(y > -PI && y <= PI, "wrap({x}) = {y}");
            assert!(
                ((x - y) / TAU - ((x - y) / TAU).round()).abs() < 1e-9,
                "{x} {y}"
            );
        }
        assert_eq!(wrap(1.25), 1.25);
        assert_eq!(wrap(-PI), PI);
    }

    #[test]
    fn tracks_frequency_steps() {
        for df in [2.0, -2.0] {
            let mut p = pll();
            let mut g = Grid::new(0.7);
            run(&mut p, &mut g, 4000, |_, _, _| {});
            assert!(p.locked());
            g.f = 50.0 + df;
            let mut f_err_after = 0.0f64;
            let mut th_err_end = 0.0f64;
            let mut kept = true;
            run(&mut p, &mut g, 4000, |k, p, g| {
                kept &= p.locked();
                if k as f64 * TS >= 0.060 {
                    f_err_after = f_err_after.max((p.omega() / TAU - g.f).abs());
                }
                if k >= 3000 {
                    th_err_end = th_err_end.max(theta_err(p, g).abs());
                }
            });
            eprintln!("{df:+} Hz step: max |f error| after 60 ms {f_err_after:.4} Hz");
            assert!(kept, "lock lost on a {df} Hz step");
            assert!(
                f_err_after < 0.1,
                "{df} Hz step: frequency error {f_err_after} Hz after 60 ms"
            );
            assert!(
                th_err_end.to_degrees() < 0.1,
                "theta error {} deg",
                th_err_end.to_degrees()
            );
        }
    }

    #[test]
    fn follows_sag_and_keeps_lock() {
        let mut p = pll();
        let mut g = Grid::new(-1.2);
        run(&mut p, &mut g, 4000, |_, _, _| {});
        assert!(p.locked());
        g.amp = 0.7 * V1;
        let mut kept = true;
        let mut v1_err_after: f64 = 0.0;
        run(&mut p, &mut g, 4000, |k, p, _| {
            kept &= p.locked();
            if k as f64 * TS >= 0.060 {
                v1_err_after = v1_err_after.max((p.v1() - 0.7 * V1).abs() / (0.7 * V1));
            }
        });
        eprintln!("sag: V1 error after 60 ms <= {:.3} %", 100.0 * v1_err_after);
        assert!(kept, "lock lost on the sag");
        assert!(v1_err_after < 0.01, "V1 error {v1_err_after} after 60 ms");
    }

    #[test]
    fn rejects_harmonics() {
        // 3rd 1.5 %, 5th 2 %, 7th 1.5 %: THD = 2.9 %.
        let mut p = pll();
        let mut g = Grid::new(0.2);
        g.harm = [(3.0, 0.015, 0.4), (5.0, 0.02, -1.1), (7.0, 0.015, 2.5)];
        run(&mut p, &mut g, 6000, |_, _, _| {});
        assert!(p.locked());
        let (mut th_max, mut v1_max): (f64, f64) = (0.0, 0.0);
        run(&mut p, &mut g, 4000, |_, p, g| {
            th_max = th_max.max(theta_err(p, g).abs());
            v1_max = v1_max.max((p.v1() - V1).abs() / V1);
            assert!(p.locked());
        });
        eprintln!(
            "harmonics: theta error {:.3} deg, V1 error {:.3} %",
            th_max.to_degrees(),
            100.0 * v1_max
        );
        assert!(
            th_max.to_degrees() < 2.0,
            "theta ripple {} deg",
            th_max.to_degrees()
        );
        assert!(v1_max < 0.01, "V1 ripple {v1_max}");
    }

    #[test]
    fn loses_lock_on_grid_loss_and_survives_nan() {
        let mut p = pll();
        let mut g = Grid::new(0.0);
        run(&mut p, &mut g, 4000, |_, _, _| {});
        assert!(p.locked());
        p.step(f64::NAN);
        assert!(p.theta().is_finite() && p.omega().is_finite());
        g.amp = 0.0;
        let mut unlocked_at = None;
        run(&mut p, &mut g, 2000, |k, p, _| {
            if !p.locked() && unlocked_at.is_none() {
                unlocked_at = Some(k);
            }
        });
        eprintln!(
            "grid loss: unlocked after {unlocked_at:?} samples, f = {} Hz",
            p.omega() / TAU
        );
        assert!(unlocked_at.is_some_and(|k| k < 400), "unlock within 20 ms");
        assert!((p.omega() / TAU - 50.0).abs() < 1.0);
    }
}
