//! `vsc design --sweep`: the design-space figures of the paper, section 5,
//! as CSV tables and SVG plots.
//!
//! - Fig. 6: %I3 (eq. 19) against the natural frequency f_n, conventional and
//!   improved schemes at phase margins 45 and 60 deg;
//! - Fig. 7: closed-loop Bode plot of G_vl for both schemes designed at
//!   |G_vl(j2ws)| = 0.04, PM 45 deg;
//! - Fig. 8: maximum bus-voltage deviation (eq. 30) for a 1 kW step against f_n;
//! - Fig. 9: ITAE (eq. 32, T = 5 s) for a 1 kW step against f_n;
//! - Fig. 10: open-loop Bode plots of the 2 % I3, PM 45 deg designs with the
//!   line voltage at 0.7, 1.0 and 1.3 times nominal (controller gains fixed).
//!
//! Every number comes from `vsc_control::{design, analysis}`; this module only
//! samples, tabulates and draws. Points A and B of the paper (the 2 % I3
//! designs) are marked on Figs 6, 8 and 9.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;
use vsc_control::analysis::{self, ClosedLoop, ITAE_HORIZON_S, PowerStep};
use vsc_control::design::{self, Bandwidth, DcBusDesign, DcBusPlant, DesignSpec, Margin, Scheme};

/// Power step of Figs 8 and 9 \[W\].
pub const SWEEP_POWER_W: f64 = 1000.0;

/// Target of the Fig. 10 designs and of points A/B \[%\].
const TARGET_I3_PERCENT: f64 = 2.0;

/// Number of bandwidth samples of Figs 6, 8, 9.
const N_BANDWIDTH: usize = 300;

/// Number of frequency samples (log-spaced) of Figs 7, 10.
const N_FREQ: usize = 400;

/// The four curves of Figs 6, 8, 9: (scheme, phase margin \[deg\], legend,
/// CSV column prefix, colour).
const CURVES: [(Scheme, f64, &str, &str, RGBColor); 4] = [
    (
        Scheme::Conventional,
        45.0,
        "conventional, PM 45",
        "conventional_pm45",
        RED,
    ),
    (
        Scheme::Improved,
        45.0,
        "improved, PM 45",
        "improved_pm45",
        BLUE,
    ),
    (
        Scheme::Conventional,
        60.0,
        "conventional, PM 60",
        "conventional_pm60",
        RGBColor(230, 140, 0),
    ),
    (
        Scheme::Improved,
        60.0,
        "improved, PM 60",
        "improved_pm60",
        RGBColor(0, 150, 60),
    ),
];

/// Line-voltage factors of Fig. 10 with their colours.
const V1_FACTORS: [(f64, RGBColor); 3] = [(0.7, RED), (1.0, BLACK), (1.3, BLUE)];

/// One plotted curve.
#[derive(Clone)]
struct Series {
    /// CSV column name.
    key: String,
    /// Legend text.
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

/// A marked design point.
struct Marker {
    label: &'static str,
    at: (f64, f64),
}

/// Write Figs 6-10 into `out_dir` (created if missing) for `plant`: for each
/// figure a CSV table and an SVG plot. Returns the paths written.
pub fn write_sweep(out_dir: &Path, plant: &DcBusPlant) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let mut written = Vec::new();
    written.extend(fig6(out_dir, plant)?);
    written.extend(fig7(out_dir, plant)?);
    written.extend(fig8_fig9(out_dir, plant)?);
    written.extend(fig10(out_dir, plant)?);
    Ok(written)
}

fn make(
    plant: &DcBusPlant,
    scheme: Scheme,
    pm_deg: f64,
    bandwidth: Bandwidth,
) -> Result<DcBusDesign> {
    design::design(&DesignSpec {
        scheme,
        margin: Margin::PhaseMarginDeg(pm_deg),
        bandwidth,
        plant: *plant,
    })
    .with_context(|| format!("designing {scheme:?} at PM {pm_deg} deg, {bandwidth:?}"))
}

/// Natural frequencies of Figs 6, 8, 9 \[Hz\]: 0.5 Hz to 30 % of 2 f_grid
/// (30 Hz at 50 Hz), inside the range the simplified model of Fig. 2b covers.
fn bandwidth_grid(plant: &DcBusPlant) -> Vec<f64> {
    let (lo, hi) = (0.5, 0.6 * plant.grid_freq_hz);
    (0..N_BANDWIDTH)
        .map(|k| lo + (hi - lo) * k as f64 / (N_BANDWIDTH - 1) as f64)
        .collect()
}

/// Log-spaced frequencies \[Hz\] from 0.1 Hz to 20 f_grid (1 kHz at 50 Hz).
fn frequency_grid(plant: &DcBusPlant) -> Vec<f64> {
    let (lo, hi) = (0.1_f64.log10(), (20.0 * plant.grid_freq_hz).log10());
    (0..N_FREQ)
        .map(|k| 10f64.powf(lo + (hi - lo) * k as f64 / (N_FREQ - 1) as f64))
        .collect()
}

/// The 2 % I3 designs at PM 45 deg (points A and B).
fn points_ab(plant: &DcBusPlant) -> Result<(DcBusDesign, DcBusDesign)> {
    let bw = Bandwidth::TargetI3Percent(TARGET_I3_PERCENT);
    Ok((
        make(plant, Scheme::Conventional, 45.0, bw)?,
        make(plant, Scheme::Improved, 45.0, bw)?,
    ))
}

/// Evaluate `f` on each (scheme, PM) curve over the bandwidth grid; the CSV
/// has one column per curve.
fn bandwidth_sweep(
    plant: &DcBusPlant,
    f: impl Fn(&DcBusDesign) -> Result<f64>,
) -> Result<(Vec<f64>, Vec<Series>)> {
    let grid = bandwidth_grid(plant);
    let mut series = Vec::new();
    for (scheme, pm, label, key, color) in CURVES {
        let mut points = Vec::with_capacity(grid.len());
        for &f_n in &grid {
            let d = make(plant, scheme, pm, Bandwidth::NaturalFreqHz(f_n))?;
            points.push((f_n, f(&d)?));
        }
        series.push(Series {
            key: key.to_string(),
            label: label.to_string(),
            color,
            points,
        });
    }
    Ok((grid, series))
}

fn fig6(out: &Path, plant: &DcBusPlant) -> Result<Vec<PathBuf>> {
    let i3 = |d: &DcBusDesign| Ok(analysis::i3_percent(d)?);
    let (grid, series) = bandwidth_sweep(plant, i3)?;
    let (a, b) = points_ab(plant)?;
    let markers = [
        Marker {
            label: "A",
            at: (a.natural_freq_hz(), TARGET_I3_PERCENT),
        },
        Marker {
            label: "B",
            at: (b.natural_freq_hz(), TARGET_I3_PERCENT),
        },
    ];
    let csv = out.join("fig6_i3_vs_bandwidth.csv");
    write_columns(&csv, "f_n_hz", &grid, &series, "i3_percent")?;
    let svg = out.join("fig6_i3_vs_bandwidth.svg");
    let y_max = series_max(&series) * 1.05;
    single_plot(
        &svg,
        "Fig. 6: third harmonic of the line current (eq. 19)",
        "natural frequency f_n [Hz]",
        "%I3",
        range_of(&grid),
        0.0..y_max,
        &series,
        &markers,
    )?;
    Ok(vec![csv, svg])
}

fn fig7(out: &Path, plant: &DcBusPlant) -> Result<Vec<PathBuf>> {
    let bw = Bandwidth::TargetG2ws(0.04);
    let conv = make(plant, Scheme::Conventional, 45.0, bw)?;
    let imp = make(plant, Scheme::Improved, 45.0, bw)?;
    let freqs = frequency_grid(plant);
    let mut mag = Vec::new();
    let mut phase = Vec::new();
    for (d, color) in [(&conv, RED), (&imp, BLUE)] {
        let cl = ClosedLoop::new(d, 1.0)?;
        let name = format!("{:?} (f_n = {:.2} Hz)", d.scheme, d.natural_freq_hz()).to_lowercase();
        let w = |f: f64| std::f64::consts::TAU * f;
        let scheme = format!("{:?}", d.scheme).to_lowercase();
        mag.push(Series {
            key: format!("{scheme}_mag_db"),
            label: name.clone(),
            color,
            points: freqs
                .iter()
                .map(|&f| (f, 20.0 * cl.magnitude(w(f)).log10()))
                .collect(),
        });
        phase.push(Series {
            key: format!("{scheme}_phase_deg"),
            label: name,
            color,
            points: freqs.iter().map(|&f| (f, cl.phase_deg(w(f)))).collect(),
        });
    }
    let csv = out.join("fig7_closed_loop_bode.csv");
    let cols = [&mag[0], &phase[0], &mag[1], &phase[1]];
    write_named_columns(&csv, "f_hz", &freqs, &cols)?;
    let svg = out.join("fig7_closed_loop_bode.svg");
    let f2 = 2.0 * plant.grid_freq_hz;
    let markers = [Marker {
        label: "2 f_s",
        at: (f2, 20.0 * 0.04_f64.log10()),
    }];
    bode_plot(
        &svg,
        "Fig. 7: closed-loop G_vl at |G_vl(j2ws)| = 0.04, PM 45 deg",
        range_of(&freqs),
        &mag,
        &phase,
        &markers,
    )?;
    Ok(vec![csv, svg])
}

fn fig8_fig9(out: &Path, plant: &DcBusPlant) -> Result<Vec<PathBuf>> {
    let dev = |d: &DcBusDesign| {
        Ok(PowerStep::new(d, SWEEP_POWER_W)?
            .max_deviation()
            .value_v
            .abs())
    };
    let itae = |d: &DcBusDesign| Ok(PowerStep::new(d, SWEEP_POWER_W)?.itae(ITAE_HORIZON_S)?);
    let (a, b) = points_ab(plant)?;
    let mut written = Vec::new();
    type Metric<'a> = &'a dyn Fn(&DcBusDesign) -> Result<f64>;
    let figs: [(&str, &str, &str, &str, Metric<'_>); 2] = [
        (
            "fig8_max_deviation_vs_bandwidth",
            "Fig. 8: maximum bus-voltage deviation, 1 kW step (eq. 30)",
            "max |e_v| [V]",
            "max_deviation_v",
            &dev,
        ),
        (
            "fig9_itae_vs_bandwidth",
            "Fig. 9: ITAE, 1 kW step, T = 5 s (eq. 32)",
            "ITAE [V s^2]",
            "itae_v_s2",
            &itae,
        ),
    ];
    for (stem, title, y_label, unit, metric) in figs {
        let (grid, series) = bandwidth_sweep(plant, metric)?;
        let csv = out.join(format!("{stem}.csv"));
        write_columns(&csv, "f_n_hz", &grid, &series, unit)?;
        let markers = [
            Marker {
                label: "A",
                at: (a.natural_freq_hz(), metric(&a)?),
            },
            Marker {
                label: "B",
                at: (b.natural_freq_hz(), metric(&b)?),
            },
        ];
        let svg = out.join(format!("{stem}.svg"));
        // The low-bandwidth end dwarfs the rest; clip at 4x point A so the
        // region of interest stays readable (the CSV keeps every value).
        let y_max = series_max(&series).min(4.0 * markers[0].at.1);
        single_plot(
            &svg,
            title,
            "natural frequency f_n [Hz]",
            y_label,
            range_of(&grid),
            0.0..y_max,
            &series,
            &markers,
        )?;
        written.push(csv);
        written.push(svg);
    }
    Ok(written)
}

fn fig10(out: &Path, plant: &DcBusPlant) -> Result<Vec<PathBuf>> {
    let (conv, imp) = points_ab(plant)?;
    let freqs = frequency_grid(plant);
    let csv = out.join("fig10_open_loop_bode.csv");
    let mut cols: Vec<Series> = Vec::new();
    let mut written = Vec::new();
    for (d, stem, title) in [
        (
            &conv,
            "fig10a_open_loop_bode_conventional",
            "Fig. 10a: open loop, conventional, PM 45 deg, 2 % I3",
        ),
        (
            &imp,
            "fig10b_open_loop_bode_improved",
            "Fig. 10b: open loop, improved, PM 45 deg, 2 % I3",
        ),
    ] {
        let scheme = format!("{:?}", d.scheme).to_lowercase();
        let mut mag = Vec::new();
        let mut phase = Vec::new();
        for (k, color) in V1_FACTORS {
            let m = analysis::margins(d, k)?;
            let label = format!(
                "V1 x {k:.1}: PM {:.1} deg at {:.1} Hz",
                m.phase_margin_deg,
                m.crossover_rad_s / std::f64::consts::TAU
            );
            let w = |f: f64| std::f64::consts::TAU * f;
            let mag_pts: Vec<(f64, f64)> = freqs
                .iter()
                .map(|&f| (f, 20.0 * analysis::open_loop(d, k, w(f)).norm().log10()))
                .collect();
            let phase_pts: Vec<(f64, f64)> = freqs
                .iter()
                .map(|&f| (f, analysis::open_loop_phase_deg(d, w(f))))
                .collect();
            mag.push(Series {
                key: format!("{scheme}_v1x{k:.1}_mag_db"),
                label: label.clone(),
                color,
                points: mag_pts,
            });
            phase.push(Series {
                key: format!("{scheme}_v1x{k:.1}_phase_deg"),
                label,
                color,
                points: phase_pts,
            });
        }
        for (m, p) in mag.iter().zip(&phase) {
            cols.push(m.clone());
            cols.push(p.clone());
        }
        let svg = out.join(format!("{stem}.svg"));
        bode_plot(&svg, title, range_of(&freqs), &mag, &phase, &[])?;
        written.push(svg);
    }
    let cols: Vec<&Series> = cols.iter().collect();
    write_named_columns(&csv, "f_hz", &freqs, &cols)?;
    written.insert(0, csv);
    Ok(written)
}

/// CSV with `x` first and one column `<key>_<unit>` per series.
fn write_columns(
    path: &Path,
    x_name: &str,
    x: &[f64],
    series: &[Series],
    unit: &str,
) -> Result<()> {
    let renamed: Vec<Series> = series
        .iter()
        .map(|s| Series {
            key: format!("{}_{unit}", s.key),
            ..s.clone()
        })
        .collect();
    let cols: Vec<&Series> = renamed.iter().collect();
    write_named_columns(path, x_name, x, &cols)
}

/// CSV with `x` first and one column per series, named by its key.
fn write_named_columns(path: &Path, x_name: &str, x: &[f64], cols: &[&Series]) -> Result<()> {
    let write = || -> Result<()> {
        let mut f = BufWriter::new(File::create(path)?);
        write!(f, "{x_name}")?;
        for s in cols {
            write!(f, ",{}", s.key)?;
        }
        writeln!(f)?;
        for (k, xv) in x.iter().enumerate() {
            write!(f, "{xv:.6e}")?;
            for s in cols {
                let y = s
                    .points
                    .get(k)
                    .map(|p| p.1)
                    .ok_or_else(|| anyhow!("short series"))?;
                write!(f, ",{y:.9e}")?;
            }
            writeln!(f)?;
        }
        f.flush()?;
        Ok(())
    };
    write().with_context(|| format!("writing {}", path.display()))
}

fn range_of(x: &[f64]) -> Range<f64> {
    let lo = x.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = x.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    lo..hi
}

fn series_max(series: &[Series]) -> f64 {
    series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
}

fn padded(lo: f64, hi: f64) -> Range<f64> {
    if hi > lo {
        let pad = 0.05 * (hi - lo);
        (lo - pad)..(hi + pad)
    } else {
        (lo - 1.0)..(lo + 1.0)
    }
}

#[allow(clippy::too_many_arguments)]
fn single_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: Range<f64>,
    y: Range<f64>,
    series: &[Series],
    markers: &[Marker],
) -> Result<()> {
    let draw = || -> Result<()> {
        let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        draw_panel(&root, title, x_label, y_label, x, y, series, markers)?;
        root.present()?;
        Ok(())
    };
    draw().with_context(|| format!("writing {}", path.display()))
}

fn bode_plot(
    path: &Path,
    title: &str,
    f_hz: Range<f64>,
    mag: &[Series],
    phase: &[Series],
    markers: &[Marker],
) -> Result<()> {
    let draw = || -> Result<()> {
        let root = SVGBackend::new(path, (900, 800)).into_drawing_area();
        root.fill(&WHITE)?;
        let (top, bottom) = root.split_vertically(420);
        let mag_lo = mag
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .fold(f64::INFINITY, f64::min)
            .max(-120.0);
        let mag_hi = mag
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .fold(f64::NEG_INFINITY, f64::max);
        let ph_lo = phase
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .fold(f64::INFINITY, f64::min);
        let ph_hi = phase
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .fold(f64::NEG_INFINITY, f64::max);
        let fx = f_hz.clone().log_scale();
        draw_panel(
            &top,
            title,
            "f [Hz]",
            "magnitude [dB]",
            fx,
            padded(mag_lo, mag_hi),
            mag,
            markers,
        )?;
        let fx = f_hz.log_scale();
        draw_panel(
            &bottom,
            "",
            "f [Hz]",
            "phase [deg]",
            fx,
            padded(ph_lo, ph_hi),
            phase,
            &[],
        )?;
        root.present()?;
        Ok(())
    };
    draw().with_context(|| format!("writing {}", path.display()))
}

#[allow(clippy::too_many_arguments)]
fn draw_panel<X>(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: X,
    y: Range<f64>,
    series: &[Series],
    markers: &[Marker],
) -> Result<()>
where
    X: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
{
    let mut c = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(65)
        .build_cartesian_2d(x, y.clone())?;
    c.configure_mesh().x_desc(x_label).y_desc(y_label).draw()?;
    for s in series {
        let color = s.color;
        c.draw_series(LineSeries::new(
            s.points
                .iter()
                .copied()
                .filter(|p| p.1.is_finite() && y.contains(&p.1)),
            color.stroke_width(2),
        ))?
        .label(s.label.as_str())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    for m in markers {
        c.draw_series(std::iter::once(Circle::new(m.at, 5, BLACK.filled())))?;
        c.draw_series(std::iter::once(Text::new(
            m.label.to_string(),
            m.at,
            ("sans-serif", 16).into_font(),
        )))?;
    }
    c.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_writes_every_figure_and_point_a_matches_the_paper() {
        let plant = DcBusPlant {
            v1_peak: 230.0 * std::f64::consts::SQRT_2,
            vo_ref: 400.0,
            co: 1.1e-3,
            grid_freq_hz: 50.0,
        };
        let dir = std::env::temp_dir().join(format!("vsc-sweep-test-{}", std::process::id()));
        let files = write_sweep(&dir, &plant).unwrap();
        assert_eq!(files.len(), 11, "{files:?}");
        for f in &files {
            let text = std::fs::read_to_string(f).unwrap();
            assert!(text.len() > 1000, "{} is too short", f.display());
            if f.extension().is_some_and(|e| e == "svg") {
                assert!(text.contains("<svg"));
            }
        }
        // Fig. 6 CSV: interpolate the conventional PM 45 column at 2 % and
        // find the paper's 4.75 Hz (point A).
        let csv = std::fs::read_to_string(dir.join("fig6_i3_vs_bandwidth.csv")).unwrap();
        let rows: Vec<Vec<f64>> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        let k = rows.iter().position(|r| r[1] >= 2.0).unwrap();
        let (f0, y0, f1, y1) = (rows[k - 1][0], rows[k - 1][1], rows[k][0], rows[k][1]);
        let f_a = f0 + (2.0 - y0) * (f1 - f0) / (y1 - y0);
        assert!((f_a - 4.75).abs() < 0.02, "{f_a}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
