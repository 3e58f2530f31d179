//! `vsc repro`: run design examples 1-4 and print the paper's Tables 2, 3 and
//! 6 beside the figures this code measures (the README's reproduction table
//! is this command's output).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use vsc_config::{ModelKind, SimConfig, Topology};
use vsc_plant::Fidelity;
use vsc_sim::scenarios::table6_variant;

/// Paper Table 2: deviation for the 960 W step [V] and %I3.
const TABLE2: [(f64, f64); 4] = [(43.2, 2.0), (23.1, 2.0), (23.1, 3.76), (37.4, 2.0)];
/// Paper Table 3: simulated %I3, %I5, %I7, %I9 at 960 W.
const TABLE3: [[f64; 4]; 4] = [
    [2.07, 0.03, 0.01, 0.02],
    [1.96, 0.03, 0.02, 0.02],
    [3.85, 0.10, 0.03, 0.01],
    [1.94, 0.02, 0.01, 0.02],
];
/// One row of the paper's Table 6: (P [W], Q_ref [var], %I3, %I5, %I7, THD).
type Table6Row = (f64, f64, f64, f64, f64, f64);

/// Paper Table 6 (experiment), three rows per example.
const TABLE6: [[Table6Row; 3]; 4] = [
    [
        (960.0, 0.0, 2.8, 0.8, 0.0, 3.0),
        (0.0, 1000.0, 2.8, 1.1, 0.0, 3.4),
        (960.0, 1000.0, 2.8, 1.5, 0.0, 3.4),
    ],
    [
        (960.0, 0.0, 1.9, 1.3, 0.0, 2.7),
        (0.0, 1000.0, 1.9, 1.1, 0.0, 2.4),
        (960.0, 1000.0, 1.9, 1.1, 0.0, 2.3),
    ],
    [
        (960.0, 0.0, 4.6, 2.0, 0.0, 5.2),
        (0.0, 1000.0, 4.6, 1.9, 0.0, 5.1),
        (960.0, 1000.0, 4.9, 1.5, 0.0, 5.2),
    ],
    [
        (960.0, 0.0, 1.7, 1.5, 0.0, 2.8),
        (0.0, 1000.0, 1.6, 1.2, 0.0, 2.2),
        (960.0, 1000.0, 1.7, 1.2, 0.0, 2.2),
    ],
];

#[derive(Serialize)]
struct Row {
    example: usize,
    model: &'static str,
    report: vsc_sim::SimReport,
}

/// One run of the topology comparison.
#[derive(Serialize)]
struct TopologyRow {
    example: usize,
    topology: &'static str,
    /// DC-bus loop rate \[Hz\].
    outer_hz: f64,
    report: vsc_sim::SimReport,
}

/// The topologies side by side (switched model): full at the paper's 4 kHz
/// DC-bus loop, split at 4 kHz (CAN FD) and 2 kHz (classic 1 Mbit/s).
fn topologies(dir: &Path, md: &mut String) -> Result<Vec<TopologyRow>> {
    let _ = writeln!(
        md,
        "\n#### Topologies: full (every loop in the daemon) and split (the stage runs the current loop and the PLL), switched model\n"
    );
    let _ = writeln!(
        md,
        "| example | topology | DC-bus loop [Hz] | dV disconnect [V] | dV connect [V] | settling [s] | %I3 | %I5 | THD |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
    let mut rows = Vec::new();
    for ex in 1..=4 {
        let path = dir.join(format!("example{ex}.toml"));
        let cfg =
            vsc_config::load_file(&path).with_context(|| format!("loading {}", path.display()))?;
        for (topology, divider) in [
            (Topology::Full, 5),
            (Topology::Split, 5),
            (Topology::Split, 10),
        ] {
            let mut c = with_model(&cfg, ModelKind::Switched);
            c.topology = topology;
            c.controller.voltage_divider = divider;
            let outer_hz = c.controller.f_sample_hz / f64::from(divider);
            let (r, _) = vsc_sim::run(&c)?;
            let d = r.disconnect.context("scenario has no disconnect")?;
            let k = r.connect.context("scenario has no connect")?;
            let h = &r.harmonics;
            let _ = writeln!(
                md,
                "| {ex} | {} | {outer_hz:.0} | {:.2} | {:.2} | {} | {:.2} | {:.2} | {:.2} |",
                topology.label(),
                d.deviation_v,
                k.deviation_v,
                d.settling_s.map_or("-".into(), |t| format!("{t:.3}")),
                h.i3_percent,
                h.i5_percent,
                h.thd_percent
            );
            rows.push(TopologyRow {
                example: ex,
                topology: topology.label(),
                outer_hz,
                report: r,
            });
        }
    }
    Ok(rows)
}

/// The three schemes side by side (`vsc_sim::comparison`), switched model,
/// at Co = 1.1 and 0.47 mF.
fn comparison(dir: &Path, md: &mut String) -> Result<Vec<vsc_sim::comparison::Row>> {
    let path = dir.join("example2.toml");
    let base =
        vsc_config::load_file(&path).with_context(|| format!("loading {}", path.display()))?;
    let rows = vsc_sim::comparison::compare(&base, &[1.1e-3, 0.47e-3], Fidelity::Switched)?;
    let _ = writeln!(
        md,
        "\n#### Three schemes at PM 45 deg (conventional and improved at 2 % I3 by eq. 19, notch at its crossover of least ITAE), switched model\n"
    );
    let _ = writeln!(
        md,
        "| scheme | Co [mF] | f [Hz] | dV connect [V] | settling [s] | dV disconnect [V] | settling [s] | %I3 | %I5 | %I7 | %I9 | THD | PM at V1 x 0.7 / 1.0 / 1.3 [deg] | 30 % sag 500 ms: v_o [V], peak i_s [A], rides through | +1 / -1 Hz step: dV [V] | %I3 at 51 / 49 Hz | fixed notch %I3 at 51 / 49 Hz |"
    );
    let _ = writeln!(
        md,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let settle = |s: Option<f64>| s.map_or("-".to_string(), |t| format!("{t:.3}"));
    for r in &rows {
        let _ = writeln!(
            md,
            "| {} | {:.2} | {:.2} | {:.2} | {} | {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} / {:.1} / {:.1} | {:.0}-{:.0}, {:.1}, {} | {:.2} / {:.2} | {:.2} / {:.2} | {} |",
            r.scheme,
            r.co_f * 1e3,
            r.freq_hz,
            r.dv_connect_v,
            settle(r.settle_connect_s),
            r.dv_disconnect_v,
            if r.tripped.is_empty() {
                settle(r.settle_disconnect_s)
            } else {
                format!("trip: {}", r.tripped.join(", "))
            },
            r.i3579[0],
            r.i3579[1],
            r.i3579[2],
            r.i3579[3],
            r.thd,
            r.pm_deg[0],
            r.pm_deg[1],
            r.pm_deg[2],
            r.sag_vo_range_v[0],
            r.sag_vo_range_v[1],
            r.sag_is_peak_a,
            if r.sag_rides_through { "yes" } else { "no" },
            r.freq_step_dv_v[0],
            r.freq_step_dv_v[1],
            r.i3_at_51_49[0],
            r.i3_at_51_49[1],
            r.fixed_notch_i3_at_51_49
                .map_or("-".to_string(), |f| format!("{:.2} / {:.2}", f[0], f[1])),
        );
    }
    Ok(rows)
}

/// The comparison's paper sequence of each scheme, as SVG per Co
/// (`comparison_<Co>mF.svg`, switched model).
fn comparison_svg(dir: &Path, out: &Path) -> Result<Vec<std::path::PathBuf>> {
    let path = dir.join("example2.toml");
    let base =
        vsc_config::load_file(&path).with_context(|| format!("loading {}", path.display()))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut files = Vec::new();
    for co in [1.1e-3, 0.47e-3] {
        let mut runs = Vec::new();
        for s in vsc_sim::comparison::SCHEMES {
            let f = vsc_sim::comparison::best_freq_hz(&base, s, 45.0)?;
            let cfg = vsc_sim::min_co::variant(&base, s, 45.0, f, co, 960.0)?;
            let (_, w) = vsc_sim::run(&with_model(&cfg, ModelKind::Switched))?;
            runs.push((format!("{} ({f:.2} Hz)", s.name()), w));
        }
        let p = out.join(format!("comparison_{:.2}mF.svg", co * 1e3));
        crate::plots::comparison_plot(
            &p,
            &format!(
                "PM 45 deg, Co = {:.2} mF, 960 W connect / disconnect",
                co * 1e3
            ),
            &runs,
        )
        .with_context(|| format!("writing {}", p.display()))?;
        files.push(p);
    }
    Ok(files)
}

fn with_model(cfg: &SimConfig, model: ModelKind) -> SimConfig {
    let mut c = cfg.clone();
    if let Some(sc) = c.scenario.as_mut() {
        sc.model = model;
    }
    c.plant.fidelity = match model {
        ModelKind::Switched => Fidelity::Switched,
        ModelKind::Averaged => Fidelity::Averaged,
    };
    c
}

/// Run `vsc repro`.
pub fn run(dir: &Path, json: bool, svg: Option<&Path>) -> Result<()> {
    let mut rows = Vec::new();
    let mut t6 = Vec::new();
    let mut md = String::new();
    let _ = writeln!(
        md,
        "#### Tables 2 and 3: the paper's sequence (connect 960 W, disconnect)\n"
    );
    let _ = writeln!(
        md,
        "| example | model | dV paper T2 [V] | dV analytic [V] | dV disconnect [V] | dV connect [V] | settling [s] | %I3 paper T3 | %I3 | %I5 | %I7 | %I9 | THD | mean i_p,ref [A] |"
    );
    let _ = writeln!(
        md,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for ex in 1..=4 {
        let path = dir.join(format!("example{ex}.toml"));
        let cfg =
            vsc_config::load_file(&path).with_context(|| format!("loading {}", path.display()))?;
        let analytic = vsc_control::analysis::max_deviation(&cfg.design, 960.0);
        for model in [ModelKind::Switched, ModelKind::Averaged] {
            let (r, _) = vsc_sim::run(&with_model(&cfg, model))?;
            let d = r.disconnect.context("scenario has no disconnect")?;
            let c = r.connect.context("scenario has no connect")?;
            let h = &r.harmonics;
            let _ = writeln!(
                md,
                "| {ex} | {} | {:.1} | {:.2} | {:.2} | {:.2} | {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.3} |",
                r.model,
                TABLE2[ex - 1].0,
                analytic,
                d.deviation_v,
                c.deviation_v,
                d.settling_s.map_or("-".into(), |t| format!("{t:.3}")),
                TABLE3[ex - 1][0],
                h.i3_percent,
                h.i5_percent,
                h.i7_percent,
                h.i9_percent,
                h.thd_percent,
                r.mean_ip_ref_a
            );
            rows.push(Row {
                example: ex,
                model: r.model,
                report: r,
            });
        }
        for &(p, q, ..) in &TABLE6[ex - 1] {
            let v = table6_variant(&cfg, p, q, true);
            let (r, _) = vsc_sim::run(&v)?;
            t6.push((ex, p, q, r));
        }
    }
    let _ = writeln!(
        md,
        "\n#### Table 6: grid with Table 7's background harmonics (switched model) beside the paper's experiment\n"
    );
    let _ = writeln!(
        md,
        "| example | P [W] | Q_ref [var] | %I3 paper | %I3 | %I5 paper | %I5 | %I7 paper | %I7 | THD paper | THD | Q measured [var] |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (i, (ex, p, q, r)) in t6.iter().enumerate() {
        let paper = TABLE6[ex - 1][i % 3];
        let h = &r.harmonics;
        let _ = writeln!(
            md,
            "| {ex} | {p:.0} | {q:.0} | {:.1} | {:.2} | {:.1} | {:.2} | {:.1} | {:.2} | {:.1} | {:.2} | {:.0} |",
            paper.2,
            h.i3_percent,
            paper.3,
            h.i5_percent,
            paper.4,
            h.i7_percent,
            paper.5,
            h.thd_percent,
            r.grid_q_var
        );
    }
    let topo = topologies(dir, &mut md)?;
    let cmp = comparison(dir, &mut md)?;
    if let Some(out) = svg {
        for f in comparison_svg(dir, out)? {
            eprintln!("wrote {}", f.display());
        }
    }
    if json {
        #[derive(Serialize)]
        struct T6<'a> {
            example: usize,
            p_w: f64,
            q_var: f64,
            report: &'a vsc_sim::SimReport,
        }
        let t6j: Vec<T6> = t6
            .iter()
            .map(|(example, p_w, q_var, report)| T6 {
                example: *example,
                p_w: *p_w,
                q_var: *q_var,
                report,
            })
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "examples": rows, "table6": t6j, "topologies": topo, "comparison": cmp })
            )?
        );
    } else {
        print!("{md}");
    }
    Ok(())
}
