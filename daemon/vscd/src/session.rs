//! One daemon run around the RT loop: the threads and their hand-offs.
//!
//! - the RT thread ("vscd-rt"): [`crate::rt::setup`], then the
//!   [`RtLoop`] until the stop flag;
//! - the hub ([`crate::hub`]): drains the loop's rings on a tokio runtime
//!   into the summary stream (bounded state: the daemon's memory does not
//!   grow with the run's length), zenoh telemetry and the MCAP recorder,
//!   and answers the `params` queryable;
//! - the calling thread: reports the RT set-up once, prints the live status
//!   line from the loop's atomics, turns SIGINT/SIGTERM/SIGHUP/SIGQUIT (the
//!   `term` flag), the run length or the hub thread's death into the stop
//!   flag, joins, and builds the summary.
//!
//! Nothing here runs on the RT thread after the loop has started.
//!
//! Every way out goes through the RT loop's safe stop (PWM-off hold, then
//! the `shutdown` status): so nothing the daemon prints may panic. Its
//! prints go through [`say`] and [`say_out`], which count a failed write
//! (stderr or stdout closed: a dead ssh session, a journal restart) in
//! [`print_failures`] instead of panicking as `eprintln!` does.

use std::io::Write;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering::Relaxed};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use ringbuf::traits::Producer;
use vsc_bus::{Bus, BusError};
use vsc_config::Topology;
use vsc_control::Controller;
use vsc_control::controller::ControlError;

use crate::config::Settings;
use crate::hub::{Hub, HubConfig, HubError, HubRings, ParamsService};
use crate::r#loop::{Event, Live, LoopConfig, LoopOutcome, Queues, RtLoop, Taps, TickRecord};
use crate::rt::{Clock, RtReport};
use crate::summary::{
    RecordingFailed, RecordingFigures, RunFacts, StepSchedule, StreamPlan, Summary,
    TelemetryFigures, summarize,
};
use crate::supervisor::Command;

/// Capacity of the RT -> recorder ring (3.3 s at 20 kHz).
const RING_CAPACITY: usize = 1 << 16;
/// Capacity of the transition ring (transitions are rare; never expected full).
const EVENT_CAPACITY: usize = 1024;
/// Capacity of the command ring.
const COMMAND_CAPACITY: usize = 64;
/// Largest accepted alive-counter jump of the Samples stream.
const SAMPLES_MAX_DELTA: u8 = 3;

/// Prints that failed (their stream closed), see [`say`].
static PRINT_FAILURES: AtomicU64 = AtomicU64::new(0);

/// Writes one line to stderr. A failed write (the reader gone) is counted
/// in [`print_failures`], never a panic: a print must not cut the safe stop
/// short.
pub fn say(line: std::fmt::Arguments<'_>) {
    let mut err = std::io::stderr().lock();
    if writeln!(err, "{line}").and_then(|()| err.flush()).is_err() {
        PRINT_FAILURES.fetch_add(1, Relaxed);
    }
}

/// Writes `text` to stdout and flushes it, counting a failure as [`say`] does.
pub fn say_out(text: &str) {
    let mut out = std::io::stdout().lock();
    if out
        .write_all(text.as_bytes())
        .and_then(|()| out.flush())
        .is_err()
    {
        PRINT_FAILURES.fetch_add(1, Relaxed);
    }
}

/// Prints of [`say`] and [`say_out`] that failed so far in this process.
pub fn print_failures() -> u64 {
    PRINT_FAILURES.load(Relaxed)
}

/// Why a run could not start or finish.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The controller rejected its parameters (cannot happen after validation).
    #[error("controller: {0}")]
    Control(#[from] ControlError),
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The emulator failed.
    #[error("emulator: {0}")]
    Emulator(vsc_emu::EmuError),
    /// A thread could not be started or panicked.
    #[error("thread: {0}")]
    Thread(String),
    /// Telemetry (when required) or recording could not start.
    #[error(transparent)]
    Hub(#[from] HubError),
}

/// Back-pressure of a deterministic run: the fill of the RT loop's record
/// ring, read by the emulated stage, which holds its next sample back while
/// the ring is more than half full ([`Backlog::must_wait`]). With the hub
/// waiting for the recorder ([`HubConfig::lossless`]), a slow recorder thus
/// slows the plant instead of losing ticks; the RT loop itself never waits
/// (it waits for samples anyway).
#[derive(Default)]
pub struct Backlog {
    ring: OnceLock<Arc<ringbuf::HeapRb<TickRecord>>>,
}

impl std::fmt::Debug for Backlog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Backlog")
            .field("records", &self.records())
            .finish()
    }
}

impl Backlog {
    /// Records waiting in the ring (0 before the run starts).
    pub fn records(&self) -> usize {
        use ringbuf::traits::Observer;
        self.ring.get().map_or(0, |r| r.occupied_len())
    }

    /// Whether the stage should hold its next sample back.
    pub fn must_wait(&self) -> bool {
        self.records() > RING_CAPACITY / 2
    }
}

/// Options of a run.
#[derive(Clone, Debug, Default)]
pub struct SessionOptions {
    /// Print the live status line to stderr.
    pub status: bool,
    /// Override of the CAN timeout \[ns\] (lockstep).
    pub timeout_ns: Option<u64>,
    /// Stop after this wall time \[s\].
    pub duration_s: Option<f64>,
    /// The load steps the summary measures.
    pub steps: StepSchedule,
    /// Raw ticks to keep in [`RunReport::records`] (the newest; 0: none,
    /// as the daemon runs: its summary is computed streaming).
    pub keep_records: usize,
    /// Every tick as CSV to this file, written as the run goes.
    pub record_csv: Option<std::path::PathBuf>,
    /// Deterministic run: the ring's fill, published for the stage's side.
    pub backlog: Option<Arc<Backlog>>,
    /// The stage runs in lockstep (`vscd --emulate --lockstep`): the run's
    /// clock in telemetry, and telemetry waits rather than drops.
    pub lockstep: bool,
}

/// The outcome of a run.
#[derive(Debug)]
pub struct RunReport {
    /// The loop's statistics.
    pub outcome: LoopOutcome,
    /// The newest raw ticks ([`SessionOptions::keep_records`] of them).
    pub records: Vec<TickRecord>,
    /// The summary stream's figures.
    pub control: crate::summary::ControlFigures,
    /// The `--record` CSV (None: off): rows written, or why it failed.
    pub csv: Option<Result<u64, String>>,
    /// The supervisor's transitions, in order.
    pub events: Vec<Event>,
    /// What the RT set-up achieved.
    pub rt: RtReport,
    /// Stopped by a signal (one of [`STOP_SIGNALS`]).
    pub interrupted: bool,
    /// Its name ("SIGTERM"), when known.
    pub signal: Option<&'static str>,
    /// The report (after [`RunReport::finish`]).
    pub summary: Option<Summary>,
    /// Telemetry counters (None: off or failed to start).
    pub telemetry: Option<vsc_telemetry::PublisherStats>,
    /// Why telemetry is off although configured.
    pub telemetry_error: Option<String>,
    /// Telemetry messages the hub dropped (publisher queue full).
    pub telemetry_dropped: u64,
    /// The MCAP recording (None: off), or why it failed to finish.
    pub recording: Option<Result<vsc_recorder::RecordSummary, String>>,
    /// The recording failed (during the run or at its end): when and why.
    pub recording_failure: Option<crate::hub::RecordingFailure>,
    /// `record.required`: a recording failure fails the run.
    pub recording_required: bool,
}

impl RunReport {
    /// Computes the summary (the stream's figures, the loop's outcome, the
    /// hub's counters).
    pub fn finish(&mut self, settings: &Settings) {
        let f = &settings.file;
        let rt_line = self.rt.message().replace("vscd: ", "");
        let mut s = summarize(
            &self.control,
            &self.outcome,
            &RunFacts {
                name: &f.name,
                rt: rt_line.split(';').next().unwrap_or(""),
                voltage_divider: f.rig.tick_voltage_divider(),
                events: &self.events,
                split: f.rig.topology == Topology::Split,
            },
        );
        s.telemetry = match (&self.telemetry, &self.telemetry_error) {
            (Some(t), _) => Some(TelemetryFigures {
                sample_batches: t.sample_batches,
                sample_records: t.sample_records,
                states: t.states,
                deadlines: t.deadlines,
                events: t.events,
                queries: t.queries,
                errors: t.errors,
                dropped: self.telemetry_dropped,
                error: None,
            }),
            (None, Some(e)) => Some(TelemetryFigures {
                dropped: self.telemetry_dropped,
                error: Some(e.clone()),
                ..TelemetryFigures::default()
            }),
            (None, None) => None,
        };
        let dt = stream_plan(settings, StepSchedule::none()).dt;
        let failed = self.recording_failure.as_ref().map(|f| RecordingFailed {
            seq: f.seq,
            t_s: f.seq as f64 * dt,
            state: f.state.label(),
        });
        let required = self.recording_required;
        s.recording = self.recording.as_ref().map(|r| match r {
            Ok(rec) => RecordingFigures {
                files: rec.files.iter().map(|p| p.display().to_string()).collect(),
                messages: rec.messages.total(),
                samples: rec.messages.samples,
                dropped_items: rec.dropped_items,
                dropped_ticks: rec.dropped_ticks,
                bytes: rec.bytes,
                error: self.recording_failure.as_ref().map(|f| f.error.clone()),
                failed: failed.clone(),
                required,
            },
            Err(e) => {
                // What reached the files before the failure, what was
                // refused after it: the recorder's counters at the end.
                let st = self
                    .recording_failure
                    .as_ref()
                    .and_then(|f| f.stats.clone())
                    .unwrap_or_default();
                RecordingFigures {
                    messages: st.messages.total(),
                    samples: st.messages.samples,
                    dropped_items: st.dropped_items,
                    dropped_ticks: st.dropped_ticks,
                    bytes: st.bytes,
                    error: Some(e.clone()),
                    failed: failed.clone(),
                    required,
                    ..RecordingFigures::default()
                }
            }
        });
        self.summary = Some(s);
    }
}

/// What the summary stream of `settings` measures against, with `steps`.
/// The records' grid: the sampling period (full) or the outer period
/// (split).
pub fn stream_plan(settings: &Settings, steps: StepSchedule) -> StreamPlan {
    let f = &settings.file;
    StreamPlan {
        dt: match f.rig.topology {
            Topology::Full => 1.0 / f.rig.controller.f_sample_hz,
            Topology::Split => {
                f64::from(f.rig.controller.voltage_divider) / f.rig.controller.f_sample_hz
            }
        },
        f_grid_hz: f.rig.plant.grid.f_hz,
        vo_ref_v: f.rig.controller.vo_ref_v,
        line_current: f.rig.topology == Topology::Full,
        steps,
    }
}

/// The loop settings of `settings`.
pub fn loop_config(settings: &Settings, timeout_ns: Option<u64>) -> LoopConfig {
    let f = &settings.file;
    let period_ns = settings.loop_period_ns();
    LoopConfig {
        base: settings.base,
        timing: f.rt.timing,
        period_ns,
        timeout_ns: timeout_ns.unwrap_or(u64::from(f.bus.can_timeout_periods) * period_ns),
        overrun_limit: f.rt.overrun_limit,
        max_delta: SAMPLES_MAX_DELTA,
        // Split: every tick of the daemon's loop is a DC-bus loop tick.
        voltage_divider: f.rig.tick_voltage_divider(),
        grid_freq_hz: f.rig.plant.grid.f_hz,
        topology: f.rig.topology,
        limits: f.rig.limits(f.protect, f.supervisor, f.rt.overrun_limit),
        safe_hold_ns: (f.supervisor.safe_hold_s * 1e9).round() as u64,
    }
}

/// The signals that stop a run through the safe stop: every terminating
/// signal a daemon is sent in practice (SIGHUP when its terminal or ssh
/// session goes, SIGQUIT from a keyboard or a supervisor). SIGKILL cannot
/// be caught; the stage's PWM watchdog covers it.
pub const STOP_SIGNALS: [i32; 4] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
    signal_hook::consts::SIGQUIT,
];

/// The process's signal flags: [`STOP_SIGNALS`] stop the run, SIGUSR1
/// asks for a fault reset.
#[derive(Clone, Debug, Default)]
pub struct Signals {
    /// Stop (any of [`STOP_SIGNALS`]).
    pub term: Arc<AtomicBool>,
    /// The number of the stop signal received last (0: none).
    pub which: Arc<AtomicUsize>,
    /// Reset a latched fault (SIGUSR1); cleared when passed on.
    pub reset: Arc<AtomicBool>,
}

impl Signals {
    /// Registers the handlers (they only set the flags).
    pub fn install() -> std::io::Result<Signals> {
        let s = Signals::default();
        for sig in STOP_SIGNALS {
            signal_hook::flag::register_usize(sig, Arc::clone(&s.which), sig as usize)?;
            signal_hook::flag::register(sig, Arc::clone(&s.term))?;
        }
        signal_hook::flag::register(signal_hook::consts::SIGUSR1, Arc::clone(&s.reset))?;
        Ok(s)
    }

    /// The name of the stop signal received ("SIGTERM"), if one was.
    pub fn received(&self) -> Option<&'static str> {
        signal_name(self.which.load(Relaxed) as i32)
    }
}

/// The name of a stop signal.
pub fn signal_name(sig: i32) -> Option<&'static str> {
    match sig {
        signal_hook::consts::SIGINT => Some("SIGINT"),
        signal_hook::consts::SIGTERM => Some("SIGTERM"),
        signal_hook::consts::SIGHUP => Some("SIGHUP"),
        signal_hook::consts::SIGQUIT => Some("SIGQUIT"),
        _ => None,
    }
}

/// Runs the daemon on `bus` until `stop` (set by the caller's side, e.g. the
/// emulator's sequencer), `term` (signals), the run length or the hub
/// thread's end. `t_of_seq` turns the sample sequence number into the
/// status line's time.
pub fn run<B: Bus + 'static>(
    settings: &Settings,
    bus: B,
    stop: Arc<AtomicBool>,
    signals: Signals,
    opts: &SessionOptions,
    t_of_seq: impl Fn(u64) -> f64,
) -> Result<RunReport, SessionError> {
    run_with_hub(
        settings,
        planned_hub(settings, opts),
        bus,
        stop,
        signals,
        opts,
        t_of_seq,
    )
}

/// The hub's plan for `settings` with what `opts` asks of the summary
/// (steps, raw ticks kept, the CSV).
pub fn planned_hub(settings: &Settings, opts: &SessionOptions) -> HubConfig {
    let mut hub = hub_config(settings, opts);
    hub.summary.steps = opts.steps.clone();
    hub.keep_records = opts.keep_records;
    hub.csv = opts.record_csv.clone();
    hub
}

/// [`run`] with the hub's plan given (tests: [`HubConfig::panic_after_records`]).
///
/// A hub thread that ends before the stop (it panicked) stops the run: the
/// RT loop holds PWM off and sends its `shutdown` status as on any stop,
/// then the run ends in [`SessionError::Thread`].
pub fn run_with_hub<B: Bus + 'static>(
    settings: &Settings,
    hub_cfg: HubConfig,
    bus: B,
    stop: Arc<AtomicBool>,
    signals: Signals,
    opts: &SessionOptions,
    t_of_seq: impl Fn(u64) -> f64,
) -> Result<RunReport, SessionError> {
    let f = &settings.file;
    let term = Arc::clone(&signals.term);
    let ctl = Controller::new(&f.rig.controller)?;
    let cfg = loop_config(settings, opts.timeout_ns);
    let (queues, taps) = Queues::new(RING_CAPACITY, EVENT_CAPACITY, COMMAND_CAPACITY);
    if let Some(b) = &opts.backlog {
        use ringbuf::wrap::Wrap;
        let _ = b.ring.set(Arc::clone(taps.records.rb_ref()));
    }
    let Taps {
        records,
        events,
        commands,
    } = taps;
    let commands: crate::hub::CommandTx = Arc::new(Mutex::new(commands));
    let live = Arc::new(Live::default());
    let rt_params = f.rt;
    let params = Arc::new(ParamsService::new(
        crate::params::ParamsCore::new(f),
        Arc::clone(&commands),
    ));
    let (hub, warning) = Hub::start(
        hub_cfg,
        HubRings {
            records,
            events,
            live: Arc::clone(&live),
        },
        params,
    )?;
    if let Some(w) = warning {
        say(format_args!("{w}"));
    }

    let (tx, rx) = std::sync::mpsc::channel::<RtReport>();
    let live_rt = Arc::clone(&live);
    let stop_rt = Arc::clone(&stop);
    let rt_thread = std::thread::Builder::new()
        .name("vscd-rt".into())
        .spawn(move || {
            let report = crate::rt::setup(&rt_params);
            let _ = tx.send(report);
            let clock = Clock::new();
            let rt_loop = RtLoop::new(bus, ctl, cfg, queues, live_rt, clock);
            rt_loop.run(&stop_rt)
        })
        .map_err(|e| SessionError::Thread(e.to_string()))?;
    let rt = rx
        .recv()
        .map_err(|_| SessionError::Thread("the RT thread died during set-up".into()))?;
    say(format_args!("{}", rt.message()));

    let started = Instant::now();
    let status_every = if opts.status && f.daemon.status_hz > 0.0 {
        Some(Duration::from_secs_f64(1.0 / f.daemon.status_hz))
    } else {
        None
    };
    let mut next_status = started + status_every.unwrap_or_default();
    let mut interrupted = false;
    let mut hub_died = false;
    // systemd (crate::notify): READY once the RT loop runs, WATCHDOG while
    // its heartbeat advances, STOPPING with the stop flag.
    let mut systemd = crate::notify::ServiceLink::from_env();
    while !rt_thread.is_finished() {
        std::thread::sleep(Duration::from_millis(5));
        if term.load(Relaxed) && !interrupted {
            interrupted = true;
            stop.store(true, Relaxed);
        }
        if !hub_died && hub.is_finished() {
            // It only ends on its own by a panic: stop safely, then report.
            hub_died = true;
            stop.store(true, Relaxed);
        }
        if signals.reset.swap(false, Relaxed) {
            say(format_args!("vscd: reset-fault requested (SIGUSR1)"));
            let pushed = commands
                .lock()
                .map(|mut q| q.try_push(Command::ResetFault).is_ok())
                .unwrap_or(false);
            if !pushed {
                say(format_args!(
                    "vscd: command queue full; reset-fault not passed on"
                ));
            }
        }
        if let Some(d) = opts.duration_s
            && started.elapsed().as_secs_f64() >= d
        {
            stop.store(true, Relaxed);
        }
        if let Some(every) = status_every
            && Instant::now() >= next_status
        {
            next_status += every;
            say(format_args!(
                "{}",
                status_line(&f.daemon.rig_id, &live, &t_of_seq)
            ));
        }
        // The RT heartbeat (every loop iteration), not the ticks: a silent
        // stage leaves the daemon alive in Fault, a stuck RT thread does not.
        let beat = live.heartbeat.load(Relaxed);
        systemd.poll(beat, stop.load(Relaxed), started.elapsed(), || {
            format!("RT loop running; {}", rt.message().replace("vscd: ", ""))
        });
    }
    systemd.finish();
    let outcome = rt_thread
        .join()
        .map_err(|_| SessionError::Thread("the RT thread panicked".into()))?;
    let hub = match hub.finish() {
        Ok(h) => h,
        Err(e) if hub_died => {
            return Err(SessionError::Thread(format!(
                "{e}; the RT loop stopped safely ({} PWM-off frames held, state {} at the stop)",
                outcome.hold_frames,
                outcome.state_at_stop.label()
            )));
        }
        Err(e) => return Err(e.into()),
    };
    if let Some(crate::r#loop::LoopError::Bus(e)) = outcome.error {
        // The peer leaving at the end of an emulated run is normal.
        if !(e == BusError::Closed && stop.load(Relaxed)) {
            return Err(SessionError::Bus(e));
        }
    }
    Ok(RunReport {
        outcome,
        records: hub.records,
        control: hub.control.unwrap_or_default(),
        csv: hub.csv,
        events: hub.events,
        rt,
        interrupted,
        signal: signals.received(),
        summary: None,
        telemetry: hub.telemetry,
        telemetry_error: hub.telemetry_error,
        telemetry_dropped: hub.telemetry_dropped,
        recording: hub.recording,
        recording_failure: hub.recording_failure,
        recording_required: f.record.required,
    })
}

/// The hub's plan from the settings: telemetry per `[telemetry]`,
/// recording per `[record]`.
pub fn hub_config(settings: &Settings, opts: &SessionOptions) -> HubConfig {
    let f = &settings.file;
    let t = &f.telemetry;
    let zenoh = t.enabled.then(|| vsc_telemetry::ZenohSettings {
        mode: match t.mode {
            vsc_config::telemetry::ZenohMode::Peer => vsc_telemetry::Mode::Peer,
            vsc_config::telemetry::ZenohMode::Client => vsc_telemetry::Mode::Client,
            vsc_config::telemetry::ZenohMode::Router => vsc_telemetry::Mode::Router,
        },
        listen: t.listen.clone(),
        connect: t.connect.clone(),
        config_file: t.zenoh_config.clone(),
    });
    let r = &f.record;
    let record = r.enabled.then(|| {
        (
            vsc_recorder::RecorderSettings {
                dir: r.dir.clone(),
                prefix: f.daemon.rig_id.clone(),
                max_file_bytes: r.max_file_bytes,
                max_file_s: r.max_file_s,
                compression: match r.compression {
                    vsc_config::telemetry::RecordCompression::Zstd => {
                        vsc_recorder::Compression::Zstd
                    }
                    vsc_config::telemetry::RecordCompression::Lz4 => vsc_recorder::Compression::Lz4,
                    vsc_config::telemetry::RecordCompression::None => {
                        vsc_recorder::Compression::None
                    }
                },
                flush_s: r.flush_s,
            },
            run_meta(settings),
        )
    });
    // The records' rate: the sampling rate (full) or the outer rate (split).
    let f_sample = 1e9 / settings.loop_period_ns() as f64;
    let (started_unix_ns, mono_to_unix_ns) = clock_offset();
    let run = vsc_payload::RunInfo {
        rig_id: f.daemon.rig_id.clone(),
        vscd_version: env!("CARGO_PKG_VERSION").to_string(),
        clock: if opts.lockstep {
            vsc_payload::RunClock::Lockstep
        } else {
            vsc_payload::RunClock::Realtime
        },
        mono_to_unix_ns: mono_to_unix_ns.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64,
        started_unix_ns: started_unix_ns.clamp(0, i128::from(u64::MAX)) as u64,
        record_rate_hz: f_sample,
        batch_samples: t.batch_samples.min(u32::MAX as usize) as u32,
        line_current: f.rig.topology == Topology::Full,
    };
    HubConfig {
        rig_id: f.daemon.rig_id.clone(),
        zenoh,
        zenoh_required: t.required,
        record,
        run,
        recorder_tuning: vsc_recorder::RecorderTuning::default(),
        lossless: opts.lockstep,
        batch_samples: t.batch_samples,
        state_period: Duration::from_secs_f64(1.0 / t.state_hz),
        // Deadline statistics go to zenoh and to the MCAP file.
        deadline_period: (t.enabled || f.record.enabled)
            .then(|| Duration::from_secs_f64(1.0 / t.deadline_hz)),
        state_window: (5.0 * f_sample / f.rig.plant.grid.f_hz).round() as usize,
        dt_s: match f.rig.topology {
            Topology::Full => 1.0 / f.rig.controller.f_sample_hz,
            Topology::Split => 1.0 / f_sample,
        },
        line_current: f.rig.topology == Topology::Full,
        summary: stream_plan(settings, StepSchedule::none()),
        keep_records: 0,
        csv: None,
        rt_cpu: f.rt.cpu,
        print_events: true,
        publish_queue: crate::hub::PUBLISH_QUEUE,
        publish_delay: Duration::ZERO,
        panic_after_records: None,
    }
}

/// What an MCAP file says about its run: the configuration (metadata
/// `vsc.run`, the file as the attachment) and the computed gains
/// (`vsc.gains`).
pub fn run_meta(settings: &Settings) -> vsc_recorder::RunMeta {
    use std::collections::BTreeMap;
    let f = &settings.file;
    let c = &f.rig.controller;
    let report = &f.report;
    let mut metadata = BTreeMap::new();
    let mut put = |k: &str, v: String| {
        metadata.insert(k.to_string(), v);
    };
    put("rig_id", f.daemon.rig_id.clone());
    put("config_name", f.name.clone());
    put("vscd_version", env!("CARGO_PKG_VERSION").to_string());
    put("f_sample_hz", c.f_sample_hz.to_string());
    put("voltage_divider", c.voltage_divider.to_string());
    put(
        "topology",
        match f.rig.topology {
            Topology::Full => "full",
            Topology::Split => "split",
        }
        .to_string(),
    );
    put("vo_ref_v", c.vo_ref_v.to_string());
    put("q_ref_var", c.q_ref_var.to_string());
    put("grid_f_hz", f.rig.plant.grid.f_hz.to_string());
    put("grid_rms_v", f.rig.plant.grid.v_rms.to_string());
    put("co_f", f.rig.plant.co_f.to_string());
    put("ls_h", f.rig.plant.ls_h.to_string());
    put("timing", format!("{:?}", f.rt.timing).to_lowercase());
    put("can_base_id", format!("0x{:03x}", f.bus.base_id));
    let mut gains: BTreeMap<String, String> = report
        .figures()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    gains.insert("scheme".into(), report.label().into());
    vsc_recorder::RunMeta {
        rig_id: f.daemon.rig_id.clone(),
        config_name: f.name.clone(),
        config_text: settings.text.clone(),
        metadata,
        gains,
        mono_to_epoch_ns: clock_offset().1,
        time_base: vsc_recorder::TimeBase::Wall,
    }
}

/// Unix-epoch now and the offset to add to a CLOCK_MONOTONIC time to get
/// Unix-epoch ns \[ns\] (the MCAP `log_time` base and the zenoh `run`
/// message's `mono_to_unix_ns`).
pub fn clock_offset() -> (i128, i128) {
    let epoch_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i128)
        .unwrap_or(0);
    (epoch_ns, epoch_ns - i128::from(vsc_bus::monotonic_ns()))
}

/// One transition as a log line.
pub fn event_line(e: &Event) -> String {
    let t = &e.transition;
    let mut line = format!(
        "vscd: [{:.6} s, sample {}] {} -> {} ({})",
        e.t_ns as f64 * 1e-9,
        e.seq,
        t.from.label(),
        t.to.label(),
        t.cause.label()
    );
    let f = t.cause.faults();
    if !f.is_empty() {
        line.push_str(&format!(" {}", f.names().collect::<Vec<_>>().join(",")));
    }
    if t.to == vsc_proto::DaemonState::Fault && !t.latched.is_empty() {
        line.push_str(&format!(
            "; latched {}",
            t.latched.names().collect::<Vec<_>>().join(",")
        ));
    }
    line
}

/// The live status line.
pub fn status_line(rig_id: &str, live: &Live, t_of_seq: &impl Fn(u64) -> f64) -> String {
    format!(
        "[{rig_id}] t {:7.3} s  v_o(avg) {:6.1} V  i_p,ref {:6.2} A  state {:<8}  response max {:7.1} us  overruns {}  stale {}",
        t_of_seq(live.seq.load(Relaxed)),
        Live::f(&live.vo_avg),
        Live::f(&live.ip_ref),
        live.state().label(),
        live.response_max_ns.load(Relaxed) as f64 / 1e3,
        live.overruns.load(Relaxed),
        live.stale.load(Relaxed),
    )
}
