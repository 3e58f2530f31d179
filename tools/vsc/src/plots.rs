//! CSV and SVG output of a simulation (Figs. 11 and 12 of the paper).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use plotters::prelude::*;
use vsc_sim::{SimReport, Waveforms};

/// Write `<name>.csv`, `<name>_fig11.svg` (v_o, its average and i_p,ref over
/// the run) and `<name>_fig12.svg` (v_s and i_s over the last two cycles of
/// the analysis window). Returns the paths written.
pub fn write_sim(out: &Path, name: &str, r: &SimReport, w: &Waveforms) -> Result<Vec<PathBuf>> {
    let csv = out.join(format!("{name}.csv"));
    write_csv(&csv, w).with_context(|| format!("writing {}", csv.display()))?;
    let fig11 = out.join(format!("{name}_fig11.svg"));
    fig11_plot(&fig11, name, w).with_context(|| format!("writing {}", fig11.display()))?;
    let fig12 = out.join(format!("{name}_fig12.svg"));
    fig12_plot(&fig12, name, r, w).with_context(|| format!("writing {}", fig12.display()))?;
    Ok(vec![csv, fig11, fig12])
}

fn write_csv(path: &Path, w: &Waveforms) -> Result<()> {
    let mut f = BufWriter::new(File::create(path)?);
    writeln!(
        f,
        "t_s,v_s_v,i_s_a,v_o_v,v_o_avg_v,ip_ref_a,iq_ref_a,is_ref_a,m"
    )?;
    for k in 0..w.t.len() {
        writeln!(
            f,
            "{:.6},{:.4},{:.5},{:.4},{:.4},{:.5},{:.5},{:.5},{:.6}",
            w.t[k],
            w.v_s[k],
            w.i_s[k],
            w.v_o[k],
            w.v_o_avg[k],
            w.ip_ref[k],
            w.iq_ref[k],
            w.is_ref[k],
            w.m[k]
        )?;
    }
    f.flush()?;
    Ok(())
}

fn range(x: &[f64]) -> (f64, f64) {
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if lo.is_finite() && hi.is_finite() && hi > lo {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    } else {
        (lo - 1.0, lo + 1.0)
    }
}

/// Decimate for plotting: at most ~4000 points per series.
fn every(n: usize) -> usize {
    (n / 4000).max(1)
}

fn fig11_plot(path: &Path, name: &str, w: &Waveforms) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(360);
    let step = every(w.t.len());
    let t_end = w.t.last().copied().unwrap_or(1.0);
    let (lo, hi) = range(&w.v_o);
    let mut c = ChartBuilder::on(&top)
        .caption(
            format!("{name}: DC-bus voltage (Fig. 11)"),
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    c.configure_mesh()
        .x_desc("t [s]")
        .y_desc("v_o [V]")
        .draw()?;
    c.draw_series(LineSeries::new(
        w.t.iter().zip(&w.v_o).step_by(step).map(|(&t, &v)| (t, v)),
        &BLUE.mix(0.4),
    ))?
    .label("v_o")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.mix(0.4)));
    c.draw_series(LineSeries::new(
        w.t.iter()
            .zip(&w.v_o_avg)
            .step_by(step)
            .map(|(&t, &v)| (t, v)),
        &RED,
    ))?
    .label("V_o (10 ms average)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    c.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;

    let (lo, hi) = range(&w.ip_ref);
    let mut c = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    c.configure_mesh()
        .x_desc("t [s]")
        .y_desc("i_p,ref [A]")
        .draw()?;
    c.draw_series(LineSeries::new(
        w.t.iter()
            .zip(&w.ip_ref)
            .step_by(step)
            .map(|(&t, &v)| (t, v)),
        &BLACK,
    ))?;
    root.present()?;
    Ok(())
}

fn fig12_plot(path: &Path, name: &str, r: &SimReport, w: &Waveforms) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let [_, wb] = r.analysis_window_s;
    let t1 = wb;
    let t0 = (wb - 0.04).max(0.0);
    let idx: Vec<usize> = (0..w.t.len())
        .filter(|&k| w.t[k] >= t0 && w.t[k] < t1)
        .collect();
    let i_s: Vec<f64> = idx.iter().map(|&k| w.i_s[k]).collect();
    let (lo, hi) = range(&i_s);
    let lim = lo.abs().max(hi.abs());
    let v_scale = 325.0 / lim.max(1e-3);
    let mut c = ChartBuilder::on(&root)
        .caption(
            format!(
                "{name}: v_s / {v_scale:.0} and i_s at steady state (Fig. 12), %I3 = {:.2}",
                r.harmonics.i3_percent
            ),
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, -lim * 1.1..lim * 1.1)?;
    c.configure_mesh().x_desc("t [s]").y_desc("[A]").draw()?;
    c.draw_series(LineSeries::new(
        idx.iter().map(|&k| (w.t[k], w.v_s[k] / v_scale)),
        &BLUE,
    ))?
    .label("v_s (scaled)")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    c.draw_series(LineSeries::new(
        idx.iter().map(|&k| (w.t[k], w.i_s[k])),
        &RED,
    ))?
    .label("i_s")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    c.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    root.present()?;
    Ok(())
}

/// The three schemes' runs of the paper's sequence on one time axis (the
/// comparison of `docs/notch.md`): the half-cycle average of v_o (top) and
/// i_s (bottom), one colour per scheme. `runs` holds (label, waveforms).
pub fn comparison_plot(path: &Path, title: &str, runs: &[(String, Waveforms)]) -> Result<()> {
    let root = SVGBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(360);
    let colours = [BLUE, RED, GREEN, BLACK];
    let t_end = runs
        .iter()
        .filter_map(|(_, w)| w.t.last().copied())
        .fold(0.0, f64::max)
        .max(1e-3);
    let all = |f: fn(&Waveforms) -> &Vec<f64>| -> Vec<f64> {
        runs.iter()
            .flat_map(|(_, w)| f(w).iter().copied())
            .collect()
    };
    let (lo, hi) = range(&all(|w| &w.v_o_avg));
    let mut c = ChartBuilder::on(&top)
        .caption(format!("{title}: V_o (10 ms average)"), ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    c.configure_mesh()
        .x_desc("t [s]")
        .y_desc("V_o [V]")
        .draw()?;
    for (i, (label, w)) in runs.iter().enumerate() {
        let col = colours[i % colours.len()];
        let step = every(w.t.len());
        c.draw_series(LineSeries::new(
            w.t.iter()
                .zip(&w.v_o_avg)
                .step_by(step)
                .map(|(&t, &v)| (t, v)),
            &col,
        ))?
        .label(label.as_str())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
    }
    c.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    let (lo, hi) = range(&all(|w| &w.i_s));
    let mut c = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_end, lo..hi)?;
    c.configure_mesh()
        .x_desc("t [s]")
        .y_desc("i_s [A]")
        .draw()?;
    for (i, (_, w)) in runs.iter().enumerate() {
        let col = colours[i % colours.len()].mix(0.6);
        // i_s at 20 kHz: every 5th sample keeps 80 points per cycle.
        c.draw_series(LineSeries::new(
            w.t.iter().zip(&w.i_s).step_by(5).map(|(&t, &v)| (t, v)),
            &col,
        ))?;
    }
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparison_plot_has_one_series_per_scheme() {
        let w = |a: f64| {
            let t: Vec<f64> = (0..2000).map(|k| k as f64 * 50e-6).collect();
            Waveforms {
                dt: 50e-6,
                v_o_avg: t.iter().map(|t| 400.0 + a * t).collect(),
                i_s: t.iter().map(|t| a * (314.0 * t).sin()).collect(),
                t,
                ..Default::default()
            }
        };
        let runs = vec![
            ("conventional".to_string(), w(1.0)),
            ("improved".to_string(), w(2.0)),
            ("notch".to_string(), w(3.0)),
        ];
        let dir = std::env::temp_dir().join(format!("vsc-cmp-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("c.svg");
        comparison_plot(&p, "t", &runs).unwrap();
        let svg = std::fs::read_to_string(&p).unwrap();
        for name in ["conventional", "improved", "notch"] {
            assert!(svg.contains(name), "{name}");
        }
        // Three v_o lines and three i_s lines (plus the mesh and legend).
        assert!(svg.matches("<polyline").count() >= 6);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
