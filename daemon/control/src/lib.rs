//! vsc-control: the pure control code of vsc-hil.
//!
//! Everything here is plain `f64` arithmetic on state the caller owns: no I/O,
//! no clock, no allocation, no `unsafe`. The same code runs on the daemon's
//! real-time thread, in the offline simulation and in the tests.
//!
//! Layout (one module per block of the paper's control system):
//! - [`pi`], [`lpf`]: the discrete PI regulator with anti-windup and the
//!   first-order low-pass filter, with their discretisation documented;
//! - [`dc_bus`]: the DC-bus voltage controller, conventional PI (eqs. 10-13)
//!   and improved PI + LPF (eqs. 21-27), producing `i_p,ref`;
//! - [`pr`], [`current`]: the proportional-resonant grid-current controller
//!   with grid-voltage feedforward and optional harmonic resonators;
//! - [`notch`]: the adaptive notch at twice the grid frequency of the
//!   notch scheme (section 7, ref. \[10\]); [`notch_design`] its design
//!   (PI for a phase margin and crossover with the notch in the loop) and
//!   analysis;
//! - [`pll`]: the single-phase SOGI PLL (theta, omega, V1, lock flag);
//! - [`inner`]: PLL + current loop at the base rate (the stage's share in
//!   the split topology), [`outer`]: the DC-bus loop and i_q,ref at the
//!   outer rate (the daemon's share);
//! - [`controller`]: the whole cascade of the full topology (inner every
//!   tick, outer every Nth tick; the split topology's halves are
//!   `vsc-stage`'s firmware and `vsc-tick`'s DC-bus law, joined by frames);
//! - [`design`]: the extended symmetrical optimum and the conventional
//!   second-order design (section 4, eqs. 12-13, 22-27);
//! - [`analysis`]: |G_vl(jw)|, %I3 (eq. 19), exact power-step responses
//!   (eqs. 14, 29-31), ITAE (eq. 32), open-loop phase margin (Fig. 10);
//! - [`feasibility`]: a design checked as a whole where it runs (sampled,
//!   delayed, clamped, between the protections);
//! - [`report`]: every figure of the design in force, computed once
//!   (gains, %I3, Table 2 row, ITAE, margins, the scheme's label);
//! - [`spectrum`]: the one harmonic analyser of sampled waveforms (%I_h,
//!   THD over whole cycles), for the simulation, the daemon's summary, the
//!   live telemetry and `vsc log`.
//!
//! # `no_std`
//!
//! Without the default `std` feature the crate is `#![no_std]` (no
//! allocation either) for a stage's firmware: everything but [`design`],
//! [`analysis`], [`feasibility`], [`report`] and [`spectrum`] (offline,
//! host-only) builds, with the maths from `libm`
//! ([`math`]). With `std` the same code uses `f64`'s own methods, so host
//! results are unchanged.
#![cfg_attr(not(feature = "std"), no_std)]
#![forbid(unsafe_code)]

#[cfg(feature = "std")]
pub mod analysis;
pub mod controller;
pub mod current;
pub mod dc_bus;
#[cfg(feature = "std")]
pub mod design;
#[cfg(feature = "std")]
pub mod feasibility;
pub mod inner;
pub mod lpf;
#[cfg_attr(feature = "std", allow(dead_code))]
mod math;
pub mod notch;
#[cfg(feature = "std")]
pub mod notch_design;
pub mod outer;
pub mod pi;
pub mod pll;
pub mod pr;
#[cfg(feature = "std")]
pub mod report;
#[cfg(feature = "std")]
pub mod spectrum;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
pub mod wire;

pub use controller::{Controller, ControllerParams, Internals};
pub use dc_bus::{DcBusDesign, DcBusPlant, Scheme};
#[cfg(feature = "std")]
pub use design::{Bandwidth, DesignError, DesignSpec, Margin};
pub use inner::{CurrentRefs, InnerLoops, InnerParams};
pub use outer::{OuterLoop, OuterParams};

/// One set of measurements sampled synchronously with the PWM: what a
/// `Samples` frame carries.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Samples {
    /// Grid voltage v_s \[V\].
    pub v_s: f64,
    /// Line current i_s \[A\], positive when the converter absorbs power from
    /// the grid (rectifier convention of the paper, Fig. 1).
    pub i_s: f64,
    /// DC-bus voltage v_o \[V\].
    pub v_o: f64,
}

/// What the controller commands the power stage for the next sampling period.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Duty {
    /// Modulation index in \[-1, 1\]: the bridge's average AC-side voltage is
    /// `m * v_o`.
    pub m: f64,
    /// PWM enable; when false the bridge is off (diodes only) and `m` is 0.
    pub enable: bool,
}

impl Duty {
    /// PWM off.
    pub const OFF: Duty = Duty {
        m: 0.0,
        enable: false,
    };
}

/// Two pi.
pub const TAU: f64 = core::f64::consts::TAU;
