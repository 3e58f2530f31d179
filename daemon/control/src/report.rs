//! The design report: every figure derived from the DC-bus design in force,
//! computed once.
//!
//! A [`DesignReport`] is made where a design is accepted (the configuration's
//! validation, a remote redesign) from the design and the [`Feasibility`]
//! it passed, and read by everything that shows the design: `vsc design`,
//! the `vsc sim` report, the daemon's `params` queryable and MCAP metadata.
//! Nothing else derives the gains' figures or %I3 of the design in force;
//! the [`analysis`] functions stay the maths a sweep or a capacitance
//! search applies to its candidate designs.

use thiserror::Error;

use crate::analysis::{self, AnalysisError};
use crate::controller::ControlError;
use crate::design::{self, Bandwidth, DcBusPlant, DesignError, DesignSpec, Margin, Table2Row};
use crate::feasibility::{self, Feasibility, Infeasible, LoopContext};
use crate::{DcBusDesign, Scheme};

/// The power step of the paper's Table 2 \[W\].
pub const TABLE2_STEP_W: f64 = 960.0;
/// The power step of the paper's ITAE comparison (eq. 32, Fig. 7) \[W\].
pub const ITAE_STEP_W: f64 = 1000.0;
/// The grid-voltage factors of the section 5 robustness check (V1 x 0.7,
/// x 1, x 1.3: the process gain moves with V1).
pub const ROBUSTNESS_V1_FACTORS: [f64; 3] = [0.7, 1.0, 1.3];

/// The %I3 a retune starts from when the design in force is the notch
/// scheme's (whose %I3 is 0 by design): the paper's 2 %.
pub const NOTCH_FALLBACK_I3_PERCENT: f64 = 2.0;

/// What a change of setpoint or targets asks the design for (a remote set,
/// a simulated scenario's `vo_ref_v` event).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Retune {
    /// The new Vo_ref \[V\] (the plant gain `V1 / (2 Vo_ref Co)` moves with
    /// it).
    pub vo_ref_v: f64,
    /// The scheme.
    pub scheme: Scheme,
    /// The %I3 target (ignored by the notch scheme).
    pub target_i3_percent: f64,
    /// The phase margin \[deg\].
    pub phase_margin_deg: f64,
}

/// Why a retune is refused.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum RetuneError {
    /// Section 4's procedure cannot make the design.
    #[error(transparent)]
    Design(#[from] DesignError),
    /// The design is outside what the controller accepts.
    #[error(transparent)]
    Invalid(#[from] ControlError),
    /// The design is not feasible where the loop runs, or trips on a
    /// full-load step.
    #[error(transparent)]
    Infeasible(#[from] Infeasible),
    /// Its figures cannot be computed.
    #[error(transparent)]
    Analysis(#[from] AnalysisError),
}

/// The open loop at one grid-voltage factor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Robustness {
    /// V1 over its design value.
    pub v1_factor: f64,
    /// Gain crossover \[Hz\].
    pub crossover_hz: f64,
    /// Phase margin \[deg\].
    pub phase_margin_deg: f64,
}

/// The figures of one accepted design (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DesignReport {
    /// The design: scheme, plant, Kp, Ti, Tf, beta or xi, omega_n, Q.
    pub design: DcBusDesign,
    /// What the design was judged feasible by, %I3 among them.
    pub feasibility: Feasibility,
    /// Largest bus deviation after a [`TABLE2_STEP_W`] step (eq. 30) \[V\].
    pub delta_vo_max_v: f64,
    /// ITAE after an [`ITAE_STEP_W`] step over the paper's 5 s (eq. 32)
    /// \[V s^2\].
    pub itae_v_s2: f64,
    /// Crossover and phase margin at [`ROBUSTNESS_V1_FACTORS`].
    pub robustness: [Robustness; 3],
}

impl DesignReport {
    /// The report of `design`, which passed `feasibility`.
    pub fn new(design: DcBusDesign, feasibility: Feasibility) -> Result<Self, AnalysisError> {
        let mut robustness = [Robustness {
            v1_factor: 1.0,
            crossover_hz: 0.0,
            phase_margin_deg: 0.0,
        }; 3];
        for (r, k) in robustness.iter_mut().zip(ROBUSTNESS_V1_FACTORS) {
            let m = analysis::margins(&design, k)?;
            *r = Robustness {
                v1_factor: k,
                crossover_hz: m.crossover_rad_s / crate::TAU,
                phase_margin_deg: m.phase_margin_deg,
            };
        }
        Ok(Self {
            design,
            feasibility,
            delta_vo_max_v: analysis::max_deviation(&design, TABLE2_STEP_W),
            itae_v_s2: analysis::itae(&design, ITAE_STEP_W),
            robustness,
        })
    }

    /// The design for `to` (section 4's procedure; for the notch scheme its
    /// crossover of least ITAE at the phase margin, with this design's Q if
    /// it is a notch design, else the default), checked as a whole and
    /// against the trips in `ctx` (a retune must not make the rig trip on
    /// a normal load step), with its report. The one redesign path: the
    /// daemon's remote sets and the simulation's setpoint events.
    pub fn retuned(&self, to: &Retune, ctx: &LoopContext) -> Result<DesignReport, RetuneError> {
        let plant = DcBusPlant {
            vo_ref: to.vo_ref_v,
            ..self.design.plant
        };
        let pm = to.phase_margin_deg;
        let d = if to.scheme == Scheme::Notch {
            // %I3 is 0 at any crossover when the notch is tuned.
            let q = self.notch_q().unwrap_or(crate::notch_design::Q_DEFAULT);
            crate::notch_design::best_crossover_hz(&plant, pm, q)
                .and_then(|f| crate::notch_design::design(&plant, pm, f, q))?
        } else {
            design::design(&DesignSpec {
                scheme: to.scheme,
                margin: Margin::PhaseMarginDeg(pm),
                bandwidth: Bandwidth::TargetI3Percent(to.target_i3_percent),
                plant,
            })?
        };
        crate::dc_bus::validate_design(&d)?;
        let feasible = feasibility::check_against_trips(&d, ctx)?;
        Ok(DesignReport::new(d, feasible)?)
    }

    /// The targets of this design, at `vo_ref_v`: what a retune that
    /// changes only the setpoint asks for (the notch scheme's %I3 target
    /// is [`NOTCH_FALLBACK_I3_PERCENT`], for a later switch to a scheme
    /// designed for a %I3).
    pub fn retune_at(&self, vo_ref_v: f64) -> Retune {
        Retune {
            vo_ref_v,
            scheme: self.design.scheme,
            target_i3_percent: if self.design.scheme == Scheme::Notch {
                NOTCH_FALLBACK_I3_PERCENT
            } else {
                self.i3_percent()
            },
            phase_margin_deg: self.design.phase_margin_deg,
        }
    }

    /// The scheme's label (`control.scheme`).
    pub fn label(&self) -> &'static str {
        self.design.scheme.name()
    }

    /// %I3 of the design (eq. 19).
    pub fn i3_percent(&self) -> f64 {
        self.feasibility.i3_percent
    }

    /// Natural frequency (the crossover for the notch scheme) \[Hz\].
    pub fn natural_freq_hz(&self) -> f64 {
        self.design.natural_freq_hz()
    }

    /// The design's row of the paper's Table 2.
    pub fn table2(&self) -> Table2Row {
        Table2Row::of(&self.design, self.delta_vo_max_v, self.i3_percent())
    }

    /// beta (improved scheme only).
    pub fn beta(&self) -> Option<f64> {
        (self.design.scheme == Scheme::Improved).then_some(self.design.beta)
    }

    /// xi (conventional scheme only).
    pub fn xi(&self) -> Option<f64> {
        (self.design.scheme == Scheme::Conventional).then_some(self.design.xi)
    }

    /// The notch's Q (notch scheme only).
    pub fn notch_q(&self) -> Option<f64> {
        (self.design.scheme == Scheme::Notch).then_some(self.design.notch_q)
    }

    /// The gains and their figures by the names the recordings and the
    /// `params` queryable use (a figure the scheme does not have is left
    /// out).
    pub fn figures(&self) -> impl Iterator<Item = (&'static str, f64)> + '_ {
        let d = &self.design;
        [
            ("kp_a_per_v", Some(d.kp)),
            ("ti_s", Some(d.ti)),
            ("tf_s", Some(d.tf)),
            ("f_n_hz", Some(self.natural_freq_hz())),
            ("phase_margin_deg", Some(d.phase_margin_deg)),
            ("beta", self.beta()),
            ("xi", self.xi()),
            ("notch_q", self.notch_q()),
            ("i3_percent", Some(self.i3_percent())),
            ("delta_vo_max_v", Some(self.delta_vo_max_v)),
            ("itae_v_s2", Some(self.itae_v_s2)),
            (
                "sampled_phase_margin_deg",
                Some(self.feasibility.sampled_phase_margin_deg),
            ),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k, v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::DcBusPlant;
    use crate::design::{Bandwidth, DesignSpec, Margin, design};
    use crate::feasibility::{self, LoopContext};

    fn plant() -> DcBusPlant {
        DcBusPlant {
            v1_peak: 230.0 * core::f64::consts::SQRT_2,
            vo_ref: 400.0,
            co: 1.1e-3,
            grid_freq_hz: 50.0,
        }
    }

    fn ctx() -> LoopContext {
        LoopContext {
            ts_s: 2.5e-4,
            delay_periods: 0,
            ip_limit_a: 40.0,
            current_bandwidth_hz: 1000.0,
            load_ohm: 400.0 * 400.0 / 960.0,
            vo_max_v: 450.0,
            vo_min_v: 300.0,
        }
    }

    fn report(scheme: Scheme) -> DesignReport {
        let d = design(&DesignSpec {
            scheme,
            margin: Margin::PhaseMarginDeg(45.0),
            bandwidth: Bandwidth::TargetI3Percent(2.0),
            plant: plant(),
        })
        .unwrap();
        let f = feasibility::check(&d, &ctx()).unwrap();
        DesignReport::new(d, f).unwrap()
    }

    #[test]
    fn the_report_holds_the_papers_table2_figures() {
        // Table 2 at Co = 1.1 mF, %I3 = 2 %, PM 45 deg: the paper's dV is
        // 23.1 V for the improved design, 43.2 V for the conventional one.
        for (scheme, dv) in [(Scheme::Improved, 23.1), (Scheme::Conventional, 43.2)] {
            let r = report(scheme);
            let row = r.table2();
            assert!((row.i3_percent - 2.0).abs() < 1e-6, "{scheme:?} {row:?}");
            assert!((row.delta_vo_max - dv).abs() < 0.1, "{scheme:?} {row:?}");
            // The design's own margin at V1 x 1.
            assert!((r.robustness[1].phase_margin_deg - 45.0).abs() < 1e-6);
            assert_eq!(r.label(), scheme.name());
        }
    }

    #[test]
    fn figures_name_only_what_the_scheme_has() {
        let r = report(Scheme::Improved);
        let keys: Vec<_> = r.figures().map(|(k, _)| k).collect();
        assert!(keys.contains(&"beta") && !keys.contains(&"xi") && !keys.contains(&"notch_q"));
        let kp = r.figures().find(|(k, _)| *k == "kp_a_per_v").unwrap().1;
        assert_eq!(kp, r.design.kp);
        let c = report(Scheme::Conventional);
        assert!(c.figures().any(|(k, _)| k == "xi"));
        assert!(!c.figures().any(|(k, _)| k == "beta"));
    }
}
