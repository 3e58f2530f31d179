//! vsc-sim: the software-in-the-loop simulation of vsc-hil.
//!
//! The daemon's own tick ([`vsc_tick::tick::Tick`]: the controller and the
//! supervisor with its start-up and protections), and in the split topology
//! the stage firmware ([`vsc_stage::Stage`]), are stepped at the paper's
//! rates (sampling and current loop 20 kHz, DC-bus loop 4 kHz) against the
//! [`vsc_plant::Plant`], with the one-period transport delay of the real
//! rig: the duty computed from the samples of period k is applied by the
//! power stage during period k + 1. With `scenario.sensing = "wire"` the
//! run is `vscd --emulate --lockstep`'s sample for sample.
//!
//! - [`runner`]: steps a validated [`vsc_config::SimConfig`] scenario and
//!   records the waveforms; [`deployed`]: the control side of a period (the
//!   tick, the stage, the frames between them);
//! - [`metrics`]: the run's figures (bus-voltage deviation and settling on the
//!   half-cycle moving average, line-current harmonics by FFT over whole grid
//!   cycles, mean i_p,ref, ripple) — pure functions on recorded samples, reused
//!   by the daemon's summary and the log tools.
//! - [`scenarios`]: variants of the design examples (Table 6).
//! - [`min_co`]: the smallest Co per scheme for a dV and a %I3 limit;
//!   [`comparison`]: the three schemes side by side (section 7).
//! - [`compliance`]: the line current's harmonics against IEC 61000-3-2
//!   class A and IEEE 519 (the one owner of those limits).

pub mod comparison;
pub mod compliance;
pub mod deployed;
pub mod metrics;
pub mod min_co;
pub mod runner;
pub mod scenarios;

pub use metrics::{HarmonicFigures, StepMetrics};
pub use runner::{RunOptions, SimError, SimReport, Waveforms, run, run_with};
