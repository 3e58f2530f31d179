//! vsc-plant: pure models of the power stage vsc-hil emulates.
//!
//! A single-phase full-bridge PWM rectifier (the paper's Fig. 1) fed from a
//! grid with optional background harmonics through `Ls`, `Rs`, with a DC-bus
//! capacitor `Co` and a load, in two fidelities with the same API: switched
//! (unipolar carrier-compared PWM, switching instants in closed form) and
//! averaged. With PWM disabled the bridge is a diode rectifier.
//!
//! The crate is pure: no I/O, no clock, no `unsafe`. Allocation happens only
//! in [`Plant::new`] (the schedule); [`Plant::step`] is cheap and
//! allocation-free so the CAN emulator can call it on its 20 kHz loop.
//!
//! - [`params`]: Table 1 / Table 7 parameters and their validation;
//! - [`load`]: DC-bus loads (open, resistor, constant power, short);
//! - [`schedule`]: timed and immediate events (load, grid sag/swell and
//!   frequency steps);
//! - [`plant`]: the model and its integrator.
#![forbid(unsafe_code)]

mod grid;
pub mod load;
pub mod plant;
pub mod schedule;

pub use load::{CONSTANT_POWER_FLOOR_V, Load, PAPER_LOAD_OHM};
pub use plant::{EnergyAccount, Plant, PlantState};
pub use schedule::{Event, Schedule};
/// The plant's parameters and their errors, defined with the configuration
/// that makes them (`vsc_config::plant`).
pub use vsc_config::plant::{
    self as params, Fidelity, GridParams, Harmonic, Harmonics, MAX_HARMONICS, PlantError,
    PlantParams,
};
