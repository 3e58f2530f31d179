//! The inner loops: the PLL and the PR grid-current loop with its
//! grid-voltage feedforward, at the base (sampling) rate, 20 kHz.
//!
//! This is what runs on a power stage's microcontroller in the split
//! topology (`vsc-stage`) and the fast half of the full-topology
//! [`crate::Controller`]: one code, both places. Per tick k:
//! 1. [`InnerLoops::sense`]: sample check (a non-finite `v_s`, `i_s` or
//!    `v_o` makes the tick a fault: PWM off for it, loop state untouched,
//!    counted), PLL update with `v_s`; on a retune tick the resonators move
//!    to the PLL's frequency if it is locked, else to nominal;
//! 2. [`InnerLoops::actuate`]: `i_s,ref = i_p,ref cos(theta) - i_q,ref
//!    sin(theta)` (paper eq. 2b) from the references in force, PR current
//!    loop -> `u` -> `m = clamp(u / v_o, -1, 1)`.
//!
//! The duty returned is meant for the next sampling period; the current-loop
//! design assumes exactly that delay. Disabled (the initial state): the PLL
//! runs, the current loop is held reset, PWM off.
//!
//! Real-time: no allocation, no lock, no I/O, no panicking path.

use crate::controller::{ControlError, CurrentLoopParams, PllParams};
use crate::current::CurrentLoop;
use crate::pll::Pll;
use crate::{Duty, Samples};

/// Parameters of the inner loops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InnerParams {
    /// Base rate \[Hz\] (20 000): PLL and current loop.
    pub f_sample_hz: f64,
    /// The resonators follow the PLL's frequency every this many ticks
    /// (1 ..= 1000; the full topology retunes at its voltage-loop ticks).
    pub retune_divider: u32,
    /// Current loop.
    pub current: CurrentLoopParams,
    /// PLL.
    pub pll: PllParams,
}

/// The current references the outer (DC-bus) loop hands the current loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CurrentRefs {
    /// Active current amplitude i_p,ref \[A\] (in phase with v_s).
    pub ip_ref: f64,
    /// Reactive current amplitude i_q,ref \[A\] (> 0: leads v_s).
    pub iq_ref: f64,
}

/// PLL + current loop.
#[derive(Clone, Debug, PartialEq)]
pub struct InnerLoops {
    pll: Pll,
    cur: CurrentLoop,
    enabled: bool,
    retune_divider: u32,
    /// `tick % retune_divider` for [`InnerLoops::step`], kept by counting.
    retune_phase: u32,
    is_ref: f64,
    m: f64,
    bad_samples: u64,
    last_ran: bool,
    last_enabled: bool,
}

impl InnerLoops {
    /// Validates the parameters and builds disabled loops (PLL in cold start).
    pub fn new(p: &InnerParams) -> Result<InnerLoops, ControlError> {
        if !(p.f_sample_hz.is_finite() && (1e3..=1e6).contains(&p.f_sample_hz)) {
            return Err(ControlError::OutOfRange {
                name: "f_sample_hz",
                value: p.f_sample_hz,
                range: "1e3 ..= 1e6",
            });
        }
        if !(1..=1000).contains(&p.retune_divider) {
            return Err(ControlError::OutOfRange {
                name: "retune_divider",
                value: f64::from(p.retune_divider),
                range: "1 ..= 1000",
            });
        }
        let ts = 1.0 / p.f_sample_hz;
        let cur = CurrentLoop::new(&p.current, ts)?;
        let pll = Pll::new(&p.pll, ts)?;
        Ok(InnerLoops {
            pll,
            cur,
            enabled: false,
            retune_divider: p.retune_divider,
            retune_phase: 0,
            is_ref: 0.0,
            m: 0.0,
            bad_samples: 0,
            last_ran: false,
            last_enabled: false,
        })
    }

    /// One whole tick with the references in force, retuning the
    /// resonators every `retune_divider` ticks (the stage's entry point).
    #[inline]
    pub fn step(&mut self, s: &Samples, refs: CurrentRefs) -> Duty {
        let retune = self.retune_phase == 0;
        self.retune_phase += 1;
        if self.retune_phase >= self.retune_divider {
            self.retune_phase = 0;
        }
        let ok = self.sense(s, retune);
        self.actuate(s, ok, refs)
    }

    /// First half of a tick: the sample check and the PLL; on `retune` the
    /// resonators follow the PLL. Returns whether the samples are finite.
    #[inline]
    pub fn sense(&mut self, s: &Samples, retune: bool) -> bool {
        let ok = s.v_s.is_finite() && s.i_s.is_finite() && s.v_o.is_finite();
        self.pll.step(s.v_s);
        if retune {
            self.cur.set_grid_omega(if self.pll.locked() {
                self.pll.omega()
            } else {
                self.pll.omega_nominal()
            });
        }
        ok
    }

    /// Second half of a tick: the current loop on `refs`; `ok` is what
    /// [`InnerLoops::sense`] returned for the same samples.
    #[inline]
    pub fn actuate(&mut self, s: &Samples, ok: bool, refs: CurrentRefs) -> Duty {
        let duty = if !ok {
            self.bad_samples = self.bad_samples.saturating_add(1);
            self.m = 0.0;
            Duty::OFF
        } else if !self.enabled {
            self.hold_reset();
            Duty::OFF
        } else {
            let (sn, cs) = self.pll.sin_cos();
            self.is_ref = refs.ip_ref * cs - refs.iq_ref * sn;
            // The samples are finite (`ok`).
            self.m = self.cur.step_sampled(self.is_ref, s.i_s, s.v_s, s.v_o);
            Duty {
                m: self.m,
                enable: true,
            }
        };
        self.last_ran = ok && self.enabled;
        self.last_enabled = self.enabled;
        duty
    }

    fn hold_reset(&mut self) {
        self.cur.reset();
        self.is_ref = 0.0;
        self.m = 0.0;
    }

    /// Current loop cleared (the PLL is kept).
    pub fn reset(&mut self) {
        self.hold_reset();
    }

    /// Enables or disables the current loop; enabling starts it from rest.
    pub fn set_enabled(&mut self, on: bool) {
        if on && !self.enabled {
            self.hold_reset();
        }
        self.enabled = on;
    }

    /// Whether the loop is enabled (takes effect at the next tick).
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Line-current reference of the last tick \[A\].
    pub fn is_ref(&self) -> f64 {
        self.is_ref
    }

    /// Modulation index of the last tick.
    pub fn m(&self) -> f64 {
        self.m
    }

    /// Bridge voltage command before saturation of the last tick \[V\] (0
    /// when the tick did not run the loop).
    pub fn u(&self) -> f64 {
        if self.last_ran { self.cur.u() } else { 0.0 }
    }

    /// Whether the loop was enabled during the last tick.
    pub fn last_enabled(&self) -> bool {
        self.last_enabled
    }

    /// Ticks whose samples were not finite.
    pub fn bad_samples(&self) -> u64 {
        self.bad_samples
    }

    /// The PLL.
    pub fn pll(&self) -> &Pll {
        &self.pll
    }

    /// The current loop.
    pub fn current_loop(&self) -> &CurrentLoop {
        &self.cur
    }

    /// The PLL's grid frequency \[Hz\].
    pub fn grid_freq_hz(&self) -> f64 {
        self.pll.omega() / crate::TAU
    }
}
