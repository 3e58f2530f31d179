//! The figures of `vsc log`: duration, messages, v_o statistics, the DC-bus
//! deviation and settling on the half-grid-cycle average of v_o, and the
//! line-current harmonics of the last second in Running state, with the
//! run metrics of `vsc-sim` (`MovingAverage`) and the one harmonic analyser
//! (`vsc_control::spectrum`), so a recorded run and a simulated one are
//! judged the same way.
//!
//! Rule: bounded memory whatever the recording's length (an hour at 20 kHz
//! is 72 M ticks). The ticks are streamed twice, never kept: the first
//! pass ([`FirstPass`]) gives what the figures are defined against (the
//! sampling period from the first and last tick, the grid frequency from
//! the mean PLL frequency, so the averaging window) and the v_o
//! statistics; the second ([`SecondPass`]) the DC-bus deviation and
//! settling (O(1) state), the harmonics (a ring of the last second of
//! Running, at most [`MAX_HARMONICS_RING`] ticks), and feeds the CSV and
//! the plot's envelope.

use std::collections::BTreeMap;

use serde::Serialize;
use std::collections::VecDeque;
use vsc_payload::TickRecord;
use vsc_proto::DaemonState;
use vsc_recorder::{RecoverReport, RunData};

use vsc_control::spectrum::spectrum;
use vsc_sim::metrics::{HarmonicFigures, MovingAverage};
use vsc_telemetry::harmonics::{Rates, grid_hz_of_mean_omega};

/// Settling band: +-0.5 % of vo_ref (the one definition, vsc-control's).
pub use vsc_control::feasibility::SETTLING_BAND as BAND_FRACTION;

/// One file read.
#[derive(Clone, Debug, Serialize)]
pub struct FileInfo {
    /// Path.
    pub path: String,
    /// Has its summary and footer.
    pub complete: bool,
    /// Why reading stopped early (incomplete file).
    pub problem: Option<String>,
    /// Size \[bytes\].
    pub bytes: u64,
}

/// A supervisor event, timed from the first sample.
#[derive(Clone, Debug, Serialize)]
pub struct EventLine {
    /// Time \[s\] from the first sample.
    pub t_s: f64,
    /// State left.
    pub from: String,
    /// State entered.
    pub to: String,
    /// Cause.
    pub cause: String,
    /// Causing faults.
    pub faults: Vec<String>,
    /// Latched faults after it.
    pub latched: Vec<String>,
}

/// min / max / mean of v_o over every sample.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct VoStats {
    /// \[V\].
    pub min_v: f64,
    /// \[V\].
    pub max_v: f64,
    /// \[V\].
    pub mean_v: f64,
}

/// Largest deviation of the averaged bus voltage in Running state and the
/// settling after it.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct DcBus {
    /// Averaging window \[s\] (half a grid cycle).
    pub window_s: f64,
    /// max |avg(v_o) - vo_ref| \[V\].
    pub deviation_v: f64,
    /// Its signed value \[V\] (negative: sag).
    pub extreme_v: f64,
    /// When \[s from the first sample\].
    pub at_s: f64,
    /// vo_ref there \[V\].
    pub vo_ref_v: f64,
    /// From the largest deviation until avg(v_o) stays within +-0.5 % of
    /// vo_ref \[s\]; None if it is still outside at the end of the Running
    /// interval.
    pub settling_s: Option<f64>,
}

/// Line-current harmonics over whole grid cycles.
#[derive(Clone, Debug, Serialize)]
pub struct LineHarmonics {
    /// Window start \[s from the first sample\].
    pub from_s: f64,
    /// Window length \[s\].
    pub window_s: f64,
    /// Grid frequency (PLL) \[Hz\].
    pub f_grid_hz: f64,
    /// The figures (cycles, I1, %I3 .. %I9, THD, every order).
    #[serde(flatten)]
    pub figures: HarmonicFigures,
}

/// The summary `vsc log` prints.
#[derive(Clone, Debug, Serialize)]
pub struct LogSummary {
    /// Files read, in order.
    pub files: Vec<FileInfo>,
    /// Rig id (`vsc.run` metadata).
    pub rig_id: Option<String>,
    /// Configuration name.
    pub config_name: Option<String>,
    /// `full` or `split` (`vsc.run` metadata; absent in older files: full).
    /// A split run's `i_s` is not the line current (the stage samples it),
    /// so it has no harmonics or verdict.
    pub topology: Option<String>,
    /// The `vsc.run` metadata of the first file.
    pub run_metadata: BTreeMap<String, String>,
    /// The `vsc.gains` metadata of the first file.
    pub gains: BTreeMap<String, String>,
    /// Names of the attachments of the first file.
    pub attachments: Vec<String>,
    /// From the first to the last message \[s\] (log_time).
    pub duration_s: f64,
    /// Sample time span \[s\].
    pub samples_span_s: f64,
    /// Messages per topic, all files.
    pub messages: BTreeMap<String, u64>,
    /// Sampling rate from the sequence numbers and times \[Hz\].
    pub sample_rate_hz: Option<f64>,
    /// Sequence numbers missing between the first and the last sample.
    pub missing_samples: u64,
    /// Supervisor events.
    pub events: Vec<EventLine>,
    /// Every fault named in the events and state messages.
    pub faults: Vec<String>,
    /// v_o over every sample.
    pub v_o: Option<VoStats>,
    /// DC-bus deviation and settling (Running state).
    pub dc_bus: Option<DcBus>,
    /// Line-current harmonics of the last second in Running state.
    pub harmonics: Option<LineHarmonics>,
    /// Their verdict against IEC 61000-3-2 class A and IEEE 519.
    pub compliance: Option<vsc_sim::compliance::Compliance>,
    /// The recovery run before the summary (`--recover`).
    pub recovered: Option<RecoverReport>,
    /// What `log_time` is (`vsc.file` `time_base`: `plant` or `wall`).
    pub time_base: Option<String>,
    /// Records lost before the files, from their `/gaps` records.
    pub gaps: Gaps,
}

/// The `/gaps` records of a run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Gaps {
    /// Gap records.
    pub records: u64,
    /// Samples they declare lost.
    pub samples_lost: u64,
    /// Records lost per `channel reason`.
    pub lost: BTreeMap<String, u64>,
    /// Every gap, in file order.
    pub list: Vec<vsc_recorder::GapMsg>,
}

fn gaps(runs: &[RunData]) -> Gaps {
    let mut g = Gaps::default();
    for x in runs.iter().flat_map(|r| &r.gaps) {
        g.records += 1;
        if x.channel == "/samples" {
            g.samples_lost += x.count;
        }
        *g.lost
            .entry(format!("{} {}", x.channel, x.reason.label()))
            .or_insert(0) += x.count;
        g.list.push(x.clone());
    }
    g
}

/// Several files of one run, concatenated (tests: the ticks in memory).
#[cfg(test)]
pub struct Merged {
    /// Ticks in file order.
    pub ticks: Vec<TickRecord>,
}

fn running(r: &TickRecord) -> bool {
    r.state == DaemonState::Running as u8
}

/// Ticks of the harmonics ring at most (over 6 s at 20 kHz): a sampling
/// rate above it shortens the "last second" to this many ticks.
pub const MAX_HARMONICS_RING: usize = 1 << 17;

/// The first pass: whole-run quantities the figures are defined against.
#[derive(Clone, Debug, Default)]
pub struct FirstPass {
    first: Option<TickRecord>,
    last: Option<TickRecord>,
    /// The grid frequency and sampling period (the estimator the live
    /// harmonics use).
    rates: Rates,
    vo: (f64, f64, f64),
    /// Value ranges of (v_o, vo_ref) and (i_s, ip_ref) for the plot.
    pub ranges: [(f64, f64); 2],
}

impl FirstPass {
    /// Takes the next tick.
    pub fn push(&mut self, r: &TickRecord) {
        if self.first.is_none() {
            self.first = Some(*r);
            self.vo = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
            self.ranges = [(f64::INFINITY, f64::NEG_INFINITY); 2];
        }
        self.last = Some(*r);
        self.rates.push(r);
        self.vo = (
            self.vo.0.min(r.v_o),
            self.vo.1.max(r.v_o),
            self.vo.2 + r.v_o,
        );
        for (k, vals) in [[r.v_o, r.vo_ref], [r.i_s, r.ip_ref]].iter().enumerate() {
            for &v in vals {
                if v.is_finite() {
                    let g = &mut self.ranges[k];
                    *g = (g.0.min(v), g.1.max(v));
                }
            }
        }
    }

    /// Ticks seen.
    pub fn count(&self) -> u64 {
        self.rates.count()
    }

    /// The first tick's receive time \[ns\].
    pub fn t0_ns(&self) -> Option<u64> {
        self.first.map(|r| r.t_ns)
    }

    /// Sampling period \[s\] ([`Rates::sample_period_s`]); None before
    /// two ticks.
    pub fn sample_period(&self) -> Option<f64> {
        (self.rates.count() >= 2).then(|| self.rates.sample_period_s())
    }

    /// Grid frequency from the PLL over every tick ([`Rates`]).
    fn grid_hz(&self) -> f64 {
        self.rates.grid_frequency_hz()
    }

    /// The half-grid-cycle averaging window \[ticks\] (None without a
    /// sampling period).
    pub fn window(&self) -> Option<usize> {
        let dt = self.sample_period()?;
        Some(((0.5 / self.grid_hz()) / dt).round().max(1.0) as usize)
    }
}

/// The second pass: the DC-bus figures and the harmonics ring.
#[derive(Clone, Debug)]
pub struct SecondPass {
    dt: Option<f64>,
    window: usize,
    avg: MovingAverage,
    i: usize,
    seg_start: Option<usize>,
    seg_id: u64,
    /// (index, deviation, t_ns, vo_ref) of the largest deviation so far.
    best: Option<(usize, f64, u64, f64)>,
    best_seg: u64,
    best_end: Option<usize>,
    last_out: Option<usize>,
    ring_cap: usize,
    /// (i_s, omega, t_ns) of the newest Running ticks of the last Running
    /// interval.
    ring: VecDeque<(f64, f64, u64)>,
    seg_len: usize,
}

impl SecondPass {
    /// A pass with the first pass's quantities.
    pub fn new(first: &FirstPass) -> Self {
        let dt = first.sample_period();
        let window = first.window().unwrap_or(200);
        let ring_cap = dt.map_or(1, |dt| {
            ((1.0 / dt).round() as usize).clamp(1, MAX_HARMONICS_RING)
        });
        Self {
            dt,
            window,
            avg: MovingAverage::new(window),
            i: 0,
            seg_start: None,
            seg_id: 0,
            best: None,
            best_seg: 0,
            best_end: None,
            last_out: None,
            ring_cap,
            ring: VecDeque::with_capacity(ring_cap),
            seg_len: 0,
        }
    }

    /// Ticks the harmonics ring holds now (at most its capacity).
    #[cfg(test)]
    pub fn ring_len(&self) -> (usize, usize) {
        (self.ring.len(), self.ring_cap)
    }

    /// Takes the next tick; returns the half-cycle average of v_o up to it.
    pub fn push(&mut self, r: &TickRecord) -> f64 {
        let i = self.i;
        self.i += 1;
        let a = self.avg.push(r.v_o);
        if running(r) {
            let s = match self.seg_start {
                Some(s) => s,
                None => {
                    self.seg_start = Some(i);
                    self.seg_id += 1;
                    self.ring.clear();
                    self.seg_len = 0;
                    i
                }
            };
            // The largest deviation where the whole window is in Running.
            if i + 1 >= s + self.window {
                let d = a - r.vo_ref;
                if self.best.is_none_or(|(_, b, _, _)| d.abs() > b.abs()) {
                    self.best = Some((i, d, r.t_ns, r.vo_ref));
                    self.best_seg = self.seg_id;
                    self.best_end = None;
                    self.last_out = None;
                }
            }
            if self.best_seg == self.seg_id
                && self.best.is_some_and(|(k, ..)| i >= k)
                && (a - r.vo_ref).abs() > BAND_FRACTION * r.vo_ref
            {
                self.last_out = Some(i);
            }
            if self.ring.len() == self.ring_cap {
                self.ring.pop_front();
            }
            self.ring.push_back((r.i_s, r.omega, r.t_ns));
            self.seg_len += 1;
        } else if self.seg_start.take().is_some() && self.best_seg == self.seg_id {
            self.best_end.get_or_insert(i);
        }
        a
    }

    /// Deviation and settling of the half-cycle average (see [`DcBus`]).
    pub fn dc_bus(&self, t0_ns: u64) -> Option<DcBus> {
        let dt = self.dt?;
        let (k, d, t_ns, vo_ref) = self.best?;
        let e = self.best_end.unwrap_or(self.i);
        let settling_s = match self.last_out {
            None => Some(0.0),
            Some(j) if j + 1 >= e => None,
            Some(j) => Some((j + 1 - k) as f64 * dt),
        };
        Some(DcBus {
            window_s: self.window as f64 * dt,
            deviation_v: d.abs(),
            extreme_v: d,
            at_s: t_ns.saturating_sub(t0_ns) as f64 * 1e-9,
            vo_ref_v: vo_ref,
            settling_s,
        })
    }

    /// Harmonics of i_s over the whole grid cycles of the last second of
    /// the last Running interval, with the compliance verdict of the same
    /// window (`vsc_sim::compliance`, default options: IEEE 519-2022,
    /// I_SC/I_L < 20).
    pub fn line_harmonics_and_compliance(
        &self,
        t0_ns: u64,
    ) -> Option<(LineHarmonics, vsc_sim::compliance::Compliance)> {
        let dt = self.dt?;
        if self.seg_len == 0 {
            return None;
        }
        let fs = 1.0 / dt;
        let avail = self.seg_len.min(fs.round() as usize).min(self.ring.len());
        let seg = self.ring.range(self.ring.len() - avail..);
        let f = grid_hz_of_mean_omega(seg.clone().map(|x| x.1).sum::<f64>() / avail.max(1) as f64);
        let i_s: Vec<f64> = seg.clone().map(|x| x.0).collect();
        let h = spectrum(&i_s, fs / f)?;
        let from_ns = seg.clone().nth(h.start).map_or(0, |x| x.2);
        let compliance = vsc_sim::compliance::verdict_from_percent(
            &h.percent,
            h.fundamental_peak,
            &vsc_sim::compliance::ComplianceOptions::default(),
        );
        let lh = LineHarmonics {
            from_s: from_ns.saturating_sub(t0_ns) as f64 * 1e-9,
            window_s: h.window_samples * dt,
            f_grid_hz: f,
            figures: HarmonicFigures::from(&h),
        };
        Some((lh, compliance))
    }
}

/// The summary of ticks held in memory (tests): both passes over `merged`.
#[cfg(test)]
pub fn summarise(runs: &[RunData], merged: &Merged) -> LogSummary {
    let mut p1 = FirstPass::default();
    for r in &merged.ticks {
        p1.push(r);
    }
    let mut p2 = SecondPass::new(&p1);
    for r in &merged.ticks {
        p2.push(r);
    }
    summarise_passes(runs, &p1, &p2)
}

/// The summary of the files `runs` (in order) from the two passes over
/// their ticks.
pub fn summarise_passes(runs: &[RunData], p1: &FirstPass, p2: &SecondPass) -> LogSummary {
    let first = runs.first();
    let meta = |k: &str| {
        first
            .and_then(|r| r.metadata.get(vsc_recorder::schema::META_RUN))
            .and_then(|m| m.get(k))
            .cloned()
    };
    let t0_ns = p1
        .t0_ns()
        .or_else(|| runs.iter().flat_map(|r| &r.event_log_times).copied().min())
        .unwrap_or(0);
    let mut messages = BTreeMap::new();
    for r in runs {
        for c in &r.channels {
            *messages.entry(c.topic.clone()).or_insert(0) += c.messages;
        }
    }
    let (lo, hi) = runs
        .iter()
        .filter_map(|r| r.log_time_range)
        .fold((u64::MAX, 0), |(a, b), (x, y)| (a.min(x), b.max(y)));
    // On the files' time axis (log_time), as the merged ticks.
    let events: Vec<EventLine> = runs
        .iter()
        .flat_map(|r| {
            r.events.iter().zip(
                r.event_log_times
                    .iter()
                    .copied()
                    .chain(std::iter::repeat(0)),
            )
        })
        .map(|(e, lt)| EventLine {
            t_s: (lt as f64 - t0_ns as f64) * 1e-9,
            from: e.from.label().to_string(),
            to: e.to.label().to_string(),
            cause: e.cause.clone(),
            faults: e.faults.clone(),
            latched: e.latched.clone(),
        })
        .collect();
    let mut faults: Vec<String> = events
        .iter()
        .flat_map(|e| e.faults.iter().chain(&e.latched))
        .chain(runs.iter().flat_map(|r| &r.states).flat_map(|s| &s.faults))
        .cloned()
        .collect();
    faults.sort();
    faults.dedup();
    let v_o = (p1.count() > 0).then(|| VoStats {
        min_v: p1.vo.0,
        max_v: p1.vo.1,
        mean_v: p1.vo.2 / p1.count() as f64,
    });
    let missing = match (p1.first, p1.last) {
        (Some(a), Some(b)) if b.seq >= a.seq => (b.seq - a.seq + 1).saturating_sub(p1.count()),
        _ => 0,
    };
    let topology = meta("topology");
    let hc = if topology.as_deref() == Some("split") {
        None
    } else {
        p2.line_harmonics_and_compliance(t0_ns)
    };
    LogSummary {
        files: runs
            .iter()
            .map(|r| FileInfo {
                path: r.path.display().to_string(),
                complete: r.complete,
                problem: r.problem.clone(),
                bytes: std::fs::metadata(&r.path).map(|m| m.len()).unwrap_or(0),
            })
            .collect(),
        rig_id: meta("rig_id"),
        config_name: meta("config_name"),
        topology,
        run_metadata: first
            .and_then(|r| r.metadata.get(vsc_recorder::schema::META_RUN).cloned())
            .unwrap_or_default(),
        gains: first
            .and_then(|r| r.metadata.get(vsc_recorder::schema::META_GAINS).cloned())
            .unwrap_or_default(),
        attachments: first
            .map(|r| r.attachments.iter().map(|a| a.name.clone()).collect())
            .unwrap_or_default(),
        duration_s: if hi >= lo {
            (hi - lo) as f64 * 1e-9
        } else {
            0.0
        },
        samples_span_s: match (p1.first, p1.last) {
            (Some(a), Some(b)) => (b.t_ns - a.t_ns) as f64 * 1e-9,
            _ => 0.0,
        },
        messages,
        sample_rate_hz: p1.sample_period().map(|dt| 1.0 / dt),
        missing_samples: missing,
        events,
        faults,
        v_o,
        dc_bus: p2.dc_bus(t0_ns),
        harmonics: hc.as_ref().map(|(h, _)| h.clone()),
        compliance: hc.map(|(_, c)| c),
        recovered: None,
        time_base: first
            .and_then(|r| r.metadata.get(vsc_recorder::schema::META_FILE))
            .and_then(|m| m.get("time_base"))
            .cloned(),
        gaps: gaps(runs),
    }
}
