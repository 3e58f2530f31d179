//! DC-bus loads.
//!
//! A load is a current `i_load(v_o)` drawn from the bus (positive = power
//! consumed). Invariant: `i_load` is finite and continuous for every finite
//! `v_o`, including 0, so the integrator never divides by ~0: the
//! constant-power load turns into a resistor below
//! [`CONSTANT_POWER_FLOOR_V`].

use vsc_config::plant::{PlantError, require};

/// Below this |v_o| \[V\] a [`Load::ConstantPower`] draws `w v_o / floor^2`
/// (the resistor that takes `w` at the floor) instead of `w / v_o`.
///
/// 50 V is far below any operating point of the 400 V bus and below the
/// 325 V diode pre-charge level, so it only shapes bus-collapse scenarios.
pub const CONSTANT_POWER_FLOOR_V: f64 = 50.0;

/// The paper's test load: 960 W at 400 V, i.e. 166.67 ohm (section 6).
pub const PAPER_LOAD_OHM: f64 = 400.0 * 400.0 / 960.0;

/// What is connected to the DC bus.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Load {
    /// Nothing: `i_load = 0`.
    #[default]
    Open,
    /// A resistor, `ohm` in [1, 1e7].
    Resistor {
        /// Resistance \[ohm\].
        ohm: f64,
    },
    /// Constant power `w` \[W\] in [-1e5, 1e5] (negative = a source feeding
    /// the bus); a resistor below [`CONSTANT_POWER_FLOOR_V`].
    ConstantPower {
        /// Power drawn \[W\].
        w: f64,
    },
    /// A bus fault: a low resistance, `ohm` in [0.01, 1]. Physically the same
    /// as a resistor; kept separate so logs and fault tests say what it is.
    Short {
        /// Fault resistance \[ohm\].
        ohm: f64,
    },
}

impl Load {
    /// Checks the load's parameter against its documented range.
    pub fn validate(&self) -> Result<(), PlantError> {
        match *self {
            Load::Open => Ok(()),
            Load::Resistor { ohm } => require(
                (1.0..=1e7).contains(&ohm),
                "Resistor.ohm",
                ohm,
                "[1, 1e7] ohm",
            ),
            Load::ConstantPower { w } => require(
                (-1e5..=1e5).contains(&w),
                "ConstantPower.w",
                w,
                "[-1e5, 1e5] W",
            ),
            Load::Short { ohm } => require(
                (0.01..=1.0).contains(&ohm),
                "Short.ohm",
                ohm,
                "[0.01, 1] ohm",
            ),
        }
    }

    /// Current drawn from the bus at voltage `v_o` \[A\].
    pub fn current(&self, v_o: f64) -> f64 {
        LoadModel::from(*self).current(v_o)
    }

    /// The smallest magnitude of the load's incremental resistance
    /// `|dv/di|` \[ohm\] over all bus voltages, or infinity for no load.
    /// Bounds the RC time constant the integrator must resolve.
    pub fn min_incremental_ohm(&self) -> f64 {
        match *self {
            Load::Open => f64::INFINITY,
            Load::Resistor { ohm } | Load::Short { ohm } => ohm,
            Load::ConstantPower { w } => {
                if w == 0.0 {
                    f64::INFINITY
                } else {
                    // |d(w/v)/dv| = |w|/v^2 peaks at the floor, where the
                    // resistor branch takes over with the same value.
                    CONSTANT_POWER_FLOOR_V * CONSTANT_POWER_FLOOR_V / w.abs()
                }
            }
        }
    }
}

/// The load reduced to arithmetic for the inner loop (no division for
/// resistors).
#[derive(Clone, Copy, Debug)]
pub(crate) enum LoadModel {
    Open,
    Conductance(f64),
    ConstantPower { w: f64, g_floor: f64 },
}

impl From<Load> for LoadModel {
    fn from(load: Load) -> Self {
        match load {
            Load::Open => LoadModel::Open,
            Load::Resistor { ohm } | Load::Short { ohm } => LoadModel::Conductance(1.0 / ohm),
            Load::ConstantPower { w } => LoadModel::ConstantPower {
                w,
                g_floor: w / (CONSTANT_POWER_FLOOR_V * CONSTANT_POWER_FLOOR_V),
            },
        }
    }
}

impl LoadModel {
    #[inline(always)]
    pub(crate) fn current(self, v: f64) -> f64 {
        match self {
            LoadModel::Open => 0.0,
            LoadModel::Conductance(g) => g * v,
            LoadModel::ConstantPower { w, g_floor } => {
                if v.abs() >= CONSTANT_POWER_FLOOR_V {
                    w / v
                } else {
                    g_floor * v
                }
            }
        }
    }
}
