//! The rig's power stage as data: the parameters a plant model (`vsc-plant`,
//! the offline simulation and the emulated stage) is built from, and their
//! validation. They live with the configuration that makes them, so the
//! configuration does not depend on the plant model; the model depends on
//! them.

mod error;
mod params;

pub use error::{PlantError, require};
pub use params::{Fidelity, GridParams, Harmonic, Harmonics, MAX_HARMONICS, PlantParams};
