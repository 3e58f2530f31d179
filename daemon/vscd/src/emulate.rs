//! `vscd --emulate`: the daemon and the emulated power stage (`vsc-emu`) in
//! one process over the in-process [`LoopbackBus`], with the paper's
//! sequence played by a [`Sequencer`] on the stage's side of the bus.
//!
//! The sequencer (`vsc_emu::sequence`, shared with `vsc-emu --sequence`) is
//! not on the RT thread: it wraps the emulator's bus end ([`StageSide`]) and
//! slips `EmuCommand` frames into the emulator's receive stream when the
//! stage's own sample clock reaches each event (load connection,
//! disconnection). Timing the events by the samples the stage has sent,
//! rather than by wall time, makes a lockstep run deterministic and keeps a
//! realtime run's events on the plant's time axis. When the run length is
//! reached it raises the daemon's stop flag. In the split topology (no
//! Samples frames, a StageReport every divider samples) the events go in
//! by the stage's period count instead, at the sample they act from in the
//! full topology, as `vsc-emu` applies them in split.
//!
//! The emulator runs on its own thread (realtime clock by default,
//! `--lockstep` for deterministic runs). In lockstep, wall-clock timeouts
//! would only add nondeterminism, so the CAN timeout and the PWM watchdog
//! are stretched to seconds and overruns never fault. In realtime they are
//! at least 100 ms: both ends share one process, and a stall of it (this
//! shared box has 10-16 ms ones) is not a lost bus; both faults latch.
//!
//! With `bus.bitrate > 0` the two ends are joined by a modelled CAN wire of
//! that bit rate (`LoopbackBus::pair_timed`, worst-case stuffing, CAN FD
//! data phase with `bus.fd_data_bitrate`): frames take their time on the
//! wire, one at a time, lowest id first, and queue behind each other. The
//! model runs on the wall clock. In realtime the stage's periods do too,
//! so the run sees the bus's latency and backlog as a rig would. In
//! lockstep the stage waits for each answer whatever it costs: the plant
//! sees no latency, the control result is that of the virtual bus, and
//! only the wall time per period grows (at least a Samples and a Duty
//! frame time, 270 us at 1 Mbit/s). A bit rate of 0 (vcan) keeps the plain
//! loopback, unchanged.
//!
//! `--inject SEL[:P]@T` arms the emulated stage's fault selectors at their
//! plant times ([`vsc_emu::inject::run_with_injections`], the code of
//! `vsc-emu --inject`) around the same emulator run: a protection can be
//! demonstrated without CAN (`--inject short_circuit@1.0`: overcurrent
//! latched, PWM off, exit 4).
//!
//! Lockstep records every tick: the hub waits for the recorder
//! ([`HubConfig::lossless`]) and the stage holds its next sample back while
//! the daemon's record ring is half full ([`Gated`], [`Backlog`]), so a
//! slow recorder slows the plant, never drops. The MCAP `log_time` is then
//! plant time (`TimeBase::Plant`).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};

use vsc_bus::{Bus, BusError, LoopbackBus, LoopbackStats, RxFrame};
use vsc_config::Topology;
use vsc_config::daemon::Timing;
use vsc_emu::inject::{Injection, run_with_injections};
use vsc_emu::{EmuClock, EmuConfig, EmuStats, Emulator};
use vsc_plant::Load;
use vsc_proto::MsgKind;
use vsc_proto::{Bitrate, Stuffing};
use vsc_stage::StageParams;

pub use vsc_emu::sequence::{
    SeqEvent, Sequencer, StageSide, acting_sample, acting_tick, by_period, paper_sequence,
};

use crate::config::Settings;
use crate::hub::HubConfig;
use crate::session::{self, Backlog, RunReport, SessionError, SessionOptions, Signals};
use crate::summary::{StepEvent, StepSchedule};

/// The load steps of the `[daemon]` sequence on the daemon's tick axis, as
/// a stage that applies them by its own sample or period count does
/// (`vsc-emu --sequence`, and `vscd --emulate` in split): from the tick of
/// their [`acting_tick`], a tick per sample (full) or per report (split).
pub fn stage_steps(settings: &Settings) -> Vec<StepEvent> {
    let d = &settings.file.daemon;
    let c = &settings.file.rig.controller;
    let divider = match settings.file.rig.topology {
        Topology::Full => 1,
        Topology::Split => c.voltage_divider,
    };
    paper_sequence(d.load_ohm, d.connect_s, d.disconnect_s)
        .iter()
        .map(|e| StepEvent {
            seq: acting_tick(e.t_s, 1.0 / c.f_sample_hz, divider),
            connect: e.command.load_connect,
        })
        .collect()
}

/// Frames each direction of the in-process bus queues.
const LOOPBACK_CAPACITY: usize = 1024;
/// Lockstep: wall-clock timeouts long enough never to fire on a loaded box.
const LOCKSTEP_TIMEOUT_NS: u64 = 2_000_000_000;
/// Realtime: the shortest CAN timeout and stage PWM watchdog (both latch).
const REALTIME_MIN_TIMEOUT_NS: u64 = 100_000_000;

/// Options of an `--emulate` run.
#[derive(Clone, Debug, Default)]
pub struct EmulateOptions {
    /// Lockstep emulator clock (deterministic); realtime otherwise.
    pub lockstep: bool,
    /// Print the live status line.
    pub status: bool,
    /// Raw ticks to keep in the report (the newest; 0: none, as `vscd`
    /// runs, see [`SessionOptions::keep_records`]).
    pub keep_records: usize,
    /// Every tick as CSV to this file, as the run goes (`vscd --record`).
    pub record_csv: Option<std::path::PathBuf>,
    /// Faults the emulated stage injects at their plant times (`vscd
    /// --emulate --inject SEL[:P]@T`, parsed and scheduled by
    /// [`vsc_emu::inject`], as `vsc-emu --inject`).
    pub inject: Vec<Injection>,
}

/// What an `--emulate` run produced.
#[derive(Debug)]
pub struct EmulateReport {
    /// The daemon's side.
    pub run: RunReport,
    /// The emulator's counters.
    pub emu: EmuStats,
    /// The stage's end of the in-process bus (on a modelled wire: its
    /// queueing, see [`LoopbackStats`]).
    pub stage_bus: LoopbackStats,
}

/// The stage's end of the bus in lockstep: before each sample (the frame
/// `sample_id`) it waits while the daemon's record ring is half full and
/// nothing asked the run to stop; and it ends the run on a tick boundary,
/// so a lockstep run records the same ticks every time: the sequencer's end
/// ([`Gated::end`], set as the stage sends its last sample) becomes the
/// daemon's stop only once the answer to that sample is back, and no sample
/// is sent after the stop (the stage waits for the run to wind down, then
/// leaves). In real time it is a plain pass-through.
pub struct Gated<B> {
    inner: B,
    sample_id: u16,
    answer_id: u16,
    lockstep: bool,
    backlog: Arc<Backlog>,
    /// The sequencer's end of the run.
    end: Arc<AtomicBool>,
    /// The daemon's stop flag.
    stop: Arc<AtomicBool>,
    /// The end of the session (the emulator's stop).
    gone: Arc<AtomicBool>,
    /// The sequencer's last sample has been sent.
    last_sent: bool,
    /// Times a sample was held back by the backlog.
    pub waits: u64,
}

impl<B: Bus> Bus for Gated<B> {
    fn send(&mut self, f: &vsc_proto::Frame) -> Result<(), BusError> {
        if self.lockstep && f.id == self.sample_id {
            if self.end.load(Relaxed) {
                if self.last_sent {
                    // A sample after the last one: its answer did not come
                    // (or did not count); stop here all the same.
                    self.stop.store(true, Relaxed);
                }
                self.last_sent = true;
            }
            if self.stop.load(Relaxed) {
                // The run is over: no further tick. Wait for the daemon's
                // safe stop to finish (its frames still arrive), then leave.
                while !self.gone.load(Relaxed) {
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
                return Err(BusError::Closed);
            }
            if self.backlog.must_wait() {
                self.waits += 1;
                while self.backlog.must_wait() && !self.stop.load(Relaxed) {
                    std::thread::sleep(std::time::Duration::from_micros(200));
                }
            }
        }
        self.inner.send(f)
    }

    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        let r = self.inner.recv_until(deadline_ns);
        if self.lockstep
            && self.end.load(Relaxed)
            && let Ok(Some(rx)) = &r
            && rx.frame.id == self.answer_id
        {
            self.stop.store(true, Relaxed);
        }
        r
    }
}

/// Runs the daemon against the emulator; `signals` are the process's signal flags.
pub fn run(
    settings: &Settings,
    opts: EmulateOptions,
    signals: Signals,
) -> Result<EmulateReport, SessionError> {
    run_with_hub(settings, opts, signals, |_| {})
}

/// [`run`] with the hub's plan adjusted by `tune` after the emulator's own
/// changes (tests: the recorder's hooks).
pub fn run_with_hub(
    settings: &Settings,
    opts: EmulateOptions,
    signals: Signals,
    tune: impl FnOnce(&mut HubConfig),
) -> Result<EmulateReport, SessionError> {
    let known_steps = stage_steps(settings);
    let mut settings = settings.clone();
    let f = &mut settings.file;
    let period_ns = (1e9 / f.rig.controller.f_sample_hz).round() as u64;
    let mut pwm_timeout_ns = u64::from(f.bus.can_timeout_periods) * period_ns;
    let mut timeout_override = None;
    if opts.lockstep {
        // The stage waits for each answer: only sample timing can drive it.
        f.rt.timing = Timing::Sample;
        f.rt.overrun_limit = 0;
        pwm_timeout_ns = LOCKSTEP_TIMEOUT_NS;
        timeout_override = Some(LOCKSTEP_TIMEOUT_NS);
    } else if pwm_timeout_ns < REALTIME_MIN_TIMEOUT_NS {
        // Stage and daemon share this machine: a scheduling stall of the
        // process (10-16 ms seen here) is not a lost bus.
        pwm_timeout_ns = REALTIME_MIN_TIMEOUT_NS;
        timeout_override = Some(REALTIME_MIN_TIMEOUT_NS);
    }
    // The sequencer's time axis is the daemon's tick input: a Samples frame
    // per sampling period (full), a StageReport per outer period (split).
    // In split the load steps go in by the stage's period count instead,
    // at the sample the full topology's would act from (as `vsc-emu` does
    // in split): a report exchange is up to divider - 1 samples away from
    // it. The sequencer then only ends the run.
    let split = f.rig.topology == Topology::Split;
    let divider = f.rig.controller.voltage_divider;
    let dt_sample = 1.0 / f.rig.controller.f_sample_hz;
    let dt = if split {
        f64::from(divider) * dt_sample
    } else {
        dt_sample
    };
    let duration = f.daemon.emulate_duration_s();
    let events = paper_sequence(f.daemon.load_ohm, f.daemon.connect_s, f.daemon.disconnect_s);
    let connects: Vec<bool> = events.iter().map(|e| e.command.load_connect).collect();
    let commands = if split {
        by_period(&events, dt_sample)
    } else {
        Vec::new()
    };
    let stop = Arc::new(AtomicBool::new(false));
    // Lockstep: the sequencer's end reaches the daemon through [`Gated`].
    let end = if opts.lockstep {
        Arc::new(AtomicBool::new(false))
    } else {
        Arc::clone(&stop)
    };
    let seq = Sequencer::new(
        if split { Vec::new() } else { events },
        dt,
        duration,
        Arc::clone(&end),
    );
    let steps = if split {
        StepSchedule::fixed(&known_steps)
    } else {
        StepSchedule::live(seq.applied(), connects)
    };

    let (daemon_end, stage_end) = match settings.bitrate {
        Bitrate::Virtual => LoopbackBus::pair(LOOPBACK_CAPACITY),
        bitrate => LoopbackBus::pair_timed(LOOPBACK_CAPACITY, bitrate, Stuffing::WorstCase),
    };
    let emu_cfg = EmuConfig {
        plant: f.rig.plant,
        vo0_v: f.daemon.vo_init_v,
        load: Load::Open,
        base: settings.base,
        clock: if opts.lockstep {
            EmuClock::Lockstep
        } else {
            EmuClock::Realtime
        },
        pwm_timeout_ns: pwm_timeout_ns.max(1),
        status_period_ns: 10_000_000,
        topology: if split {
            // The emulated stage's reference watchdog is the PWM watchdog
            // of the full topology (stretched the same way in lockstep and
            // on this shared machine).
            let mut p = StageParams::new(f.rig.controller.inner(), divider)
                .with_ref_timeout_s(pwm_timeout_ns as f64 * 1e-9)
                .map_err(|e| SessionError::Emulator(e.into()))?;
            p.i_trip_a = f.protect.i_max_a;
            p.base = settings.base;
            vsc_emu::Topology::Split(p)
        } else {
            vsc_emu::Topology::Full
        },
    };
    let mut emulator = Emulator::new(&emu_cfg).map_err(SessionError::Emulator)?;
    let emu_stop = Arc::new(AtomicBool::new(false));
    let emu_stop2 = Arc::clone(&emu_stop);
    let base = settings.base;
    // The stage gets real-time priority just below the daemon's (it is the
    // "hardware"); no pinning, memory is locked process-wide by the daemon.
    let stage_rt = vsc_config::daemon::RtParams {
        priority: f.rt.priority.map(|p| p.saturating_sub(1).max(1)),
        cpu: None,
        mlockall: false,
        cpu_dma_latency_zero: false,
        ..f.rt
    };
    let backlog = opts.lockstep.then(|| Arc::new(Backlog::default()));
    let (sample, answer) = if split {
        (MsgKind::StageReport, MsgKind::Reference)
    } else {
        (MsgKind::Samples, MsgKind::Duty)
    };
    let gated = Gated {
        inner: stage_end,
        sample_id: base.id(sample),
        answer_id: base.id(answer),
        lockstep: opts.lockstep,
        backlog: backlog.clone().unwrap_or_default(),
        end,
        stop: Arc::clone(&stop),
        gone: Arc::clone(&emu_stop),
        last_sent: false,
        waits: 0,
    };
    let injections = opts.inject.clone();
    let emu_thread = std::thread::Builder::new()
        .name("vsc-emu".into())
        .spawn(move || {
            let _ = crate::rt::setup(&stage_rt);
            let side = StageSide::new(gated, base, seq);
            let mut side = if split {
                side.counting(MsgKind::StageReport)
            } else {
                side
            };
            let r = run_with_injections(
                &mut emulator,
                &mut side,
                &emu_stop2,
                u64::MAX,
                &injections,
                &commands,
                |inj, sample| {
                    session::say(format_args!(
                        "vscd: [emulated stage, sample {sample}] injected {}:{}",
                        inj.fault, inj.param
                    ));
                },
            );
            (r, emulator.stats(), side.into_inner().inner.stats())
        })
        .map_err(|e| SessionError::Thread(e.to_string()))?;

    let sopts = SessionOptions {
        status: opts.status,
        timeout_ns: timeout_override,
        duration_s: None,
        steps,
        keep_records: opts.keep_records,
        record_csv: opts.record_csv.clone(),
        backlog,
        lockstep: opts.lockstep,
    };
    let mut hub = session::planned_hub(&settings, &sopts);
    if opts.lockstep {
        hub.lossless = true;
        if let Some((_, meta)) = &mut hub.record {
            let now_ns = (i128::from(vsc_bus::monotonic_ns()) + meta.mono_to_epoch_ns).max(0);
            meta.time_base = vsc_recorder::TimeBase::Plant {
                period_ns: settings.loop_period_ns(),
                origin_ns: now_ns as u64,
            };
        }
    }
    tune(&mut hub);
    let result = session::run_with_hub(
        &settings,
        hub,
        daemon_end,
        stop,
        signals,
        &sopts,
        |seq_now| {
            // The status line's notion of "t" is the stage's sample time.
            seq_now as f64 * dt
        },
    );
    emu_stop.store(true, Relaxed);
    let (emu_result, emu_stats, stage_bus) = emu_thread
        .join()
        .map_err(|_| SessionError::Thread("the emulator thread panicked".into()))?;
    let mut run = result?;
    if let Err(e) = emu_result {
        // A closed bus at the end is the daemon leaving first; anything
        // else is worth reporting.
        if !matches!(e, vsc_emu::EmuError::Bus(BusError::Closed)) {
            return Err(SessionError::Emulator(e));
        }
    }
    run.finish(&settings);
    Ok(EmulateReport {
        run,
        emu: emu_stats,
        stage_bus,
    })
}
