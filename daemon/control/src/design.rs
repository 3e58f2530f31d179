//! Design of the DC-bus voltage controller (paper section 3, eqs. 12-13, and
//! section 4, eqs. 22-27: the extended symmetrical optimum).
//!
//! Input: the DC-bus plant (V1, Vo_ref, Co, grid frequency), a stability margin
//! (phase margin, or beta / xi directly) and a bandwidth (omega_n directly, or a
//! target %I3, or a target |G_vl(j2ws)|). Output: beta or xi, omega_n, Kp, Ti, Tf.
//!
//! Invariants: [`design`] validates every input and returns a typed
//! [`DesignError`] naming the config key, the value and the accepted range;
//! a returned design is stable on its nominal plant. No allocation except the
//! range text of [`DesignError::Unreachable`] on the error path; no I/O.

use crate::analysis::{self, Complex};
use thiserror::Error;

pub use crate::dc_bus::{DcBusDesign, DcBusPlant, Scheme};

/// The stability margin the design starts from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Margin {
    /// Phase margin \[deg\]: gives beta by eq. 23 (improved) or xi (conventional).
    PhaseMarginDeg(f64),
    /// beta of the extended SO directly (improved scheme only), > 1.
    Beta(f64),
    /// Damping ratio xi directly (conventional scheme only), > 0.
    Xi(f64),
}

/// How the bandwidth omega_n is chosen (step 2 of the design procedure).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Bandwidth {
    /// omega_n = 2 pi f_n given directly \[Hz\].
    NaturalFreqHz(f64),
    /// The omega_n whose %I3 = 50 |G_vl(j2ws)| equals this \[%\] (eq. 19).
    TargetI3Percent(f64),
    /// The omega_n whose |G_vl(j2ws)| equals this (dimensionless, < 1).
    TargetG2ws(f64),
}

/// Everything the design procedure needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DesignSpec {
    /// Scheme to design.
    pub scheme: Scheme,
    /// Stability margin.
    pub margin: Margin,
    /// Bandwidth choice.
    pub bandwidth: Bandwidth,
    /// DC-bus plant.
    pub plant: DcBusPlant,
}

/// Why a design could not be made. Every variant names the quantity, the
/// value and the accepted range, so a config error can be reported as is.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum DesignError {
    /// A parameter is outside its accepted range.
    #[error("{name} = {value} is out of range: accepted {range}")]
    OutOfRange {
        /// Parameter name (as in the config file).
        name: &'static str,
        /// The value given.
        value: f64,
        /// Human-readable accepted range.
        range: &'static str,
    },
    /// No omega_n reaches the target %I3 / |G_vl(j2ws)|.
    #[error("target {name} = {value} cannot be reached by any bandwidth: accepted {range}")]
    Unreachable {
        /// Target name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// Accepted range, computed for this plant and margin.
        range: String,
    },
    /// The margin variant does not fit the scheme (Beta with conventional, Xi with improved).
    #[error("{margin} does not apply to the {scheme} scheme")]
    MarginScheme {
        /// Margin kind given.
        margin: &'static str,
        /// Scheme.
        scheme: &'static str,
    },
}

/// Highest damping ratio accepted for the conventional scheme.
pub const XI_MAX: f64 = 10.0;

/// Points of the omega_n grid on which the reachable |G_vl(j2ws)| is scanned.
const BANDWIDTH_GRID: usize = 600;

/// Lowest omega_n of that grid, as a fraction of 2 omega_s.
const BANDWIDTH_GRID_LOW: f64 = 1e-6;

/// beta of the extended SO for a phase margin \[deg\], eq. 23 inverted:
/// `sqrt(beta) = tan(theta) + sqrt(tan^2(theta) + 1)`. No range check
/// (NaN or <= 1 outside (0, 90) deg); [`design`] validates.
pub fn beta_from_phase_margin(deg: f64) -> f64 {
    let t = deg.to_radians().tan();
    let sb = t + (t * t + 1.0).sqrt();
    sb * sb
}

/// Phase margin \[deg\] of the extended SO for a beta, eq. 23.
pub fn phase_margin_from_beta(beta: f64) -> f64 {
    ((beta - 1.0) / (2.0 * beta.sqrt())).atan().to_degrees()
}

/// Damping ratio of the conventional loop for a phase margin \[deg\].
///
/// The open loop of Fig. 3 is `omega_n^2 (1 + 2 xi s/omega_n) / s^2`; its
/// crossover `x = w/omega_n` satisfies `x^2 = 2 xi^2 + sqrt(4 xi^4 + 1)` and
/// `PM = atan(2 xi x)`. Eliminating x gives the closed form
/// `xi = sin(PM) / (2 sqrt(cos(PM)))` (checked against the forward relation
/// [`phase_margin_from_xi`] in the tests).
pub fn xi_from_phase_margin(deg: f64) -> f64 {
    let th = deg.to_radians();
    th.sin() / (2.0 * th.cos().sqrt())
}

/// Phase margin \[deg\] of the conventional loop for a damping ratio.
pub fn phase_margin_from_xi(xi: f64) -> f64 {
    let x = (2.0 * xi * xi + (4.0 * xi.powi(4) + 1.0).sqrt()).sqrt();
    (2.0 * xi * x).atan().to_degrees()
}

/// The normalised closed-loop shape of a design: eq. 11 or eq. 26.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LoopShape {
    /// Conventional second order with damping ratio xi.
    Conventional {
        /// Damping ratio.
        xi: f64,
    },
    /// Extended SO third order with beta.
    Improved {
        /// beta of eq. 22.
        beta: f64,
    },
}

impl LoopShape {
    /// `G_vl(j x omega_n)`, x = w / omega_n.
    pub fn g_vl(self, x: f64) -> Complex {
        match self {
            Self::Conventional { xi } => analysis::g_vl_conventional(xi, x),
            Self::Improved { beta } => analysis::g_vl_improved(beta, x),
        }
    }

    /// Phase margin \[deg\] of this shape.
    pub fn phase_margin_deg(self) -> f64 {
        match self {
            Self::Conventional { xi } => phase_margin_from_xi(xi),
            Self::Improved { beta } => phase_margin_from_beta(beta),
        }
    }

    /// Gains for this shape at `omega_n` on `plant` (eqs. 12-13, 22, 27).
    pub fn gains(self, plant: DcBusPlant, omega_n: f64) -> DcBusDesign {
        let inv_gain = 2.0 * plant.vo_ref * plant.co / plant.v1_peak;
        match self {
            Self::Conventional { xi } => DcBusDesign {
                scheme: Scheme::Conventional,
                plant,
                phase_margin_deg: phase_margin_from_xi(xi),
                beta: f64::NAN,
                xi,
                omega_n,
                kp: 2.0 * xi * omega_n * inv_gain,
                ti: 2.0 * xi / omega_n,
                tf: 0.0,
                notch_q: f64::NAN,
            },
            Self::Improved { beta } => {
                let sb = beta.sqrt();
                let tf = 1.0 / (sb * omega_n);
                DcBusDesign {
                    scheme: Scheme::Improved,
                    plant,
                    phase_margin_deg: phase_margin_from_beta(beta),
                    beta,
                    xi: f64::NAN,
                    omega_n,
                    kp: inv_gain / (sb * tf),
                    ti: beta * tf,
                    notch_q: f64::NAN,
                    tf,
                }
            }
        }
    }

    /// `|G_vl(j 2 omega_s)|` when the loop is designed at `omega_n`.
    fn g2ws(self, omega_s: f64, omega_n: f64) -> f64 {
        self.g_vl(2.0 * omega_s / omega_n).norm()
    }

    /// Supremum of `|G_vl(j 2 omega_s)|` over the accepted bandwidths
    /// `0 < omega_n < 2 omega_s`, on the scan grid used by [`design`].
    pub fn reachable_g2ws(self, omega_s: f64) -> f64 {
        (0..BANDWIDTH_GRID)
            .map(|k| self.g2ws(omega_s, grid_omega_n(omega_s, k)))
            .fold(0.0, f64::max)
    }

    /// The lowest omega_n in (0, 2 omega_s) with `|G_vl(j 2 omega_s)| = target`,
    /// or `Err(sup)` when the target is outside `(0, sup)`.
    fn solve_omega_n(self, omega_s: f64, target: f64) -> Result<f64, f64> {
        let sup = self.reachable_g2ws(omega_s);
        if !(target > 0.0 && target < sup) {
            return Err(sup);
        }
        // The first grid point at or above the target brackets the crossing
        // (|G_vl(j2ws)| -> 0 as omega_n -> 0), so no monotonicity is assumed.
        let mut lo = 0.0;
        let mut hi = 2.0 * omega_s;
        for k in 0..BANDWIDTH_GRID {
            let w = grid_omega_n(omega_s, k);
            if self.g2ws(omega_s, w) >= target {
                hi = w;
                break;
            }
            lo = w;
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if self.g2ws(omega_s, mid) >= target {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }
}

/// k-th omega_n of the log-spaced scan grid, the last one just below 2 omega_s.
fn grid_omega_n(omega_s: f64, k: usize) -> f64 {
    let top = 2.0 * omega_s * (1.0 - 1e-12);
    let frac = k as f64 / (BANDWIDTH_GRID - 1) as f64;
    top * BANDWIDTH_GRID_LOW.powf(1.0 - frac)
}

fn out_of_range(name: &'static str, value: f64, range: &'static str) -> DesignError {
    DesignError::OutOfRange { name, value, range }
}

fn validate_plant(p: &DcBusPlant) -> Result<(), DesignError> {
    if !(p.co > 0.0 && p.co.is_finite()) {
        return Err(out_of_range("plant.co_f", p.co, "> 0 F, finite"));
    }
    if !(p.v1_peak > 0.0 && p.v1_peak.is_finite()) {
        return Err(out_of_range(
            "plant.grid_rms_v",
            p.v1_peak / core::f64::consts::SQRT_2,
            "> 0 V, finite",
        ));
    }
    if !(p.grid_freq_hz > 0.0 && p.grid_freq_hz.is_finite()) {
        return Err(out_of_range(
            "plant.grid_freq_hz",
            p.grid_freq_hz,
            "> 0 Hz, finite",
        ));
    }
    if !(p.vo_ref > p.v1_peak && p.vo_ref.is_finite()) {
        return Err(out_of_range(
            "control.vo_ref_v",
            p.vo_ref,
            "vo_ref must be above the grid peak sqrt(2) * plant.grid_rms_v",
        ));
    }
    Ok(())
}

fn shape_of(scheme: Scheme, margin: Margin) -> Result<LoopShape, DesignError> {
    match (scheme, margin) {
        (_, Margin::PhaseMarginDeg(d)) if !(d > 0.0 && d < 90.0) => {
            Err(out_of_range("control.phase_margin_deg", d, "(0, 90) deg"))
        }
        (Scheme::Improved, Margin::PhaseMarginDeg(d)) => Ok(LoopShape::Improved {
            beta: beta_from_phase_margin(d),
        }),
        (Scheme::Conventional, Margin::PhaseMarginDeg(d)) => {
            let xi = xi_from_phase_margin(d);
            if xi > XI_MAX {
                Err(out_of_range(
                    "control.phase_margin_deg",
                    d,
                    "(0, 89.856] deg for the conventional scheme (xi <= 10)",
                ))
            } else {
                Ok(LoopShape::Conventional { xi })
            }
        }
        (Scheme::Improved, Margin::Beta(beta)) => {
            if beta > 1.0 && beta.is_finite() {
                Ok(LoopShape::Improved { beta })
            } else {
                Err(out_of_range("control.beta", beta, "> 1, finite"))
            }
        }
        (Scheme::Conventional, Margin::Xi(xi)) => {
            if xi > 0.0 && xi <= XI_MAX {
                Ok(LoopShape::Conventional { xi })
            } else {
                Err(out_of_range("control.xi", xi, "(0, 10]"))
            }
        }
        (Scheme::Conventional, Margin::Beta(_)) => Err(DesignError::MarginScheme {
            margin: "control.beta",
            scheme: "conventional",
        }),
        (Scheme::Improved, Margin::Xi(_)) => Err(DesignError::MarginScheme {
            margin: "control.xi",
            scheme: "improved",
        }),
        // design() takes the notch scheme to design_notch first.
        (Scheme::Notch, _) => Err(DesignError::MarginScheme {
            margin: "a normalised loop shape",
            scheme: "notch",
        }),
    }
}

/// Design the DC-bus voltage controller (paper section 4 procedure):
///
/// 1. beta (eq. 23) or xi from the margin;
/// 2. omega_n from the bandwidth choice (eq. 26 or eq. 11 solved for the
///    target |G_vl(j2ws)|);
/// 3. Tf from eq. 27;
/// 4. Kp, Ti from eq. 22 (improved) or eqs. 12-13 (conventional).
///
/// The notch scheme has its own procedure ([`crate::notch_design::design`],
/// with [`crate::notch_design::Q_DEFAULT`] here): the phase margin and the
/// crossover `control.natural_freq_hz` (a %I3 or |G_vl(j2ws)| target does
/// not apply: both are 0 at any crossover when the notch is tuned).
pub fn design(spec: &DesignSpec) -> Result<DcBusDesign, DesignError> {
    let plant = spec.plant;
    validate_plant(&plant)?;
    if spec.scheme == Scheme::Notch {
        return design_notch(spec, crate::notch_design::Q_DEFAULT);
    }
    let shape = shape_of(spec.scheme, spec.margin)?;
    let ws = analysis::omega_s(&plant);
    let omega_n = match spec.bandwidth {
        Bandwidth::NaturalFreqHz(f) => {
            if f > 0.0 && f < 2.0 * plant.grid_freq_hz {
                crate::TAU * f
            } else {
                return Err(out_of_range(
                    "control.natural_freq_hz",
                    f,
                    "(0, 2 * plant.grid_freq_hz) Hz",
                ));
            }
        }
        Bandwidth::TargetI3Percent(pct) => {
            shape
                .solve_omega_n(ws, pct / 50.0)
                .map_err(|sup| DesignError::Unreachable {
                    name: "control.target_i3_percent",
                    value: pct,
                    range: format!(
                        "(0, {:.4}) % for this plant and margin (natural frequency below 2 x grid frequency)",
                        50.0 * sup
                    ),
                })?
        }
        Bandwidth::TargetG2ws(g) => {
            shape
                .solve_omega_n(ws, g)
                .map_err(|sup| DesignError::Unreachable {
                    name: "control.target_g2ws",
                    value: g,
                    range: format!(
                        "(0, {sup:.6}) for this plant and margin (natural frequency below 2 x grid frequency)"
                    ),
                })?
        }
    };
    Ok(shape.gains(plant, omega_n))
}

/// The notch scheme's design from a [`DesignSpec`] with notch quality `q`:
/// the margin must be a phase margin and the bandwidth the crossover.
pub fn design_notch(spec: &DesignSpec, q: f64) -> Result<DcBusDesign, DesignError> {
    validate_plant(&spec.plant)?;
    let pm = match spec.margin {
        Margin::PhaseMarginDeg(d) => d,
        Margin::Beta(_) => {
            return Err(DesignError::MarginScheme {
                margin: "control.beta",
                scheme: "notch",
            });
        }
        Margin::Xi(_) => {
            return Err(DesignError::MarginScheme {
                margin: "control.xi",
                scheme: "notch",
            });
        }
    };
    match spec.bandwidth {
        Bandwidth::NaturalFreqHz(f) => crate::notch_design::design(&spec.plant, pm, f, q),
        Bandwidth::TargetI3Percent(_) => Err(DesignError::MarginScheme {
            margin: "control.target_i3_percent (0 at any crossover when the notch is tuned: give control.natural_freq_hz, the crossover)",
            scheme: "notch",
        }),
        Bandwidth::TargetG2ws(_) => Err(DesignError::MarginScheme {
            margin: "control.target_g2ws (0 at any crossover when the notch is tuned: give control.natural_freq_hz, the crossover)",
            scheme: "notch",
        }),
    }
}

/// One row of the paper's Table 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Table2Row {
    /// Natural frequency omega_n \[rad/s\].
    pub omega_n: f64,
    /// Bus capacitance Co \[F\].
    pub co: f64,
    /// Maximum bus-voltage deviation after the power step \[V\] (eq. 30).
    pub delta_vo_max: f64,
    /// Third harmonic of the line current \[%\] (eq. 19).
    pub i3_percent: f64,
}

impl Table2Row {
    /// The row of `design` with its deviation \[V\] and %I3.
    pub fn of(design: &DcBusDesign, delta_vo_max: f64, i3_percent: f64) -> Self {
        Self {
            omega_n: design.omega_n,
            co: design.plant.co,
            delta_vo_max,
            i3_percent,
        }
    }
}

impl DcBusDesign {
    /// Natural frequency f_n = omega_n / 2 pi \[Hz\].
    pub fn natural_freq_hz(&self) -> f64 {
        self.omega_n / crate::TAU
    }

    /// The normalised loop shape (xi or beta) of this design; the notch
    /// scheme has none (`None`): see [`crate::notch_design`].
    pub fn loop_shape(&self) -> Option<LoopShape> {
        match self.scheme {
            Scheme::Conventional => Some(LoopShape::Conventional { xi: self.xi }),
            Scheme::Improved => Some(LoopShape::Improved { beta: self.beta }),
            Scheme::Notch => None,
        }
    }

    /// The normalised loop shape (xi or beta) of this design.
    ///
    /// # Panics
    /// For the notch scheme, which has no normalised shape (use
    /// [`DcBusDesign::loop_shape`]).
    pub fn shape(&self) -> LoopShape {
        self.loop_shape()
            .expect("the notch scheme has no normalised loop shape")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant() -> DcBusPlant {
        DcBusPlant {
            v1_peak: 230.0 * core::f64::consts::SQRT_2,
            vo_ref: 400.0,
            co: 1.1e-3,
            grid_freq_hz: 50.0,
        }
    }

    fn spec(scheme: Scheme, margin: Margin, bandwidth: Bandwidth) -> DesignSpec {
        DesignSpec {
            scheme,
            margin,
            bandwidth,
            plant: plant(),
        }
    }

    #[test]
    fn beta_and_phase_margin_are_inverse() {
        for deg in [10.0, 36.87, 45.0, 53.13, 60.0, 80.0] {
            let b = beta_from_phase_margin(deg);
            assert!((phase_margin_from_beta(b) - deg).abs() < 1e-10, "{deg}");
        }
        // Paper: beta from 4 to 16 spans 36.87 to 61.93 deg.
        assert!((phase_margin_from_beta(4.0) - 36.869_897_645_844).abs() < 1e-9);
    }

    #[test]
    fn xi_closed_form_inverts_the_crossover_relation() {
        for deg in [5.0, 30.0, 45.0, 60.0, 75.0, 89.0] {
            let xi = xi_from_phase_margin(deg);
            assert!((phase_margin_from_xi(xi) - deg).abs() < 1e-9, "{deg}");
        }
        // The upper bound quoted (rounded down) in the error text.
        let top = phase_margin_from_xi(XI_MAX);
        assert!((89.856..89.857).contains(&top), "{top}");
    }

    #[test]
    fn improved_gains_follow_eq_22_and_27() {
        let d = design(&spec(
            Scheme::Improved,
            Margin::Beta(9.0),
            Bandwidth::NaturalFreqHz(10.0),
        ))
        .unwrap();
        let wn = crate::TAU * 10.0;
        assert!((d.tf - 1.0 / (3.0 * wn)).abs() < 1e-15);
        assert!((d.ti - 9.0 * d.tf).abs() < 1e-15);
        let k = analysis::process_gain(&d.plant);
        // Open-loop crossover at omega_o = omega_n (eq. 27).
        let l = analysis::open_loop(&d, 1.0, wn).norm();
        assert!((l - 1.0).abs() < 1e-12, "{l}");
        assert!((d.kp * k - wn).abs() < 1e-9);
    }

    #[test]
    fn designed_closed_loop_matches_normalised_shape() {
        for scheme in [Scheme::Conventional, Scheme::Improved] {
            let d = design(&spec(
                scheme,
                Margin::PhaseMarginDeg(45.0),
                Bandwidth::NaturalFreqHz(7.0),
            ))
            .unwrap();
            let cl = analysis::ClosedLoop::new(&d, 1.0).unwrap();
            for x in [0.01, 0.3, 1.0, 2.0, 20.0] {
                let a = cl.response(x * d.omega_n);
                let b = d.shape().g_vl(x);
                assert!(
                    (a - b).norm() < 1e-12 * b.norm().max(1e-6),
                    "{scheme:?} {x}"
                );
            }
        }
    }

    #[test]
    fn target_solution_hits_target() {
        let d = design(&spec(
            Scheme::Improved,
            Margin::PhaseMarginDeg(45.0),
            Bandwidth::TargetG2ws(0.04),
        ))
        .unwrap();
        let g = analysis::g2ws(&d).unwrap().norm();
        assert!((g - 0.04).abs() < 1e-12, "{g}");
    }
}
