//! `vsc log FILE.mcap...`: the summary of a recorded run (one file, or the
//! rotated files of one run in order): duration, messages per channel, the
//! rig and configuration, the events and faults, v_o min/max/mean, the
//! DC-bus deviation of the half-grid-cycle average of v_o from vo_ref and
//! the settling after it, and the line-current harmonics of the last second
//! in Running state. `--json` prints it as JSON; `--csv` exports the
//! samples, `--plot` draws v_o, i_s and i_p,ref; `--recover OUT.mcap`
//! rewrites a killed recording (no footer) into a finished file first and
//! summarises that.

mod analysis;
mod export;

use std::path::PathBuf;

use anyhow::{Context, Result};
use vsc_recorder::{RunData, read_run_streaming, recover};

use analysis::LogSummary;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// MCAP file(s) of a run (several: its rotated files, in order).
    #[arg(required = true, value_name = "FILE.mcap")]
    pub files: Vec<PathBuf>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Export every sample to this CSV file.
    #[arg(long, value_name = "OUT.csv")]
    pub csv: Option<PathBuf>,
    /// Plot v_o, i_s and i_p,ref over time into this SVG file.
    #[arg(long, value_name = "OUT.svg")]
    pub plot: Option<PathBuf>,
    /// Recover a killed recording (FILE has no footer) into OUT.mcap, then
    /// summarise OUT.mcap.
    #[arg(long, value_name = "OUT.mcap")]
    pub recover: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    let mut files = args.files.clone();
    let mut recovered = None;
    if let Some(out) = &args.recover {
        anyhow::ensure!(
            files.len() == 1,
            "--recover takes one input file ({} given)",
            files.len()
        );
        let rep = recover(&files[0], out).context("--recover")?;
        if !args.json {
            println!(
                "recovered {} -> {}: {} messages ({} samples), input {}{}",
                files[0].display(),
                out.display(),
                rep.messages.total(),
                rep.messages.samples,
                if rep.truncated {
                    "truncated"
                } else {
                    "complete"
                },
                rep.problem
                    .as_deref()
                    .map(|p| format!(" (stopped at: {p})"))
                    .unwrap_or_default()
            );
        }
        recovered = Some(rep);
        files = vec![out.clone()];
    }
    let mut s = summarise_files(&files, args.csv.as_deref(), args.plot.as_deref())?;
    s.recovered = recovered;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print!("{}", text(&s));
        for p in [&args.csv, &args.plot].into_iter().flatten() {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

/// The summary of `files` (one run, in order), writing the CSV and the plot
/// on the way: two streaming passes over the files (analysis.rs), so memory
/// does not grow with the recording.
fn summarise_files(
    files: &[PathBuf],
    csv_path: Option<&std::path::Path>,
    plot_path: Option<&std::path::Path>,
) -> Result<LogSummary> {
    let mut p1 = analysis::FirstPass::default();
    let runs: Vec<RunData> = files
        .iter()
        .map(|f| {
            read_run_streaming(f, |t, lt| p1.push(&on_file_axis(t, lt)))
                .map_err(anyhow::Error::from)
        })
        .collect::<Result<_>>()?;
    let mut p2 = analysis::SecondPass::new(&p1);
    let mut csv = csv_path.map(export::CsvOut::create).transpose()?;
    let mut plot = plot_path
        .is_some()
        .then(|| export::PlotData::new(p1.count() as usize, p1.ranges));
    let mut csv_error = None;
    for f in files {
        read_run_streaming(f, |t, lt| {
            let t = on_file_axis(t, lt);
            let a = p2.push(&t);
            if let Some(c) = csv.as_mut()
                && csv_error.is_none()
                && let Err(e) = c.row(&t, a)
            {
                csv_error = Some(e);
            }
            if let Some(p) = plot.as_mut() {
                p.push(&t, a);
            }
        })?;
    }
    if let Some(e) = csv_error {
        return Err(e);
    }
    let s = analysis::summarise_passes(&runs, &p1, &p2);
    if let Some(c) = csv {
        c.finish()?;
    }
    if let (Some(svg), Some(data)) = (plot_path, plot) {
        let title = s
            .rig_id
            .clone()
            .unwrap_or_else(|| files[0].display().to_string());
        export::write_plot(svg, &title, data)?;
    }
    Ok(s)
}

/// A tick on the files' time axis: `t_ns` replaced by the message's
/// `log_time` (plant time for a lockstep run, the wall clock in real time;
/// `vsc.file` `time_base`), as the events are.
fn on_file_axis(t: vsc_payload::TickRecord, log_time: u64) -> vsc_payload::TickRecord {
    vsc_payload::TickRecord {
        t_ns: log_time,
        ..t
    }
}

/// The ticks of the files in order, on the files' time axis (tests: in
/// memory); `summarise_files` streams the same.
#[cfg(test)]
fn merge(runs: &[RunData]) -> analysis::Merged {
    analysis::Merged {
        ticks: runs
            .iter()
            .flat_map(|r| {
                r.ticks
                    .iter()
                    .zip(&r.tick_log_times)
                    .map(|(t, &lt)| on_file_axis(*t, lt))
            })
            .collect(),
    }
}

fn opt(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.3} {unit}"))
}

/// The human-readable summary.
fn text(s: &LogSummary) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    for f in &s.files {
        let _ = writeln!(
            o,
            "file {} ({:.1} MB, {})",
            f.path,
            f.bytes as f64 / 1e6,
            if f.complete {
                "complete".to_string()
            } else {
                format!(
                    "NOT finished: {}; recover with `vsc log {} --recover OUT.mcap`",
                    f.problem.as_deref().unwrap_or("no footer"),
                    f.path
                )
            }
        );
    }
    let _ = writeln!(
        o,
        "rig {}, config {}",
        s.rig_id.as_deref().unwrap_or("?"),
        s.config_name.as_deref().unwrap_or("?")
    );
    if !s.gains.is_empty() {
        let g: Vec<String> = s.gains.iter().map(|(k, v)| format!("{k}={v}")).collect();
        let _ = writeln!(o, "gains {}", g.join(" "));
    }
    let _ = writeln!(
        o,
        "duration {:.3} s (samples {:.3} s at {}, {} missing)",
        s.duration_s,
        s.samples_span_s,
        opt(s.sample_rate_hz, "Hz"),
        s.missing_samples
    );
    let m: Vec<String> = s.messages.iter().map(|(k, v)| format!("{k} {v}")).collect();
    let _ = writeln!(o, "messages {}", m.join(", "));
    let _ = writeln!(
        o,
        "time base: {}",
        s.time_base.as_deref().unwrap_or("? (no vsc.file metadata)")
    );
    let g = &s.gaps;
    if g.records == 0 {
        let _ = writeln!(o, "gaps: none (no record lost before the file)");
    } else {
        let by: Vec<String> = g.lost.iter().map(|(k, v)| format!("{k} {v}")).collect();
        let _ = writeln!(
            o,
            "gaps: {} records, {} samples lost ({})",
            g.records,
            g.samples_lost,
            by.join(", ")
        );
        for x in g.list.iter().take(10) {
            let _ = writeln!(
                o,
                "  {} seq {}..={} ({} lost, {})",
                x.channel,
                x.first_seq,
                x.last_seq,
                x.count,
                x.reason.label()
            );
        }
        if g.list.len() > 10 {
            let _ = writeln!(o, "  ... {} more", g.list.len() - 10);
        }
    }
    let _ = writeln!(o, "events ({}):", s.events.len());
    for e in &s.events {
        let mut line = format!("  {:>9.3} s  {} -> {} ({})", e.t_s, e.from, e.to, e.cause);
        if !e.faults.is_empty() {
            line += &format!(" faults: {}", e.faults.join(","));
        }
        if !e.latched.is_empty() {
            line += &format!(" latched: {}", e.latched.join(","));
        }
        let _ = writeln!(o, "{line}");
    }
    let _ = writeln!(
        o,
        "faults seen: {}",
        if s.faults.is_empty() {
            "none".to_string()
        } else {
            s.faults.join(", ")
        }
    );
    if let Some(v) = s.v_o {
        let _ = writeln!(
            o,
            "v_o min {:.2} V, max {:.2} V, mean {:.2} V",
            v.min_v, v.max_v, v.mean_v
        );
    }
    match s.dc_bus {
        Some(d) => {
            let _ = writeln!(
                o,
                "DC bus ({:.1} ms average, Running): largest deviation {:.3} V ({:+.3} V) at {:.4} s from vo_ref {:.1} V; settling to +-0.5 %: {}",
                d.window_s * 1e3,
                d.deviation_v,
                d.extreme_v,
                d.at_s,
                d.vo_ref_v,
                d.settling_s
                    .map_or_else(|| "not settled by the end".into(), |x| format!("{x:.4} s"))
            );
        }
        None => {
            let _ = writeln!(o, "DC bus: no Running interval");
        }
    }
    if let Some(c) = &s.compliance {
        o.push_str(&crate::sim_cmd::format_compliance(c));
    }
    match &s.harmonics {
        Some(lh) => {
            let h = &lh.figures;
            let _ = writeln!(
                o,
                "line current, last {:.3} s of Running ({} cycles at {:.2} Hz, I1 {:.3} A peak): {}",
                lh.window_s,
                h.cycles,
                lh.f_grid_hz,
                h.i1_peak_a,
                h.orders_text(3)
            );
        }
        None if s.topology.as_deref() == Some("split") => {
            let _ = writeln!(
                o,
                "line current: not recorded (split topology: the stage samples it)"
            );
        }
        None => {
            let _ = writeln!(o, "line current: no whole grid cycle in Running state");
        }
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsc_recorder::{Compression, Item, Recorder, RecorderSettings};
    use vsc_recorder::{read_run, synthetic};

    fn record(dir: &std::path::Path) -> PathBuf {
        let _ = std::fs::remove_dir_all(dir);
        let s = RecorderSettings {
            dir: dir.into(),
            prefix: "rig-3".into(),
            max_file_bytes: 0,
            max_file_s: 0.0,
            compression: Compression::Zstd,
            flush_s: 1.0,
        };
        let rec = Recorder::start(s, synthetic::meta("rig-3")).unwrap();
        for e in synthetic::events(true) {
            assert!(rec.send_blocking(Item::Event(e)));
        }
        for k in 0..400 {
            assert!(rec.send_blocking(Item::Ticks(synthetic::ticks(k * 100, k * 100 + 100))));
        }
        rec.finish().unwrap().files.remove(0)
    }

    #[test]
    fn summary_of_a_synthetic_run() {
        let dir = std::env::temp_dir().join(format!("vsc-log-test-{}", std::process::id()));
        let f = record(&dir);
        let run = read_run(&f).unwrap();
        let merged = merge(std::slice::from_ref(&run));
        let s = analysis::summarise(std::slice::from_ref(&run), &merged);
        assert_eq!(s.messages["/samples"], 40_000);
        assert_eq!(s.messages["/events"], 5);
        assert_eq!(s.rig_id.as_deref(), Some("rig-3"));
        assert_eq!(s.config_name.as_deref(), Some("example2"));
        assert!((s.sample_rate_hz.unwrap() - 20_000.0).abs() < 1e-6);
        assert_eq!(s.missing_samples, 0);
        assert_eq!(s.faults, vec!["overcurrent".to_string()]);
        assert!((s.events[3].t_s - 1.5).abs() < 1e-9);
        let v = s.v_o.unwrap();
        assert!(v.max_v > 402.0 && v.max_v <= 402.5, "{v:?}");
        // The synthetic step: -6 V x (ramp over 20 ms) x exp(-t / 30 ms)
        // from 0.8 s; its 10 ms trailing mean (computed independently with
        // a direct sum) bottoms at -2.883574 V at 0.8243 s and stays inside
        // +-2 V from 0.83810 s on: settling 13.8 ms after the peak. The
        // 100 Hz ripple averages out over the window.
        let d = s.dc_bus.unwrap();
        assert!((d.window_s - 0.01).abs() < 1e-9);
        assert!((d.extreme_v + 2.883_574).abs() < 1e-5, "{d:?}");
        assert!((d.at_s - 0.8243).abs() < 1e-9, "{d:?}");
        assert!((d.settling_s.unwrap() - 0.0138).abs() < 1e-9, "{d:?}");
        // i_s: fundamental 5.9 A with a 3 % third harmonic.
        let h = &s.harmonics.as_ref().unwrap().figures;
        assert_eq!(h.cycles, 50);
        assert!((h.i3_percent - 3.0).abs() < 1e-6, "{h:?}");
        assert!(h.i5_percent < 1e-6 && h.i9_percent < 1e-6);
        assert!((h.thd_percent - 3.0).abs() < 1e-6);
        assert!((h.i1_peak_a - 5.9).abs() < 1e-9);
        // Its verdict, by hand: I1 = 5.9 / sqrt 2 = 4.172 A rms, I3 = 3 %
        // of it = 0.1252 A <= 2.30 A (IEC class A); 3 % <= 4 % of I_L and
        // TDD 3 % <= 5 % (IEEE 519-2022, < 20): both pass, the least
        // margin at the 3rd, (4 - 3) / 4 = 25 % for IEEE.
        let c = s.compliance.as_ref().unwrap();
        assert!(c.pass, "{c:?}");
        assert!((c.fundamental_rms_a - 5.9 / 2f64.sqrt()).abs() < 1e-9);
        assert_eq!(c.ieee_519.worst_order, 3);
        assert!((c.ieee_519.worst_margin_fraction - 0.25).abs() < 1e-6);
        assert_eq!(c.iec_61000_3_2_class_a.worst_order, 3);
        let o3 = &c.iec_61000_3_2_class_a.orders[1];
        assert!((o3.value - 0.03 * 5.9 / 2f64.sqrt()).abs() < 1e-7, "{o3:?}");
        let txt = text(&s);
        assert!(
            txt.contains("IEC 61000-3-2:2018+A1:2020 class A: PASS"),
            "{txt}"
        );
        assert!(txt.contains("%I3 3.000"), "{txt}");
        assert!(txt.contains("running -> fault (trip)"), "{txt}");
        assert!(txt.contains("gaps: none"), "{txt}");
        assert!(txt.contains("time base: wall"), "{txt}");

        // The files streamed (twice) give the summary of the ticks in
        // memory, figure for figure.
        let streamed = summarise_files(std::slice::from_ref(&f), None, None).unwrap();
        assert_eq!(
            serde_json::to_string(&streamed).unwrap(),
            serde_json::to_string(&s).unwrap()
        );

        // CSV and plot.
        let csv = dir.join("out.csv");
        let svg = dir.join("out.svg");
        run_args(&f, &csv, &svg);
        let text = std::fs::read_to_string(&csv).unwrap();
        assert_eq!(text.lines().count(), 40_001);
        assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn run_args(f: &std::path::Path, csv: &std::path::Path, svg: &std::path::Path) {
        run(Args {
            files: vec![f.into()],
            json: true,
            csv: Some(csv.into()),
            plot: Some(svg.into()),
            recover: None,
        })
        .unwrap();
    }

    #[test]
    fn the_passes_hold_bounded_state_over_an_hour_of_ticks() {
        // An hour at 20 kHz, all Running: the harmonics ring stays at one
        // second of ticks; nothing else grows.
        let mut p1 = analysis::FirstPass::default();
        let tick = |k: u64| vsc_payload::TickRecord {
            seq: k,
            t_ns: k * 50_000,
            v_o: 400.0 + ((k % 400) as f64 - 200.0) * 1e-3,
            vo_ref: 400.0,
            i_s: (core::f64::consts::TAU * k as f64 / 400.0).cos(),
            omega: core::f64::consts::TAU * 50.0,
            state: vsc_proto::DaemonState::Running as u8,
            ..Default::default()
        };
        let n = 72_000_000u64;
        for k in (0..n).step_by(1000) {
            p1.push(&tick(k));
        }
        // The first pass saw every 1000th tick: a 20 Hz "rate"; use the
        // real one for the second.
        let mut p1 = analysis::FirstPass::default();
        p1.push(&tick(0));
        p1.push(&tick(n - 1));
        let mut p2 = analysis::SecondPass::new(&p1);
        for k in 0..2_000_000 {
            p2.push(&tick(k));
        }
        assert_eq!(p2.ring_len(), (20_000, 20_000));
        let (lh, _) = p2.line_harmonics_and_compliance(0).expect("harmonics");
        let h = lh.figures;
        assert_eq!(h.cycles, 50);
        assert!((h.i1_peak_a - 1.0).abs() < 1e-9, "{h:?}");
    }

    #[test]
    fn gaps_are_reported_from_the_gap_records() {
        let dir = std::env::temp_dir().join(format!("vsc-log-gaps-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let s = RecorderSettings {
            dir: dir.clone(),
            prefix: "rig-3".into(),
            max_file_bytes: 0,
            max_file_s: 0.0,
            compression: Compression::Zstd,
            flush_s: 1.0,
        };
        let rec = Recorder::start(s, synthetic::meta("rig-3")).unwrap();
        for k in 0..100 {
            if k == 30 || k == 31 {
                continue; // lost upstream: 200 ticks, reported below
            }
            assert!(rec.send_blocking(Item::Ticks(synthetic::ticks(k * 100, k * 100 + 100))));
        }
        assert!(rec.send(Item::Gap(vsc_recorder::GapMsg {
            t_ns: synthetic::tick(3000).t_ns,
            channel: "/samples".into(),
            first_seq: 3000,
            last_seq: 3199,
            count: 200,
            reason: vsc_recorder::GapReason::RtRingFull,
        })));
        let f = rec.finish().unwrap().files.remove(0);
        let run = read_run(&f).unwrap();
        let s = analysis::summarise(
            std::slice::from_ref(&run),
            &merge(std::slice::from_ref(&run)),
        );
        assert_eq!(s.missing_samples, 200);
        assert_eq!((s.gaps.records, s.gaps.samples_lost), (1, 200));
        assert_eq!(s.gaps.lost["/samples rt_ring_full"], 200);
        let txt = text(&s);
        assert!(
            txt.contains("gaps: 1 records, 200 samples lost (/samples rt_ring_full 200)"),
            "{txt}"
        );
        assert!(
            txt.contains("/samples seq 3000..=3199 (200 lost, rt_ring_full)"),
            "{txt}"
        );
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["gaps"]["samples_lost"], 200);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn missing_and_garbled_files_are_clear_errors() {
        let dir = std::env::temp_dir().join(format!("vsc-log-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.mcap");
        std::fs::write(&bad, b"garbage").unwrap();
        let e = |p: &std::path::Path| {
            format!(
                "{:#}",
                run(Args {
                    files: vec![p.into()],
                    json: false,
                    csv: None,
                    plot: None,
                    recover: None,
                })
                .unwrap_err()
            )
        };
        assert!(e(&bad).contains("is not an MCAP file"), "{}", e(&bad));
        let missing = dir.join("nope.mcap");
        assert!(e(&missing).contains("No such file"), "{}", e(&missing));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
