//! The comparison the paper did not make (section 7 only infers it): the
//! conventional, improved and notch schemes at the same phase margin (45
//! deg) and the same Co, each at its best bandwidth (the first two at 2 %
//! I3 by eq. 19, the notch at its crossover of least ITAE), through
//!
//! - the paper's sequence (connect 960 W, disconnect): dV and settling,
//!   %I3-%I9 and THD at full load;
//! - the phase margin at V1 x 0.7 / 1.0 / 1.3 (the analysis of Fig. 10);
//! - a 30 % grid sag of 500 ms at 960 W (the ride-through the paper says
//!   was not examined for the notch): the bus-voltage excursion, the peak
//!   line current, and whether the daemon's protections (the supervisor
//!   the simulation runs, with the file's `[protect]`: by default
//!   undervoltage 0.8 x grid peak, overvoltage 1.2 x Vo_ref, overcurrent
//!   25 A) stay quiet;
//! - a +-1 Hz grid frequency step at 960 W: the bus-voltage excursion, and
//!   the steady-state %I3 at 49 and 51 Hz beside the %I3 a fixed notch
//!   (centred at 100 Hz) would let through (eq. 19 with the notch
//!   detuned).
//!
//! Shared by `vsc repro` (the table) and the tests (the orderings). Offline.

use vsc_config::{Action, Event, SimConfig};
use vsc_control::design::Scheme;
use vsc_control::{analysis, notch_design};
use vsc_plant::Fidelity;

use crate::min_co::{self, MinCoError};
use crate::runner::RunOptions;

/// The schemes compared, in table order.
pub const SCHEMES: [Scheme; 3] = [Scheme::Conventional, Scheme::Improved, Scheme::Notch];

/// One scheme's row.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Row {
    /// Scheme name.
    pub scheme: &'static str,
    /// Bus capacitance \[F\].
    pub co_f: f64,
    /// omega_n / 2 pi (crossover for the notch) \[Hz\].
    pub freq_hz: f64,
    /// Deviation at connect \[V\].
    pub dv_connect_v: f64,
    /// Settling after connect (+-0.5 %) \[s\], None if not settled.
    pub settle_connect_s: Option<f64>,
    /// Deviation at disconnect \[V\].
    pub dv_disconnect_v: f64,
    /// Settling after disconnect \[s\].
    pub settle_disconnect_s: Option<f64>,
    /// The protections that tripped in the paper's sequence (empty: none;
    /// after a trip PWM is off and the figures that follow are the bus
    /// without control).
    pub tripped: Vec<&'static str>,
    /// %I3, %I5, %I7, %I9 at 960 W.
    pub i3579: [f64; 4],
    /// THD at 960 W \[%\].
    pub thd: f64,
    /// Phase margin at V1 x 0.7, 1.0, 1.3 \[deg\].
    pub pm_deg: [f64; 3],
    /// Sag: lowest and highest half-cycle average of v_o \[V\].
    pub sag_vo_range_v: [f64; 2],
    /// Sag: peak |i_s| \[A\].
    pub sag_is_peak_a: f64,
    /// Sag: no protection tripped.
    pub sag_rides_through: bool,
    /// Frequency steps +1 and -1 Hz: largest |avg(v_o) - Vo_ref| \[V\].
    pub freq_step_dv_v: [f64; 2],
    /// Steady %I3 with the grid at 51 and 49 Hz (this scheme as built).
    pub i3_at_51_49: [f64; 2],
    /// Notch only: %I3 of a fixed notch at 100 Hz, grid at 51 and 49 Hz
    /// (eq. 19, analytic).
    pub fixed_notch_i3_at_51_49: Option<[f64; 2]>,
}

fn at_model(mut cfg: SimConfig, fidelity: Fidelity) -> SimConfig {
    cfg.plant.fidelity = fidelity;
    if let Some(sc) = cfg.scenario.as_mut() {
        sc.model = match fidelity {
            Fidelity::Switched => vsc_config::ModelKind::Switched,
            Fidelity::Averaged => vsc_config::ModelKind::Averaged,
        };
    }
    cfg
}

/// The bandwidth each scheme is compared at \[Hz\]: 2 % I3 (eq. 19) for
/// the conventional and improved schemes, least ITAE for the notch.
pub fn best_freq_hz(base: &SimConfig, scheme: Scheme, pm_deg: f64) -> Result<f64, MinCoError> {
    min_co::analytic_freq_hz(
        base,
        scheme,
        &min_co::MinCoSpec {
            dv_max_v: 1.0,
            i3_max_percent: 2.0,
            pm_deg,
            step_w: 960.0,
        },
    )
}

/// Largest |avg(v_o) - vo_ref| at or after `t0` \[V\], and the range of
/// avg(v_o) there.
fn excursion(w: &crate::Waveforms, t0: f64, vo_ref: f64) -> (f64, f64, f64) {
    let k0 = (t0 / w.dt).round() as usize;
    let tail = &w.v_o_avg[k0.min(w.v_o_avg.len())..];
    let lo = tail.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = tail.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    ((vo_ref - lo).max(hi - vo_ref), lo, hi)
}

/// One scheme at `co_f` (the paper's sequence in the `fidelity` model).
pub fn row(
    base: &SimConfig,
    scheme: Scheme,
    co_f: f64,
    fidelity: Fidelity,
) -> Result<Row, MinCoError> {
    let pm = 45.0;
    let f = best_freq_hz(base, scheme, pm)?;
    let cfg = at_model(min_co::variant(base, scheme, pm, f, co_f, 960.0)?, fidelity);
    let vo_ref = cfg.controller.vo_ref_v;
    let (r, _) = crate::run_with(
        &cfg,
        &RunOptions {
            record_waveforms: false,
        },
    )?;
    let c = r.connect.ok_or(MinCoError::Infeasible {
        scheme: scheme.name(),
        what: "no connect".into(),
    })?;
    let d = r.disconnect.ok_or(MinCoError::Infeasible {
        scheme: scheme.name(),
        what: "no disconnect".into(),
    })?;
    let mut pms = [0.0; 3];
    for (p, k) in pms.iter_mut().zip([0.7, 1.0, 1.3]) {
        *p = analysis::margins(&cfg.design, k)?.phase_margin_deg;
    }
    // The sag: 960 W from 0.8 s, 70 % grid over [1.2, 1.7] s.
    let load = Event {
        t_s: 0.8,
        action: Action::LoadResistor(vo_ref * vo_ref / 960.0),
    };
    let mut sag = cfg.clone();
    if let Some(sc) = sag.scenario.as_mut() {
        sc.duration_s = 2.4;
        sc.analysis_window_s = [2.0, 2.4];
        sc.events = vec![
            load,
            Event {
                t_s: 1.2,
                action: Action::GridScale(0.7),
            },
            Event {
                t_s: 1.7,
                action: Action::GridScale(1.0),
            },
        ];
    }
    let (sag_report, w) = crate::run(&sag)?;
    let (_, lo, hi) = excursion(&w, 1.2, vo_ref);
    let k0 = (1.2 / w.dt) as usize;
    let is_peak = w.i_s[k0..].iter().fold(0.0_f64, |m, x| m.max(x.abs()));
    let rides = sag_report.faults.is_empty();
    // Frequency steps at 1.2 s.
    let mut fdv = [0.0; 2];
    for (out, df) in fdv.iter_mut().zip([1.0, -1.0]) {
        let mut fs = cfg.clone();
        if let Some(sc) = fs.scenario.as_mut() {
            sc.duration_s = 2.0;
            sc.analysis_window_s = [1.6, 2.0];
            sc.events = vec![
                load,
                Event {
                    t_s: 1.2,
                    action: Action::GridFreqHz(cfg.plant.grid.f_hz + df),
                },
            ];
        }
        let (_, w) = crate::run(&fs)?;
        *out = excursion(&w, 1.2, vo_ref).0;
    }
    // Steady state off-nominal: the grid at 51 / 49 Hz from the start (the
    // analysis window is then whole cycles of the actual frequency).
    let mut i3_off = [0.0; 2];
    for (out, df) in i3_off.iter_mut().zip([1.0, -1.0]) {
        let mut off = cfg.clone();
        off.plant.grid.f_hz += df;
        if let Some(sc) = off.scenario.as_mut() {
            sc.duration_s = 1.6;
            sc.analysis_window_s = [1.2, 1.6];
            sc.events = vec![load];
        }
        let (r, _) = crate::run_with(
            &off,
            &RunOptions {
                record_waveforms: false,
            },
        )?;
        *out = r.harmonics.i3_percent;
    }
    let fixed = (scheme == Scheme::Notch).then(|| {
        let g = cfg.design.plant.grid_freq_hz;
        [1.0, -1.0].map(|df| notch_design::i3_percent_detuned(&cfg.design, g + df, 2.0 * g))
    });
    Ok(Row {
        scheme: scheme.name(),
        co_f,
        freq_hz: f,
        dv_connect_v: c.deviation_v,
        settle_connect_s: c.settling_s,
        dv_disconnect_v: d.deviation_v,
        settle_disconnect_s: d.settling_s,
        tripped: r.faults.clone(),
        i3579: [
            r.harmonics.i3_percent,
            r.harmonics.i5_percent,
            r.harmonics.i7_percent,
            r.harmonics.i9_percent,
        ],
        thd: r.harmonics.thd_percent,
        pm_deg: pms,
        sag_vo_range_v: [lo, hi],
        sag_is_peak_a: is_peak,
        sag_rides_through: rides,
        freq_step_dv_v: fdv,
        i3_at_51_49: i3_off,
        fixed_notch_i3_at_51_49: fixed,
    })
}

/// Every scheme at every Co of `cos_f`.
pub fn compare(
    base: &SimConfig,
    cos_f: &[f64],
    fidelity: Fidelity,
) -> Result<Vec<Row>, MinCoError> {
    let mut rows = Vec::new();
    for &co in cos_f {
        for s in SCHEMES {
            rows.push(row(base, s, co, fidelity)?);
        }
    }
    Ok(rows)
}
