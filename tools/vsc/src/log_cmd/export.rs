//! `vsc log --csv` (every sample, exact values) and `--plot` (v_o with its
//! half-cycle average and vo_ref; i_s and i_p,ref; min/max per pixel column
//! so long runs keep their envelope).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};
use plotters::prelude::*;
use vsc_proto::DaemonState;
use vsc_proto::telemetry::TickRecord;
use vsc_sim::metrics::moving_average;

/// Writes the samples as CSV (time from the first sample).
pub fn write_csv(path: &Path, t: &[TickRecord], window: usize) -> Result<()> {
    let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut f = BufWriter::new(f);
    let t0 = t.first().map_or(0, |r| r.t_ns);
    let avg = moving_average(&t.iter().map(|r| r.v_o).collect::<Vec<_>>(), window);
    writeln!(
        f,
        "t_s,seq,t_ns,v_s_v,i_s_a,v_o_v,v_o_avg_v,ip_ref_a,iq_ref_a,theta_rad,omega_rad_s,v1_v,m,vo_ref_v,q_ref_var,faults,state,pwm"
    )?;
    for (r, a) in t.iter().zip(&avg) {
        writeln!(
            f,
            "{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.t_ns.saturating_sub(t0) as f64 * 1e-9,
            r.seq,
            r.t_ns,
            r.v_s,
            r.i_s,
            r.v_o,
            a,
            r.ip_ref,
            r.iq_ref,
            r.theta,
            r.omega,
            r.v1,
            r.m,
            r.vo_ref,
            r.q_ref,
            r.faults,
            DaemonState::from_raw(r.state).map_or("unknown", |s| s.label()),
            u8::from(r.pwm)
        )?;
    }
    f.flush()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Min and max of each of about `cols` buckets, in time order.
fn envelope(t: &[f64], y: &[f64], cols: usize) -> Vec<(f64, f64)> {
    let step = (t.len() / cols.max(1)).max(1);
    if step <= 2 {
        return t.iter().copied().zip(y.iter().copied()).collect();
    }
    let mut out = Vec::with_capacity(2 * cols + 2);
    for k in (0..t.len()).step_by(step) {
        let e = (k + step).min(t.len());
        let (mut lo, mut hi) = (k, k);
        for i in k..e {
            if y[i] < y[lo] {
                lo = i;
            }
            if y[i] > y[hi] {
                hi = i;
            }
        }
        let (a, b) = if lo <= hi { (lo, hi) } else { (hi, lo) };
        out.push((t[a], y[a]));
        out.push((t[b], y[b]));
    }
    out
}

fn range(series: &[&[f64]]) -> (f64, f64) {
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.iter())
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if lo.is_finite() && hi > lo {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (0.0, 1.0)
    }
}

/// Writes the SVG plot of the run.
pub fn write_plot(path: &Path, title: &str, t: &[TickRecord], window: usize) -> Result<()> {
    anyhow::ensure!(!t.is_empty(), "no /samples to plot");
    let t0 = t[0].t_ns;
    let ts: Vec<f64> = t
        .iter()
        .map(|r| r.t_ns.saturating_sub(t0) as f64 * 1e-9)
        .collect();
    let col = |f: fn(&TickRecord) -> f64| t.iter().map(f).collect::<Vec<f64>>();
    let (v_o, vo_ref, i_s, ip_ref) = (
        col(|r| r.v_o),
        col(|r| r.vo_ref),
        col(|r| r.i_s),
        col(|r| r.ip_ref),
    );
    let avg = moving_average(&v_o, window);
    let t_end = ts.last().copied().filter(|&x| x > 0.0).unwrap_or(1.0);
    let draw = || -> Result<()> {
        let root = SVGBackend::new(path, (1100, 760)).into_drawing_area();
        root.fill(&WHITE)?;
        let (top, bottom) = root.split_vertically(380);
        let (lo, hi) = range(&[&v_o, &vo_ref]);
        let mut c = ChartBuilder::on(&top)
            .caption(format!("{title}: DC-bus voltage"), ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)?;
        c.configure_mesh()
            .x_desc("t [s]")
            .y_desc("v_o [V]")
            .draw()?;
        let series: [(&[f64], RGBAColor, &str); 3] = [
            (&v_o, BLUE.mix(0.4), "v_o"),
            (&avg, RED.to_rgba(), "v_o (half-cycle average)"),
            (&vo_ref, BLACK.mix(0.6), "vo_ref"),
        ];
        for (y, colour, label) in series {
            c.draw_series(LineSeries::new(envelope(&ts, y, 2000), colour))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        c.configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()?;
        let (lo, hi) = range(&[&i_s, &ip_ref]);
        let mut c = ChartBuilder::on(&bottom)
            .caption("line current and i_p,ref", ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)?;
        c.configure_mesh().x_desc("t [s]").y_desc("[A]").draw()?;
        let series: [(&[f64], RGBAColor, &str); 2] = [
            (&i_s, BLUE.mix(0.5), "i_s"),
            (&ip_ref, RED.to_rgba(), "i_p,ref"),
        ];
        for (y, colour, label) in series {
            c.draw_series(LineSeries::new(envelope(&ts, y, 2000), colour))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        c.configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().with_context(|| format!("writing {}", path.display()))
}
