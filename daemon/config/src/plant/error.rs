//! The one error type of the plant: what its parameters (here) and its
//! model (`vsc-plant`: loads, events, schedules) refuse.
//!
//! Every rejection names the parameter, the offending value and the accepted
//! range, so a configuration error can be reported to the user verbatim. All
//! variants are `Copy` so they can be returned from the emulator's real-time
//! command path without allocating.

/// A parameter, load, event or schedule entry the plant refuses.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// A scalar parameter outside its accepted range (or not finite).
    #[error("{name} = {value} is outside the accepted range {range}")]
    OutOfRange {
        /// Parameter name as written in the code, e.g. `co_f` or `Resistor.ohm`.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// The accepted range, human-readable, e.g. `(0, 10] F`.
        range: &'static str,
    },
    /// A field of one grid harmonic outside its accepted range.
    #[error("harmonic #{index}: {field} = {value} is outside the accepted range {range}")]
    Harmonic {
        /// Position of the harmonic in the list given.
        index: usize,
        /// `order`, `percent` or `phase_rad`.
        field: &'static str,
        /// The rejected value.
        value: f64,
        /// The accepted range.
        range: &'static str,
    },
    /// The same harmonic order listed twice.
    #[error("harmonic order {order} is listed more than once")]
    DuplicateHarmonic {
        /// The repeated order.
        order: u32,
    },
    /// More harmonics than the fixed-capacity list holds.
    #[error("at most {max} grid harmonics are supported")]
    TooManyHarmonics {
        /// The capacity, [`super::MAX_HARMONICS`].
        max: usize,
    },
    /// A schedule entry whose time or event is invalid.
    #[error(
        "schedule entry #{index} (t = {t_s} s): {name} = {value} is outside the accepted range {range}"
    )]
    Schedule {
        /// Position of the entry in the list given to `vsc_plant::Schedule::new`.
        index: usize,
        /// The entry's time \[s\].
        t_s: f64,
        /// The offending field (`t_s` or the event's parameter).
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// The accepted range.
        range: &'static str,
    },
}

/// `Ok` when `ok` holds, else [`PlantError::OutOfRange`] with these fields.
pub fn require(
    ok: bool,
    name: &'static str,
    value: f64,
    range: &'static str,
) -> Result<(), PlantError> {
    if ok {
        Ok(())
    } else {
        Err(PlantError::OutOfRange { name, value, range })
    }
}
