//! The non-RT side of a run: a thread ("vscd-hub") with a tokio runtime,
//! whose threads are kept off the RT core, drains the RT loop's rings every
//! 250 us and fans what it finds out to
//! - the summary stream ([`crate::summary::SummaryStream`]: bounded state,
//!   whatever the run's length), every event, and the newest
//!   `keep_records` raw ticks when asked (tests; 0 in the daemon);
//! - zenoh telemetry ([`vsc_telemetry::Publisher`]): sample batches of
//!   `telemetry.batch_samples`, the state message every `1 / state_hz`
//!   (v_o and i_p,ref means, %I3 over the last five grid cycles), deadline
//!   statistics as the RT loop pushes them, and every event (reliable);
//! - the MCAP recorder ([`vsc_recorder::Recorder`], its own thread).
//!
//! A recording that fails (a full disk, an I/O error) never touches
//! control: the recorder's thread stops, the hub sees it on its next drain
//! and announces it once, as an event that is not a transition
//! ([`RecordingFailure`]: the printed event line, a `recording_failed`
//! [`EventMsg`] on zenoh, the report's [`HubReport::recording_failure`]);
//! the run goes on, and how it ends is the caller's (`record.required`).
//! The file keeps what was written before the failure (readable with
//! `vsc_recorder::read_run`, `complete == false`, or `vsc log --recover`).
//!
//! The state message is the state as it is: state and latched faults are
//! the RT loop's present ones ([`Live`]), and when no record came since
//! the last message (after a stop the loop records nothing: a remote
//! `stop` leaves it running in `shutdown`) v_o and i_p,ref are the loop's
//! live figures, not the last window again. A last state message goes out
//! when the hub finishes.
//!
//! The RT loop never waits on any of this: its rings absorb 3.3 s of
//! records; what the hub cannot keep up with is counted where it is lost
//! (RT ring full: `records_dropped`; recorder queue full: its `dropped`)
//! and written into the recording as a `/gaps` record (the RT ring's
//! losses are seen here, as a jump in the records' seq while the loop's
//! `records_dropped` grew). With [`HubConfig::lossless`] (deterministic
//! runs: lockstep) the hub waits for the recorder and for room at the
//! publisher's queue instead of dropping, and the emulated plant waits for
//! the hub ([`crate::session::Backlog`]), so every tick is written and
//! published.
//!
//! Every telemetry message is numbered here, where it is made (the batch's
//! `batch_seq`, the JSON messages' `msg_seq`), so a message dropped at the
//! publisher's queue is a gap a subscriber sees, like one lost in transit.
//!
//! Every loss is also published, on `telemetry/gaps` ([`GapMsg`]): the RT
//! ring's (`rt_ring_full`, sample seqs), the recorder's own refusals
//! (`recorder_queue_full`, `recorder_stopped`, as it numbers them) and
//! the messages dropped at the publisher's queue (`publisher_queue_full`,
//! channel the zenoh key, seqs its `batch_seq` / `msg_seq`). Samples never
//! ticked are not (on zenoh they are holes in the records' seq inside an
//! unbroken run of `batch_seq`). A gap is never dropped itself, and never
//! holds up the drain: losses of one channel and reason are merged for
//! [`GAP_HOLD`] into one message (`count` of the seqs in
//! `first_seq..=last_seq`), which then goes before any other telemetry
//! (the hub drops, and declares, data rather than the gap while the queue
//! is full), and the last ones are awaited at the end.
//!
//! The parameter and command queryables are answered by [`ParamsService`]:
//! checked by [`crate::params::ParamsCore`], queued as one
//! [`Command::Apply`].

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ringbuf::HeapCons;
use ringbuf::HeapProd;
use ringbuf::traits::{Consumer, Producer};
use vsc_payload::{
    DeadlineRecord, EventMsg, Params, RemoteCommand, RunInfo, StateMsg, TickRecord, Topic,
};
use vsc_proto::{DaemonState, Faults};
use vsc_recorder::{
    GapMsg, GapReason, Item, RecordSummary, Recorder, RecorderSettings, RecorderTuning, RunMeta,
};
use vsc_telemetry::harmonics::Window;
use vsc_telemetry::{ParamsHandler, Publisher, PublisherStats, ZenohSettings};

use crate::r#loop::{Event, Live};
use crate::params::{ParamsCore, command};
use crate::supervisor::Command;

/// The command ring's producer, shared by the signal path and the params
/// queryable (both non-RT).
pub type CommandTx = Arc<Mutex<HeapProd<Command>>>;

/// The `params` queryable's handler: the pure core behind a lock, and the
/// command ring.
pub struct ParamsService {
    core: Mutex<ParamsCore>,
    commands: CommandTx,
}

impl ParamsService {
    /// A service over `core`, queueing to `commands`.
    pub fn new(core: ParamsCore, commands: CommandTx) -> Self {
        Self {
            core: Mutex::new(core),
            commands,
        }
    }

    fn params(&self) -> Params {
        self.core
            .lock()
            .map(|c| c.params())
            .unwrap_or_else(|e| e.into_inner().params())
    }

    fn push(&self, c: Command) -> Result<(), String> {
        let mut q = self
            .commands
            .lock()
            .map_err(|_| "command queue poisoned".to_string())?;
        q.try_push(c)
            .map_err(|_| "command queue full; try again".to_string())
    }
}

impl ParamsHandler for ParamsService {
    fn get(&self) -> Params {
        self.params()
    }

    fn set(&self, json: &[u8]) -> Result<Params, String> {
        {
            let mut core = self
                .core
                .lock()
                .map_err(|_| "params state poisoned".to_string())?;
            let (next, update) = core.prepare(json)?;
            self.push(Command::Apply(update))?;
            core.commit(next);
        }
        Ok(self.params())
    }

    fn command(&self, cmd: RemoteCommand) -> Result<Params, String> {
        let allowed = self.core.lock().map(|c| c.set_allowed()).unwrap_or(false);
        command(cmd, allowed).and_then(|c| self.push(c))?;
        Ok(self.params())
    }
}

/// What the hub publishes and records.
pub struct HubConfig {
    /// Rig id (zenoh key, file names).
    pub rig_id: String,
    /// zenoh session, when telemetry is on.
    pub zenoh: Option<ZenohSettings>,
    /// A zenoh failure ends the start-up (else: a warning, no telemetry).
    pub zenoh_required: bool,
    /// MCAP recording, when on.
    pub record: Option<(RecorderSettings, RunMeta)>,
    /// The recorder's queue and test hooks (the daemon: the defaults,
    /// hooks off).
    pub recorder_tuning: RecorderTuning,
    /// The `run` message (clock, monotonic -> Unix offset, rates).
    pub run: RunInfo,
    /// Deterministic run: wait for the recorder and for room at the
    /// publisher's queue rather than drop (the plant is held back
    /// meanwhile, see [`crate::session::Backlog`]).
    pub lossless: bool,
    /// Samples per `telemetry/samples` message.
    pub batch_samples: usize,
    /// Period of `telemetry/state`.
    pub state_period: Duration,
    /// Period of the `deadline` messages (None: neither telemetry nor a
    /// recording takes them).
    pub deadline_period: Option<Duration>,
    /// Records of the state window (five grid cycles).
    pub state_window: usize,
    /// Sampling period \[s\].
    pub dt_s: f64,
    /// The records hold the sampled line current (full topology); split
    /// ones hold the stage's per-report peak, so no %I3.
    pub line_current: bool,
    /// What the summary stream measures against.
    pub summary: crate::summary::StreamPlan,
    /// Raw ticks kept (the newest; 0: none). The summary does not need
    /// them; tests that look at single ticks do.
    pub keep_records: usize,
    /// Every tick as CSV to this file, as it comes (`vscd --record`).
    pub csv: Option<std::path::PathBuf>,
    /// The RT thread's CPU, which the hub's threads avoid.
    pub rt_cpu: Option<usize>,
    /// Print each event on stderr.
    pub print_events: bool,
    /// Capacity of the queue to the publisher task (the daemon:
    /// [`PUBLISH_QUEUE`]; tests make it small to force drops).
    pub publish_queue: usize,
    /// Test hook: the publisher task waits this long before each put (a
    /// slow link). The daemon: zero.
    pub publish_delay: Duration,
    /// Fault injection for the tests of the safe stop: the hub thread
    /// panics once it has drained this many records. The daemon's
    /// configuration never sets it (`None`).
    pub panic_after_records: Option<u64>,
}

/// The consumer ends the hub drains.
pub struct HubRings {
    /// Tick records.
    pub records: HeapCons<TickRecord>,
    /// Transitions.
    pub events: HeapCons<Event>,
    /// The RT loop's counters (`records_dropped`: the ring's losses).
    pub live: Arc<Live>,
}

/// What the hub leaves behind.
#[derive(Debug, Default)]
pub struct HubReport {
    /// The newest raw ticks (at most `keep_records`).
    pub records: Vec<TickRecord>,
    /// The summary stream's figures (None: the hub did not drain).
    pub control: Option<crate::summary::ControlFigures>,
    /// The CSV file (None: off): rows written, or why it failed.
    pub csv: Option<Result<u64, String>>,
    /// Every transition.
    pub events: Vec<Event>,
    /// Telemetry counters (None: telemetry off or failed).
    pub telemetry: Option<PublisherStats>,
    /// Why telemetry is off although configured.
    pub telemetry_error: Option<String>,
    /// The recording (None: off), or why it failed to finish.
    pub recording: Option<Result<RecordSummary, String>>,
    /// State messages made.
    pub states: u64,
    /// Telemetry messages dropped at the hub's queue to the publisher
    /// (the network could not keep up; events and gaps are never
    /// dropped): each is in a `publisher_queue_full` gap message.
    pub telemetry_dropped: u64,
    /// Gap messages handed to the publisher (`telemetry/gaps`).
    pub gaps_published: u64,
    /// The recording failed during the run (or at its end): when, and why.
    pub recording_failure: Option<RecordingFailure>,
}

/// A recording that failed: announced once, when the hub first sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordingFailure {
    /// When the hub saw it \[ns, CLOCK_MONOTONIC\].
    pub t_ns: u64,
    /// The newest sample's sequence number then.
    pub seq: u64,
    /// The supervisor's state then (unchanged by the failure).
    pub state: DaemonState,
    /// The recorder's error.
    pub error: String,
    /// The recorder's counters when the hub finished (what reached the
    /// files before the failure, what was refused after it).
    pub stats: Option<vsc_recorder::RecorderStats>,
}

impl RecordingFailure {
    /// The failure as seen now on `live`.
    pub fn now(live: &Live, error: String) -> Self {
        RecordingFailure {
            t_ns: live.t_ns.load(Relaxed),
            seq: live.seq.load(Relaxed),
            state: live.state(),
            error,
            stats: None,
        }
    }

    /// Its `events` message: `from == to` (no transition), cause
    /// `recording_failed`, `detail` the error.
    pub fn event_msg(&self, latched: Faults) -> EventMsg {
        EventMsg {
            t_ns: self.t_ns,
            seq: self.seq,
            from: self.state,
            to: self.state,
            cause: vsc_payload::CAUSE_RECORDING_FAILED.to_string(),
            faults: Vec::new(),
            latched: latched.names().map(str::to_string).collect(),
            detail: Some(self.error.clone()),
        }
    }

    /// Its printed event line.
    pub fn line(&self) -> String {
        format!(
            "vscd: [{:.6} s, sample {}] recording failed ({}): {}; control goes on",
            self.t_ns as f64 * 1e-9,
            self.seq,
            self.state.label(),
            self.error
        )
    }
}

/// The running hub.
pub struct Hub {
    done: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<HubReport>,
}

/// Why the hub could not start.
#[derive(Debug, thiserror::Error)]
pub enum HubError {
    /// The tokio runtime or the thread.
    #[error("hub: {0}")]
    Runtime(String),
    /// zenoh, with `telemetry.required = true`.
    #[error("telemetry (telemetry.required = true): {0}")]
    Telemetry(String),
    /// The recorder.
    #[error("recording: {0}")]
    Record(String),
    /// The `--record` CSV file cannot be created.
    #[error("--record {path}: {error}")]
    Csv {
        /// The file.
        path: String,
        /// Why.
        error: String,
    },
}

/// An event as its JSON payload.
pub fn event_msg(e: &Event) -> EventMsg {
    let t = &e.transition;
    EventMsg {
        t_ns: e.t_ns,
        seq: e.seq,
        from: t.from,
        to: t.to,
        cause: t.cause.label().to_string(),
        faults: t.cause.faults().names().map(str::to_string).collect(),
        latched: t.latched.names().map(str::to_string).collect(),
        detail: None,
    }
}

/// The state message of a window of records (the newest last; `dt_s` the
/// sampling period: the records' receive times are the wire's, not the
/// plant's, under a lockstep emulator). v_o and i_p,ref are means over the
/// window (five grid cycles once it is full), %I3, the fundamental and
/// every order up to the 40th over its whole cycles at the PLL's frequency
/// (what `vsc mon`'s compliance verdict is made from).
pub fn state_msg(w: &Window, dt_s: f64, line_current: bool) -> Option<StateMsg> {
    let recs = w.records();
    let last = recs.last()?;
    let n = recs.len() as f64;
    let mean = |f: fn(&TickRecord) -> f64| recs.iter().map(f).sum::<f64>() / n;
    let f_grid = vsc_telemetry::harmonics::grid_frequency_hz(recs);
    let spectrum = line_current
        .then(|| vsc_telemetry::harmonics::line_current_spectrum(recs, f_grid, dt_s))
        .flatten();
    Some(StateMsg {
        t_ns: last.t_ns,
        seq: last.seq,
        state: last.daemon_state(),
        faults: Faults::from_bits_truncate(last.faults)
            .names()
            .map(str::to_string)
            .collect(),
        vo_mean_v: mean(|r| r.v_o),
        ip_ref_mean_a: mean(|r| r.ip_ref),
        i3_percent: spectrum.as_ref().map(|s| s.pct(3)),
        i1_peak_a: spectrum.as_ref().map(|s| s.fundamental_peak),
        harmonics_percent: spectrum.map(|s| s.percent.to_vec()).unwrap_or_default(),
        v1_v: last.v1,
        f_hz: last.omega / core::f64::consts::TAU,
        vo_ref_v: last.vo_ref,
        q_ref_var: last.q_ref,
        records: recs.len() as u64,
    })
}

/// The state message as it is now: [`state_msg`] of the window when
/// records came since the last message (`fresh`), with the state and the
/// latched faults the RT loop has now; without fresh records (stopped, or
/// no samples) the loop's live v_o and i_p,ref at its newest sample, no
/// %I3, `records` 0. None before the first record.
pub fn state_now(
    w: &Window,
    fresh: bool,
    live: &Live,
    dt_s: f64,
    line_current: bool,
) -> Option<StateMsg> {
    let mut m = state_msg(w, dt_s, line_current)?;
    m.state = live.state();
    m.faults = Faults::from_bits_truncate(live.faults.load(Relaxed) as u16)
        .names()
        .map(str::to_string)
        .collect();
    if !fresh {
        m.t_ns = m.t_ns.max(live.t_ns.load(Relaxed));
        m.seq = m.seq.max(live.seq.load(Relaxed));
        m.vo_mean_v = Live::f(&live.vo_avg);
        m.ip_ref_mean_a = Live::f(&live.ip_ref);
        // No line-current window of the present: no spectrum either.
        m.i3_percent = None;
        m.i1_peak_a = None;
        m.harmonics_percent = Vec::new();
        m.records = 0;
    }
    Some(m)
}

impl Hub {
    /// Starts the hub: opens zenoh and the recorder before returning (so a
    /// failure is known before the RT loop starts), then drains until
    /// [`Hub::finish`].
    pub fn start(
        cfg: HubConfig,
        rings: HubRings,
        params: Arc<dyn ParamsHandler>,
    ) -> Result<(Hub, Option<String>), HubError> {
        let csv = match &cfg.csv {
            Some(p) => Some(
                crate::record_csv::CsvSink::create(p).map_err(|e| HubError::Csv {
                    path: p.display().to_string(),
                    error: e.to_string(),
                })?,
            ),
            None => None,
        };
        let recorder = match cfg.record.clone() {
            Some((s, meta)) => Some(
                Recorder::start_tuned(s, meta, cfg.recorder_tuning.clone())
                    .map_err(|e| HubError::Record(e.to_string()))?,
            ),
            None => None,
        };
        let done = Arc::new(AtomicBool::new(false));
        let done2 = Arc::clone(&done);
        let (tx, rx) = std::sync::mpsc::channel::<Result<Option<String>, HubError>>();
        let thread = std::thread::Builder::new()
            .name("vscd-hub".into())
            .spawn(move || hub_thread(cfg, rings, params, (recorder, csv), done2, tx))
            .map_err(|e| HubError::Runtime(e.to_string()))?;
        let warning = rx
            .recv_timeout(Duration::from_secs(30))
            .map_err(|_| HubError::Runtime("the hub did not start within 30 s".into()))??;
        Ok((Hub { done, thread }, warning))
    }

    /// Whether the hub thread has ended (before [`Hub::finish`]: it panicked).
    pub fn is_finished(&self) -> bool {
        self.thread.is_finished()
    }

    /// Drains what is left, closes zenoh and finishes the MCAP file.
    pub fn finish(self) -> Result<HubReport, HubError> {
        self.done.store(true, Relaxed);
        self.thread
            .join()
            .map_err(|_| HubError::Runtime("the hub thread panicked".into()))
    }
}

fn hub_thread(
    cfg: HubConfig,
    rings: HubRings,
    params: Arc<dyn ParamsHandler>,
    (recorder, mut csv): (Option<Recorder>, Option<crate::record_csv::CsvSink>),
    done: Arc<AtomicBool>,
    started: std::sync::mpsc::Sender<Result<Option<String>, HubError>>,
) -> HubReport {
    if let Some(cpu) = cfg.rt_cpu {
        crate::rt::avoid_cpu(cpu);
    }
    let rt_cpu = cfg.rt_cpu;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .thread_name("vscd-tokio")
        .on_thread_start(move || {
            if let Some(cpu) = rt_cpu {
                crate::rt::avoid_cpu(cpu);
            }
        })
        .build();
    let runtime = match runtime {
        Ok(r) => r,
        Err(e) => {
            let _ = started.send(Err(HubError::Runtime(e.to_string())));
            return HubReport::default();
        }
    };
    runtime.block_on(async move {
        let mut report = HubReport::default();
        let mut publisher = None;
        let mut warning = None;
        if let Some(z) = &cfg.zenoh {
            match Publisher::open(z, &cfg.rig_id, params, &cfg.run).await {
                Ok(p) => publisher = Some(p),
                Err(e) if cfg.zenoh_required => {
                    let _ = started.send(Err(HubError::Telemetry(e.to_string())));
                    return report;
                }
                Err(e) => {
                    let msg = format!("telemetry off: {e}");
                    warning = Some(format!("vscd: warning: {msg}"));
                    report.telemetry_error = Some(msg);
                }
            }
        }
        let _ = started.send(Ok(warning));
        // The publisher on a task of its own behind a bounded queue: a slow
        // link never holds up the drain (or the recorder).
        let (out, task) = match publisher {
            Some(p) => {
                let (tx, rx) = tokio::sync::mpsc::channel::<Out>(cfg.publish_queue.max(1));
                (
                    Some(tx),
                    Some(tokio::spawn(publish(p, rx, cfg.publish_delay))),
                )
            }
            None => (None, None),
        };
        let live = Arc::clone(&rings.live);
        let mut seqs = drain(
            &cfg,
            rings,
            out.as_ref(),
            (recorder.as_ref(), csv.as_mut()),
            &done,
            &mut report,
        )
        .await;
        report.csv = csv.map(crate::record_csv::CsvSink::finish);
        if let Some(r) = recorder {
            let stats = r.stats();
            let finished = r.finish().map_err(|e| e.to_string());
            if let Err(e) = &finished
                && report.recording_failure.is_none()
            {
                // Failed at the end (the last file's summary or sync): as
                // loud as during the run; the publisher is still open.
                announce(
                    &cfg,
                    RecordingFailure::now(&live, e.clone()),
                    &live,
                    out.as_ref(),
                    &mut seqs,
                    &mut report,
                )
                .await;
            }
            if let Some(f) = &mut report.recording_failure {
                f.stats = Some(stats);
            }
            report.recording = Some(finished);
        }
        drop(out);
        if let Some(t) = task
            && let Ok(p) = t.await
        {
            report.telemetry = Some(p.stats());
            let _ = p.close().await;
        }
        report
    })
}

/// Messages to the publisher task, with their numbers.
enum Out {
    Samples(u64, Vec<TickRecord>),
    State(u64, StateMsg),
    Deadline(u64, DeadlineRecord),
    Event(u64, EventMsg),
    Gap(u64, GapMsg),
}

impl Out {
    /// The gap a drop of this message at the queue is: its key, its
    /// number, the time of its (first) record.
    fn dropped(&self) -> Option<GapMsg> {
        let (topic, seq, t_ns) = match self {
            Out::Samples(n, b) => (Topic::Samples, *n, b.first().map_or(0, |r| r.t_ns)),
            Out::State(n, m) => (Topic::State, *n, m.t_ns),
            Out::Deadline(n, d) => (Topic::Deadline, *n, d.t_ns),
            // Never dropped.
            Out::Event(..) | Out::Gap(..) => return None,
        };
        Some(GapMsg {
            t_ns,
            channel: topic.suffix().into(),
            first_seq: seq,
            last_seq: seq,
            count: 1,
            reason: GapReason::PublisherQueueFull,
        })
    }
}

/// The next number of each kind of telemetry message.
#[derive(Default)]
struct Seqs {
    batch: u64,
    state: u64,
    deadline: u64,
    event: u64,
    gap: u64,
}

/// How long losses of one channel and reason are merged before their gap
/// message goes out: at most 10 gap messages per second per channel and
/// reason, however the losses are spread.
pub const GAP_HOLD: Duration = Duration::from_millis(100);

/// The gaps not yet handed to the publisher: at most one per (channel,
/// reason).
#[derive(Default)]
struct PendingGaps {
    gaps: Vec<GapMsg>,
    /// When the oldest pending loss was added.
    since: Option<Instant>,
}

impl PendingGaps {
    /// Adds `g`, merged into the pending gap of its channel and reason
    /// (then `count <= last_seq - first_seq + 1`).
    fn add(&mut self, g: GapMsg) {
        match self
            .gaps
            .iter_mut()
            .find(|p| p.channel == g.channel && p.reason == g.reason)
        {
            Some(p) => {
                p.t_ns = p.t_ns.min(g.t_ns);
                p.first_seq = p.first_seq.min(g.first_seq);
                p.last_seq = p.last_seq.max(g.last_seq);
                p.count += g.count;
            }
            None => self.gaps.push(g),
        }
        self.since.get_or_insert_with(Instant::now);
    }

    /// Whether some gap has waited [`GAP_HOLD`]: it goes before data.
    fn due(&self) -> bool {
        self.since.is_some_and(|t| t.elapsed() >= GAP_HOLD)
    }

    /// Hands the due gaps that fit in the queue to the publisher.
    fn try_flush(
        &mut self,
        out: Option<&tokio::sync::mpsc::Sender<Out>>,
        seqs: &mut Seqs,
        report: &mut HubReport,
    ) {
        let Some(tx) = out else {
            self.gaps.clear();
            self.since = None;
            return;
        };
        if !self.due() {
            return;
        }
        while !self.gaps.is_empty() {
            let Ok(permit) = tx.try_reserve() else {
                return;
            };
            permit.send(Out::Gap(next(&mut seqs.gap), self.gaps.remove(0)));
            report.gaps_published += 1;
        }
        self.since = None;
    }

    /// Hands every pending gap to the publisher, waiting for room (the end
    /// of the run).
    async fn flush(
        &mut self,
        out: Option<&tokio::sync::mpsc::Sender<Out>>,
        seqs: &mut Seqs,
        report: &mut HubReport,
    ) {
        self.since = None;
        let Some(tx) = out else {
            self.gaps.clear();
            return;
        };
        for g in self.gaps.drain(..) {
            let _ = tx.send(Out::Gap(next(&mut seqs.gap), g)).await;
            report.gaps_published += 1;
        }
    }
}

/// The telemetry side of the drain: the queue to the publisher, the
/// numbering, the pending gaps.
struct Telemetry<'a> {
    out: Option<&'a tokio::sync::mpsc::Sender<Out>>,
    seqs: Seqs,
    gaps: PendingGaps,
}

impl Telemetry<'_> {
    /// Hands `m` to the publisher task unless its queue is full or a due
    /// gap waits for room; a drop is counted and becomes a gap.
    fn offer(&mut self, m: Out, report: &mut HubReport) {
        let Some(tx) = self.out else {
            return;
        };
        self.gaps.try_flush(self.out, &mut self.seqs, report);
        let refused = if self.gaps.due() {
            Some(m)
        } else {
            tx.try_send(m).err().map(|e| e.into_inner())
        };
        if let Some(g) = refused.as_ref().and_then(Out::dropped) {
            report.telemetry_dropped += 1;
            self.gaps.add(g);
        }
    }

    /// A loss to publish (RT ring, recorder).
    fn gap(&mut self, g: GapMsg) {
        if self.out.is_some() {
            self.gaps.add(g);
        }
    }
}

fn next(n: &mut u64) -> u64 {
    let v = *n;
    *n += 1;
    v
}

/// Capacity of the queue to the publisher task: 32 batches, 160 ms at
/// 20 kHz. Live telemetry that is later than that is dropped (counted), not
/// delivered seconds late after a stall; the recorder is the lossless path.
pub const PUBLISH_QUEUE: usize = 32;

/// Period of the drain \[us\]. tokio's timer has 1 ms resolution, which
/// alone put 1.1 ms into the p99 of sample -> subscriber; the drain runs on
/// the hub's own thread (in `block_on`, not on a runtime worker), so it
/// sleeps with the OS timer instead: 4 wake-ups per ms, a few us each.
pub const DRAIN_PERIOD_US: u64 = 250;

async fn publish(
    p: Publisher,
    mut rx: tokio::sync::mpsc::Receiver<Out>,
    delay: Duration,
) -> Publisher {
    while let Some(m) = rx.recv().await {
        if !delay.is_zero() {
            tokio::time::sleep(delay).await;
        }
        // Failures are counted in the publisher's stats.
        let _ = match m {
            Out::Samples(n, b) => p.samples(n, &b).await,
            Out::State(n, s) => p.state(n, &s).await,
            Out::Deadline(n, d) => p.deadline(n, &d).await,
            Out::Event(n, e) => p.event(n, &e).await,
            Out::Gap(n, g) => p.gap(n, &g).await,
        };
    }
    p
}

/// Announces a recording failure: the event line, the `events` message
/// (never dropped), the report.
async fn announce(
    cfg: &HubConfig,
    f: RecordingFailure,
    live: &Live,
    out: Option<&tokio::sync::mpsc::Sender<Out>>,
    seqs: &mut Seqs,
    report: &mut HubReport,
) {
    if cfg.print_events {
        crate::session::say(format_args!("{}", f.line()));
    }
    let latched = Faults::from_bits_truncate(live.faults.load(Relaxed) as u16);
    if let Some(tx) = out {
        let _ = tx
            .send(Out::Event(next(&mut seqs.event), f.event_msg(latched)))
            .await;
    }
    report.recording_failure = Some(f);
}

async fn drain(
    cfg: &HubConfig,
    mut rings: HubRings,
    out: Option<&tokio::sync::mpsc::Sender<Out>>,
    (recorder, mut csv): (Option<&Recorder>, Option<&mut crate::record_csv::CsvSink>),
    done: &AtomicBool,
    report: &mut HubReport,
) -> Seqs {
    let mut kept: VecDeque<TickRecord> = VecDeque::with_capacity(cfg.keep_records.min(1 << 18));
    let mut stream = crate::summary::SummaryStream::new(cfg.summary.clone());
    let n = cfg.batch_samples.max(1);
    let mut batch: Vec<TickRecord> = Vec::with_capacity(n);
    let mut window = Window::new(cfg.state_window.max(2));
    let mut next_state = Instant::now() + cfg.state_period;
    let mut next_deadline = cfg.deadline_period.map(|p| Instant::now() + p);
    // The newest record's time: the deadline messages' time stamp.
    let mut last_t_ns = None;
    let mut drained: u64 = 0;
    let mut ring_losses = RingLosses::default();
    let send = |r: &Recorder, item: Item| {
        if cfg.lossless {
            r.send_blocking(item)
        } else {
            r.send(item)
        }
    };
    let mut tele = Telemetry {
        out,
        seqs: Seqs::default(),
        gaps: PendingGaps::default(),
    };
    // Start the recorder's loss tap before its first item.
    if let Some(r) = recorder {
        r.take_losses();
    }
    // Records drained since the last state message.
    let mut fresh = false;
    loop {
        let finished = done.load(Relaxed);
        while let Some(r) = rings.records.try_pop() {
            fresh = true;
            for g in ring_losses.next(&r, &rings.live).into_iter().flatten() {
                if g.reason != GapReason::NotTicked {
                    tele.gap(g.clone());
                }
                if let Some(rec) = recorder {
                    rec.send(Item::Gap(g));
                }
            }
            drained += 1;
            if cfg.panic_after_records.is_some_and(|n| drained >= n) {
                panic!("vscd-hub: injected panic after {drained} records (panic_after_records)");
            }
            stream.push(&r);
            last_t_ns = Some(r.t_ns);
            if let Some(c) = csv.as_deref_mut() {
                c.push(&r);
            }
            if cfg.keep_records > 0 {
                if kept.len() == cfg.keep_records {
                    kept.pop_front();
                }
                kept.push_back(r);
            }
            window.extend(std::slice::from_ref(&r));
            batch.push(r);
            if batch.len() == n {
                flush_batch(&mut batch, &mut tele, cfg.lossless, recorder, report).await;
            }
        }
        while let Some(e) = rings.events.try_pop() {
            if cfg.print_events {
                crate::session::say(format_args!("{}", crate::session::event_line(&e)));
            }
            let msg = event_msg(&e);
            if let Some(r) = recorder {
                // Events are rare and must not be lost: wait for room.
                r.send_blocking(Item::Event(msg.clone()));
            }
            if let Some(tx) = out {
                // Never dropped: wait for room.
                let _ = tx.send(Out::Event(next(&mut tele.seqs.event), msg)).await;
            }
            report.events.push(e);
        }
        if report.recording_failure.is_none()
            && let Some(error) = recorder.and_then(Recorder::failure)
        {
            let f = RecordingFailure::now(&rings.live, error);
            announce(cfg, f, &rings.live, out, &mut tele.seqs, report).await;
        }
        // The deadline statistics, made here from the records' timings (the
        // RT thread only counts).
        if let (Some(due), Some(period), Some(t_ns)) =
            (next_deadline, cfg.deadline_period, last_t_ns)
            && Instant::now() >= due
        {
            next_deadline = Some(due + period);
            let d = stream.timing().message(t_ns, &rings.live);
            if let Some(r) = recorder {
                send(r, Item::Deadline(d));
            }
            let m = Out::Deadline(next(&mut tele.seqs.deadline), d);
            tele.offer(m, report);
        }
        // Every state period, and once more at the end: the state the run
        // ended in (a stop's `shutdown`), not the last running window.
        if Instant::now() >= next_state || finished {
            next_state += cfg.state_period;
            if let Some(m) = state_now(&window, fresh, &rings.live, cfg.dt_s, cfg.line_current) {
                fresh = false;
                report.states += 1;
                if let Some(r) = recorder {
                    send(r, Item::State(m.clone()));
                }
                let m = Out::State(next(&mut tele.seqs.state), m);
                match out {
                    // The last one must arrive: wait for room.
                    Some(tx) if finished || cfg.lossless => {
                        let _ = tx.send(m).await;
                    }
                    _ => tele.offer(m, report),
                }
            }
        }
        if finished {
            if !batch.is_empty() {
                flush_batch(&mut batch, &mut tele, cfg.lossless, recorder, report).await;
            }
            if let Some(g) = ring_losses.at_end(&rings.live) {
                tele.gap(g.clone());
                if let Some(rec) = recorder {
                    rec.send(Item::Gap(g));
                }
            }
            if let Some(rec) = recorder {
                rec.take_losses().into_iter().for_each(|g| tele.gap(g));
            }
            tele.gaps.flush(out, &mut tele.seqs, report).await;
            break;
        }
        if let Some(rec) = recorder {
            rec.take_losses().into_iter().for_each(|g| tele.gap(g));
        }
        tele.gaps.try_flush(out, &mut tele.seqs, report);
        // The hub thread's own sleep (see DRAIN_PERIOD_US): the publisher
        // task and zenoh run on the runtime's worker threads meanwhile.
        std::thread::sleep(Duration::from_micros(DRAIN_PERIOD_US));
    }
    report.records = Vec::from(kept);
    report.control = Some(stream.finish());
    tele.seqs
}

/// The holes in the records' seq as gaps: the RT ring's losses (the
/// loop's `records_dropped` grew) and, for the rest of a hole, samples the
/// loop never ticked on.
#[derive(Default)]
struct RingLosses {
    prev: Option<(u64, u64)>,
    counted: u64,
}

impl RingLosses {
    /// The gaps before record `r` (ring losses, then samples not ticked).
    fn next(&mut self, r: &TickRecord, live: &Live) -> [Option<GapMsg>; 2] {
        let Some((p, _)) = self.prev.replace((r.seq, r.t_ns)) else {
            return [None, None];
        };
        if r.seq <= p + 1 {
            return [None, None];
        }
        let span = r.seq - p - 1;
        let lost = live
            .records_dropped
            .load(Relaxed)
            .saturating_sub(self.counted);
        let ring = lost.min(span);
        self.counted += ring;
        let gap = |first: u64, count: u64, reason| {
            (count > 0).then(|| GapMsg {
                t_ns: r.t_ns,
                channel: "/samples".into(),
                first_seq: first,
                last_seq: first + count - 1,
                count,
                reason,
            })
        };
        [
            gap(p + 1, span - ring, GapReason::NotTicked),
            gap(p + 1 + span - ring, ring, GapReason::RtRingFull),
        ]
    }

    /// Losses after the last record drained.
    fn at_end(&mut self, live: &Live) -> Option<GapMsg> {
        let lost = live
            .records_dropped
            .load(Relaxed)
            .saturating_sub(self.counted);
        let (p, t) = self.prev?;
        (lost > 0).then(|| {
            self.counted += lost;
            GapMsg {
                t_ns: t,
                channel: "/samples".into(),
                first_seq: p + 1,
                last_seq: p + lost,
                count: lost,
                reason: GapReason::RtRingFull,
            }
        })
    }
}

async fn flush_batch(
    batch: &mut Vec<TickRecord>,
    tele: &mut Telemetry<'_>,
    lossless: bool,
    recorder: Option<&Recorder>,
    report: &mut HubReport,
) {
    if let Some(r) = recorder {
        if lossless {
            r.send_blocking(Item::Ticks(batch.clone()));
        } else {
            r.send(Item::Ticks(batch.clone()));
        }
    }
    let full = std::mem::replace(batch, Vec::with_capacity(batch.capacity()));
    let m = Out::Samples(next(&mut tele.seqs.batch), full);
    match tele.out {
        // The publisher task ends only after the drain: a failed send
        // cannot happen while it runs.
        Some(tx) if lossless => {
            let _ = tx.send(m).await;
        }
        _ => tele.offer(m, report),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn running_window() -> Window {
        let mut w = Window::new(400);
        let recs: Vec<TickRecord> = (0..400)
            .map(|i| TickRecord {
                seq: i,
                t_ns: i * 50_000,
                v_o: 400.0,
                ip_ref: 6.0,
                state: DaemonState::Running.raw(),
                ..TickRecord::default()
            })
            .collect();
        w.extend(&recs);
        w
    }

    #[test]
    fn after_a_stop_the_state_message_is_the_loops_state_and_live_v_o() {
        let w = running_window();
        let live = Live::default();
        live.state.store(DaemonState::Shutdown.raw(), Relaxed);
        live.seq.store(460, Relaxed);
        live.t_ns.store(460 * 50_000, Relaxed);
        live.vo_avg.store(294.0f64.to_bits(), Relaxed);
        live.ip_ref.store(0.0f64.to_bits(), Relaxed);
        // No record since the last message: the loop's figures.
        let m = state_now(&w, false, &live, 50e-6, true).expect("a message");
        assert_eq!(m.state, DaemonState::Shutdown);
        assert_eq!((m.seq, m.vo_mean_v, m.ip_ref_mean_a), (460, 294.0, 0.0));
        assert_eq!((m.records, m.i3_percent), (0, None));
        // Fresh records: their window, with the state as it is now.
        let m = state_now(&w, true, &live, 50e-6, true).expect("a message");
        assert_eq!(
            (m.state, m.seq, m.vo_mean_v),
            (DaemonState::Shutdown, 399, 400.0)
        );
        // The window alone still says what its records said.
        assert_eq!(
            state_msg(&w, 50e-6, true).unwrap().state,
            DaemonState::Running
        );
    }

    #[test]
    fn a_recording_failure_is_an_event_that_is_not_a_transition() {
        let live = Live::default();
        live.state.store(DaemonState::Running.raw(), Relaxed);
        live.seq.store(1234, Relaxed);
        let f = RecordingFailure::now(&live, "No space left on device".into());
        let e = f.event_msg(Faults::NONE);
        assert_eq!((e.from, e.to), (DaemonState::Running, DaemonState::Running));
        assert_eq!(e.cause, "recording_failed");
        assert_eq!(e.detail.as_deref(), Some("No space left on device"));
        assert_eq!(e.seq, 1234);
        let json = serde_json::to_string(&e).unwrap();
        assert!(
            json.contains("\"detail\":\"No space left on device\""),
            "{json}"
        );
        // A transition's JSON has no detail key.
        let mut t = e.clone();
        t.detail = None;
        assert!(!serde_json::to_string(&t).unwrap().contains("detail"));
        assert!(
            f.line()
                .contains("sample 1234] recording failed (running): No space left")
        );
    }
}
