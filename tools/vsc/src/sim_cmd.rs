//! `vsc sim`: run a scenario, print its report, write waveforms and plots.

use std::path::Path;

use anyhow::{Context, Result, bail};
use vsc_config::ModelKind;
use vsc_plant::Fidelity;

use crate::plots;
use vsc_sim::compliance::{Compliance, ComplianceOptions, IeeeEdition, ScRatio};

/// The embedded default scenario: design example 2.
const DEFAULT_SCENARIO: &str = include_str!("../../../config/example2.toml");

/// The compliance options of the command line, checked.
pub fn compliance_options(
    ieee519: u32,
    isc_il: &str,
    demand_current_a: Option<f64>,
) -> Result<ComplianceOptions> {
    let ieee_edition = IeeeEdition::from_year(ieee519)
        .with_context(|| format!("--ieee519 {ieee519} is not accepted: 2014 or 2022"))?;
    let sc_ratio = ScRatio::from_name(isc_il)
        .with_context(|| format!("--isc-il {isc_il:?} is not accepted: {}", ScRatio::NAMES))?;
    if let Some(a) = demand_current_a
        && !(a.is_finite() && a > 0.0)
    {
        bail!("--demand-current-a {a} is not accepted: > 0 A, finite");
    }
    Ok(ComplianceOptions {
        ieee_edition,
        sc_ratio,
        demand_current_a,
    })
}

/// Run `vsc sim`.
pub fn run(
    path: Option<&Path>,
    out: &Path,
    model: Option<&str>,
    no_files: bool,
    json: bool,
    compliance: &ComplianceOptions,
) -> Result<()> {
    let mut cfg = match path {
        Some(p) => vsc_config::load_file(p)?,
        None => vsc_config::parse_str(DEFAULT_SCENARIO, "example2")?,
    };
    for w in &cfg.warnings {
        eprintln!("vsc: warning: {w}");
    }
    if let Some(m) = model {
        let (kind, fid) = match m {
            "switched" => (ModelKind::Switched, Fidelity::Switched),
            "averaged" => (ModelKind::Averaged, Fidelity::Averaged),
            other => bail!("--model {other:?} is not accepted: switched or averaged"),
        };
        if let Some(sc) = cfg.scenario.as_mut() {
            sc.model = kind;
        }
        cfg.plant.fidelity = fid;
    }
    // Without files nothing reads the waveforms: skip recording them (the
    // report is the same).
    let opts = vsc_sim::RunOptions {
        record_waveforms: !no_files,
    };
    let (mut report, waves) = vsc_sim::run_with(&cfg, &opts)?;
    report.compliance = vsc_sim::compliance::verdict_from_percent(
        &report.harmonics.percent,
        report.harmonics.i1_peak_a,
        compliance,
    );
    let mut files = Vec::new();
    if !no_files {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        files = plots::write_sim(out, &cfg.name, &report, &waves)?;
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", format_report(&report));
        for f in &files {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// The human-readable report.
pub fn format_report(r: &vsc_sim::SimReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: {} scheme, f_n = {:.2} Hz, Co = {:.2} mF, {} model",
        r.name,
        r.scheme,
        r.natural_freq_hz,
        r.co_f * 1e3,
        r.model
    );
    let step = |s: &mut String, what: &str, m: &Option<vsc_sim::StepMetrics>| {
        if let Some(m) = m {
            let settle = m
                .settling_s
                .map_or("not settled".to_string(), |t| format!("{:.3} s", t));
            let _ = writeln!(
                s,
                "  {what:<10} at {:.3} s: deviation {:.2} V, settling (+-0.5 %) {settle}",
                m.t_s, m.deviation_v
            );
        }
    };
    let _ = writeln!(
        s,
        "  start-up: {} sensing, Run (Vo_ref ramped, PWM on) at {}; {}",
        r.sensing,
        r.running_at_s
            .map_or("- (never)".to_string(), |t| format!("{t:.4} s")),
        match r.trip_at_s {
            None => format!("nothing tripped, {} at the end", r.state_at_end),
            Some(t) => format!(
                "TRIPPED at {t:.4} s: {} latched, PWM off from then on",
                r.faults.join(", ")
            ),
        }
    );
    step(&mut s, "connect", &r.connect);
    step(&mut s, "disconnect", &r.disconnect);
    let h = &r.harmonics;
    let _ = writeln!(
        s,
        "  line current in [{:.2}, {:.2}] s: I1 = {:.3} A peak, {}",
        r.analysis_window_s[0],
        r.analysis_window_s[1],
        h.i1_peak_a,
        h.orders_text(2)
    );
    s.push_str(&format_compliance(&r.compliance));
    let _ = writeln!(
        s,
        "  mean i_p,ref {:.3} A, v_o mean {:.2} V, ripple {:.2} V p-p, P {:.1} W, Q {:.1} var",
        r.mean_ip_ref_a, r.vo_mean_v, r.vo_ripple_pp_v, r.grid_p_w, r.grid_q_var
    );
    let _ = writeln!(
        s,
        "  {:.2} s simulated in {:.3} s ({:.0}x real time)",
        r.simulated_s, r.wall_s, r.realtime_factor
    );
    s
}

/// The compliance verdict in two lines (one per standard): pass or fail,
/// the worst order and its margin, and the first orders that fail.
pub fn format_compliance(c: &Compliance) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for v in [&c.iec_61000_3_2_class_a, &c.ieee_519] {
        let worst = v
            .orders
            .iter()
            .chain(v.tdd.iter())
            .find(|o| o.order == v.worst_order);
        let what = |o: usize| {
            if o == 0 {
                "TDD".to_string()
            } else {
                format!("h{o}")
            }
        };
        let failing: Vec<String> = v
            .orders
            .iter()
            .chain(v.tdd.iter())
            .filter(|o| !o.pass)
            .map(|o| format!("{} {:.3} > {:.3}", what(o.order), o.value, o.limit))
            .collect();
        let _ = write!(
            s,
            "  {}: {} (orders {}-{}); least margin {}",
            v.standard,
            if v.pass { "PASS" } else { "FAIL" },
            v.orders_checked[0],
            v.orders_checked[1],
            what(v.worst_order),
        );
        if let Some(o) = worst {
            let _ = write!(
                s,
                " {:.3} of {:.3} {} ({:+.1} %)",
                o.value,
                o.limit,
                v.unit,
                100.0 * v.worst_margin_fraction
            );
        }
        if !failing.is_empty() {
            let _ = write!(s, "; exceeded: {}", failing.join(", "));
        }
        s.push('\n');
    }
    s
}
