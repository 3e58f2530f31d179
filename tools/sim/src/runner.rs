//! Steps a scenario: the deployed control path ([`crate::deployed`]: the
//! daemon's tick with its supervisor, and the stage firmware in the split
//! topology) against the plant at the sampling rate.
//!
//! Timing of one period k (t_k = k dt, dt the daemon's sampling period), as
//! on the rig and in `vscd --emulate --lockstep`:
//! 1. the scenario events due at t_k are applied (plant commands at once;
//!    `vo_ref_v` / `q_ref_var` as a parameter set at the next voltage-loop
//!    boundary, as a remote set acts);
//! 2. the plant is sampled (v_s, i_s, v_o at the carrier peak/valley);
//! 3. the control computes the duty from those samples;
//! 4. the plant advances to t_{k+1} with the duty computed in period k - 1.
//!
//! 3 and 4 do not depend on each other, and the loop issues 4 first (see
//! there). [`run_with`] can skip recording the waveforms ([`RunOptions`]);
//! the report is the same either way.
//!
//! The start-up is the daemon's: PWM off (the bridge a diode rectifier)
//! until the PLL locks with the grid in its window and the bus precharged
//! (WaitGrid), then Vo_ref slews from v_o to its setpoint (Ramp), then
//! Run; a protection that trips latches PWM off for the rest of the run
//! (the report says which and when).

use std::time::Instant;

use serde::Serialize;
use thiserror::Error;
use vsc_config::{Action, ModelKind, SimConfig};
use vsc_control::Duty;
use vsc_plant::{Event as PlantEvent, Load, Plant, PlantError, Schedule};
use vsc_proto::DaemonState;

use crate::deployed::Deployed;
use crate::metrics::{self, HarmonicFigures, StepMetrics};
use vsc_control::spectrum::{Spectrum, spectrum};

/// Why a simulation could not run.
#[derive(Debug, Error)]
pub enum SimError {
    /// The configuration has no `[scenario]` table.
    #[error("the configuration has no [scenario] table: add one (see config/README.md)")]
    NoScenario,
    /// The controller rejected its parameters.
    #[error(transparent)]
    Control(#[from] vsc_control::controller::ControlError),
    /// The plant rejected its parameters.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The split topology's stage rejected its parameters.
    #[error("stage: {0}")]
    Stage(vsc_stage::StageError),
    /// The analysis window holds less than one grid cycle of samples
    /// (validation keeps it at least one cycle long).
    #[error(
        "scenario.analysis_window_s = [{from_s}, {to_s}] holds less than one grid cycle of samples"
    )]
    NoAnalysisWindow {
        /// Window start \[s\].
        from_s: f64,
        /// Window end \[s\].
        to_s: f64,
    },
}

/// Waveforms sampled at every period (the samples the controller saw and
/// what it computed).
#[derive(Clone, Debug, Default)]
pub struct Waveforms {
    /// Sampling period \[s\].
    pub dt: f64,
    /// Time \[s\].
    pub t: Vec<f64>,
    /// Grid voltage \[V\].
    pub v_s: Vec<f64>,
    /// Line current \[A\].
    pub i_s: Vec<f64>,
    /// Bus voltage \[V\].
    pub v_o: Vec<f64>,
    /// Half-cycle moving average of the bus voltage \[V\].
    pub v_o_avg: Vec<f64>,
    /// Active current reference i_p,ref \[A\].
    pub ip_ref: Vec<f64>,
    /// Reactive current reference i_q,ref \[A\].
    pub iq_ref: Vec<f64>,
    /// Line current reference \[A\].
    pub is_ref: Vec<f64>,
    /// Modulation index.
    pub m: Vec<f64>,
    /// The daemon tick's record of every tick, as `vscd` records them
    /// (every period in the full topology, every report in the split one;
    /// `seq` the tick's input count, `t_ns` and the timings 0).
    pub ticks: Vec<vsc_proto::TickRecord>,
}

/// The report of one run (`vsc sim --json` prints it).
#[derive(Clone, Debug, Serialize)]
pub struct SimReport {
    /// Configuration name.
    pub name: String,
    /// "switched" or "averaged".
    pub model: &'static str,
    /// "conventional", "improved" or "notch".
    pub scheme: &'static str,
    /// "full" or "split" (`control.topology`).
    pub topology: &'static str,
    /// "ideal" or "wire" (`scenario.sensing`).
    pub sensing: &'static str,
    /// When the supervisor reached Run (start-up done) \[s\].
    pub running_at_s: Option<f64>,
    /// When a protection tripped \[s\] (PWM off from then on).
    pub trip_at_s: Option<f64>,
    /// The supervisor's state at the end ("running" when nothing tripped).
    pub state_at_end: &'static str,
    /// The faults latched at the end (the protections' names).
    pub faults: Vec<&'static str>,
    /// Natural frequency of the DC-bus design \[Hz\].
    pub natural_freq_hz: f64,
    /// Bus capacitance \[F\].
    pub co_f: f64,
    /// One entry per load change, in time order.
    pub load_steps: Vec<StepMetrics>,
    /// The first load connection, if any.
    pub connect: Option<StepMetrics>,
    /// The first disconnection after it, if any.
    pub disconnect: Option<StepMetrics>,
    /// Steady-state window used for the figures below \[s\].
    pub analysis_window_s: [f64; 2],
    /// Line-current harmonics in the window.
    pub harmonics: HarmonicFigures,
    /// The window's line current against IEC 61000-3-2 class A and IEEE
    /// 519 (default options: IEEE 519-2022, I_SC/I_L < 20).
    pub compliance: crate::compliance::Compliance,
    /// Mean i_p,ref in the window \[A\].
    pub mean_ip_ref_a: f64,
    /// Mean bus voltage in the window \[V\].
    pub vo_mean_v: f64,
    /// Peak-to-peak bus-voltage ripple in the window \[V\].
    pub vo_ripple_pp_v: f64,
    /// Active power drawn from the grid in the window \[W\].
    pub grid_p_w: f64,
    /// Reactive power supplied to the grid in the window \[var\]
    /// (fundamental; positive when the current leads the voltage, i.e.
    /// capacitive, the sign of Q_ref).
    pub grid_q_var: f64,
    /// Simulated time \[s\].
    pub simulated_s: f64,
    /// Wall-clock time of the stepping loop \[s\].
    pub wall_s: f64,
    /// simulated / wall.
    pub realtime_factor: f64,
}

/// What [`run_with`] records besides the report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunOptions {
    /// Record every waveform at every period ([`Waveforms`] complete, as
    /// [`run`] returns it). When false only the samples the report needs are
    /// kept internally (v_s, i_s, i_p,ref and v_o over the analysis window;
    /// the step metrics are taken during the run either way) and the
    /// returned [`Waveforms`] has `dt` set and every series empty. The report
    /// is the same either way, figure for figure (same samples, same
    /// arithmetic); only `wall_s` and `realtime_factor` differ.
    pub record_waveforms: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            record_waveforms: true,
        }
    }
}

/// Run the scenario of `cfg`, recording every waveform.
pub fn run(cfg: &SimConfig) -> Result<(SimReport, Waveforms), SimError> {
    run_with(cfg, &RunOptions::default())
}

/// Run the scenario of `cfg` with `opts` (see [`RunOptions`]).
pub fn run_with(cfg: &SimConfig, opts: &RunOptions) -> Result<(SimReport, Waveforms), SimError> {
    let sc = cfg.scenario.as_ref().ok_or(SimError::NoScenario)?;
    let mut ctl = Deployed::new(cfg)?;
    let mut plant = Plant::new(&cfg.plant, sc.vo_init_v, Load::Open, Schedule::empty())?;
    // The report has no energy figures; the trajectory is the same without
    // the plant's energy integrals.
    plant.set_energy_accounting(false);
    // The daemon's sampling period, as its loop counts it (the plant's
    // `0.5 / f_sw` is the same number).
    let dt = cfg.rig().period_ns() as f64 * 1e-9;
    let n = (sc.duration_s / dt).round() as usize;
    let record = opts.record_waveforms;

    // The analysis window: a whole number of grid cycles ending at its end.
    let f_grid = cfg.plant.grid.f_hz;
    let [wa, wb] = sc.analysis_window_s;
    let cycles = ((wb - wa) * f_grid).round() as usize;
    let per_cycle = (1.0 / (f_grid * dt)).round() as usize;
    let i1 = ((wb * 1.0 / dt).round() as usize).min(n);
    let i0 = i1.saturating_sub(cycles * per_cycle);

    let mut w = Waveforms {
        dt,
        ..Default::default()
    };
    if record {
        for v in [
            &mut w.t,
            &mut w.v_s,
            &mut w.i_s,
            &mut w.ip_ref,
            &mut w.iq_ref,
            &mut w.is_ref,
            &mut w.m,
        ] {
            v.reserve_exact(n);
        }
    }
    // The step metrics are taken as the run goes, on the half-cycle average
    // of the bus voltage (the same sums and comparisons as
    // `metrics::moving_average` and `metrics::step_metrics` on the recorded
    // series); without recording, v_s, i_s, i_p,ref and v_o are kept only
    // over the window [i0, i1).
    let half_cycle = (0.5 / (f_grid * dt)).round() as usize;
    let mut avg = metrics::MovingAverage::new(half_cycle);
    let mut step: Option<metrics::StepTracker> = None;
    let mut load_steps = Vec::new();
    let mut v_o = Vec::new();
    let mut v_o_avg = Vec::new();
    let mut win_v_s = Vec::new();
    let mut win_i_s = Vec::new();
    let mut win_ip_ref = Vec::new();
    let mut win_v_o = Vec::new();
    if record {
        v_o.reserve_exact(n);
        v_o_avg.reserve_exact(n);
    } else {
        for v in [&mut win_v_s, &mut win_i_s, &mut win_ip_ref, &mut win_v_o] {
            v.reserve_exact(i1 - i0);
        }
    }
    // Sample index at which each event takes effect, and the Vo_ref then.
    let mut event_idx = Vec::with_capacity(sc.events.len());
    let mut next_event = 0;
    // The first period each event is due at (`t_s <= t_k + dt / 2`), found
    // once, so the loop compares integers.
    let fire: Vec<usize> = sc
        .events
        .iter()
        .scan(0usize, |from, ev| {
            *from = first_due(ev.t_s, dt, *from, n);
            Some(*from)
        })
        .collect();
    let mut pending = Duty::default();
    let (mut running_at, mut trip_at) = (None, None);
    let start = Instant::now();
    for k in 0..n {
        while next_event < fire.len() && fire[next_event] <= k {
            let ev = sc.events[next_event];
            match ev.action {
                Action::LoadResistor(ohm) => {
                    plant.apply(PlantEvent::SetLoad(Load::Resistor { ohm }))?
                }
                Action::LoadPower(w) => {
                    plant.apply(PlantEvent::SetLoad(Load::ConstantPower { w }))?
                }
                Action::LoadOpen => plant.apply(PlantEvent::SetLoad(Load::Open))?,
                Action::GridScale(s) => plant.apply(PlantEvent::GridScale(s))?,
                Action::GridFreqHz(f) => plant.apply(PlantEvent::GridFreq(f))?,
                Action::QRefVar(q) => ctl.set_q_ref_var(q),
                Action::VoRefV(v, design) => ctl.set_vo_ref_v(v, design),
            }
            let vo_ref = ctl.vo_ref();
            if ev.action.is_load_change() {
                // Each load step is measured until the next one.
                if let Some(t) = step.take() {
                    load_steps.push(t.finish(k, dt));
                }
                step = Some(metrics::StepTracker::new(
                    k,
                    vo_ref,
                    vsc_control::feasibility::SETTLING_BAND,
                ));
            }
            event_idx.push((k, ev, vo_ref));
            next_event += 1;
        }
        let s = plant.sample();
        // The plant's step over this period uses the duty of the previous
        // one, so it does not wait for the controller: issued first, the two
        // dependency chains (RK4 and the PLL loop) overlap in the CPU.
        plant.step(pending, dt);
        let out = ctl.period(&s, pending.enable);
        if let Some(t) = out.transition {
            match t.to {
                DaemonState::Running if running_at.is_none() => running_at = Some(k as f64 * dt),
                DaemonState::Fault if trip_at.is_none() => trip_at = Some(k as f64 * dt),
                _ => {}
            }
        }
        let (d, s) = (out.duty, out.seen);
        let a = avg.push(s.v_o);
        if let Some(t) = step.as_mut() {
            t.push(k, a);
        }
        if record {
            v_o.push(s.v_o);
            v_o_avg.push(a);
            w.t.push(k as f64 * dt);
            w.v_s.push(s.v_s);
            w.i_s.push(s.i_s);
            w.ip_ref.push(out.refs[0]);
            w.iq_ref.push(out.refs[1]);
            w.is_ref.push(ctl.is_ref());
            w.m.push(d.m);
            if let Some(mut r) = out.record {
                r.seq = w.ticks.len() as u64;
                w.ticks.push(r);
            }
        } else if (i0..i1).contains(&k) {
            win_v_s.push(s.v_s);
            win_i_s.push(s.i_s);
            win_ip_ref.push(out.refs[0]);
            win_v_o.push(s.v_o);
        }
        pending = d;
    }
    let wall = start.elapsed().as_secs_f64();

    if let Some(t) = step.take() {
        load_steps.push(t.finish(n, dt));
    }
    let loads: Vec<_> = event_idx
        .iter()
        .filter(|(_, ev, _)| ev.action.is_load_change())
        .collect();
    let connect_pos = loads
        .iter()
        .position(|(_, ev, _)| matches!(ev.action, Action::LoadResistor(_) | Action::LoadPower(_)));
    let connect = connect_pos.map(|i| load_steps[i]);
    let disconnect = connect_pos.and_then(|i| {
        loads
            .iter()
            .enumerate()
            .skip(i + 1)
            .find(|(_, (_, ev, _))| matches!(ev.action, Action::LoadOpen))
            .map(|(j, _)| load_steps[j])
    });

    let (win_v_s, win_i_s, win_ip_ref, win_v_o) = if record {
        (
            &w.v_s[i0..i1],
            &w.i_s[i0..i1],
            &w.ip_ref[i0..i1],
            &v_o[i0..i1],
        )
    } else {
        (&win_v_s[..], &win_i_s[..], &win_ip_ref[..], &win_v_o[..])
    };
    let h = spectrum(win_i_s, per_cycle as f64).ok_or(SimError::NoAnalysisWindow {
        from_s: wa,
        to_s: wb,
    })?;
    let (p, q) = fundamental_powers(win_v_s, win_i_s, &h, per_cycle);

    let report = SimReport {
        name: cfg.name.clone(),
        model: match sc.model {
            ModelKind::Switched => "switched",
            ModelKind::Averaged => "averaged",
        },
        scheme: cfg.design.scheme.name(),
        topology: cfg.topology.label(),
        sensing: sc.sensing.label(),
        running_at_s: running_at,
        trip_at_s: trip_at,
        state_at_end: ctl.state().label(),
        faults: ctl.latched().names().collect(),
        natural_freq_hz: cfg.design.omega_n / core::f64::consts::TAU,
        co_f: cfg.design.plant.co,
        load_steps,
        connect,
        disconnect,
        analysis_window_s: [i0 as f64 * dt, i1 as f64 * dt],
        harmonics: HarmonicFigures::from(&h),
        compliance: crate::compliance::verdict_from_percent(
            &h.percent,
            h.fundamental_peak,
            &crate::compliance::ComplianceOptions::default(),
        ),
        mean_ip_ref_a: metrics::mean(win_ip_ref),
        vo_mean_v: metrics::mean(win_v_o),
        vo_ripple_pp_v: metrics::peak_to_peak(win_v_o),
        grid_p_w: p,
        grid_q_var: q,
        simulated_s: n as f64 * dt,
        wall_s: wall,
        realtime_factor: n as f64 * dt / wall.max(1e-9),
    };
    if record {
        w.v_o = v_o;
        w.v_o_avg = v_o_avg;
    }
    Ok((report, w))
}

/// The first period `k >= from` (up to `n`: never) at which an event at
/// `t_s` is due, `t_s <= k dt + dt / 2`, by the same floating-point test the
/// events' times are compared with at every period.
fn first_due(t_s: f64, dt: f64, from: usize, n: usize) -> usize {
    let due = |k: usize| t_s <= k as f64 * dt + 0.5 * dt;
    let guess = ((t_s - 0.5 * dt) / dt).ceil();
    let mut k = if guess.is_finite() && guess > 0.0 {
        (guess as usize).clamp(from, n)
    } else {
        from
    };
    while k > from && due(k - 1) {
        k -= 1;
    }
    while k < n && !due(k) {
        k += 1;
    }
    k
}

/// Active power (mean of v i) and fundamental reactive power supplied to the
/// grid (V1 I1 sin(phi_i - phi_v) / 2, positive for a leading current) over a
/// whole number of cycles of `per_cycle` samples; `hi` is `i`'s spectrum.
fn fundamental_powers(v: &[f64], i: &[f64], hi: &Spectrum, per_cycle: usize) -> (f64, f64) {
    let p = metrics::mean(&v.iter().zip(i).map(|(a, b)| a * b).collect::<Vec<_>>());
    let Some(hv) = spectrum(v, per_cycle as f64) else {
        return (p, 0.0);
    };
    let q = 0.5
        * hv.fundamental_peak
        * hi.fundamental_peak
        * (hi.fundamental_phase - hv.fundamental_phase).sin();
    (p, q)
}
