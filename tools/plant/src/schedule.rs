//! Timed and immediate commands to the emulated plant (load, grid
//! sag/swell and frequency, a bridge short).
//!
//! A [`Schedule`] is built (and validated, and sorted by time) once, at
//! construction; [`crate::Plant::step`] applies each entry at its exact time by
//! splitting the step there, so an event never lands later than its time by
//! more than the 1e-9-of-a-sampling-period tolerance used for boundaries.
//! Entries with equal times are applied in the order given.

use crate::load::Load;
use vsc_config::plant::{PlantError, require};

/// A command changing the plant's environment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Event {
    /// Replace the DC-bus load.
    SetLoad(Load),
    /// Set the grid amplitude to this multiple of `GridParams::v_rms`
    /// (sag < 1 < swell), in [0, 2]. Applies to fundamental and harmonics.
    GridScale(f64),
    /// Set the grid frequency \[Hz\], in [10, 200]; the phase stays continuous.
    GridFreq(f64),
    /// Short the bridge's AC terminals (`true`) or remove the short
    /// (`false`): the bridge output voltage is 0 whatever the PWM does (both
    /// fidelities; PWM enabled or not), so the grid drives `i_s` through
    /// `Ls`, `Rs` alone (`Ls di_s/dt = v_s - Rs i_s`, about 40 A in 1 ms
    /// from a grid peak with Table 1's reactor) and no current reaches the
    /// DC bus, which only the load discharges.
    BridgeShort(bool),
}

impl Event {
    /// Checks the event's parameter against its documented range.
    pub fn validate(&self) -> Result<(), PlantError> {
        match *self {
            Event::SetLoad(load) => load.validate(),
            Event::GridScale(k) => require((0.0..=2.0).contains(&k), "GridScale", k, "[0, 2]"),
            Event::GridFreq(f) => {
                require((10.0..=200.0).contains(&f), "GridFreq", f, "[10, 200] Hz")
            }
            Event::BridgeShort(_) => Ok(()),
        }
    }
}

/// Events at given plant times, sorted by time.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Schedule {
    entries: Vec<(f64, Event)>,
}

impl Schedule {
    /// No events.
    pub fn empty() -> Self {
        Schedule::default()
    }

    /// Validates every entry (time finite and >= 0, event parameters in
    /// range) and sorts the entries by time, keeping the given order among
    /// equal times.
    pub fn new(mut entries: Vec<(f64, Event)>) -> Result<Self, PlantError> {
        for (index, &(t_s, ev)) in entries.iter().enumerate() {
            let bad = |e: PlantError| match e {
                PlantError::OutOfRange { name, value, range } => PlantError::Schedule {
                    index,
                    t_s,
                    name,
                    value,
                    range,
                },
                other => other,
            };
            require(t_s.is_finite() && t_s >= 0.0, "t_s", t_s, "[0, inf) s").map_err(bad)?;
            ev.validate().map_err(bad)?;
        }
        entries.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(Schedule { entries })
    }

    /// The entries, sorted by time.
    pub fn entries(&self) -> &[(f64, Event)] {
        &self.entries
    }
}
