//! `vsc-emu`: the emulated power stage on a SocketCAN interface.
//!
//! `vsc-emu --interface vcan0 --clock lockstep|realtime [--config FILE]`
//! runs until SIGINT/SIGTERM (or a `DaemonStatus` in state shutdown) and
//! prints its counters. `--config` takes the same TOML as
//! `config/example*.toml`; only `[plant]` (and `[scenario].vo_init_v` as the
//! initial bus voltage) are used, plus, with `--sequence`, the `[daemon]`
//! table's sequence (`vo_init_v`, `load_ohm`, `connect_s`, `disconnect_s`,
//! run length `duration_s` or the sequence's end), which the stage then plays
//! by its own period count (`vsc_emu::sequence`): deterministic in lockstep,
//! and on the same sample axis `vscd --stage-sequence` measures the steps on.
//!
//! `--inject SEL[:PARAM]@T` (repeatable; parsed and scheduled by
//! [`vsc_emu::inject`], shared with `vscd --emulate --inject`) arms fault `SEL` (an `EmuFault`
//! label: `drop_samples`, `corrupt_crc`, `freeze_counter`, `delay_samples`,
//! `bus_off`, `overvoltage_trip`, `pwm_stuck`, `grid_loss`, `stuck_sensor`,
//! `short_circuit`, `none`) with `PARAM` (default 0; meaning as in
//! `EmuCommand.fault_param`) from the first sample at plant time `T` \[s\]
//! (sample `round(T / Ts)`), outside the command stream
//! (`Emulator::inject`): a sequence's load commands do not clear it.
//!
//! `--topology split` (default: the config's `control.topology`, else
//! full) runs the stage firmware (`vsc-stage`: PLL, current
//! loop, overcurrent trip `--i-trip-a`, reference watchdog
//! `--pwm-timeout-ms`) in the emulator: a StageReport every
//! `--report-divider` periods (default: the config's
//! `control.voltage_divider`, the outer rate of both topologies), a
//! Reference answering each. The controller parameters of the inner loops
//! come from `--config`, which split needs. With `--sequence` the load
//! commands are applied at the same samples as in the full topology
//! (`vsc_emu::sequence::acting_sample`), by the emulator's own period count.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};
use vsc_bus::{SocketCanBus, SocketCanOptions};
use vsc_emu::inject::{Injection, run_with_injections};
use vsc_emu::sequence::{Sequencer, StageSide, by_period, paper_sequence};
use vsc_emu::{EmuClock, EmuConfig, Emulator, StageParams, Topology};
use vsc_plant::{Load, PlantParams};
use vsc_proto::{CanBase, MsgKind};

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ClockArg {
    Lockstep,
    Realtime,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum TopologyArg {
    /// Samples out every period, Duty in: the daemon runs every loop.
    Full,
    /// The stage runs vsc-stage; StageReport / Reference at the outer rate.
    Split,
}

/// Emulated single-phase VSC power stage on CAN.
#[derive(Debug, Parser)]
#[command(name = "vsc-emu", version)]
struct Cli {
    /// SocketCAN interface.
    #[arg(long, default_value = "vcan0")]
    interface: String,
    /// Pacing: wait for each Duty (lockstep) or a fixed-rate clock (realtime).
    #[arg(long, value_enum, default_value = "lockstep")]
    clock: ClockArg,
    /// Configuration file (config/example*.toml format); Table 1 plant if omitted.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Initial DC-bus voltage [V] (default: the config's scenario vo_init_v, else the grid peak).
    #[arg(long)]
    vo0: Option<f64>,
    /// Initial resistive load [ohm] (default: none).
    #[arg(long)]
    load_ohm: Option<f64>,
    /// CAN id base (decimal or 0x hex).
    #[arg(long, default_value = "0x100", value_parser = parse_u16)]
    base: u16,
    /// PWM watchdog timeout [ms].
    #[arg(long, default_value_t = 1.0)]
    pwm_timeout_ms: f64,
    /// StageStatus period [ms] (0 = off).
    #[arg(long, default_value_t = 10.0)]
    status_period_ms: f64,
    /// Stop after this much plant time [s] (default: run until signalled,
    /// or with --sequence the sequence's run length).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Play the config's [daemon] load sequence by the stage's own period
    /// count (needs --config).
    #[arg(long, requires = "config")]
    sequence: bool,
    /// Inject a fault: SEL[:PARAM]@T, e.g. drop_samples:10@0.5,
    /// short_circuit@1.0, none@1.2 (T = plant time [s]; repeatable).
    #[arg(long)]
    inject: Vec<Injection>,
    /// Lockstep: wall time to wait for each answer [ms] (default: the PWM
    /// watchdog timeout); unanswered periods count toward the watchdog.
    #[arg(long)]
    answer_wait_ms: Option<f64>,
    /// Topology (default: the config's control.topology, else full).
    #[arg(long, value_enum)]
    topology: Option<TopologyArg>,
    /// Split: a StageReport every N sampling periods (default: the
    /// config's control.voltage_divider).
    #[arg(long)]
    report_divider: Option<u32>,
    /// Split: the stage's overcurrent trip [A].
    #[arg(long, default_value_t = vsc_stage::DEFAULT_I_TRIP_A)]
    i_trip_a: f64,
}

fn parse_u16(s: &str) -> Result<u16, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u16::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|e| format!("{s:?}: {e}"))
}

fn ms_to_ns(ms: f64, what: &str) -> Result<u64> {
    anyhow::ensure!(
        ms.is_finite() && ms >= 0.0,
        "{what} = {ms} ms must be finite and >= 0"
    );
    Ok((ms * 1e6).round() as u64)
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let sim = match &cli.config {
        Some(p) => Some(
            vsc_config::load_file(p)
                .with_context(|| format!("loading configuration {}", p.display()))?,
        ),
        None => None,
    };
    let plant = sim.as_ref().map_or_else(PlantParams::table1, |c| c.plant);
    let vo0_cfg = sim
        .as_ref()
        .and_then(|c| c.scenario.as_ref())
        .map(|s| s.vo_init_v);
    // The [daemon] table, with the sequence and its initial bus voltage.
    let daemon = match (&cli.config, cli.sequence) {
        (Some(p), true) => Some(
            vsc_config::daemon::load_daemon_file(p)
                .with_context(|| format!("loading the [daemon] sequence of {}", p.display()))?
                .daemon,
        ),
        _ => None,
    };
    let vo0_cfg = daemon.as_ref().map(|d| d.vo_init_v).or(vo0_cfg);
    let mut cfg = EmuConfig::new(plant);
    if let Some(v) = cli.vo0.or(vo0_cfg) {
        cfg.vo0_v = v;
    }
    if let Some(ohm) = cli.load_ohm {
        cfg.load = Load::Resistor { ohm };
    }
    cfg.base = CanBase::new(cli.base)?;
    cfg.clock = match cli.clock {
        ClockArg::Lockstep => EmuClock::Lockstep,
        ClockArg::Realtime => EmuClock::Realtime,
    };
    cfg.pwm_timeout_ns = ms_to_ns(cli.pwm_timeout_ms, "--pwm-timeout-ms")?;
    cfg.status_period_ns = ms_to_ns(cli.status_period_ms, "--status-period-ms")?;
    // The flag, else the config's control.topology, else full.
    let topology = cli
        .topology
        .unwrap_or(match sim.as_ref().map(|c| c.topology) {
            Some(vsc_config::Topology::Split) => TopologyArg::Split,
            _ => TopologyArg::Full,
        });
    if topology == TopologyArg::Split {
        let sim = sim
            .as_ref()
            .context("--topology split needs --config (the inner loops' parameters)")?;
        let divider = cli.report_divider.unwrap_or(sim.controller.voltage_divider);
        let mut p = StageParams::new(sim.controller.inner(), divider)
            .with_ref_timeout_s(cli.pwm_timeout_ms * 1e-3)
            .with_context(|| format!("--pwm-timeout-ms {}", cli.pwm_timeout_ms))?;
        p.i_trip_a = cli.i_trip_a;
        p.base = cfg.base;
        cfg.topology = Topology::Split(p);
    } else {
        anyhow::ensure!(
            cli.report_divider.is_none(),
            "--report-divider needs --topology split"
        );
    }
    let mut emu = Emulator::new(&cfg)?;
    if let Some(ms) = cli.answer_wait_ms {
        emu.set_answer_wait_ns(ms_to_ns(ms, "--answer-wait-ms")?);
    }

    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .with_context(|| format!("installing the handler for signal {sig}"))?;
    }
    let opts = SocketCanOptions {
        accept_ids: [
            MsgKind::Duty,
            MsgKind::Reference,
            MsgKind::DaemonStatus,
            MsgKind::EmuCommand,
        ]
        .iter()
        .map(|&k| cfg.base.id(k))
        .collect(),
        ..SocketCanOptions::default()
    };
    let mut bus = SocketCanBus::open(&cli.interface, &opts)?;
    eprintln!(
        "vsc-emu: {} {} on {} (id base {:#05x}, Ts = {} ns, rcvbuf {} B)",
        match cfg.clock {
            EmuClock::Lockstep => "lockstep",
            EmuClock::Realtime => "realtime",
        },
        match cfg.topology {
            Topology::Full => "full".to_owned(),
            Topology::Split(p) => format!("split (a report every {} periods)", p.report_divider),
        },
        cli.interface,
        cfg.base.get(),
        emu.sampling_period_ns(),
        bus.stats().rcvbuf_bytes
    );
    let duration = cli
        .duration_s
        .or(daemon.as_ref().map(|d| d.emulate_duration_s()));
    let periods = match duration {
        Some(d) => {
            anyhow::ensure!(d.is_finite() && d > 0.0, "--duration-s must be > 0");
            (d * 1e9 / emu.sampling_period_ns() as f64).round() as u64
        }
        None => u64::MAX,
    };
    let said = |inj: &Injection, sample: u64| {
        eprintln!(
            "vsc-emu: injected {}:{} from sample {sample}",
            inj.fault, inj.param
        );
    };
    let mut applied = None;
    if let (Some(d), Topology::Split(_)) = (&daemon, cfg.topology) {
        // No Samples to count: the commands go in by the period count, at
        // the samples the full topology's StageSide would apply them.
        let dt = plant.sampling_period_s();
        let commands = by_period(&paper_sequence(d.load_ohm, d.connect_s, d.disconnect_s), dt);
        run_with_injections(
            &mut emu,
            &mut bus,
            &stop,
            periods,
            &cli.inject,
            &commands,
            said,
        )?;
        let at: Vec<String> = commands.iter().map(|(k, _)| k.to_string()).collect();
        println!("vsc-emu: sequence steps at samples {}", at.join(", "));
    } else if let Some(d) = &daemon {
        let dt = plant.sampling_period_s();
        // The run length is `periods` here; the sequencer's own end flag
        // (the daemon's stop under `vscd --emulate`) is not needed.
        let seq = Sequencer::new(
            paper_sequence(d.load_ohm, d.connect_s, d.disconnect_s),
            dt,
            f64::INFINITY,
            Arc::new(AtomicBool::new(false)),
        );
        applied = Some(seq.applied());
        let mut side = StageSide::new(bus, cfg.base, seq);
        run_with_injections(&mut emu, &mut side, &stop, periods, &cli.inject, &[], said)?;
        bus = side.into_inner();
    } else {
        run_with_injections(&mut emu, &mut bus, &stop, periods, &cli.inject, &[], said)?;
    }
    if let Some(a) = applied {
        let at: Vec<String> = a
            .iter()
            .map(|s| match s.load(std::sync::atomic::Ordering::Relaxed) {
                u64::MAX => "-".to_owned(),
                n => n.to_string(),
            })
            .collect();
        println!("vsc-emu: sequence steps at samples {}", at.join(", "));
    }
    let s = emu.stats();
    println!(
        "vsc-emu: injected: dropped {} corrupted {} repeated {} delayed {} bus-off frames {} \
         unanswered {} stuck-pwm periods {} grid-loss periods {}",
        s.samples_dropped,
        s.samples_corrupted,
        s.samples_repeated,
        s.samples_delayed,
        s.bus_off_frames,
        s.unanswered_periods,
        s.pwm_stuck_periods,
        s.grid_loss_periods
    );
    if let Some(st) = emu.stage() {
        let c = st.counters();
        println!(
            "vsc-emu: stage reports {} references ok {} bad {} stale {} watchdog expiries {} \
             overcurrent trips {} cleared {} faults {:?}",
            s.reports_sent,
            c.refs_ok,
            c.refs_bad,
            c.refs_stale,
            c.watchdog_expiries,
            c.overcurrent_trips,
            c.trips_cleared,
            emu.faults()
        );
    }
    println!(
        "vsc-emu: periods {} samples {} status {} duty ok {} bad {} stale {} pwm_timeouts {} \
         commands {} rejected {} overruns {} tx_full {} max_vo {:.2} V plant time {:.4} s \
         wall {:.3} s ({:.0} periods/s); bus {:?}",
        s.periods,
        s.samples_sent,
        s.status_sent,
        s.duty_ok,
        s.duty_bad,
        s.stale_duty,
        s.pwm_timeouts,
        s.commands_applied,
        s.commands_rejected,
        s.overruns,
        s.tx_full,
        s.max_vo_v,
        s.plant_time_s,
        s.wall_ns as f64 * 1e-9,
        s.periods as f64 / (s.wall_ns as f64 * 1e-9).max(1e-9),
        bus.stats()
    );
    Ok(())
}
