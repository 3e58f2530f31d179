//! Parameters of the emulated power stage and of the grid feeding it.
//!
//! Defaults are the paper's Table 1 (Ls = 8.2 mH, Rs = 0.68 ohm, Co = 1.1 mF,
//! f_sw = 10 kHz, 230 V rms / 50 Hz) and Table 7 (measured background
//! harmonics of the lab grid). Everything is plain data; [`PlantParams::validate`]
//! is the single place where ranges are enforced, and `vsc_plant::Plant::new`
//! calls it, so a constructed plant always has valid parameters.
//!
//! The ranges are physical sanity bounds that also keep the integrator's
//! substep count bounded (a step never needs more than a few hundred RK4
//! substeps), which the real-time emulator relies on.

use super::error::{PlantError, require};

/// Capacity of the fixed-size harmonic list of [`GridParams`].
pub const MAX_HARMONICS: usize = 16;

/// One grid-voltage harmonic: `percent/100 * cos(order * theta + phase_rad)`
/// relative to the fundamental `cos(theta)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Harmonic {
    /// Harmonic order, 2..=50.
    pub order: u32,
    /// Amplitude in percent of the fundamental, 0..=20.
    pub percent: f64,
    /// Phase \[rad\] relative to `order` times the fundamental's phase.
    pub phase_rad: f64,
}

/// Fixed-capacity list of grid harmonics (no allocation, `Copy`).
///
/// Invariant: the slots past `len` are `Harmonic::default()`, so the derived
/// `PartialEq` compares only meaningful content. Entries are validated on
/// insertion (order 2..=50, percent 0..=20, finite phase, no duplicate order).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Harmonics {
    items: [Harmonic; MAX_HARMONICS],
    len: usize,
}

impl Harmonics {
    /// The empty list: a pure sinusoidal grid.
    pub const fn new() -> Self {
        Harmonics {
            items: [Harmonic {
                order: 0,
                percent: 0.0,
                phase_rad: 0.0,
            }; MAX_HARMONICS],
            len: 0,
        }
    }

    /// A list holding `items`, each validated as by [`Harmonics::push`].
    pub fn from_slice(items: &[Harmonic]) -> Result<Self, PlantError> {
        let mut list = Harmonics::new();
        for &h in items {
            list.push(h)?;
        }
        Ok(list)
    }

    /// Appends one harmonic after validating it against the list so far.
    pub fn push(&mut self, h: Harmonic) -> Result<(), PlantError> {
        let index = self.len;
        if index >= MAX_HARMONICS {
            return Err(PlantError::TooManyHarmonics { max: MAX_HARMONICS });
        }
        validate_harmonic(index, &h)?;
        if self.as_slice().iter().any(|o| o.order == h.order) {
            return Err(PlantError::DuplicateHarmonic { order: h.order });
        }
        self.items[index] = h;
        self.len += 1;
        Ok(())
    }

    /// The harmonics in insertion order.
    pub fn as_slice(&self) -> &[Harmonic] {
        &self.items[..self.len]
    }

    /// Number of harmonics.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True for a pure sinusoidal grid.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Total harmonic distortion \[%\] of the voltage these harmonics produce.
    pub fn thd_percent(&self) -> f64 {
        self.as_slice()
            .iter()
            .map(|h| h.percent * h.percent)
            .sum::<f64>()
            .sqrt()
    }
}

fn validate_harmonic(index: usize, h: &Harmonic) -> Result<(), PlantError> {
    if !(2..=50).contains(&h.order) {
        return Err(PlantError::Harmonic {
            index,
            field: "order",
            value: f64::from(h.order),
            range: "2..=50",
        });
    }
    if !(h.percent >= 0.0 && h.percent <= 20.0) {
        return Err(PlantError::Harmonic {
            index,
            field: "percent",
            value: h.percent,
            range: "[0, 20] %",
        });
    }
    if !h.phase_rad.is_finite() {
        return Err(PlantError::Harmonic {
            index,
            field: "phase_rad",
            value: h.phase_rad,
            range: "finite",
        });
    }
    Ok(())
}

/// The grid voltage source:
/// `v_s = sqrt2 * v_rms * scale * [cos(theta) + sum_k h_k cos(k theta + phi_k)]`
/// with `theta(0) = phase0_rad` and `d theta/dt = 2 pi f`, `f` starting at
/// `f_hz` (frequency steps keep `theta` continuous).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridParams {
    /// RMS value of the fundamental \[V\], 0..=1000. (The total rms is
    /// `v_rms * sqrt(1 + sum (percent/100)^2)`.)
    pub v_rms: f64,
    /// Initial grid frequency \[Hz\], 10..=200.
    pub f_hz: f64,
    /// Grid phase at t = 0 \[rad\]; 0 puts the plant at the voltage peak,
    /// as in the paper's eq. (1).
    pub phase0_rad: f64,
    /// Background harmonics.
    pub harmonics: Harmonics,
}

impl GridParams {
    /// Table 1: 230 V rms, 50 Hz, purely sinusoidal, starting at the peak.
    pub fn table1() -> Self {
        GridParams {
            v_rms: 230.0,
            f_hz: 50.0,
            phase0_rad: 0.0,
            harmonics: Harmonics::new(),
        }
    }

    /// Table 7: the lab grid measured before the experiments, 229.1 V rms
    /// with 0.3 % 3rd, 1.6 % 5th, 0.1 % 7th and 0.3 % 9th harmonic.
    ///
    /// The paper gives no harmonic phases; they are set to 0 (all harmonics
    /// peak together with the fundamental). The listed THD of 2.0 % includes
    /// orders the table omits; these four alone give 1.66 %.
    pub fn table7() -> Self {
        let mut harmonics = Harmonics::new();
        for (order, percent) in [(3, 0.3), (5, 1.6), (7, 0.1), (9, 0.3)] {
            // Capacity and ranges are static facts of this table.
            let pushed = harmonics.push(Harmonic {
                order,
                percent,
                phase_rad: 0.0,
            });
            debug_assert!(pushed.is_ok());
        }
        GridParams {
            v_rms: 229.1,
            f_hz: 50.0,
            phase0_rad: 0.0,
            harmonics,
        }
    }

    /// Peak of the fundamental, `sqrt2 * v_rms` \[V\].
    pub fn peak_v(&self) -> f64 {
        core::f64::consts::SQRT_2 * self.v_rms
    }

    /// Checks every field; the harmonics were checked on insertion but are
    /// re-checked because the struct's fields are public.
    pub fn validate(&self) -> Result<(), PlantError> {
        require(
            self.v_rms >= 0.0 && self.v_rms <= 1000.0,
            "grid.v_rms",
            self.v_rms,
            "[0, 1000] V",
        )?;
        require(
            self.f_hz >= 10.0 && self.f_hz <= 200.0,
            "grid.f_hz",
            self.f_hz,
            "[10, 200] Hz",
        )?;
        require(
            self.phase0_rad.is_finite(),
            "grid.phase0_rad",
            self.phase0_rad,
            "finite",
        )?;
        Harmonics::from_slice(self.harmonics.as_slice()).map(|_| ())
    }
}

impl Default for GridParams {
    fn default() -> Self {
        GridParams::table1()
    }
}

/// How the bridge is modelled.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Fidelity {
    /// Unipolar PWM against a symmetric triangular carrier at `f_sw_hz`: the
    /// bridge voltage is `q v_o` with `q` in {-1, 0, +1}, switching instants
    /// computed in closed form, the ODE integrated piecewise between them.
    #[default]
    Switched,
    /// Averaged bridge, `q = m`: no switching ripple.
    Averaged,
}

/// Everything that defines the power stage.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantParams {
    /// Line inductance Ls \[H\], (0, 1] with Ls >= 1e-5.
    pub ls_h: f64,
    /// Line (winding + switch) resistance Rs \[ohm\], [0, 10].
    pub rs_ohm: f64,
    /// DC-bus capacitance Co \[F\], [1e-6, 10].
    pub co_f: f64,
    /// Switching (carrier) frequency \[Hz\], [1e3, 1e5]. The sampling period
    /// is `1 / (2 f_sw)` (carrier peak and valley).
    pub f_sw_hz: f64,
    /// The grid source.
    pub grid: GridParams,
    /// Switched or averaged bridge.
    pub fidelity: Fidelity,
    /// Upper bound on one RK4 substep \[s\], [1e-8, 1e-3]. The plant may use
    /// smaller substeps: switching instants, events and diode commutations
    /// always split a substep, and stiff loads cap it further.
    pub max_substep_s: f64,
}

impl PlantParams {
    /// Table 1 of the paper, switched model, `max_substep_s` = one sampling
    /// period (50 us): one RK4 substep per segment of constant bridge state.
    /// Halving it changes the state after 0.1 s of open-loop PWM by < 1e-8
    /// (see `tests/convergence.rs`), and it keeps the averaged model near
    /// 1000x real time.
    pub fn table1() -> Self {
        let f_sw_hz = 10e3;
        PlantParams {
            ls_h: 8.2e-3,
            rs_ohm: 0.68,
            co_f: 1.1e-3,
            f_sw_hz,
            grid: GridParams::table1(),
            fidelity: Fidelity::Switched,
            max_substep_s: 0.5 / f_sw_hz,
        }
    }

    /// The sampling period `1 / (2 f_sw)` \[s\]: the normal `dt` of
    /// `vsc_plant::Plant::step`.
    pub fn sampling_period_s(&self) -> f64 {
        0.5 / self.f_sw_hz
    }

    /// Checks every field against its documented range.
    pub fn validate(&self) -> Result<(), PlantError> {
        require(
            self.ls_h >= 1e-5 && self.ls_h <= 1.0,
            "ls_h",
            self.ls_h,
            "[1e-5, 1] H",
        )?;
        require(
            self.rs_ohm >= 0.0 && self.rs_ohm <= 10.0,
            "rs_ohm",
            self.rs_ohm,
            "[0, 10] ohm",
        )?;
        require(
            self.co_f >= 1e-6 && self.co_f <= 10.0,
            "co_f",
            self.co_f,
            "[1e-6, 10] F",
        )?;
        require(
            self.f_sw_hz >= 1e3 && self.f_sw_hz <= 1e5,
            "f_sw_hz",
            self.f_sw_hz,
            "[1e3, 1e5] Hz",
        )?;
        require(
            self.max_substep_s >= 1e-8 && self.max_substep_s <= 1e-3,
            "max_substep_s",
            self.max_substep_s,
            "[1e-8, 1e-3] s",
        )?;
        self.grid.validate()
    }
}

impl Default for PlantParams {
    fn default() -> Self {
        PlantParams::table1()
    }
}
