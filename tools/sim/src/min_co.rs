//! The designer's question: the smallest DC-bus capacitance Co, per
//! scheme, whose bus-voltage deviation after a power step stays within
//! `dv_max_v` and whose line current's third harmonic stays within
//! `i3_max_percent` (`vsc design --min-co`).
//!
//! Two stages:
//!
//! 1. **Analytic** (the paper's linear model): the bandwidth comes from
//!    the %I3 limit by eq. 19 for the conventional and improved schemes
//!    (their %I3 does not depend on Co, section 3); the notch scheme's %I3
//!    is 0 at any crossover when tuned, so it takes its crossover of least
//!    ITAE ([`vsc_control::notch_design::best_crossover_hz`]). At a fixed
//!    bandwidth and loop shape the gains scale with Co and `e_v` with
//!    `1/Co` (eqs. 14, 29-31), so `Co_min = Co_ref dV(Co_ref) / dV_max`
//!    exactly. The paper's point B is such an answer: the improved scheme
//!    at 12.93 Hz allows 589 uF for the conventional scheme's 45 V at 1 kW.
//! 2. **Simulated** (the averaged plant with the real cascade: PLL,
//!    current loop, 4 kHz DC-bus loop): the bandwidth is lowered by
//!    bisection until the simulated %I3 meets the limit (the current loop
//!    and the PLL add a little %I3 the linear model does not have, Table 3:
//!    2.07 % for 2 %), then Co is found by bisection to 0.25 % on the
//!    simulated dV (the larger of connect and disconnect), starting from the
//!    analytic answer; if %I3 misses there (it moves a little with Co, via
//!    the ripple), the bandwidth drops by 2 % and Co is searched again. The
//!    answer is the simulated one; both are reported.
//!
//! Not for the RT path (offline, allocates).

use vsc_config::{Action, Event, ModelKind, SimConfig};
use vsc_control::design::{self, Bandwidth, DcBusDesign, DesignSpec, Margin, Scheme};
use vsc_control::{analysis, notch_design};
use vsc_plant::Fidelity;

use crate::runner::{RunOptions, SimError};

/// What `--min-co` asks.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MinCoSpec {
    /// Largest accepted bus-voltage deviation after the step \[V\].
    pub dv_max_v: f64,
    /// Largest accepted %I3 of the line current at full load \[%\].
    pub i3_max_percent: f64,
    /// Phase margin of every scheme's design \[deg\].
    pub pm_deg: f64,
    /// Power step (connect, then disconnect) \[W\].
    pub step_w: f64,
}

/// Why no answer.
#[derive(Debug, thiserror::Error)]
pub enum MinCoError {
    /// An input is out of range.
    #[error("{name} = {value} is out of range: accepted {range}")]
    OutOfRange {
        /// Option name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// Accepted range.
        range: &'static str,
    },
    /// The design procedure refused.
    #[error(transparent)]
    Design(#[from] vsc_control::DesignError),
    /// The analysis refused.
    #[error(transparent)]
    Analysis(#[from] vsc_control::analysis::AnalysisError),
    /// A simulation failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The simulated limits cannot be met in the search range.
    #[error("{scheme}: {what}")]
    Infeasible {
        /// Scheme.
        scheme: &'static str,
        /// What could not be met.
        what: String,
    },
}

/// The simulated figures of one configuration.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Simulated {
    /// Largest deviation of connect and disconnect \[V\].
    pub dv_v: f64,
    /// %I3 at full load.
    pub i3_percent: f64,
}

/// One scheme's answer.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MinCoAnswer {
    /// Scheme name.
    pub scheme: &'static str,
    /// Bandwidth of the analytic answer: omega_n / 2 pi (crossover for the
    /// notch) \[Hz\].
    pub analytic_freq_hz: f64,
    /// Analytic smallest Co \[F\].
    pub analytic_co_f: f64,
    /// Analytic %I3 (eq. 19) at that bandwidth.
    pub analytic_i3_percent: f64,
    /// Bandwidth of the answer (after the simulated %I3 check) \[Hz\].
    pub freq_hz: f64,
    /// The answer: the smallest Co whose simulation meets both limits \[F\].
    pub co_f: f64,
    /// The simulation at `co_f`.
    pub at_co: Simulated,
    /// The simulation at 0.95 `co_f` (must break a limit).
    pub at_95_percent: Simulated,
    /// `dv_max_v - at_co.dv_v` \[V\].
    pub dv_margin_v: f64,
    /// `i3_max_percent - at_co.i3_percent` \[percentage points\].
    pub i3_margin_pp: f64,
    /// Simulations run for this answer.
    pub simulations: usize,
    /// The configuration to use (TOML), with the paper's sequence at the
    /// step as its scenario.
    pub config_toml: String,
}

/// The configuration `base` with `scheme` designed at `freq_hz` and `pm_deg`
/// on a bus of `co_f` (the notch with its default Q), and the paper's
/// sequence at `step_w` as its scenario (averaged model).
pub fn variant(
    base: &SimConfig,
    scheme: Scheme,
    pm_deg: f64,
    freq_hz: f64,
    co_f: f64,
    step_w: f64,
) -> Result<SimConfig, MinCoError> {
    let mut cfg = base.clone();
    let mut plant = base.design.plant;
    plant.co = co_f;
    let d = design_at(scheme, pm_deg, freq_hz, plant)?;
    cfg.design = d;
    cfg.design_spec = DesignSpec {
        scheme,
        margin: Margin::PhaseMarginDeg(pm_deg),
        bandwidth: Bandwidth::NaturalFreqHz(freq_hz),
        plant,
    };
    cfg.controller.dc_bus = d;
    cfg.plant.co_f = co_f;
    cfg.plant.fidelity = Fidelity::Averaged;
    let vo = cfg.controller.vo_ref_v;
    let sc = cfg.scenario.get_or_insert_with(|| vsc_config::Scenario {
        model: ModelKind::Averaged,
        duration_s: 2.4,
        vo_init_v: plant.v1_peak,
        analysis_window_s: [1.2, 1.6],
        events: Vec::new(),
        sensing: vsc_config::Sensing::Ideal,
    });
    sc.model = ModelKind::Averaged;
    sc.duration_s = 2.4;
    sc.analysis_window_s = [1.2, 1.6];
    sc.events = vec![
        Event {
            t_s: 0.8,
            action: Action::LoadResistor(vo * vo / step_w),
        },
        Event {
            t_s: 1.6,
            action: Action::LoadOpen,
        },
    ];
    cfg.name = format!("min-co-{}", scheme.name());
    Ok(cfg)
}

fn design_at(
    scheme: Scheme,
    pm_deg: f64,
    freq_hz: f64,
    plant: vsc_control::DcBusPlant,
) -> Result<DcBusDesign, MinCoError> {
    Ok(match scheme {
        Scheme::Notch => notch_design::design(&plant, pm_deg, freq_hz, notch_design::Q_DEFAULT)?,
        Scheme::Conventional | Scheme::Improved => design::design(&DesignSpec {
            scheme,
            margin: Margin::PhaseMarginDeg(pm_deg),
            bandwidth: Bandwidth::NaturalFreqHz(freq_hz),
            plant,
        })?,
    })
}

/// Runs a variant and returns its dV and %I3.
pub fn simulate(cfg: &SimConfig) -> Result<Simulated, MinCoError> {
    let (r, _) = crate::run_with(
        cfg,
        &RunOptions {
            record_waveforms: false,
        },
    )?;
    let dv = [r.connect, r.disconnect]
        .iter()
        .flatten()
        .map(|m| m.deviation_v)
        .fold(f64::NAN, f64::max);
    Ok(Simulated {
        dv_v: dv,
        i3_percent: r.harmonics.i3_percent,
    })
}

fn meets(s: &Simulated, spec: &MinCoSpec) -> bool {
    s.dv_v <= spec.dv_max_v && s.i3_percent <= spec.i3_max_percent
}

/// The analytic bandwidth \[Hz\] of `scheme` for the %I3 limit (the
/// notch: its crossover of least ITAE).
pub fn analytic_freq_hz(
    base: &SimConfig,
    scheme: Scheme,
    spec: &MinCoSpec,
) -> Result<f64, MinCoError> {
    let plant = base.design.plant;
    Ok(match scheme {
        Scheme::Notch => {
            notch_design::best_crossover_hz(&plant, spec.pm_deg, notch_design::Q_DEFAULT)?
        }
        Scheme::Conventional | Scheme::Improved => design::design(&DesignSpec {
            scheme,
            margin: Margin::PhaseMarginDeg(spec.pm_deg),
            bandwidth: Bandwidth::TargetI3Percent(spec.i3_max_percent),
            plant,
        })?
        .natural_freq_hz(),
    })
}

/// Analytic answer: (bandwidth \[Hz\], Co \[F\], %I3) by the 1/Co scaling
/// of the deviation at a fixed bandwidth.
pub fn analytic(
    base: &SimConfig,
    scheme: Scheme,
    spec: &MinCoSpec,
) -> Result<(f64, f64, f64), MinCoError> {
    let f = analytic_freq_hz(base, scheme, spec)?;
    let plant = base.design.plant;
    let d = design_at(scheme, spec.pm_deg, f, plant)?;
    let dv = analysis::max_deviation(&d, spec.step_w);
    if !dv.is_finite() {
        return Err(MinCoError::Infeasible {
            scheme: scheme.name(),
            what: format!("no finite deviation at {f:.3} Hz"),
        });
    }
    Ok((f, plant.co * dv / spec.dv_max_v, analysis::i3_percent(&d)?))
}

fn check_spec(spec: &MinCoSpec) -> Result<(), MinCoError> {
    let bad = |name, value, range| Err(MinCoError::OutOfRange { name, value, range });
    if !(spec.dv_max_v > 0.0 && spec.dv_max_v.is_finite()) {
        return bad("--dv-max", spec.dv_max_v, "> 0 V, finite");
    }
    if !(spec.i3_max_percent > 0.0 && spec.i3_max_percent < 50.0) {
        return bad("--i3-max", spec.i3_max_percent, "(0, 50) %");
    }
    if !(spec.pm_deg > 0.0 && spec.pm_deg < 90.0) {
        return bad("--pm", spec.pm_deg, "(0, 90) deg");
    }
    if !(spec.step_w > 0.0 && spec.step_w <= 1e5) {
        return bad("--step", spec.step_w, "(0, 100000] W");
    }
    Ok(())
}

/// The answer for one scheme (see the module documentation).
pub fn min_co(
    base: &SimConfig,
    scheme: Scheme,
    spec: &MinCoSpec,
) -> Result<MinCoAnswer, MinCoError> {
    check_spec(spec)?;
    let (fa, coa, i3a) = analytic(base, scheme, spec)?;
    let mut sims = 0usize;
    let mut sim = |f: f64, co: f64| -> Result<Simulated, MinCoError> {
        sims += 1;
        simulate(&variant(base, scheme, spec.pm_deg, f, co, spec.step_w)?)
    };
    // Bandwidth: the simulated %I3 at the analytic Co must meet the limit
    // (only the conventional and improved schemes' %I3 depends on it).
    let mut f = fa;
    let s0 = sim(f, coa)?;
    if s0.i3_percent > spec.i3_max_percent {
        if scheme == Scheme::Notch {
            return Err(MinCoError::Infeasible {
                scheme: scheme.name(),
                what: format!(
                    "simulated %I3 {:.3} above {} at its crossover {f:.2} Hz",
                    s0.i3_percent, spec.i3_max_percent
                ),
            });
        }
        let (mut lo, mut hi) = (0.5 * fa, fa);
        if sim(lo, coa)?.i3_percent > spec.i3_max_percent {
            return Err(MinCoError::Infeasible {
                scheme: scheme.name(),
                what: format!(
                    "simulated %I3 above {} even at {lo:.2} Hz",
                    spec.i3_max_percent
                ),
            });
        }
        for _ in 0..10 {
            let mid = 0.5 * (lo + hi);
            if sim(mid, coa)?.i3_percent <= spec.i3_max_percent {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        f = lo;
    }
    // Co: bracket [lo too large a dV, hi within it], bisect to 0.25 % on
    // the deviation alone (monotonic in Co), then check %I3 at the answer:
    // it moves a little with Co (the ripple), so a miss lowers the
    // bandwidth by 2 % and searches again.
    let dv_ok = |s: &Simulated| s.dv_v <= spec.dv_max_v;
    let mut hi = coa;
    let mut tries = 0;
    let at_co = loop {
        let mut lo = 0.8 * hi;
        hi *= 1.25;
        let mut grow = 0;
        while !dv_ok(&sim(f, hi)?) {
            lo = hi;
            hi *= 1.25;
            grow += 1;
            if grow > 8 {
                return Err(MinCoError::Infeasible {
                    scheme: scheme.name(),
                    what: format!("dV above {} V up to Co = {:.3} mF", spec.dv_max_v, hi * 1e3),
                });
            }
        }
        while dv_ok(&sim(f, lo)?) {
            hi = lo;
            lo *= 0.8;
        }
        while hi / lo > 1.0025 {
            let mid = (lo * hi).sqrt();
            if dv_ok(&sim(f, mid)?) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let s = sim(f, hi)?;
        if meets(&s, spec) {
            break s;
        }
        tries += 1;
        if scheme == Scheme::Notch || tries > 10 {
            return Err(MinCoError::Infeasible {
                scheme: scheme.name(),
                what: format!(
                    "simulated %I3 {:.3} above {} at {f:.2} Hz, Co = {:.3} mF",
                    s.i3_percent,
                    spec.i3_max_percent,
                    hi * 1e3
                ),
            });
        }
        f *= 0.98;
    };
    let at_95 = sim(f, 0.95 * hi)?;
    let cfg = variant(base, scheme, spec.pm_deg, f, hi, spec.step_w)?;
    Ok(MinCoAnswer {
        scheme: scheme.name(),
        analytic_freq_hz: fa,
        analytic_co_f: coa,
        analytic_i3_percent: i3a,
        freq_hz: f,
        co_f: hi,
        at_co,
        at_95_percent: at_95,
        dv_margin_v: spec.dv_max_v - at_co.dv_v,
        i3_margin_pp: spec.i3_max_percent - at_co.i3_percent,
        simulations: sims,
        config_toml: config_toml(&cfg, spec),
    })
}

/// The configuration file of an answer: the keys that differ from the
/// paper's Table 1 defaults are written out, every other key keeps its
/// documented default (config/README.md).
pub fn config_toml(cfg: &SimConfig, spec: &MinCoSpec) -> String {
    let d = &cfg.design;
    let p = &cfg.plant;
    let c = &cfg.controller;
    let notch_q = if d.scheme == Scheme::Notch {
        format!("notch_q = {}\n", d.notch_q)
    } else {
        String::new()
    };
    format!(
        "# vsc design --min-co --dv-max {dv} --i3-max {i3} --pm {pm} --step {step}: {scheme} scheme\n\
         # the smallest Co whose simulated deviation and %I3 meet the limits.\n\
         name = \"{name}\"\n\n\
         [plant]\n\
         grid_rms_v = {vrms}\n\
         grid_freq_hz = {fg}\n\
         ls_h = {ls}\n\
         rs_ohm = {rs}\n\
         co_f = {co:e}\n\
         f_sw_hz = {fsw}\n\n\
         [control]\n\
         scheme = \"{scheme}\"\n\
         vo_ref_v = {vo}\n\
         phase_margin_deg = {pm}\n\
         natural_freq_hz = {fn_}\n\
         {notch_q}\
         ip_limit_a = {ip}\n\
         f_sample_hz = {fs}\n\
         voltage_divider = {div}\n\
         current_bandwidth_hz = {cbw}\n\n\
         [scenario]\n\
         model = \"averaged\"\n\
         duration_s = 2.4\n\
         vo_init_v = {v1:.2}\n\
         analysis_window_s = [1.2, 1.6]\n\
         events = [\n    {{ t_s = 0.8, action = \"load_resistor\", value = {r} }},\n    {{ t_s = 1.6, action = \"load_open\" }},\n]\n",
        dv = spec.dv_max_v,
        i3 = spec.i3_max_percent,
        pm = spec.pm_deg,
        step = spec.step_w,
        scheme = d.scheme.name(),
        name = cfg.name,
        vrms = p.grid.v_rms,
        fg = p.grid.f_hz,
        ls = p.ls_h,
        rs = p.rs_ohm,
        co = d.plant.co,
        fsw = p.f_sw_hz,
        vo = c.vo_ref_v,
        fn_ = d.natural_freq_hz(),
        ip = c.ip_limit_a,
        fs = c.f_sample_hz,
        div = c.voltage_divider,
        cbw = c.current.bandwidth_hz,
        v1 = d.plant.v1_peak,
        r = c.vo_ref_v * c.vo_ref_v / spec.step_w,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> SimConfig {
        vsc_config::parse_str(include_str!("../../../config/example2.toml"), "example2").unwrap()
    }

    /// The paper's points A and B (section 5): for 45 V at a 1 kW step and
    /// 2 % I3 at 45 deg, the conventional scheme (4.75 Hz) needs the
    /// 1.1 mF of Table 1 and the improved one (12.93 Hz) 589 uF.
    #[test]
    fn analytic_answers_are_the_papers_points_a_and_b() {
        let spec = MinCoSpec {
            dv_max_v: 45.0,
            i3_max_percent: 2.0,
            pm_deg: 45.0,
            step_w: 1000.0,
        };
        let (f, co, i3) = analytic(&base(), Scheme::Improved, &spec).unwrap();
        assert!((f - 12.93).abs() < 0.02, "{f}");
        assert!((co - 589e-6).abs() < 3e-6, "{co}");
        assert!((i3 - 2.0).abs() < 1e-6);
        let (f, co, _) = analytic(&base(), Scheme::Conventional, &spec).unwrap();
        assert!((f - 4.75).abs() < 0.02, "{f}");
        assert!((co - 1.1e-3).abs() < 0.01e-3, "{co}");
        let (f, co, i3) = analytic(&base(), Scheme::Notch, &spec).unwrap();
        assert!(f > 20.0 && co < 589e-6 && i3 < 1e-9, "{f} {co} {i3}");
    }
}
