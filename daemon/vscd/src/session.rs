//! One daemon run around the RT loop: the threads and their hand-offs.
//!
//! - the RT thread ("vscd-rt"): [`crate::rt::setup`], then the
//!   [`RtLoop`] until the stop flag;
//! - the recorder thread: drains the loop's record ring into memory (a
//!   rolling window of [`MAX_RECORDS`]);
//! - the calling thread: reports the RT set-up once, prints the live status
//!   line from the loop's atomics, turns SIGINT/SIGTERM (the `term` flag)
//!   or the run length into the stop flag, joins, and builds the summary.
//!
//! Nothing here runs on the RT thread after the loop has started.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::{Duration, Instant};

use ringbuf::traits::{Consumer, Producer};
use vsc_bus::{Bus, BusError};
use vsc_control::Controller;
use vsc_control::controller::ControlError;

use crate::config::Settings;
use crate::r#loop::{Event, Live, LoopConfig, LoopOutcome, Queues, Record, RtLoop, Taps};
use crate::rt::{Clock, RtReport};
use crate::summary::{RunFacts, StepEvent, Summary, summarize};
use crate::supervisor::{Command, Limits};

/// Records kept for the summary (the newest; 150 s at 20 kHz).
pub const MAX_RECORDS: usize = 3_000_000;
/// Capacity of the RT -> recorder ring (3.3 s at 20 kHz).
const RING_CAPACITY: usize = 1 << 16;
/// Capacity of the transition ring (transitions are rare; never expected full).
const EVENT_CAPACITY: usize = 1024;
/// Capacity of the command ring.
const COMMAND_CAPACITY: usize = 64;
/// Largest accepted alive-counter jump of the Samples stream.
const SAMPLES_MAX_DELTA: u8 = 3;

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
}

/// Options of a run.
#[derive(Clone, Copy, Debug, Default)]
pub struct SessionOptions {
    /// Print the live status line to stderr.
    pub status: bool,
    /// Override of the CAN timeout \[ns\] (lockstep).
    pub timeout_ns: Option<u64>,
    /// Stop after this wall time \[s\].
    pub duration_s: Option<f64>,
}

/// The outcome of a run.
#[derive(Debug)]
pub struct RunReport {
    /// The loop's statistics.
    pub outcome: LoopOutcome,
    /// The recorded ticks.
    pub records: Vec<Record>,
    /// The supervisor's transitions, in order.
    pub events: Vec<Event>,
    /// What the RT set-up achieved.
    pub rt: RtReport,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// The report (after [`RunReport::finish`]).
    pub summary: Option<Summary>,
}

impl RunReport {
    /// Computes the summary with the load steps that were applied.
    pub fn finish(&mut self, settings: &Settings, steps: &[StepEvent]) {
        let f = &settings.file;
        let rt_line = self.rt.message().replace("vscd: ", "");
        self.summary = Some(summarize(
            &self.records,
            &self.outcome,
            &RunFacts {
                name: &f.name,
                dt: 1.0 / f.rig.controller.f_sample_hz,
                f_grid_hz: f.rig.plant.grid.f_hz,
                vo_ref_v: f.rig.controller.vo_ref_v,
                steps,
                rt: rt_line.split(';').next().unwrap_or(""),
                voltage_divider: f.rig.controller.voltage_divider,
                events: &self.events,
            },
        ));
    }
}

/// The loop settings of `settings`.
pub fn loop_config(settings: &Settings, timeout_ns: Option<u64>) -> LoopConfig {
    let f = &settings.file;
    let period_ns = settings.period_ns();
    LoopConfig {
        base: settings.base,
        timing: f.rt.timing,
        period_ns,
        timeout_ns: timeout_ns.unwrap_or(u64::from(f.bus.can_timeout_periods) * period_ns),
        overrun_limit: f.rt.overrun_limit,
        max_delta: SAMPLES_MAX_DELTA,
        voltage_divider: f.rig.controller.voltage_divider,
        grid_freq_hz: f.rig.plant.grid.f_hz,
        limits: Limits {
            protect: f.protect,
            supervisor: f.supervisor,
            vo_setpoint: f.rig.controller.vo_ref_v,
            v1_nominal: f.rig.design.plant.v1_peak,
            dt: period_ns as f64 * 1e-9,
            overrun_limit: f.rt.overrun_limit,
        },
        safe_hold_ns: (f.supervisor.safe_hold_s * 1e9).round() as u64,
    }
}

/// The process's signal flags: SIGINT/SIGTERM stop the run, SIGUSR1 asks
/// for a fault reset.
#[derive(Clone, Debug, Default)]
pub struct Signals {
    /// Stop (SIGINT, SIGTERM).
    pub term: Arc<AtomicBool>,
    /// Reset a latched fault (SIGUSR1); cleared when passed on.
    pub reset: Arc<AtomicBool>,
}

impl Signals {
    /// Registers the handlers (they only set the flags).
    pub fn install() -> std::io::Result<Signals> {
        let s = Signals::default();
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register(sig, Arc::clone(&s.term))?;
        }
        signal_hook::flag::register(signal_hook::consts::SIGUSR1, Arc::clone(&s.reset))?;
        Ok(s)
    }
}

/// Runs the daemon on `bus` until `stop` (set by the caller's side, e.g. the
/// emulator's sequencer), `term` (signals) or the run length. `t_of_seq`
/// turns the sample sequence number into the status line's time.
pub fn run<B: Bus + 'static>(
    settings: &Settings,
    bus: B,
    stop: Arc<AtomicBool>,
    signals: Signals,
    opts: &SessionOptions,
    t_of_seq: impl Fn(u64) -> f64,
) -> Result<RunReport, SessionError> {
    let f = &settings.file;
    let term = signals.term;
    let ctl = Controller::new(&f.rig.controller)?;
    let cfg = loop_config(settings, opts.timeout_ns);
    let (queues, taps) = Queues::new(RING_CAPACITY, EVENT_CAPACITY, COMMAND_CAPACITY);
    let Taps {
        records: mut cons,
        events: mut ev_cons,
        commands: mut cmd_prod,
    } = taps;
    let live = Arc::new(Live::default());
    let rt_params = f.rt;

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
    eprintln!("{}", rt.message());

    let rec_done = Arc::new(AtomicBool::new(false));
    let rec_done2 = Arc::clone(&rec_done);
    let recorder = std::thread::Builder::new()
        .name("vscd-rec".into())
        .spawn(move || {
            let mut kept: VecDeque<Record> = VecDeque::with_capacity(1 << 18);
            let mut events = Vec::new();
            loop {
                let finished = rec_done2.load(Relaxed);
                while let Some(r) = cons.try_pop() {
                    if kept.len() == MAX_RECORDS {
                        kept.pop_front();
                    }
                    kept.push_back(r);
                }
                while let Some(e) = ev_cons.try_pop() {
                    eprintln!("{}", event_line(&e));
                    events.push(e);
                }
                if finished {
                    break;
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            (Vec::from(kept), events)
        })
        .map_err(|e| SessionError::Thread(e.to_string()))?;

    let started = Instant::now();
    let status_every = if opts.status && f.daemon.status_hz > 0.0 {
        Some(Duration::from_secs_f64(1.0 / f.daemon.status_hz))
    } else {
        None
    };
    let mut next_status = started + status_every.unwrap_or_default();
    let mut interrupted = false;
    // systemd (crate::notify): READY once the RT loop runs, WATCHDOG while
    // its heartbeat advances, STOPPING with the stop flag.
    let mut systemd = crate::notify::ServiceLink::from_env();
    while !rt_thread.is_finished() {
        std::thread::sleep(Duration::from_millis(5));
        if term.load(Relaxed) && !interrupted {
            interrupted = true;
            stop.store(true, Relaxed);
        }
        if signals.reset.swap(false, Relaxed) {
            eprintln!("vscd: reset-fault requested (SIGUSR1)");
            if cmd_prod.try_push(Command::ResetFault).is_err() {
                eprintln!("vscd: command queue full; reset-fault not passed on");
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
            eprintln!("{}", status_line(&f.daemon.rig_id, &live, &t_of_seq));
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
    rec_done.store(true, Relaxed);
    let (records, events) = recorder
        .join()
        .map_err(|_| SessionError::Thread("the recorder thread panicked".into()))?;
    if let Some(crate::r#loop::LoopError::Bus(e)) = outcome.error {
        // The peer leaving at the end of an emulated run is normal.
        if !(e == BusError::Closed && stop.load(Relaxed)) {
            return Err(SessionError::Bus(e));
        }
    }
    Ok(RunReport {
        outcome,
        records,
        events,
        rt,
        interrupted,
        summary: None,
    })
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
