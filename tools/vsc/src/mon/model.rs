//! The dashboard's model: what `vsc mon` knows about every rig, fed one
//! [`Incoming`] at a time, and the JSON summary of the headless mode.
//!
//! Pure: no zenoh, no terminal, no clock. The caller passes the time of
//! arrival (`now_ns`, any monotonic clock of its own, e.g. nanoseconds since
//! the monitor started) with every message, so tests drive it with synthetic
//! messages and times.
//!
//! Per rig it keeps the counters (batches, samples, lost batches: gaps in
//! the batches' `batch_seq`; samples the daemon skipped: gaps in the
//! records' `seq`), its liveliness (up, gone) and run information, the
//! newest contiguous records for
//! the harmonics and the i_s chart ([`Window`]), a v_o history for the
//! chart, the last state, latched faults, deadline statistics, the last
//! [`EVENT_LOG`] transitions, the daemon's declared losses
//! (`telemetry/gaps`, per reason) and the compliance verdict of the line
//! current (from the newest state message's harmonics: the hub's window
//! of five grid cycles, orders 2-40; [`vsc_sim::compliance`], default
//! options, as `vsc sim` and `vsc log`).

use std::collections::{BTreeMap, VecDeque};

use serde::Serialize;
use vsc_control::spectrum::Spectrum;
use vsc_payload::{DeadlineRecord, EventMsg, GapMsg, RunInfo, StateMsg, TickRecord};
use vsc_proto::{DaemonState, Faults};
use vsc_sim::HarmonicFigures;
use vsc_sim::compliance::{Compliance, ComplianceOptions, verdict_from_percent};
use vsc_telemetry::Incoming;
use vsc_telemetry::harmonics::Window;

/// Records kept for the harmonics and the i_s chart: 200 ms at 20 kHz and
/// the closing sample, 10 grid cycles at 50 Hz.
pub const WINDOW_RECORDS: usize = 4001;
/// Length of the v_o history \[s\] (daemon time).
pub const VO_HISTORY_S: f64 = 10.0;
/// Transitions kept in the event log.
pub const EVENT_LOG: usize = 50;
/// Window of the batch-rate estimate \[ns\].
pub const RATE_WINDOW_NS: u64 = 2_000_000_000;
/// The harmonics are recomputed at most this often while batches arrive
/// \[ns\] (a DFT of 41 orders over the window costs ~1 ms).
pub const HARMONICS_EVERY_NS: u64 = 100_000_000;
/// A rig silent for this long is shown as stale \[ns\].
pub const STALE_NS: u64 = 2_000_000_000;

/// What the monitor knows about one rig.
#[derive(Clone, Debug)]
pub struct Rig {
    /// Rig id.
    pub id: String,
    /// Sample batches received.
    pub batches: u64,
    /// Records received.
    pub samples: u64,
    /// Batches lost on the way: gaps in `batch_seq`.
    pub lost_batches: u64,
    /// `batch_seq` of the newest batch.
    pub last_batch_seq: Option<u64>,
    /// The liveliness token: `Some(true)` up, `Some(false)` gone (the
    /// daemon stopped, crashed or lost its connection), `None` not seen.
    pub alive: Option<bool>,
    /// Times the token went.
    pub gone: u64,
    /// The run information (clock, monotonic -> Unix offset, rates).
    pub run: Option<RunInfo>,
    /// Samples missing between consecutive batches.
    pub lost_samples: u64,
    /// Samples missing inside batches (`seq` gaps the daemon itself had:
    /// samples lost on the CAN bus or records it dropped).
    pub gap_samples_in_batches: u64,
    /// Times `seq` went backwards (a daemon restart).
    pub restarts: u64,
    /// `seq` of the newest record.
    pub last_seq: Option<u64>,
    /// Size of the newest batch.
    pub last_batch_len: usize,
    /// State label (from the newest record, state message or event).
    pub state: Option<DaemonState>,
    /// Latched fault names (same source as `state`).
    pub faults: Vec<String>,
    /// Grid frequency of the PLL \[Hz\] (newest record or state message).
    pub f_hz: Option<f64>,
    /// The newest state message.
    pub state_msg: Option<StateMsg>,
    /// State messages received.
    pub state_msgs: u64,
    /// The newest deadline statistics.
    pub deadline: Option<DeadlineRecord>,
    /// Deadline messages received.
    pub deadline_msgs: u64,
    /// The last [`EVENT_LOG`] transitions, oldest first.
    pub events: VecDeque<EventMsg>,
    /// Transitions received.
    pub events_total: u64,
    /// The daemon's declared losses.
    pub gaps: GapsSummary,
    /// The newest contiguous records.
    pub window: Window,
    /// v_o at each batch: (daemon time \[s\] of its newest record, mean over
    /// the newest grid cycle \[V\]), the last [`VO_HISTORY_S`].
    pub vo_history: VecDeque<(f64, f64)>,
    /// Line-current harmonics of the window (refreshed every
    /// [`HARMONICS_EVERY_NS`]).
    pub harmonics: Option<Spectrum>,
    harmonics_at_ns: Option<u64>,
    /// Arrival times of the batches of the last [`RATE_WINDOW_NS`].
    batch_arrivals: VecDeque<u64>,
    first_batch_ns: Option<u64>,
    /// Arrival time of the newest message of this rig \[ns, caller's clock\].
    pub last_seen_ns: u64,
}

impl Rig {
    /// A rig nothing was received from yet.
    pub fn new(id: &str) -> Self {
        Rig {
            id: id.to_string(),
            batches: 0,
            samples: 0,
            lost_batches: 0,
            last_batch_seq: None,
            alive: None,
            gone: 0,
            run: None,
            lost_samples: 0,
            gap_samples_in_batches: 0,
            restarts: 0,
            last_seq: None,
            last_batch_len: 0,
            state: None,
            faults: Vec::new(),
            f_hz: None,
            state_msg: None,
            state_msgs: 0,
            deadline: None,
            deadline_msgs: 0,
            events: VecDeque::new(),
            events_total: 0,
            gaps: GapsSummary::default(),
            window: Window::new(WINDOW_RECORDS),
            vo_history: VecDeque::new(),
            harmonics: None,
            harmonics_at_ns: None,
            batch_arrivals: VecDeque::new(),
            first_batch_ns: None,
            last_seen_ns: 0,
        }
    }

    fn samples_batch(&mut self, batch_seq: u64, records: &[TickRecord], now_ns: u64) {
        let (Some(first), Some(last)) = (records.first(), records.last()) else {
            return;
        };
        let len = records.len() as u64;
        self.batches += 1;
        self.samples += len;
        match self.last_batch_seq {
            Some(prev) if batch_seq <= prev => {
                self.restarts += 1;
                self.vo_history.clear();
            }
            Some(prev) => {
                self.lost_batches += batch_seq - prev - 1;
                if let Some(p) = self.last_seq {
                    self.lost_samples += first.seq.saturating_sub(p.saturating_add(1));
                }
            }
            None => {}
        }
        self.last_batch_seq = Some(batch_seq);
        self.gap_samples_in_batches += records
            .windows(2)
            .map(|w| w[1].seq.saturating_sub(w[0].seq.saturating_add(1)))
            .sum::<u64>();
        self.last_seq = Some(last.seq);
        self.last_batch_len = records.len();
        self.window.extend(records);

        // The v_o history, on the daemon's time axis.
        let t = last.t_ns as f64 * 1e-9;
        if self.vo_history.back().is_some_and(|&(tb, _)| t < tb) {
            self.vo_history.clear();
        }
        // Mean over the newest grid cycle of the window (the double-frequency
        // ripple cancels; a batch alone is only half a ripple period).
        let vo = {
            let w = self.window.records();
            let per_cycle = 1.0 / (self.window.grid_frequency_hz() * self.window.sample_period_s());
            let n = (per_cycle.round() as usize).clamp(1, w.len());
            w[w.len() - n..].iter().map(|r| r.v_o).sum::<f64>() / n as f64
        };
        self.vo_history.push_back((t, vo));
        while self
            .vo_history
            .front()
            .is_some_and(|&(t0, _)| t0 < t - VO_HISTORY_S)
        {
            self.vo_history.pop_front();
        }

        self.state = DaemonState::from_raw(last.state).or(self.state);
        self.faults = fault_names(last.faults);
        let f = last.omega / core::f64::consts::TAU;
        self.f_hz = f.is_finite().then_some(f);

        self.first_batch_ns.get_or_insert(now_ns);
        self.batch_arrivals.push_back(now_ns);
        while self
            .batch_arrivals
            .front()
            .is_some_and(|&a| a + RATE_WINDOW_NS < now_ns)
        {
            self.batch_arrivals.pop_front();
        }
        if self
            .harmonics_at_ns
            .is_none_or(|at| now_ns >= at + HARMONICS_EVERY_NS)
        {
            self.refresh_harmonics(now_ns);
        }
    }

    /// Recomputes [`Rig::harmonics`] from the window now.
    pub fn refresh_harmonics(&mut self, now_ns: u64) {
        self.harmonics = self.window.spectrum();
        self.harmonics_at_ns = Some(now_ns);
    }

    /// Batches per second over the last [`RATE_WINDOW_NS`] at `now_ns`
    /// (None before 200 ms of batches; 0 once they stop).
    pub fn batch_rate(&self, now_ns: u64) -> Option<f64> {
        let first = self.first_batch_ns?;
        let span = now_ns.saturating_sub(first).min(RATE_WINDOW_NS);
        if span < 200_000_000 {
            return None;
        }
        let n = self
            .batch_arrivals
            .iter()
            .filter(|&&a| a + span > now_ns && a <= now_ns)
            .count();
        Some(n as f64 / (span as f64 * 1e-9))
    }

    /// Mean v_o \[V\]: over the window of records, else the newest state
    /// message's.
    pub fn vo_mean(&self) -> Option<f64> {
        self.window
            .vo_mean()
            .or_else(|| self.state_msg.as_ref().map(|m| m.vo_mean_v))
    }

    /// %I3: from the sample batches, else the newest state message's.
    pub fn i3_percent(&self) -> Option<f64> {
        self.harmonics
            .map(|h| h.pct(3))
            .or_else(|| self.state_msg.as_ref().and_then(|m| m.i3_percent))
    }

    /// The compliance verdict of the line current from the newest state
    /// message's harmonics (None: no state message with a whole cycle of
    /// current yet).
    pub fn compliance(&self) -> Option<Compliance> {
        let m = self.state_msg.as_ref()?;
        let i1 = m.i1_peak_a?;
        (m.harmonics_percent.len() > 2)
            .then(|| verdict_from_percent(&m.harmonics_percent, i1, &ComplianceOptions::default()))
    }

    /// Nothing received for [`STALE_NS`] at `now_ns`.
    pub fn is_stale(&self, now_ns: u64) -> bool {
        now_ns.saturating_sub(self.last_seen_ns) > STALE_NS
    }

    /// The line current of the newest `cycles` grid cycles (or what the
    /// window holds): (time before the newest record \[ms\], i_s \[A\]).
    pub fn i_s_points(&self, cycles: f64) -> Vec<(f64, f64)> {
        let r = self.window.records();
        let dt = self.window.sample_period_s();
        let per_cycle = 1.0 / (self.window.grid_frequency_hz() * dt);
        let n = ((cycles * per_cycle - 1e-6).ceil().max(0.0) as usize).min(r.len());
        let r = &r[r.len() - n..];
        let newest = r.len().saturating_sub(1);
        r.iter()
            .enumerate()
            .map(|(k, x)| (-((newest - k) as f64) * dt * 1e3, x.i_s))
            .collect()
    }

    /// The v_o history as (time before the newest point \[s\], v_o \[V\]).
    pub fn vo_points(&self) -> Vec<(f64, f64)> {
        let t_end = self.vo_history.back().map_or(0.0, |p| p.0);
        self.vo_history
            .iter()
            .map(|&(t, v)| (t - t_end, v))
            .collect()
    }

    fn summary(&self, now_ns: u64) -> RigSummary {
        let harmonics = self.window.spectrum().or(self.harmonics);
        RigSummary {
            batches: self.batches,
            samples: self.samples,
            lost_batches: self.lost_batches,
            alive: self.alive,
            gone: self.gone,
            clock: self.run.as_ref().map(|r| r.clock),
            lost_samples: self.lost_samples,
            gap_samples_in_batches: self.gap_samples_in_batches,
            restarts: self.restarts,
            batches_per_s: self.batch_rate(now_ns),
            last_seq: self.last_seq,
            state: self.state.map(|s| s.label().to_string()),
            faults: self.faults.clone(),
            vo_mean: self.vo_mean(),
            f_grid_hz: self.f_hz,
            i3_percent: harmonics
                .map(|h| h.pct(3))
                .or_else(|| self.state_msg.as_ref().and_then(|m| m.i3_percent)),
            harmonics: harmonics.as_ref().map(HarmonicFigures::from),
            deadline: self.deadline,
            state_msgs: self.state_msgs,
            deadline_msgs: self.deadline_msgs,
            events: self.events_total,
            last_event: self.events.back().cloned(),
            gaps: self.gaps.clone(),
            compliance: self.compliance(),
        }
    }
}

/// Names of the fault bits of a record.
fn fault_names(bits: u16) -> Vec<String> {
    Faults::from_bits_truncate(bits)
        .names()
        .map(str::to_string)
        .collect()
}

/// Every rig seen, by id.
#[derive(Clone, Debug, Default)]
pub struct Model {
    /// The rigs, sorted by id.
    pub rigs: BTreeMap<String, Rig>,
    /// Payloads that did not decode.
    pub undecodable: u64,
    /// The newest of them: "key: error".
    pub last_undecodable: Option<String>,
}

impl Model {
    /// An empty model.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes one message, received at `now_ns` (the caller's monotonic
    /// clock).
    pub fn ingest(&mut self, msg: Incoming, now_ns: u64) {
        let rig = match &msg {
            Incoming::Undecodable { key, error } => {
                self.undecodable += 1;
                self.last_undecodable = Some(format!("{key}: {error}"));
                return;
            }
            m => m.rig().unwrap_or_default().to_string(),
        };
        let r = self.rigs.entry(rig).or_insert_with_key(|id| Rig::new(id));
        r.last_seen_ns = r.last_seen_ns.max(now_ns);
        match msg {
            Incoming::Samples {
                batch_seq, records, ..
            } => r.samples_batch(batch_seq, &records, now_ns),
            Incoming::State { msg, .. } => {
                r.state_msgs += 1;
                r.state = Some(msg.state);
                r.faults = msg.faults.clone();
                r.f_hz = Some(msg.f_hz);
                r.state_msg = Some(msg);
            }
            Incoming::Deadline { msg, .. } => {
                r.deadline_msgs += 1;
                r.deadline = Some(msg);
            }
            Incoming::Event { msg, .. } => {
                r.events_total += 1;
                r.state = Some(msg.to);
                r.faults = msg.latched.clone();
                if r.events.len() == EVENT_LOG {
                    r.events.pop_front();
                }
                r.events.push_back(msg);
            }
            Incoming::Gap { msg_seq, msg, .. } => r.gaps.add(msg_seq, msg),
            Incoming::Run { info, .. } => r.run = Some(info),
            Incoming::Alive { alive, .. } => {
                if !alive && r.alive == Some(true) {
                    r.gone += 1;
                }
                r.alive = Some(alive);
            }
            Incoming::Undecodable { .. } => unreachable!("handled above"),
        }
    }

    /// The rig ids, sorted.
    pub fn ids(&self) -> impl Iterator<Item = &str> {
        self.rigs.keys().map(String::as_str)
    }

    /// The JSON summary at `now_ns`, after `duration_s` of monitoring.
    pub fn summary(&self, now_ns: u64, duration_s: f64) -> Summary {
        Summary {
            duration_s,
            undecodable: self.undecodable,
            client_dropped: 0,
            rigs: self
                .rigs
                .iter()
                .map(|(id, r)| (id.clone(), r.summary(now_ns)))
                .collect(),
        }
    }
}

/// The headless output: one JSON object.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// How long the monitor listened \[s\].
    pub duration_s: f64,
    /// Payloads that did not decode.
    pub undecodable: u64,
    /// Messages the zenoh client dropped because the monitor lagged (its
    /// channel was full; set by the caller, 0 from [`Model::summary`]).
    pub client_dropped: u64,
    /// Per rig, by id.
    pub rigs: BTreeMap<String, RigSummary>,
}

/// One rig in the [`Summary`].
#[derive(Clone, Debug, Serialize)]
pub struct RigSummary {
    /// Sample batches received.
    pub batches: u64,
    /// Records received.
    pub samples: u64,
    /// Batches lost (gaps in `batch_seq`).
    pub lost_batches: u64,
    /// The liveliness token at the end (None: never seen).
    pub alive: Option<bool>,
    /// Times the token went.
    pub gone: u64,
    /// The run's clock (from its run information).
    pub clock: Option<vsc_payload::RunClock>,
    /// Samples missing between batches.
    pub lost_samples: u64,
    /// Samples missing inside batches.
    pub gap_samples_in_batches: u64,
    /// Daemon restarts seen (`seq` going backwards).
    pub restarts: u64,
    /// Batch rate over the last 2 s at the end \[1/s\].
    pub batches_per_s: Option<f64>,
    /// `seq` of the newest record.
    pub last_seq: Option<u64>,
    /// The last state.
    pub state: Option<String>,
    /// Latched faults.
    pub faults: Vec<String>,
    /// Mean v_o \[V\] (newest 200 ms of records).
    pub vo_mean: Option<f64>,
    /// Grid frequency (PLL) \[Hz\].
    pub f_grid_hz: Option<f64>,
    /// %I3 of the line current.
    pub i3_percent: Option<f64>,
    /// Line-current harmonics (None without a whole cycle of current).
    pub harmonics: Option<HarmonicFigures>,
    /// The newest deadline statistics.
    pub deadline: Option<DeadlineRecord>,
    /// State messages received.
    pub state_msgs: u64,
    /// Deadline messages received.
    pub deadline_msgs: u64,
    /// Transitions received.
    pub events: u64,
    /// The newest transition.
    pub last_event: Option<EventMsg>,
    /// The daemon's declared losses (`telemetry/gaps`).
    pub gaps: GapsSummary,
    /// The line current against IEC 61000-3-2 class A and IEEE 519 (from
    /// the newest state message; None without one holding harmonics).
    pub compliance: Option<Compliance>,
}

/// The `telemetry/gaps` messages of one rig: what the daemon says it lost.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct GapsSummary {
    /// Gap messages received.
    pub messages: u64,
    /// Gap messages missing (holes in their `msg_seq`: lost on the way).
    pub messages_lost: u64,
    /// Records or messages declared lost, per reason label
    /// (`rt_ring_full`, `publisher_queue_full`, ...).
    pub by_reason: BTreeMap<String, u64>,
    /// The same per channel (`/samples`, `telemetry/samples`, ...).
    pub by_channel: BTreeMap<String, u64>,
    /// The newest.
    pub last: Option<GapMsg>,
    #[serde(skip)]
    next_seq: u64,
}

impl GapsSummary {
    fn add(&mut self, msg_seq: u64, g: GapMsg) {
        if msg_seq < self.next_seq {
            // A daemon restart: its numbering starts afresh.
            self.next_seq = 0;
        }
        self.messages_lost += msg_seq - self.next_seq;
        self.next_seq = msg_seq + 1;
        self.messages += 1;
        *self.by_reason.entry(g.reason.label().into()).or_default() += g.count;
        *self.by_channel.entry(g.channel.clone()).or_default() += g.count;
        self.last = Some(g);
    }

    /// Records or messages declared lost, all reasons.
    pub fn total(&self) -> u64 {
        self.by_reason.values().sum()
    }
}

/// Synthetic messages for the tests of the model and the rendering.
#[cfg(test)]
pub(crate) mod synth {
    use super::*;
    use core::f64::consts::TAU;

    /// Batch `b` (records `b * len ..`) of a running rig at 50 Hz, 20 kHz:
    /// v_o = 400 + 0.5 sin(2wt), i_s = 6 cos(wt) + 0.12 cos(3wt).
    pub fn batch(rig: &str, b: u64, len: u64) -> Incoming {
        let records = (b * len..(b + 1) * len)
            .map(|k| {
                let th = TAU * 50.0 * k as f64 * 50e-6;
                TickRecord {
                    seq: k,
                    t_ns: 1_000_000_000 + 50_000 * k,
                    v_s: 325.0 * th.cos(),
                    i_s: 6.0 * th.cos() + 0.12 * (3.0 * th).cos(),
                    v_o: 400.0 + 0.5 * (2.0 * th).sin(),
                    omega: TAU * 50.0,
                    v1: 325.0,
                    vo_ref: 400.0,
                    state: DaemonState::Running as u8,
                    pwm: true,
                    ..TickRecord::default()
                }
            })
            .collect();
        Incoming::Samples {
            rig: rig.to_string(),
            batch_seq: b,
            records,
            received_ns: 0,
        }
    }

    /// A transition.
    pub fn event(rig: &str, from: &str, to: &str, cause: &str, latched: &[&str]) -> Incoming {
        Incoming::Event {
            rig: rig.to_string(),
            msg_seq: 0,
            msg: EventMsg {
                t_ns: 2_000_000_000,
                seq: 20_000,
                from: vsc_payload::state_label::parse(from).expect("a state label"),
                to: vsc_payload::state_label::parse(to).expect("a state label"),
                cause: cause.to_string(),
                faults: latched.iter().map(|s| s.to_string()).collect(),
                latched: latched.iter().map(|s| s.to_string()).collect(),
                detail: None,
            },
        }
    }

    /// Deadline statistics.
    pub fn deadline(rig: &str) -> Incoming {
        Incoming::Deadline {
            rig: rig.to_string(),
            msg_seq: 0,
            msg: DeadlineRecord {
                t_ns: 3_000_000_000,
                ticks: 40_000,
                wake_p50_ns: 4_000,
                wake_p99_ns: 12_000,
                wake_max_ns: 55_000,
                exec_p50_ns: 3_000,
                exec_p99_ns: 8_000,
                exec_max_ns: 20_000,
                response_p99_ns: 15_000,
                response_max_ns: 60_000,
                overruns: 2,
                missed_periods: 1,
                stale_samples: 3,
                records_dropped: 0,
                events_dropped: 0,
            },
        }
    }

    /// A model with two rigs: `rig-a` running 1 s of batches (200 x 100,
    /// every 5 ms from t = 0) with batches 50 and 51 lost, a transition and
    /// deadline statistics; `rig-b` with 10 batches, then a fault.
    pub fn two_rigs() -> Model {
        let mut m = Model::new();
        for b in 0..200 {
            if b == 50 || b == 51 {
                continue;
            }
            m.ingest(batch("rig-a", b, 100), b * 5_000_000);
        }
        m.ingest(
            event("rig-a", "ramp", "running", "ramp_done", &[]),
            1_000_000_000,
        );
        m.ingest(deadline("rig-a"), 1_000_000_000);
        for b in 0..10 {
            m.ingest(batch("rig-b", b, 100), b * 5_000_000);
        }
        m.ingest(
            event("rig-b", "running", "fault", "trip", &["overvoltage"]),
            60_000_000,
        );
        m
    }
}

#[cfg(test)]
mod tests {
    use super::synth::*;
    use super::*;

    #[test]
    fn two_rigs_are_kept_apart() {
        let m = two_rigs();
        assert_eq!(m.ids().collect::<Vec<_>>(), ["rig-a", "rig-b"]);
        let a = &m.rigs["rig-a"];
        assert_eq!(a.batches, 198);
        assert_eq!(a.samples, 19_800);
        assert_eq!(a.last_seq, Some(19_999));
        let b = &m.rigs["rig-b"];
        assert_eq!(b.batches, 10);
        assert_eq!(b.samples, 1000);
        assert_eq!(b.lost_batches, 0);
        assert_eq!(b.restarts, 0);
    }

    #[test]
    fn a_gap_in_seq_counts_as_lost_batches() {
        let m = two_rigs();
        let a = &m.rigs["rig-a"];
        assert_eq!(a.lost_samples, 200);
        assert_eq!(a.lost_batches, 2);
        assert_eq!(a.gap_samples_in_batches, 0);
        // The window restarted after the gap: it holds the newest 4000
        // contiguous records, 10 cycles: the harmonics are those of i_s.
        assert_eq!(a.window.len(), 4001);
        assert_eq!(a.window.resets(), 1);
        let h = a.window.spectrum().unwrap();
        assert_eq!(h.cycles, 10);
        assert!((h.pct(3) - 2.0).abs() < 1e-6, "{h:?}");
        assert!((h.fundamental_peak - 6.0).abs() < 1e-9);
        // v_o: the 100 Hz ripple averages out over the window.
        assert!((a.vo_mean().unwrap() - 400.0).abs() < 1e-6);

        // A short gap (one sample lost on the bus) inside and between
        // batches: counted as samples, not as a lost batch.
        let mut m = Model::new();
        m.ingest(batch("r", 0, 100), 0);
        let Incoming::Samples { mut records, .. } = batch("r", 1, 100) else {
            unreachable!()
        };
        records.remove(0); // seq 100 missing between batches
        records.remove(50); // seq 151 missing inside the batch
        m.ingest(
            Incoming::Samples {
                rig: "r".into(),
                batch_seq: 1,
                records,
                received_ns: 0,
            },
            5_000_000,
        );
        let r = &m.rigs["r"];
        assert_eq!(r.lost_samples, 1);
        assert_eq!(r.lost_batches, 0);
        assert_eq!(r.gap_samples_in_batches, 1);
    }

    #[test]
    fn rigs_come_and_go_with_their_liveliness_token() {
        let mut m = Model::new();
        let up = |alive| Incoming::Alive {
            rig: "r".into(),
            alive,
        };
        m.ingest(up(true), 0);
        assert_eq!(m.ids().collect::<Vec<_>>(), ["r"], "known before any data");
        assert_eq!((m.rigs["r"].alive, m.rigs["r"].gone), (Some(true), 0));
        m.ingest(batch("r", 0, 100), 1);
        m.ingest(up(false), 2);
        let r = &m.rigs["r"];
        assert_eq!((r.alive, r.gone), (Some(false), 1));
        let s = m.summary(3, 1.0);
        assert_eq!(s.rigs["r"].alive, Some(false));
        assert_eq!(s.rigs["r"].gone, 1);
        // Back: a restart, counted as one when its batches start at 0.
        m.ingest(up(true), 4);
        m.ingest(batch("r", 0, 100), 5);
        let r = &m.rigs["r"];
        assert_eq!((r.alive, r.gone, r.restarts), (Some(true), 1, 1));
    }

    #[test]
    fn a_restart_is_not_a_loss() {
        let mut m = Model::new();
        for b in 0..5 {
            m.ingest(batch("r", b, 100), b * 5_000_000);
        }
        m.ingest(batch("r", 0, 100), 30_000_000);
        let r = &m.rigs["r"];
        assert_eq!(r.restarts, 1);
        assert_eq!(r.lost_batches, 0);
        assert_eq!(r.last_seq, Some(99));
        assert_eq!(r.window.len(), 100);
    }

    #[test]
    fn an_event_appears_in_the_log_and_sets_the_state() {
        let m = two_rigs();
        let b = &m.rigs["rig-b"];
        assert_eq!(b.events_total, 1);
        let e = b.events.back().unwrap();
        assert_eq!((e.from, e.to), (DaemonState::Running, DaemonState::Fault));
        assert_eq!(e.cause, "trip");
        assert_eq!(b.state, Some(DaemonState::Fault));
        assert_eq!(b.faults, ["overvoltage"]);
        let a = &m.rigs["rig-a"];
        assert_eq!(a.state, Some(DaemonState::Running));
        assert!(a.faults.is_empty());

        // The log keeps the last EVENT_LOG transitions.
        let mut m = Model::new();
        for i in 0..(EVENT_LOG + 7) {
            let cause = format!("c{i}");
            m.ingest(event("r", "ramp", "running", &cause, &[]), i as u64);
        }
        let r = &m.rigs["r"];
        assert_eq!(r.events_total, EVENT_LOG as u64 + 7);
        assert_eq!(r.events.len(), EVENT_LOG);
        assert_eq!(r.events.front().unwrap().cause, "c7");
        assert_eq!(
            r.events.back().unwrap().cause,
            format!("c{}", EVENT_LOG + 6)
        );
    }

    #[test]
    fn state_and_faults_follow_the_newest_record() {
        let mut m = Model::new();
        let Incoming::Samples { mut records, .. } = batch("r", 0, 100) else {
            unreachable!()
        };
        let last = records.last_mut().unwrap();
        last.state = DaemonState::Fault as u8;
        last.faults = (Faults::OVERCURRENT | Faults::PLL_UNLOCKED).bits();
        m.ingest(
            Incoming::Samples {
                rig: "r".into(),
                batch_seq: 0,
                records,
                received_ns: 0,
            },
            0,
        );
        let r = &m.rigs["r"];
        assert_eq!(r.state, Some(DaemonState::Fault));
        assert_eq!(r.faults, ["overcurrent", "pll_unlocked"]);
        assert!((r.f_hz.unwrap() - 50.0).abs() < 1e-9);
    }

    #[test]
    fn batch_rate_and_staleness() {
        let m = two_rigs();
        let a = &m.rigs["rig-a"];
        // 198 batches every 5 ms over 1 s (two lost): at t = 995 ms the
        // 2 s window is cut to the 995 ms since the first batch.
        let rate = a.batch_rate(995_000_000).unwrap();
        assert!((rate - 197.0 / 0.995).abs() < 1e-9, "{rate}");
        // Long after the last batch: 0 per second, and stale.
        assert_eq!(a.batch_rate(10_000_000_000), Some(0.0));
        assert!(a.is_stale(10_000_000_000));
        assert!(!a.is_stale(1_500_000_000));
        // Too early to tell.
        assert_eq!(m.rigs["rig-b"].batch_rate(45_000_000), None);
    }

    #[test]
    fn the_v_o_history_covers_the_last_seconds() {
        let mut m = Model::new();
        // 12 s of batches (daemon time): the history keeps the last 10 s.
        for b in 0..2400 {
            m.ingest(batch("r", b, 100), b * 5_000_000);
        }
        let r = &m.rigs["r"];
        let p = r.vo_points();
        assert_eq!(p.last().unwrap().0, 0.0);
        assert!(p[0].0 > -VO_HISTORY_S - 1e-6 && p[0].0 < -VO_HISTORY_S + 0.01);
        assert!((2000..=2001).contains(&p.len()), "{}", p.len());
        // Each point is the mean over the newest grid cycle: the 100 Hz
        // ripple (0.5 V) cancels.
        assert!(p.iter().all(|&(_, v)| (v - 400.0).abs() < 1e-9), "{p:?}");
        // i_s: two cycles = 800 samples, 0 .. -39.95 ms.
        let i = r.i_s_points(2.0);
        assert_eq!(i.len(), 800);
        assert_eq!(i.last().unwrap().0, 0.0);
        assert!((i[0].0 + 39.95).abs() < 1e-9);
    }

    #[test]
    fn undecodable_payloads_are_counted() {
        let mut m = Model::new();
        m.ingest(
            Incoming::Undecodable {
                key: "vsc/x/telemetry/samples".into(),
                error: "bad magic".into(),
            },
            0,
        );
        assert_eq!(m.undecodable, 1);
        assert!(m.rigs.is_empty());
        assert_eq!(
            m.last_undecodable.as_deref(),
            Some("vsc/x/telemetry/samples: bad magic")
        );
    }

    #[test]
    fn a_state_message_alone_gives_state_v_o_and_i3() {
        let mut m = Model::new();
        m.ingest(
            Incoming::State {
                rig: "r".into(),
                msg_seq: 0,
                msg: StateMsg {
                    state: DaemonState::WaitGrid,
                    faults: vec!["undervoltage".into()],
                    vo_mean_v: 325.5,
                    i3_percent: Some(1.25),
                    f_hz: 49.9,
                    ..StateMsg::default()
                },
            },
            7,
        );
        let r = &m.rigs["r"];
        assert_eq!(r.state, Some(DaemonState::WaitGrid));
        assert_eq!(r.vo_mean(), Some(325.5));
        assert_eq!(r.i3_percent(), Some(1.25));
        assert_eq!(r.last_seen_ns, 7);
    }

    /// I1 = 5.9 A peak with 3 % of 3rd harmonic, by hand: I1 = 5.9 / sqrt 2
    /// = 4.172 A rms, I3 = 0.1252 A rms <= 2.30 A (IEC 61000-3-2 class A,
    /// least margin at the 3rd, (2.30 - 0.1252) / 2.30 = 94.56 %); 3 % <=
    /// 4 % of I_L and TDD 3 % <= 5 % (IEEE 519-2022, < 20): both pass, the
    /// least margin at the 3rd, (4 - 3) / 4 = 25 %.
    #[test]
    fn the_compliance_verdict_comes_from_the_state_message() {
        let mut m = Model::new();
        let mut pct = vec![0.0; 40];
        pct[1] = 100.0;
        pct[3] = 3.0;
        m.ingest(
            Incoming::State {
                rig: "r".into(),
                msg_seq: 0,
                msg: StateMsg {
                    state: DaemonState::Running,
                    i3_percent: Some(3.0),
                    i1_peak_a: Some(5.9),
                    harmonics_percent: pct,
                    ..StateMsg::default()
                },
            },
            7,
        );
        let c = m.rigs["r"].compliance().expect("a verdict");
        assert!(c.pass, "{c:?}");
        assert!((c.fundamental_rms_a - 5.9 / 2f64.sqrt()).abs() < 1e-12);
        let iec = &c.iec_61000_3_2_class_a;
        assert_eq!(iec.worst_order, 3);
        let o3 = iec.orders.iter().find(|o| o.order == 3).unwrap();
        assert!(
            (o3.value - 0.03 * 5.9 / 2f64.sqrt()).abs() < 1e-12,
            "{o3:?}"
        );
        assert!((o3.value - 0.125_158).abs() < 1e-6, "{o3:?}");
        assert_eq!(o3.limit, 2.30);
        assert!((iec.worst_margin_fraction - (2.30 - 0.125_158) / 2.30).abs() < 1e-6);
        assert_eq!(c.ieee_519.worst_order, 3);
        assert!((c.ieee_519.worst_margin_fraction - 0.25).abs() < 1e-9);
        assert!(c.ieee_519.pass && iec.pass);
        assert_eq!(iec.orders_checked, [2, 39]);
        // In the JSON summary, and absent without harmonics.
        let v = serde_json::to_value(m.summary(8, 1.0)).unwrap();
        let j = &v["rigs"]["r"]["compliance"];
        assert_eq!(j["pass"], true);
        assert_eq!(j["ieee_519"]["worst_order"], 3);
        assert_eq!(j["iec_61000_3_2_class_a"]["pass"], true);
        let v = serde_json::to_value(two_rigs().summary(1, 1.0)).unwrap();
        assert!(v["rigs"]["rig-a"]["compliance"].is_null());
    }

    #[test]
    fn gap_messages_are_summed_per_reason() {
        use vsc_payload::GapReason;
        let mut m = Model::new();
        let gap = |msg_seq, channel: &str, first, count, reason| Incoming::Gap {
            rig: "r".into(),
            msg_seq,
            msg: GapMsg {
                t_ns: 1,
                channel: channel.into(),
                first_seq: first,
                last_seq: first + count - 1,
                count,
                reason,
            },
        };
        m.ingest(gap(0, "/samples", 100, 40, GapReason::RtRingFull), 1);
        m.ingest(
            gap(1, "telemetry/samples", 7, 3, GapReason::PublisherQueueFull),
            2,
        );
        // msg_seq 2 lost on the way.
        m.ingest(
            gap(3, "telemetry/state", 1, 1, GapReason::PublisherQueueFull),
            3,
        );
        let g = &m.rigs["r"].gaps;
        assert_eq!(g.messages, 3);
        assert_eq!(g.messages_lost, 1);
        assert_eq!(g.by_reason["rt_ring_full"], 40);
        assert_eq!(g.by_reason["publisher_queue_full"], 4);
        assert_eq!(g.by_channel["telemetry/samples"], 3);
        assert_eq!(g.total(), 44);
        let v = serde_json::to_value(m.summary(4, 1.0)).unwrap();
        assert_eq!(v["rigs"]["r"]["gaps"]["by_reason"]["rt_ring_full"], 40);
        assert_eq!(v["rigs"]["r"]["gaps"]["last"]["channel"], "telemetry/state");
    }

    #[test]
    fn json_summary_has_both_rigs() {
        let m = two_rigs();
        let s = m.summary(1_000_000_000, 1.0);
        let v: serde_json::Value = serde_json::to_value(&s).unwrap();
        assert_eq!(v["duration_s"], 1.0);
        let a = &v["rigs"]["rig-a"];
        assert_eq!(a["batches"], 198);
        assert_eq!(a["samples"], 19_800);
        assert_eq!(a["lost_batches"], 2);
        assert_eq!(a["state"], "running");
        assert_eq!(a["faults"].as_array().unwrap().len(), 0);
        assert!((a["vo_mean"].as_f64().unwrap() - 400.0).abs() < 1e-6);
        assert!((a["i3_percent"].as_f64().unwrap() - 2.0).abs() < 1e-6);
        assert!((a["harmonics"]["thd_percent"].as_f64().unwrap() - 2.0).abs() < 1e-6);
        assert_eq!(a["deadline"]["wake_p99_ns"], 12_000);
        assert_eq!(a["deadline"]["overruns"], 2);
        assert_eq!(a["events"], 1);
        let b = &v["rigs"]["rig-b"];
        assert_eq!(b["batches"], 10);
        assert_eq!(b["state"], "fault");
        assert_eq!(b["faults"][0], "overvoltage");
        assert_eq!(b["last_event"]["cause"], "trip");
        assert!(b["deadline"].is_null());
        // rig-b: 1000 records, 50 ms: 2 whole cycles.
        assert_eq!(b["harmonics"]["cycles"], 2);
    }
}
