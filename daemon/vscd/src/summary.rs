//! End-of-run report: the control figures of the recorded run (bus-voltage
//! deviation and settling at the load steps, line-current harmonics in
//! steady state) computed with the simulation's own metrics
//! (`vsc_sim::metrics`), and the deadline statistics of the RT loop.
//!
//! Definitions are the simulation's: deviation and settling on the
//! half-cycle moving average of v_o, band +-0.5 % of Vo_ref, each step
//! measured until the next one; harmonics by FFT over a whole number of grid
//! cycles ending at the disconnection (at most 20 cycles, at most the second
//! half of the time the load was on), or the last 20 cycles of the run when
//! there was no load step. Records are taken as uniformly spaced by the
//! sampling period (a lost sample shortens the record by one).

use std::fmt;

use vsc_sim::metrics::{self, Harmonics, StepMetrics};

use crate::deadline::{DeadlineMonitor, Group, GroupStats, Stat};
use crate::r#loop::{LoopOutcome, Record};

/// A load step the sequence applied, at sample sequence number `seq`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepEvent {
    /// Sample sequence number from which the step acts.
    pub seq: u64,
    /// True for a connection, false for a disconnection.
    pub connect: bool,
}

/// min / mean / p99 / max of one timing quantity \[us\].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimingFigures {
    /// Samples.
    pub count: u64,
    /// Smallest \[us\].
    pub min_us: f64,
    /// Mean \[us\].
    pub mean_us: f64,
    /// 99th percentile from the 1 us histogram \[us\] (the max when it is in
    /// the overflow bin).
    pub p99_us: f64,
    /// Largest \[us\].
    pub max_us: f64,
}

impl TimingFigures {
    fn of(s: &Stat) -> Self {
        Self {
            count: s.count,
            min_us: s.min().unwrap_or(0) as f64 / 1e3,
            mean_us: s.mean_ns() / 1e3,
            p99_us: match s.percentile_us(0.99) {
                Some(Ok(us)) | Some(Err(us)) => us as f64,
                None => 0.0,
            },
            max_us: s.max_ns as f64 / 1e3,
        }
    }
}

/// Deadline figures of one rate group.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroupFigures {
    /// Wake-up latency.
    pub wake: TimingFigures,
    /// Execution time.
    pub exec: TimingFigures,
    /// Sample received -> duty sent.
    pub response: TimingFigures,
    /// Overrunning ticks.
    pub overruns: u64,
    /// Periods skipped.
    pub missed_periods: u64,
    /// Longest run of consecutive overruns.
    pub max_consecutive_overruns: u64,
}

impl GroupFigures {
    fn of(g: &GroupStats) -> Self {
        Self {
            wake: TimingFigures::of(&g.wake),
            exec: TimingFigures::of(&g.exec),
            response: TimingFigures::of(&g.response),
            overruns: g.overruns,
            missed_periods: g.missed_periods,
            max_consecutive_overruns: g.max_consecutive_overruns,
        }
    }
}

/// The end-of-run report.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Configuration name.
    pub name: String,
    /// Recorded time \[s\] (sample grid, first to last recorded sample).
    pub recorded_s: f64,
    /// Ticks recorded.
    pub recorded_ticks: u64,
    /// Ticks run.
    pub ticks: u64,
    /// First load connection.
    pub connect: Option<StepMetrics>,
    /// First disconnection after it.
    pub disconnect: Option<StepMetrics>,
    /// Steady-state window of the harmonics \[s\] (sample time).
    pub window_s: Option<[f64; 2]>,
    /// Line-current harmonics in the window.
    pub harmonics: Option<Harmonics>,
    /// Mean v_o in the window \[V\].
    pub vo_mean_v: Option<f64>,
    /// Rate of the base group (sampling, current loop) \[Hz\].
    pub base_hz: f64,
    /// Rate of the slow group (DC-bus loop) \[Hz\].
    pub slow_hz: f64,
    /// Split topology: the daemon ran only the DC-bus loop, on the stage's
    /// reports (no line-current samples, one rate group).
    pub split: bool,
    /// The base group (every tick).
    pub base: GroupFigures,
    /// The slow group (ticks in which the DC-bus loop ran).
    pub slow: GroupFigures,
    /// Stale samples.
    pub stale_samples: u64,
    /// E2E-rejected Samples frames.
    pub e2e_errors: u64,
    /// Of them, Samples frames with a wrong CRC.
    pub e2e_wrong_crc: u64,
    /// Samples reported lost by the alive counter.
    pub samples_lost: u64,
    /// Bus errors.
    pub bus_errors: u64,
    /// CAN error frames reported by the controller.
    pub error_frames: u64,
    /// Records lost (ring full).
    pub records_dropped: u64,
    /// Faults seen (DBC names).
    pub faults: Vec<&'static str>,
    /// Supervisor state when the stop came (DBC label).
    pub state_at_stop: &'static str,
    /// Faults latched when the stop came (DBC names).
    pub latched_at_stop: Vec<&'static str>,
    /// The supervisor's transitions, in order.
    pub transitions: Vec<TransitionFigures>,
    /// How the RT thread was scheduled (one line).
    pub rt: String,
}

/// One supervisor transition in the summary.
#[derive(Clone, Debug, PartialEq)]
pub struct TransitionFigures {
    /// Sample number of the newest sample at the time.
    pub seq: u64,
    /// Its time on the sample grid \[s\].
    pub t_s: f64,
    /// State before (DBC label).
    pub from: &'static str,
    /// State after.
    pub to: &'static str,
    /// Cause (`Cause::label`).
    pub cause: &'static str,
    /// Fault bits of the cause (trip, refused reset).
    pub faults: Vec<&'static str>,
}

/// Inputs of [`summarize`] besides the loop's outcome.
#[derive(Clone, Copy, Debug)]
pub struct RunFacts<'a> {
    /// Configuration name.
    pub name: &'a str,
    /// Sampling period \[s\].
    pub dt: f64,
    /// Nominal grid frequency \[Hz\].
    pub f_grid_hz: f64,
    /// DC-bus reference \[V\].
    pub vo_ref_v: f64,
    /// The load steps applied.
    pub steps: &'a [StepEvent],
    /// RT set-up line.
    pub rt: &'a str,
    /// The DC-bus loop runs every this many ticks.
    pub voltage_divider: u32,
    /// The supervisor's transitions.
    pub events: &'a [crate::r#loop::Event],
    /// The records hold the sampled line current (full topology); in the
    /// split one they hold the stage's per-report peak, so no harmonics.
    pub line_current: bool,
}

/// v_o and i_s on the sample grid from the first recorded sequence number
/// to the last: samples the loop did not use (superseded, lost) are
/// interpolated linearly between their neighbours, so time stays aligned.
fn uniform(records: &[Record]) -> (u64, Vec<f64>, Vec<f64>) {
    let Some(first) = records.first().map(|r| r.seq) else {
        return (0, Vec::new(), Vec::new());
    };
    let last = records.iter().map(|r| r.seq).max().unwrap_or(first);
    let len = (last - first + 1) as usize;
    let mut v_o = Vec::with_capacity(len);
    let mut i_s = Vec::with_capacity(len);
    let mut prev: Option<&Record> = None;
    for r in records {
        if let Some(p) = prev {
            if r.seq <= p.seq {
                continue;
            }
            let gap = r.seq - p.seq;
            for j in 1..gap {
                let w = j as f64 / gap as f64;
                v_o.push(p.v_o + w * (r.v_o - p.v_o));
                i_s.push(p.i_s + w * (r.i_s - p.i_s));
            }
        }
        v_o.push(r.v_o);
        i_s.push(r.i_s);
        prev = Some(r);
    }
    (first, v_o, i_s)
}

/// The report of a run.
pub fn summarize(records: &[Record], out: &LoopOutcome, f: &RunFacts<'_>) -> Summary {
    let dt = f.dt;
    let (first, v_o, i_s) = uniform(records);
    let half_cycle = (0.5 / (f.f_grid_hz * dt)).round() as usize;
    let per_cycle = (1.0 / (f.f_grid_hz * dt)).round() as usize;
    let avg = metrics::moving_average(&v_o, half_cycle);
    let n = v_o.len();
    let index_of = |seq: u64| (seq.saturating_sub(first) as usize).min(n);

    let conn = f.steps.iter().position(|s| s.connect);
    let step_at = |i: usize| -> StepMetrics {
        let from = index_of(f.steps[i].seq);
        let to = f.steps.get(i + 1).map_or(n, |s| index_of(s.seq));
        let mut m = metrics::step_metrics(&avg, dt, from, to, f.vo_ref_v, 0.005);
        m.t_s = f.steps[i].seq as f64 * dt;
        m
    };
    let connect = conn.filter(|&i| index_of(f.steps[i].seq) < n).map(step_at);
    let disc = conn.and_then(|c| {
        f.steps
            .iter()
            .enumerate()
            .skip(c + 1)
            .find(|(_, s)| !s.connect)
            .map(|(j, _)| j)
    });
    let disconnect = disc.filter(|&j| index_of(f.steps[j].seq) < n).map(step_at);

    // Steady-state window: whole cycles ending at the disconnection.
    let (end, max_cycles) = match (conn, disc) {
        (Some(c), Some(d)) => {
            let (ic, id) = (index_of(f.steps[c].seq), index_of(f.steps[d].seq).min(n));
            (id, (id.saturating_sub(ic) / 2) / per_cycle.max(1))
        }
        _ => (n, n / per_cycle.max(1)),
    };
    let cycles = max_cycles.min(20);
    let (window_s, harmonics, vo_mean_v) = if cycles >= 1 && per_cycle > 0 {
        let start = end - cycles * per_cycle;
        (
            Some([
                (first as usize + start) as f64 * dt,
                (first as usize + end) as f64 * dt,
            ]),
            f.line_current
                .then(|| metrics::harmonics(&i_s[start..end], cycles)),
            Some(metrics::mean(&v_o[start..end])),
        )
    } else {
        (None, None, None)
    };

    let m: &DeadlineMonitor = &out.monitor;
    Summary {
        name: f.name.to_string(),
        recorded_s: n as f64 * dt,
        recorded_ticks: records.len() as u64,
        ticks: out.ticks,
        connect,
        disconnect,
        window_s,
        harmonics,
        vo_mean_v,
        base: GroupFigures::of(m.group(Group::Base)),
        slow: GroupFigures::of(m.group(Group::Slow)),
        stale_samples: m.stale_samples,
        e2e_errors: out.e2e.errors(),
        e2e_wrong_crc: out.e2e.wrong_crc,
        samples_lost: out.e2e.lost,
        bus_errors: out.bus_errors,
        error_frames: out.error_frames,
        records_dropped: out.records_dropped,
        faults: out.faults_seen.names().collect(),
        state_at_stop: out.state_at_stop.label(),
        latched_at_stop: out.latched_at_stop.names().collect(),
        transitions: f
            .events
            .iter()
            .map(|e| TransitionFigures {
                seq: e.seq,
                t_s: e.seq as f64 * dt,
                from: e.transition.from.label(),
                to: e.transition.to.label(),
                cause: e.transition.cause.label(),
                faults: e.transition.cause.faults().names().collect(),
            })
            .collect(),
        rt: f.rt.to_string(),
        base_hz: 1.0 / dt,
        slow_hz: 1.0 / (dt * f64::from(f.voltage_divider.max(1))),
        split: !f.line_current,
    }
}

fn step_line(f: &mut fmt::Formatter<'_>, what: &str, s: &Option<StepMetrics>) -> fmt::Result {
    match s {
        Some(m) => {
            let settle = match m.settling_s {
                Some(t) => format!("{:.1} ms", t * 1e3),
                None => "not settled".to_string(),
            };
            writeln!(
                f,
                "  {what:<11} at {:>6.3} s: deviation {:>6.2} V ({:+.2} V), settling (+-0.5 %) {settle}",
                m.t_s, m.deviation_v, m.extreme_v
            )
        }
        None => writeln!(f, "  {what:<11}: not in this run"),
    }
}

fn timing_line(f: &mut fmt::Formatter<'_>, what: &str, t: &TimingFigures) -> fmt::Result {
    writeln!(
        f,
        "    {what:<13} min {:>8.1}  mean {:>8.1}  p99 {:>7.0}  max {:>9.1} us",
        t.min_us, t.mean_us, t.p99_us, t.max_us
    )
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "vscd summary: {} — {:.3} s recorded, {} ticks",
            self.name, self.recorded_s, self.ticks
        )?;
        writeln!(f, "  control (half-cycle average of v_o):")?;
        step_line(f, "connect", &self.connect)?;
        step_line(f, "disconnect", &self.disconnect)?;
        match (&self.harmonics, self.window_s, self.vo_mean_v) {
            (Some(h), Some([a, b]), Some(vo)) => writeln!(
                f,
                "  steady state {a:.3}-{b:.3} s: %I3 {:.2}  %I5 {:.2}  %I7 {:.2}  THD {:.2} %  I1 {:.2} A peak  mean v_o {vo:.2} V",
                h.pct(3),
                h.pct(5),
                h.pct(7),
                h.thd_percent,
                h.fundamental_peak
            )?,
            (None, Some([a, b]), Some(vo)) => writeln!(
                f,
                "  steady state {a:.3}-{b:.3} s: mean v_o {vo:.2} V (line current not seen by the daemon: the stage samples it in the split topology)"
            )?,
            _ => writeln!(f, "  steady state: not enough recorded for one grid cycle")?,
        }
        writeln!(f, "  deadlines ({}):", self.rt)?;
        // In the split topology every tick is a DC-bus loop tick: one group.
        let groups: &[(f64, &str, &GroupFigures)] = if self.split {
            &[(self.slow_hz, "DC-bus loop", &self.slow)]
        } else {
            &[
                (self.base_hz, "current loop", &self.base),
                (self.slow_hz, "DC-bus loop ticks", &self.slow),
            ]
        };
        for &(hz, name, g) in groups {
            writeln!(
                f,
                "   {} kHz {name}: {} ticks, {} overruns, {} missed periods (longest run {})",
                hz / 1000.0,
                g.response.count,
                g.overruns,
                g.missed_periods,
                g.max_consecutive_overruns
            )?;
            timing_line(f, "wake latency", &g.wake)?;
            timing_line(f, "execution", &g.exec)?;
            timing_line(f, "response", &g.response)?;
        }
        writeln!(
            f,
            "  samples: {} stale, {} lost, {} E2E errors ({} wrong CRC); {} bus errors, {} CAN error frames; {} records dropped; faults: {}",
            self.stale_samples,
            self.samples_lost,
            self.e2e_errors,
            self.e2e_wrong_crc,
            self.bus_errors,
            self.error_frames,
            self.records_dropped,
            if self.faults.is_empty() {
                "none".to_string()
            } else {
                self.faults.join(", ")
            }
        )?;
        let path: Vec<String> = self
            .transitions
            .iter()
            .map(|t| {
                let mut s = format!("{} ({}", t.to, t.cause);
                if !t.faults.is_empty() {
                    s.push_str(&format!(": {}", t.faults.join(",")));
                }
                s.push_str(&format!(", {:.3} s)", t.t_s));
                s
            })
            .collect();
        writeln!(
            f,
            "  supervisor: {}; at stop {}, latched {}",
            path.join(" -> "),
            self.state_at_stop,
            if self.latched_at_stop.is_empty() {
                "none".to_string()
            } else {
                self.latched_at_stop.join(", ")
            }
        )
    }
}

/// A JSON number, or `null` for NaN and infinities (JSON has neither).
fn jnum(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        "null".to_string()
    }
}

/// A JSON string literal.
fn jstr(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn jstep(s: &Option<StepMetrics>) -> String {
    match s {
        Some(m) => format!(
            "{{\"t_s\":{},\"deviation_v\":{},\"extreme_v\":{},\"settling_s\":{}}}",
            jnum(m.t_s),
            jnum(m.deviation_v),
            jnum(m.extreme_v),
            m.settling_s.map_or("null".to_string(), jnum)
        ),
        None => "null".to_string(),
    }
}

fn jtiming(t: &TimingFigures) -> String {
    format!(
        "{{\"count\":{},\"min_us\":{},\"mean_us\":{},\"p99_us\":{},\"max_us\":{}}}",
        t.count,
        jnum(t.min_us),
        jnum(t.mean_us),
        jnum(t.p99_us),
        jnum(t.max_us)
    )
}

fn jgroup(g: &GroupFigures) -> String {
    format!(
        "{{\"wake\":{},\"exec\":{},\"response\":{},\"overruns\":{},\"missed_periods\":{},\"max_consecutive_overruns\":{}}}",
        jtiming(&g.wake),
        jtiming(&g.exec),
        jtiming(&g.response),
        g.overruns,
        g.missed_periods,
        g.max_consecutive_overruns
    )
}

impl Summary {
    /// The report as one JSON object (`vscd --json FILE`), for scripts and
    /// tests: the same figures as the text, keys named as the fields,
    /// harmonics as `pct_3`, `pct_5`, `pct_7`, `thd_percent` and
    /// `fundamental_peak`; absent figures are `null`.
    pub fn to_json(&self) -> String {
        let harmonics = match &self.harmonics {
            Some(h) => format!(
                "{{\"pct_3\":{},\"pct_5\":{},\"pct_7\":{},\"thd_percent\":{},\"fundamental_peak\":{}}}",
                jnum(h.pct(3)),
                jnum(h.pct(5)),
                jnum(h.pct(7)),
                jnum(h.thd_percent),
                jnum(h.fundamental_peak)
            ),
            None => "null".to_string(),
        };
        let window = match self.window_s {
            Some([a, b]) => format!("[{},{}]", jnum(a), jnum(b)),
            None => "null".to_string(),
        };
        let faults: Vec<String> = self.faults.iter().map(|f| jstr(f)).collect();
        let latched: Vec<String> = self.latched_at_stop.iter().map(|f| jstr(f)).collect();
        let transitions: Vec<String> = self
            .transitions
            .iter()
            .map(|t| {
                let faults: Vec<String> = t.faults.iter().map(|f| jstr(f)).collect();
                format!(
                    "{{\"seq\":{},\"t_s\":{},\"from\":{},\"to\":{},\"cause\":{},\"faults\":[{}]}}",
                    t.seq,
                    jnum(t.t_s),
                    jstr(t.from),
                    jstr(t.to),
                    jstr(t.cause),
                    faults.join(",")
                )
            })
            .collect();
        format!(
            "{{\"name\":{},\"recorded_s\":{},\"recorded_ticks\":{},\"ticks\":{},\"connect\":{},\"disconnect\":{},\"window_s\":{window},\"harmonics\":{harmonics},\"vo_mean_v\":{},\"base\":{},\"slow\":{},\"stale_samples\":{},\"e2e_errors\":{},\"e2e_wrong_crc\":{},\"samples_lost\":{},\"bus_errors\":{},\"error_frames\":{},\"records_dropped\":{},\"faults\":[{}],\"state_at_stop\":{},\"latched_at_stop\":[{}],\"transitions\":[{}],\"rt\":{}}}",
            jstr(&self.name),
            jnum(self.recorded_s),
            self.recorded_ticks,
            self.ticks,
            jstep(&self.connect),
            jstep(&self.disconnect),
            self.vo_mean_v.map_or("null".to_string(), jnum),
            jgroup(&self.base),
            jgroup(&self.slow),
            self.stale_samples,
            self.e2e_errors,
            self.e2e_wrong_crc,
            self.samples_lost,
            self.bus_errors,
            self.error_frames,
            self.records_dropped,
            faults.join(","),
            jstr(self.state_at_stop),
            latched.join(","),
            transitions.join(","),
            jstr(&self.rt)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsc_proto::{E2eCounters, Faults};

    #[test]
    fn a_synthetic_step_and_harmonics_are_measured_on_the_record() {
        // 20 kHz, 50 Hz; v_o dips 10 V * exp(-t / 20 ms) at the connection
        // (seq 4000) and i_s has a 2 % third harmonic.
        let dt = 5e-5;
        let n = 24_000u64;
        let records: Vec<Record> = (0..n)
            .map(|k| {
                let t = k as f64 * dt;
                let th = core::f64::consts::TAU * 50.0 * t;
                let dip = if k >= 4000 {
                    -10.0 * (-(t - 0.2) / 0.02).exp()
                } else {
                    0.0
                };
                Record {
                    seq: k,
                    v_o: 400.0 + dip,
                    i_s: 6.0 * th.cos() + 0.12 * (3.0 * th).cos(),
                    ..Record::default()
                }
            })
            .collect();
        let out = LoopOutcome {
            monitor: Box::new(DeadlineMonitor::new(50_000)),
            ticks: n,
            e2e: E2eCounters::default(),
            decode_errors: 0,
            bus_errors: 0,
            error_frames: 0,
            records_dropped: 0,
            faults_seen: Faults::NONE,
            latched_at_stop: Faults::NONE,
            state_at_stop: vsc_proto::DaemonState::Running,
            events_dropped: 0,
            hold_frames: 0,
            deadline_dropped: 0,
            updates_applied: 0,
            error: None,
        };
        let steps = [
            StepEvent {
                seq: 4000,
                connect: true,
            },
            StepEvent {
                seq: 20_000,
                connect: false,
            },
        ];
        let s = summarize(
            &records,
            &out,
            &RunFacts {
                name: "t",
                dt,
                f_grid_hz: 50.0,
                vo_ref_v: 400.0,
                steps: &steps,
                rt: "test",
                voltage_divider: 5,
                events: &[],
                line_current: true,
            },
        );
        let c = s.connect.expect("connect measured");
        // The half-cycle average of the dip peaks below 10 V.
        assert!(c.deviation_v > 5.0 && c.deviation_v < 10.0, "{c:?}");
        assert!(c.extreme_v < 0.0);
        let d = s.disconnect.expect("disconnect measured");
        assert!(d.deviation_v < 1e-3, "{d:?}");
        let h = s.harmonics.as_ref().expect("window found");
        assert!((h.pct(3) - 2.0).abs() < 1e-6, "{}", h.pct(3));
        // 20 cycles ending at the disconnection at 1.0 s.
        let [a, b] = s.window_s.expect("window");
        assert!((a - 0.6).abs() < 1e-9 && (b - 1.0).abs() < 1e-9, "{a} {b}");
        assert!(s.to_string().contains("%I3 2.00"), "{s}");
        let j = s.to_json();
        assert!(j.contains("\"pct_3\":"), "{j}");
        assert!(j.contains("\"name\":\"t\""), "{j}");
        assert!(j.contains("\"disconnect\":{\"t_s\":"), "{j}");
        assert_eq!(jstr("a\"b\\\n"), "\"a\\\"b\\\\\\u000a\"");
        assert_eq!(jnum(f64::NAN), "null");
    }
}
