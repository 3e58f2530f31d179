//! The grid source as a set of rotating phasors (internal).
//!
//! `theta` is the authoritative phase, advanced by `omega h` each substep.
//! For speed the fundamental and each harmonic also keep a unit phasor
//! `z_k = exp(j(k theta + phi_k))` advanced by complex multiplication with a
//! precomputed rotation, so evaluating `v_s` inside RK4 needs no
//! transcendental function. Rotations are cached per (substep, omega) and,
//! for the small angles of a substep, computed by a Taylor polynomial that is
//! exact to rounding; the sampling period's rotations are kept apart
//! ([`Grid::step_ts`], the averaged model's every step), so that step needs
//! no cache lookup. Rounding drift of the phasors (magnitude and phase) is
//! removed by re-deriving them from `theta` every [`RESYNC_SUBSTEPS`] substeps
//! and after every frequency change, bounding it to ~1e-13.

use vsc_config::plant::{GridParams, MAX_HARMONICS};

/// Substeps between two re-derivations of the phasors from `theta`.
const RESYNC_SUBSTEPS: u32 = 4096;
const N: usize = MAX_HARMONICS + 1;

/// A complex number, just enough for rotations.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Cx {
    pub(crate) re: f64,
    pub(crate) im: f64,
}

impl Cx {
    const ONE: Cx = Cx { re: 1.0, im: 0.0 };

    #[inline(always)]
    fn mul(self, o: Cx) -> Cx {
        Cx {
            re: self.re * o.re - self.im * o.im,
            im: self.re * o.im + self.im * o.re,
        }
    }

    /// `exp(j a)`: Taylor to a^11 when |a| <= 0.25 (truncation < 1e-16),
    /// libm otherwise. The coefficients are reciprocals folded at compile
    /// time so the polynomial has no division.
    #[inline]
    fn expj(a: f64) -> Cx {
        if a.abs() <= 0.25 {
            let a2 = a * a;
            let c = 1.0
                - a2 * (1.0 / 2.0)
                    * (1.0
                        - a2 * (1.0 / 12.0)
                            * (1.0
                                - a2 * (1.0 / 30.0)
                                    * (1.0 - a2 * (1.0 / 56.0) * (1.0 - a2 * (1.0 / 90.0)))));
            let s = a
                * (1.0
                    - a2 * (1.0 / 6.0)
                        * (1.0
                            - a2 * (1.0 / 20.0)
                                * (1.0
                                    - a2 * (1.0 / 42.0)
                                        * (1.0 - a2 * (1.0 / 72.0) * (1.0 - a2 * (1.0 / 110.0))))));
            Cx { re: c, im: s }
        } else {
            let (s, c) = a.sin_cos();
            Cx { re: c, im: s }
        }
    }
}

/// Grid state and cached rotations. Index 0 is the fundamental.
#[derive(Clone, Debug)]
pub(crate) struct Grid {
    n: usize,
    order: [f64; N],
    weight: [f64; N],
    phase: [f64; N],
    z: [Cx; N],
    amp_nominal: f64,
    scale: f64,
    amp: f64,
    omega: f64,
    theta: f64,
    /// Two cached rotation sets (the switched model's half period has two
    /// distinct segment lengths: the outer zero-vector intervals are equal).
    slots: [Slot; 2],
    /// The slot [`Grid::prepare`] selected.
    active: usize,
    since_sync: u32,
    /// The sampling period `ts` [`Grid::step_ts`] serves, and its half and
    /// whole rotations of the fundamental at `omega` (refreshed when
    /// `omega` changes), the same values [`Grid::prepare`] computes.
    ts: f64,
    ts_half: Cx,
    ts_full: Cx,
}

/// Rotations of one substep length at one frequency.
#[derive(Clone, Copy, Debug)]
struct Slot {
    h: f64,
    omega: f64,
    half: [Cx; N],
    full: [Cx; N],
}

impl Slot {
    const EMPTY: Slot = Slot {
        h: f64::NAN,
        omega: f64::NAN,
        half: [Cx::ONE; N],
        full: [Cx::ONE; N],
    };

    /// Whether this slot serves substep `h` at `omega`. A relative mismatch
    /// of 1e-12 in `h` (rounding of segment boundaries) rotates the phasors
    /// by ~1e-14 rad differently from `theta`; resynchronisation removes it.
    #[inline(always)]
    fn serves(&self, h: f64, omega: f64) -> bool {
        omega == self.omega && (h - self.h).abs() <= 1e-12 * h
    }
}

/// Rotations for one substep: by half the substep and by the whole substep.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Rotations {
    half: [Cx; N],
    full: [Cx; N],
}

impl Grid {
    /// The grid of `p`, sampled every `ts` \[s\] (see [`Grid::step_ts`]).
    pub(crate) fn new(p: &GridParams, ts: f64) -> Self {
        let mut order = [0.0; N];
        let mut weight = [0.0; N];
        let mut phase = [0.0; N];
        order[0] = 1.0;
        weight[0] = 1.0;
        let hs = p.harmonics.as_slice();
        for (k, h) in hs.iter().enumerate() {
            order[k + 1] = f64::from(h.order);
            weight[k + 1] = h.percent / 100.0;
            phase[k + 1] = h.phase_rad;
        }
        let amp_nominal = p.peak_v();
        let mut g = Grid {
            n: hs.len() + 1,
            order,
            weight,
            phase,
            z: [Cx::ONE; N],
            amp_nominal,
            scale: 1.0,
            amp: amp_nominal,
            omega: core::f64::consts::TAU * p.f_hz,
            theta: p.phase0_rad.rem_euclid(core::f64::consts::TAU),
            slots: [Slot::EMPTY; 2],
            active: 0,
            since_sync: 0,
            ts,
            ts_half: Cx::ONE,
            ts_full: Cx::ONE,
        };
        g.resync();
        g.update_ts();
        g
    }

    /// Recomputes the rotations of [`Grid::step_ts`] for the present
    /// `omega`, as [`Grid::prepare`] would.
    fn update_ts(&mut self) {
        let half = Cx::expj(0.5 * self.omega * self.ts);
        self.ts_half = half;
        self.ts_full = half.mul(half);
    }

    fn resync(&mut self) {
        for k in 0..self.n {
            self.z[k] = Cx::expj_any(self.order[k] * self.theta + self.phase[k]);
        }
        self.since_sync = 0;
    }

    pub(crate) fn theta(&self) -> f64 {
        self.theta
    }

    pub(crate) fn f_hz(&self) -> f64 {
        self.omega / core::f64::consts::TAU
    }

    pub(crate) fn scale(&self) -> f64 {
        self.scale
    }

    pub(crate) fn set_scale(&mut self, k: f64) {
        self.scale = k;
        self.amp = self.amp_nominal * k;
    }

    pub(crate) fn set_f_hz(&mut self, f: f64) {
        self.omega = core::f64::consts::TAU * f;
        self.resync();
        self.update_ts();
    }

    /// `v_s` half a sampling period and a whole one ahead, the grid moved
    /// on by the period: [`Grid::prepare`], [`Grid::v_ahead_cached`] and
    /// [`Grid::advance_cached`] for `h = ts`, with the same values, without
    /// the cache lookup; for a pure sinusoid also without the harmonics'
    /// loop, and the end value is the rotated phasor's (one product).
    #[inline(always)]
    pub(crate) fn step_ts(&mut self) -> (f64, f64) {
        if self.n != 1 {
            let h = self.ts;
            self.prepare(h);
            let r = self.v_ahead_cached();
            self.advance_cached(h);
            return r;
        }
        // Weight 1 for the fundamental: `amp (z h).re`, `amp (z f).re` as
        // in `v_ahead_with`.
        let (z, h) = (self.z[0], self.ts_half);
        let mid = self.amp * (z.re * h.re - z.im * h.im);
        let z1 = z.mul(self.ts_full);
        self.z[0] = z1;
        let end = self.amp * z1.re;
        self.advance_theta(self.ts);
        (mid, end)
    }

    /// `v_s` at the present phase.
    #[inline(always)]
    pub(crate) fn v_now(&self) -> f64 {
        let mut s = 0.0;
        for k in 0..self.n {
            s += self.weight[k] * self.z[k].re;
        }
        self.amp * s
    }

    /// Rotations for a substep `h`, without touching the cache.
    pub(crate) fn rotations(&self, h: f64) -> Rotations {
        let mut r = Rotations {
            half: [Cx::ONE; N],
            full: [Cx::ONE; N],
        };
        let a = 0.5 * self.omega * h;
        for k in 0..self.n {
            let half = Cx::expj(self.order[k] * a);
            r.half[k] = half;
            r.full[k] = half.mul(half);
        }
        r
    }

    /// Makes the cached rotations those of substep `h`, recomputing the
    /// least recently used slot on a miss.
    #[inline(always)]
    pub(crate) fn prepare(&mut self, h: f64) {
        if self.slots[self.active].serves(h, self.omega) {
            return;
        }
        let other = 1 - self.active;
        self.active = other;
        if self.slots[other].serves(h, self.omega) {
            return;
        }
        let a = 0.5 * self.omega * h;
        let slot = &mut self.slots[other];
        for k in 0..self.n {
            let half = Cx::expj(self.order[k] * a);
            slot.half[k] = half;
            slot.full[k] = half.mul(half);
        }
        slot.h = h;
        slot.omega = self.omega;
    }

    /// `v_s` half a substep and a whole substep ahead, for the substep last
    /// given to [`Grid::prepare`].
    #[inline(always)]
    pub(crate) fn v_ahead_cached(&self) -> (f64, f64) {
        let slot = &self.slots[self.active];
        self.v_ahead_with(&slot.half, &slot.full)
    }

    /// `v_s` half a substep and a whole substep ahead for rotations `r`.
    pub(crate) fn v_ahead(&self, r: &Rotations) -> (f64, f64) {
        self.v_ahead_with(&r.half, &r.full)
    }

    #[inline(always)]
    fn v_ahead_with(&self, half: &[Cx; N], full: &[Cx; N]) -> (f64, f64) {
        if self.n == 1 {
            // A pure sinusoid: the loop below for k = 0 (weight 1), written
            // out so the common case skips the loop's bookkeeping; `0.0 +`
            // keeps the sum's rounding (and sign of zero) the loop's.
            let (z, h, f) = (self.z[0], half[0], full[0]);
            let mid = 0.0 + self.weight[0] * (z.re * h.re - z.im * h.im);
            let end = 0.0 + self.weight[0] * (z.re * f.re - z.im * f.im);
            return (self.amp * mid, self.amp * end);
        }
        let (mut mid, mut end) = (0.0, 0.0);
        for k in 0..self.n {
            let z = self.z[k];
            let (h, f) = (half[k], full[k]);
            mid += self.weight[k] * (z.re * h.re - z.im * h.im);
            end += self.weight[k] * (z.re * f.re - z.im * f.im);
        }
        (self.amp * mid, self.amp * end)
    }

    /// Moves the grid one substep `h` ahead, `h` as last given to
    /// [`Grid::prepare`].
    #[inline(always)]
    pub(crate) fn advance_cached(&mut self, h: f64) {
        let slot = &self.slots[self.active];
        if self.n == 1 {
            self.z[0] = self.z[0].mul(slot.full[0]);
        } else {
            for k in 0..self.n {
                self.z[k] = self.z[k].mul(slot.full[k]);
            }
        }
        self.advance_theta(h);
    }

    /// Moves the grid one substep `h` ahead using rotations `r` of that `h`.
    pub(crate) fn advance(&mut self, h: f64, r: &Rotations) {
        for k in 0..self.n {
            self.z[k] = self.z[k].mul(r.full[k]);
        }
        self.advance_theta(h);
    }

    #[inline(always)]
    fn advance_theta(&mut self, h: f64) {
        self.theta += self.omega * h;
        if self.theta >= core::f64::consts::TAU {
            self.theta = self.theta.rem_euclid(core::f64::consts::TAU);
        }
        self.since_sync += 1;
        if self.since_sync >= RESYNC_SUBSTEPS {
            self.resync();
        }
    }
}

impl Cx {
    fn expj_any(a: f64) -> Cx {
        let (s, c) = a.sin_cos();
        Cx { re: c, im: s }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsc_config::plant::{GridParams, Harmonic};

    #[test]
    fn taylor_rotation_matches_libm() {
        let mut worst: f64 = 0.0;
        for k in -3000..=3000 {
            let a = f64::from(k) * 1e-4; // up to 0.3: both branches
            let z = Cx::expj(a);
            let (s, c) = a.sin_cos();
            worst = worst.max((z.re - c).abs()).max((z.im - s).abs());
        }
        assert!(worst < 4e-16, "{worst}");
    }

    #[test]
    fn rotated_phasors_track_theta_through_resyncs() {
        let mut p = GridParams::table1();
        p.harmonics
            .push(Harmonic {
                order: 13,
                percent: 5.0,
                phase_rad: 0.4,
            })
            .expect("valid");
        let mut g = Grid::new(&p, 50e-6);
        // Alternate two substep lengths to exercise both cache slots.
        for k in 0..(3 * RESYNC_SUBSTEPS) {
            let h = if k % 2 == 0 { 17e-6 } else { 33e-6 };
            g.prepare(h);
            let (_, end) = g.v_ahead_cached();
            g.advance_cached(h);
            assert!((g.v_now() - end).abs() < 1e-9);
            let th = g.theta();
            let want = p.peak_v() * (th.cos() + 0.05 * (13.0 * th + 0.4).cos());
            assert!((g.v_now() - want).abs() < 1e-9, "k = {k}");
        }
    }
}
