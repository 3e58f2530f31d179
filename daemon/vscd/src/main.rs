//! `vscd`: the command line of the controller daemon.
//!
//! - `vscd --check-config FILE`: validate (keys, ranges, CAN bus load) and
//!   exit 0, or print the error and exit 2;
//! - `vscd --emulate [CONFIG] [--lockstep] [--inject SEL[:P]@T]...`: daemon
//!   and emulated stage in one process, the paper's sequence, live status
//!   and summary; `--inject` has the stage inject a fault (`vsc-emu`'s
//!   selectors, [`vsc_emu::inject`]) to demonstrate a protection;
//! - `vscd [--interface IF] [CONFIG]`: the daemon on a CAN interface until
//!   SIGINT/SIGTERM; with `--stage-sequence` the stage is known to play the
//!   configuration's `[daemon]` load sequence by its own sample count
//!   (`vsc-emu --sequence`), so the summary measures the steps at those
//!   samples (the daemon must have seen the stage's first sample);
//! - `--json FILE` also writes the summary as JSON;
//! - telemetry on zenoh per `[telemetry]` (default: peer on
//!   tcp/127.0.0.1:7447), `--no-telemetry` turns it off;
//! - `--mcap DIR` records the run as MCAP files in DIR (`[record]`);
//! - `--force-bus-budget` (hidden, test only) lets `--emulate` run a loop
//!   rate over the bus-load budget, on the modelled bus of `bus.bitrate`,
//!   to show what the budget prevents (`tests/modelled_bus.rs`).
//!
//! Exit codes (table in `daemon/vscd/README.md`): 0 ok, 1 other (also: a
//! `--json` / `--record` file that could not be written at the end), 2
//! configuration error (also: a `--json` / `--record` path that cannot be
//! created, checked before the RT thread starts), 3 bus error, 4 stopped (a
//! stop signal or end of run) while a fault was latched, 5 the MCAP
//! recording failed (`record.required = true`, the default); see
//! [`vscd::RunEnd`].
//!
//! Signals: SIGINT, SIGTERM, SIGHUP and SIGQUIT stop the run (safe state
//! first, then the summary); SIGUSR1 asks the supervisor to reset a latched
//! fault.
//!
//! Nothing printed here may panic (a closed stderr or stdout must not cut
//! the stop short): every print goes through [`session::say`] /
//! [`session::say_out`], which count a failed write instead.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use vscd::output::OutputFile;
use vscd::session::{say, say_out};
use vscd::{Error, config, emulate, rig, session};

/// Exit code of an output path (`--json`, `--record`) that cannot be
/// created: refused before the run, like a configuration error.
const EXIT_OUTPUT_REFUSED: u8 = 2;

/// The vsc-hil controller daemon.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    /// Configuration file (default with --emulate: design example 2, embedded).
    config: Option<PathBuf>,
    /// Validate FILE and exit (0 valid, 2 invalid).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["emulate", "interface"])]
    check_config: Option<PathBuf>,
    /// Run against the emulated power stage in this process (in-process bus).
    #[arg(long, conflicts_with = "interface")]
    emulate: bool,
    /// With --emulate: lockstep emulator clock (deterministic, not real time).
    #[arg(long, requires = "emulate")]
    lockstep: bool,
    /// With --emulate: the emulated stage injects a fault, SEL[:PARAM]@T
    /// (T plant time [s]; repeatable), e.g. short_circuit@1.0,
    /// stuck_sensor:1@1.0, overvoltage_trip@1.0 (selectors as vsc-emu's).
    #[arg(long, value_name = "SEL[:P]@T", requires = "emulate")]
    inject: Vec<vsc_emu::inject::Injection>,
    /// CAN interface (default: bus.interface of the configuration).
    #[arg(long, value_name = "IF")]
    interface: Option<String>,
    /// Override rt.timing: "timer" or "sample".
    #[arg(long, value_name = "MODE")]
    timing: Option<String>,
    /// Override rt.priority (0 = normal scheduler).
    #[arg(long, value_name = "N")]
    priority: Option<u8>,
    /// Write the recorded ticks as CSV to FILE at the end.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// Write the summary as JSON to FILE at the end.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// On an interface: the stage plays the config's [daemon] load sequence
    /// by its own sample count (vsc-emu --sequence); measure the steps there.
    #[arg(long, conflicts_with = "emulate")]
    stage_sequence: bool,
    /// No live status line.
    #[arg(long, short)]
    quiet: bool,
    /// Record the run as MCAP files in DIR (turns [record] on, overrides record.dir).
    #[arg(long, value_name = "DIR")]
    mcap: Option<PathBuf>,
    /// Do not publish telemetry on zenoh (overrides telemetry.enabled).
    #[arg(long)]
    no_telemetry: bool,
    /// Test only: with --emulate, run a loop rate over the bus-load budget
    /// (on the modelled bus of bus.bitrate, to see it fail).
    #[arg(long, hide = true, requires = "emulate")]
    force_bus_budget: bool,
}

/// Writes an output file opened at the start; false (and the error said)
/// when it failed.
fn write_out(out: Option<OutputFile>, text: impl FnOnce() -> String) -> bool {
    let Some(out) = out else { return true };
    match out.write(text().as_bytes()) {
        Ok(()) => true,
        Err(e) => {
            say(format_args!("vscd: error: {e}"));
            false
        }
    }
}

fn write_json(out: Option<OutputFile>, summary: Option<&vscd::summary::Summary>) -> bool {
    write_out(out, || {
        summary.map_or_else(|| "null".to_string(), |s| s.to_json()) + "\n"
    })
}

fn fail(e: &Error) -> ExitCode {
    say(format_args!("vscd: error: {e}"));
    if let Error::Session(session::SessionError::Bus(b)) = e
        && let Some(h) = rig::hint(b)
    {
        say(format_args!("{h}"));
    }
    ExitCode::from(e.exit_code() as u8)
}

/// Reports a `--record` CSV that failed while the run wrote it (false then).
fn write_record(path: Option<&std::path::Path>, csv: &Option<Result<u64, String>>) -> bool {
    if let (Some(path), Some(Err(e))) = (path, csv) {
        say(format_args!("vscd: cannot write {}: {e}", path.display()));
        return false;
    }
    true
}

/// The telemetry and recording lines of the summary.
fn hub_lines(r: &session::RunReport) -> String {
    let mut s = String::new();
    match (&r.telemetry, &r.telemetry_error) {
        (Some(t), _) => s.push_str(&format!(
            "  telemetry: {} sample batches ({} samples), {} state, {} deadline, {} events, {} gaps, {} params queries, {} errors, {} dropped at the queue\n",
            t.sample_batches, t.sample_records, t.states, t.deadlines, t.events, t.gaps, t.queries, t.errors, r.telemetry_dropped
        )),
        (None, Some(e)) => s.push_str(&format!("  telemetry: {e}\n")),
        (None, None) => {}
    }
    match &r.recording {
        Some(Ok(rec)) => s.push_str(&format!(
            "  recording: {} file(s), {} messages ({} samples), {} dropped ({} ticks), {} gap records ({} ticks): {}\n",
            rec.files.len(),
            rec.messages.total(),
            rec.messages.samples,
            rec.dropped_items,
            rec.dropped_ticks,
            rec.messages.gaps,
            rec.gap_records.samples,
            rec.files
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )),
        Some(Err(e)) => {
            s.push_str(&format!("  recording FAILED: {e}\n"));
            if let Some(f) = &r.recording_failure {
                let st = f.stats.clone().unwrap_or_default();
                s.push_str(&format!(
                    "    at sample {} (state {}): {} messages ({} samples, {} bytes) written before it, {} items ({} ticks) refused after it; record.required = {}{}\n",
                    f.seq,
                    f.state.label(),
                    st.messages.total(),
                    st.messages.samples,
                    st.bytes,
                    st.dropped_items,
                    st.dropped_ticks,
                    r.recording_required,
                    if r.recording_required { " (exit 5)" } else { "" }
                ));
            }
        }
        None => {}
    }
    s
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(path) = &cli.check_config {
        return match config::load(Some(path)) {
            Ok(s) => {
                for w in &s.file.warnings {
                    say(format_args!("vscd: warning: {w}"));
                }
                let f = &s.file.report.feasibility;
                say_out(&format!(
                    "{}: ok ({}; {} Hz sampling, bus load {:.1} %; DC-bus design: crossover {:.2} Hz, sampled phase margin {:.1} deg, %I3 {:.2}, full-load steps {:.1} ..= {:.1} V)\n",
                    path.display(),
                    s.file.name,
                    s.file.rig.controller.f_sample_hz,
                    s.bus_load.load * 100.0,
                    f.crossover_rad_s / vsc_control::TAU,
                    f.sampled_phase_margin_deg,
                    f.i3_percent,
                    f.connection.min_v,
                    f.disconnection.max_v,
                ));
                ExitCode::SUCCESS
            }
            Err(e) => fail(&Error::from(e)),
        };
    }
    let loaded = if cli.force_bus_budget {
        config::load_over_budget(cli.config.as_deref())
    } else {
        config::load(cli.config.as_deref())
    };
    let mut settings = match loaded {
        Ok(s) => s,
        Err(e) => return fail(&Error::from(e)),
    };
    for w in &settings.file.warnings {
        say(format_args!("vscd: warning: {w}"));
    }
    if cli.force_bus_budget && settings.bus_load.load > settings.file.bus.max_bus_load {
        eprintln!(
            "vscd: warning: --force-bus-budget (test only): bus load {:.1} % over the {:.0} % budget",
            settings.bus_load.load * 100.0,
            settings.file.bus.max_bus_load * 100.0
        );
    }
    if let Some(t) = &cli.timing {
        settings.file.rt.timing = match t.as_str() {
            "timer" => vsc_config::daemon::Timing::Timer,
            "sample" => vsc_config::daemon::Timing::Sample,
            other => {
                say(format_args!(
                    "vscd: error: --timing {other:?}: accepted \"timer\" or \"sample\""
                ));
                return ExitCode::from(2);
            }
        };
    }
    if let Some(p) = cli.priority {
        if p > 99 {
            say(format_args!(
                "vscd: error: --priority {p}: accepted 0 ..= 99"
            ));
            return ExitCode::from(2);
        }
        settings.file.rt.priority = (p > 0).then_some(p);
    }
    if cli.no_telemetry {
        settings.file.telemetry.enabled = false;
    }
    if let Some(dir) = &cli.mcap {
        settings.file.record.enabled = true;
        settings.file.record.dir = dir.clone();
    }
    // The output files exist (created, writable) before anything runs: a
    // bad path is refused now, not at the end with the run's data lost.
    let outputs = OutputFile::create_opt("--json", cli.json.as_deref())
        .and_then(|j| OutputFile::create_opt("--record", cli.record.as_deref()).map(|r| (j, r)));
    // The --record file is written row by row by the hub (which opens it
    // again); created here only to refuse a bad path before the run.
    let (json_out, _record_checked) = match outputs {
        Ok(o) => o,
        Err(e) => {
            say(format_args!("vscd: error: {e}"));
            return ExitCode::from(EXIT_OUTPUT_REFUSED);
        }
    };
    let mut outputs_written = true;
    let signals = match session::Signals::install() {
        Ok(s) => s,
        Err(e) => {
            say(format_args!(
                "vscd: error: cannot install the signal handlers: {e}"
            ));
            return ExitCode::from(1);
        }
    };
    let status = !cli.quiet;
    if let Some(late) = cli
        .inject
        .iter()
        .find(|i| i.t_s >= settings.file.daemon.emulate_duration_s())
    {
        say(format_args!(
            "vscd: error: --inject {late}: T is not before the end of the run ({} s of plant time)",
            settings.file.daemon.emulate_duration_s()
        ));
        return ExitCode::from(2);
    }
    let summary = if cli.emulate {
        let opts = emulate::EmulateOptions {
            lockstep: cli.lockstep,
            status,
            keep_records: 0,
            record_csv: cli.record.clone(),
            inject: cli.inject.clone(),
        };
        emulate::run(&settings, opts, signals).map(|r| {
            outputs_written &= write_record(cli.record.as_deref(), &r.run.csv);
            outputs_written &= write_json(json_out, r.run.summary.as_ref());
            let mut s = r.run.summary.as_ref().map(|s| s.to_string()).unwrap_or_default();
            s.push_str(&hub_lines(&r.run));
            if r.run.interrupted {
                s.push_str(&format!(
                    "  stopped early by {}\n",
                    r.run.signal.unwrap_or("a signal")
                ));
            }
            let end = vscd::RunEnd::of(&r.run, outputs_written);
            let text = format!(
                "{s}  emulator: {} periods, plant time {:.3} s, {} duty ok, {} stale, {} bad, {} PWM watchdog trips, {} overruns, {} commands applied, max v_o {:.1} V\n",
                r.emu.periods,
                r.emu.plant_time_s,
                r.emu.duty_ok,
                r.emu.stale_duty,
                r.emu.duty_bad,
                r.emu.pwm_timeouts,
                r.emu.overruns,
                r.emu.commands_applied,
                r.emu.max_vo_v
            );
            let b = &r.stage_bus;
            let text = if settings.bitrate == vsc_proto::Bitrate::Virtual {
                text
            } else {
                format!(
                    "{text}  modelled bus: stage sent {} frames, {} through arbitration, {} refused (TX full), max queueing delay {:.3} ms\n",
                    b.sent,
                    b.delivered,
                    b.tx_full,
                    b.max_queue_delay_ns as f64 / 1e6
                )
            };
            (text, end)
        })
    } else {
        let iface = cli
            .interface
            .clone()
            .unwrap_or_else(|| settings.file.bus.interface.clone());
        let steps = if cli.stage_sequence {
            vscd::summary::StepSchedule::fixed(&emulate::stage_steps(&settings))
        } else {
            vscd::summary::StepSchedule::none()
        };
        rig::run(
            &settings,
            &iface,
            signals,
            status,
            steps,
            cli.record.clone(),
        )
        .map(|r| {
            outputs_written &= write_record(cli.record.as_deref(), &r.csv);
            outputs_written &= write_json(json_out, r.summary.as_ref());
            let mut s = r
                .summary
                .as_ref()
                .map(|s| s.to_string())
                .unwrap_or_default();
            s.push_str(&hub_lines(&r));
            if r.interrupted {
                s.push_str(&format!(
                    "  stopped by {}\n",
                    r.signal.unwrap_or("a signal")
                ));
            }
            let end = vscd::RunEnd::of(&r, outputs_written);
            (s, end)
        })
    };
    match summary {
        Ok((mut s, end)) => {
            let lost = session::print_failures();
            if lost > 0 {
                s.push_str(&format!(
                    "  {lost} line(s) not printed: stderr or stdout closed\n"
                ));
            }
            say_out(&s);
            if let Some(line) = end.line() {
                say(format_args!("{line}"));
            }
            ExitCode::from(end.exit_code())
        }
        Err(e) => fail(&Error::from(e)),
    }
}
