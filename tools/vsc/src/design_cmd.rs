//! `vsc design`: gains and Table 2 row of a configuration, or the sweeps of
//! Figs. 6-10.

use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use vsc_control::Scheme;
use vsc_control::design::DcBusPlant;
use vsc_control::feasibility::Settle;

/// What `vsc design --json` prints.
#[derive(Serialize)]
struct DesignOut {
    name: String,
    scheme: &'static str,
    phase_margin_deg: f64,
    beta: Option<f64>,
    xi: Option<f64>,
    /// Notch scheme: the notch's Q (its centre is 2 x the grid frequency,
    /// and omega_n is the crossover).
    notch_q: Option<f64>,
    omega_n_rad_s: f64,
    natural_freq_hz: f64,
    kp_a_per_v: f64,
    ti_s: f64,
    tf_s: f64,
    table2: Table2,
    robustness: Vec<Margin>,
    feasibility: Feasible,
    warnings: Vec<String>,
}

/// The figures the design was accepted by (`vsc_control::feasibility`).
#[derive(Serialize)]
struct Feasible {
    voltage_loop_period_s: f64,
    crossover_hz: f64,
    sampled_phase_margin_deg: f64,
    i3_percent: f64,
    full_load_w: f64,
    disconnection_peak_v: f64,
    disconnection_settling_s: Option<f64>,
    connection_dip_v: f64,
    connection_settling_s: Option<f64>,
    ripple_v: f64,
}

fn settled(s: Settle) -> Option<f64> {
    match s {
        Settle::At(t) => Some(t),
        Settle::Never { .. } => None,
    }
}

#[derive(Serialize)]
struct Table2 {
    power_step_w: f64,
    co_f: f64,
    delta_vo_max_v: f64,
    i3_percent: f64,
    itae_1kw_v_s2: f64,
}

#[derive(Serialize)]
struct Margin {
    v1_factor: f64,
    crossover_hz: f64,
    phase_margin_deg: f64,
}

/// Run `vsc design`.
pub fn run(config: Option<&Path>, sweep: bool, out: &Path, json: bool) -> Result<()> {
    if sweep {
        let plant = match config {
            Some(p) => vsc_config::load_file(p)?.design.plant,
            None => DcBusPlant {
                v1_peak: 230.0 * core::f64::consts::SQRT_2,
                vo_ref: 400.0,
                co: 1.1e-3,
                grid_freq_hz: 50.0,
            },
        };
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let files = crate::sweep::write_sweep(out, &plant)?;
        if json {
            println!("{}", serde_json::to_string_pretty(&files)?);
        } else {
            for f in files {
                println!("wrote {}", f.display());
            }
        }
        return Ok(());
    }
    let path = config.context("a CONFIG file is required without --sweep")?;
    let cfg = vsc_config::load_file(path)?;
    let r = &cfg.report;
    let d = r.design;
    let row = r.table2();
    let itae = r.itae_v_s2;
    let robustness = r
        .robustness
        .iter()
        .map(|m| Margin {
            v1_factor: m.v1_factor,
            crossover_hz: m.crossover_hz,
            phase_margin_deg: m.phase_margin_deg,
        })
        .collect();
    let f = &r.feasibility;
    for w in &cfg.warnings {
        eprintln!("vsc: warning: {w}");
    }
    let o = DesignOut {
        name: cfg.name.clone(),
        scheme: r.label(),
        phase_margin_deg: d.phase_margin_deg,
        beta: r.beta(),
        xi: r.xi(),
        notch_q: r.notch_q(),
        omega_n_rad_s: d.omega_n,
        natural_freq_hz: r.natural_freq_hz(),
        kp_a_per_v: d.kp,
        ti_s: d.ti,
        tf_s: d.tf,
        table2: Table2 {
            power_step_w: vsc_control::report::TABLE2_STEP_W,
            co_f: row.co,
            delta_vo_max_v: row.delta_vo_max,
            i3_percent: row.i3_percent,
            itae_1kw_v_s2: itae,
        },
        robustness,
        feasibility: Feasible {
            voltage_loop_period_s: f.ts_s,
            crossover_hz: f.crossover_rad_s / vsc_control::TAU,
            sampled_phase_margin_deg: f.sampled_phase_margin_deg,
            i3_percent: f.i3_percent,
            full_load_w: f.disconnection.load_w,
            disconnection_peak_v: f.disconnection.max_v,
            disconnection_settling_s: settled(f.disconnection.settle),
            connection_dip_v: f.connection.min_v,
            connection_settling_s: settled(f.connection.settle),
            ripple_v: f.ripple_v,
        },
        warnings: cfg.warnings.clone(),
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&o)?);
        return Ok(());
    }
    println!("{}: {} scheme", o.name, o.scheme);
    match (o.beta, o.xi, o.notch_q) {
        (Some(b), _, _) => println!(
            "  phase margin {:.2} deg -> beta = {b:.4}",
            o.phase_margin_deg
        ),
        (_, Some(x), _) => println!(
            "  phase margin {:.2} deg -> xi = {x:.4}",
            o.phase_margin_deg
        ),
        (_, _, Some(q)) => println!(
            "  phase margin {:.2} deg at the crossover with the notch (Q = {q}) at {:.1} Hz in the loop",
            o.phase_margin_deg,
            2.0 * d.plant.grid_freq_hz
        ),
        _ => {}
    }
    if d.scheme == Scheme::Notch {
        println!(
            "  crossover omega_c = {:.3} rad/s ({:.3} Hz)",
            o.omega_n_rad_s, o.natural_freq_hz
        );
    } else {
        println!(
            "  omega_n = {:.3} rad/s (f_n = {:.3} Hz)",
            o.omega_n_rad_s, o.natural_freq_hz
        );
    }
    println!(
        "  Kp = {:.5} A/V, Ti = {:.5} s, Tf = {:.5} s",
        o.kp_a_per_v, o.ti_s, o.tf_s
    );
    println!("  Table 2 row (960 W step):");
    println!("    | omega_n [rad/s] | Co [mF] | dVo,max [V] | I3 [%] |");
    println!(
        "    | 2 pi x {:.2} | {:.2} | {:.1} | {:.2} |",
        o.natural_freq_hz,
        o.table2.co_f * 1e3,
        o.table2.delta_vo_max_v,
        o.table2.i3_percent
    );
    println!("  ITAE for a 1 kW step over 5 s: {:.4} V s^2", itae);
    for m in &o.robustness {
        println!(
            "  V1 x {:.1}: crossover {:.2} Hz, phase margin {:.2} deg",
            m.v1_factor, m.crossover_hz, m.phase_margin_deg
        );
    }
    let q = &o.feasibility;
    let t = |s: Option<f64>| s.map_or("not settled".into(), |t| format!("{t:.3} s"));
    println!(
        "  feasible at a {:.3} ms voltage loop: sampled phase margin {:.2} deg; full load {:.0} W off: peak {:.1} V, settled (+-0.5 %) in {}; on: dip {:.1} V (ripple {:.2} V), settled in {}",
        q.voltage_loop_period_s * 1e3,
        q.sampled_phase_margin_deg,
        q.full_load_w,
        q.disconnection_peak_v,
        t(q.disconnection_settling_s),
        q.connection_dip_v,
        q.ripple_v,
        t(q.connection_settling_s)
    );
    Ok(())
}

/// `vsc design --min-co`: per scheme, the smallest Co and its bandwidth
/// meeting the limits (analytic, then checked and refined by simulation;
/// `vsc_sim::min_co`), printed with the margins left, and the
/// configuration to use written to `out/min_co_<scheme>.toml`.
pub fn run_min_co(
    config: Option<&Path>,
    spec: &vsc_sim::min_co::MinCoSpec,
    out: &Path,
    json: bool,
) -> Result<()> {
    let base = match config {
        Some(p) => vsc_config::load_file(p)?,
        None => vsc_config::parse_str(include_str!("../../../config/example2.toml"), "table1")?,
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut answers = Vec::new();
    for scheme in [Scheme::Conventional, Scheme::Improved, Scheme::Notch] {
        let a = vsc_sim::min_co::min_co(&base, scheme, spec)?;
        let path = out.join(format!("min_co_{}.toml", a.scheme));
        std::fs::write(&path, &a.config_toml)
            .with_context(|| format!("writing {}", path.display()))?;
        answers.push((a, path));
    }
    if json {
        #[derive(Serialize)]
        struct Out<'a> {
            spec: &'a vsc_sim::min_co::MinCoSpec,
            answers: Vec<serde_json::Value>,
        }
        let answers = answers
            .iter()
            .map(|(a, p)| {
                let mut v = serde_json::to_value(a).unwrap_or_default();
                v["config_file"] = serde_json::Value::String(p.display().to_string());
                v
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&Out { spec, answers })?);
        return Ok(());
    }
    println!(
        "smallest Co for dV <= {} V after a {} W step and %I3 <= {} % at {} deg (averaged plant, the paper's sequence):",
        spec.dv_max_v, spec.step_w, spec.i3_max_percent, spec.pm_deg
    );
    println!(
        "| scheme | f [Hz] analytic | Co [uF] analytic | f [Hz] | Co [uF] | dV [V] (margin) | %I3 (margin) | at 0.95 Co: dV, %I3 | runs |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for (a, _) in &answers {
        println!(
            "| {} | {:.2} | {:.0} | {:.2} | {:.0} | {:.2} ({:+.2}) | {:.2} ({:+.2}) | {:.2}, {:.2} | {} |",
            a.scheme,
            a.analytic_freq_hz,
            a.analytic_co_f * 1e6,
            a.freq_hz,
            a.co_f * 1e6,
            a.at_co.dv_v,
            a.dv_margin_v,
            a.at_co.i3_percent,
            a.i3_margin_pp,
            a.at_95_percent.dv_v,
            a.at_95_percent.i3_percent,
            a.simulations
        );
    }
    for (_, p) in &answers {
        println!("wrote {}", p.display());
    }
    Ok(())
}
