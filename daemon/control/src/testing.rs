//! Test support (feature `testing`, enabled only through dev-dependencies;
//! `cargo xtask rt-deps` checks that no shipped binary turns it on): the
//! averaged converter of design example 2 that the closed-loop unit tests
//! of the cascade (here) and of the stage firmware (`vsc-stage`) run
//! against, one copy for both.

use crate::{Samples, TAU};

/// Sampling rate of the example \[Hz\].
pub const FS: f64 = 20_000.0;
/// Sampling period \[s\].
pub const TS: f64 = 1.0 / FS;
/// Grid voltage peak \[V\] (230 V rms).
pub const V1: f64 = 325.27;
/// DC-bus reference \[V\].
pub const VO: f64 = 400.0;
/// Bus capacitance \[F\].
pub const CO: f64 = 1.1e-3;
/// Line inductance \[H\].
pub const LS: f64 = 8.2e-3;
/// Line resistance \[ohm\].
pub const RS: f64 = 0.68;
/// Full load (960 W at 400 V) \[ohm\].
pub const R_LOAD: f64 = 166.67;
/// Grid frequency \[Hz\].
pub const F_GRID: f64 = 50.0;

/// Averaged converter: `Ls di/dt = v_s - Rs i - m v_o`,
/// `Co dv_o/dt = m i - v_o / R`, RK4 with 4 sub-steps per period, m held
/// over the period. The grid phase starts at `phase0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AveragedRig {
    /// Line current \[A\].
    pub i: f64,
    /// Bus voltage \[V\].
    pub vo: f64,
    /// Time \[s\].
    pub t: f64,
    /// Grid phase at t = 0 \[rad\].
    pub phase0: f64,
    /// Load resistance \[ohm\].
    pub r_load: f64,
}

impl AveragedRig {
    /// At rest: no current, the bus at [`VO`], full load, grid phase
    /// `phase0`.
    pub fn new(phase0: f64) -> Self {
        Self {
            i: 0.0,
            vo: VO,
            t: 0.0,
            phase0,
            r_load: R_LOAD,
        }
    }

    /// Grid voltage at `t` \[V\].
    pub fn vs(&self, t: f64) -> f64 {
        V1 * (TAU * F_GRID * t + self.phase0).cos()
    }

    fn deriv(&self, t: f64, i: f64, vo: f64, m: f64) -> (f64, f64) {
        (
            (self.vs(t) - RS * i - m * vo) / LS,
            (m * i - vo / self.r_load) / CO,
        )
    }

    /// One sampling period at modulation `m`.
    pub fn advance(&mut self, m: f64) {
        let h = TS / 4.0;
        for _ in 0..4 {
            let (t, i, v) = (self.t, self.i, self.vo);
            let k1 = self.deriv(t, i, v, m);
            let k2 = self.deriv(t + h / 2.0, i + h / 2.0 * k1.0, v + h / 2.0 * k1.1, m);
            let k3 = self.deriv(t + h / 2.0, i + h / 2.0 * k2.0, v + h / 2.0 * k2.1, m);
            let k4 = self.deriv(t + h, i + h * k3.0, v + h * k3.1, m);
            self.i += h / 6.0 * (k1.0 + 2.0 * k2.0 + 2.0 * k3.0 + k4.0);
            self.vo += h / 6.0 * (k1.1 + 2.0 * k2.1 + 2.0 * k3.1 + k4.1);
            self.t += h;
        }
    }

    /// What the stage samples now.
    pub fn samples(&self) -> Samples {
        Samples {
            v_s: self.vs(self.t),
            i_s: self.i,
            v_o: self.vo,
        }
    }
}
