//! The notch scheme (PI + adaptive notch at 2 f_grid) runs in the daemon as
//! it runs in the simulation (issue 15 item 1):
//!
//! - `config/notch.toml` through `vscd --emulate --lockstep` (the daemon's
//!   RT loop and the emulated stage over the in-process bus, the paper's
//!   sequence: 960 W connected at 0.8 s, disconnected at 1.6 s) gives the
//!   figures of `vsc sim` of the same file (`vsc_sim`'s runner, switched
//!   model): the deviation at connect and at disconnect within
//!   [`DV_TOL`] of the simulation's, %I3 within [`I3_TOL`] (both below
//!   0.5 %, the notch's point), the same fundamental within 2 %;
//! - a remote scheme change to the notch at 960 W (the params path:
//!   `ParamsCore::prepare`, the checked set of the `params/set` queryable,
//!   then its one `Command::Apply`) is bumpless: i_p,ref steps across the
//!   switch by no more than the band its 100 Hz ripple swept in the grid
//!   cycle before it (measured: a 0.34-0.36 A step in a 0.46 A band, at
//!   a 6 A reference), v_o stays within 1 V of the reference, nothing trips, and
//!   the 100 Hz ripple the improved scheme leaves in the current (%I3
//!   about 2) is gone a few tenths of a second later.

mod common;

use std::path::PathBuf;

use common::{Lockstep, stage};
use vsc_proto::DaemonState;
use vsc_telemetry::harmonics::line_current_spectrum;
use vscd::emulate::{self, EmulateOptions};
use vscd::params::ParamsCore;
use vscd::session::Signals;
use vscd::supervisor::Command;

/// Deviation at connect and disconnect: the daemon's within this fraction
/// of the simulation's. The two differ where they must: the daemon's
/// stage answers through the CAN frames' quantisation (v_o in 10 mV, i_s in
/// mA) and the stage's own PWM model.
const DV_TOL: f64 = 0.10;
/// %I3: the daemon's within this many points of the simulation's.
const I3_TOL: f64 = 0.2;

fn notch_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/notch.toml")
}

#[test]
fn notch_config_in_lockstep_gives_the_figures_of_vsc_sim() {
    let path = notch_path();
    let mut settings = vscd::config::load(Some(&path)).expect("config/notch.toml is valid");
    settings.file.telemetry.enabled = false;
    settings.file.rt.priority = None;
    settings.file.rt.mlockall = false;
    let opts = EmulateOptions {
        lockstep: true,
        status: false,
        ..Default::default()
    };
    let r = emulate::run(&settings, opts, Signals::default()).expect("runs");
    assert_eq!(r.run.outcome.state_at_stop, DaemonState::Running);
    let d = r.run.summary.expect("summary");
    assert!(d.faults.is_empty(), "faults {:?}", d.faults);

    let cfg = vsc_config::load_file(&path).expect("config/notch.toml is valid");
    assert_eq!(cfg.design.scheme, vsc_control::Scheme::Notch);
    let (sim, _) = vsc_sim::run_with(
        &cfg,
        &vsc_sim::RunOptions {
            record_waveforms: false,
        },
    )
    .expect("simulates");

    let (dc, dd) = (
        d.connect.expect("connect"),
        d.disconnect.expect("disconnect"),
    );
    let (sc, sd) = (
        sim.connect.expect("connect"),
        sim.disconnect.expect("disconnect"),
    );
    let h = d.harmonics.as_ref().expect("steady-state window");
    eprintln!(
        "notch, vscd lockstep vs vsc sim: dV connect {:.3} vs {:.3} V, disconnect {:.3} vs {:.3} V, \
         %I3 {:.3} vs {:.3}, I1 {:.3} vs {:.3} A, settling after disconnect {:?} vs {:?} s",
        dc.deviation_v,
        sc.deviation_v,
        dd.deviation_v,
        sd.deviation_v,
        h.pct(3),
        sim.harmonics.i3_percent,
        h.fundamental_peak,
        sim.harmonics.i1_peak_a,
        dd.settling_s,
        sd.settling_s
    );
    for (what, got, want) in [
        ("connect", dc.deviation_v, sc.deviation_v),
        ("disconnect", dd.deviation_v, sd.deviation_v),
    ] {
        assert!(
            (got - want).abs() <= DV_TOL * want,
            "dV at {what}: vscd {got:.3} V, vsc sim {want:.3} V (+- {:.0} %)",
            100.0 * DV_TOL
        );
    }
    assert!(dc.extreme_v < 0.0 && dd.extreme_v > 0.0);
    assert!(dd.settling_s.is_some(), "settles after the disconnection");
    assert!(
        (h.pct(3) - sim.harmonics.i3_percent).abs() <= I3_TOL,
        "%I3: vscd {:.3}, vsc sim {:.3} (+- {I3_TOL})",
        h.pct(3),
        sim.harmonics.i3_percent
    );
    assert!(h.pct(3) < 0.5 && sim.harmonics.i3_percent < 0.5);
    assert!(
        (h.fundamental_peak - sim.harmonics.i1_peak_a).abs() <= 0.02 * sim.harmonics.i1_peak_a,
        "I1: vscd {:.3} A, vsc sim {:.3} A",
        h.fundamental_peak,
        sim.harmonics.i1_peak_a
    );
}

/// Samples per grid cycle at 20 kHz, 50 Hz.
const CYCLE: u64 = 400;
/// The scheme change is pushed at 1.0 s (the load connected at 0.3 s).
const SWITCH_AT: u64 = 20_000;

#[test]
fn a_remote_scheme_change_to_the_notch_at_960_w_is_bumpless() {
    let mut s = common::settings(None);
    s.file.remote.allow_set = true;
    s.file.remote.allow_scheme_change = true;
    assert_eq!(s.file.rig.design.scheme, vsc_control::Scheme::Improved);
    let core = ParamsCore::new(&s.file);
    let (next, update) = core
        .prepare(br#"{"scheme": "notch"}"#)
        .expect("a switch to the notch is accepted");
    assert_eq!(next.params().scheme, "notch");
    let mut l = Lockstep::new(s, 1.6).at(0.3, stage(true));
    l.commands_at = vec![(SWITCH_AT, Command::Apply(update))];
    let o = l.run();

    assert_eq!(o.first_trip().map(|e| e.seq), None, "{:?}", o.events);
    assert!(o.outcome.faults_seen.is_empty(), "{:?}", o.events);
    assert_eq!(o.outcome.updates_applied, 1);
    assert_eq!(o.final_state(), DaemonState::Running);
    let recs = &o.records;
    let from = |a: u64, b: u64| -> Vec<vsc_payload::TickRecord> {
        recs.iter()
            .filter(|r| r.seq >= a && r.seq < b)
            .copied()
            .collect()
    };
    // Running, PWM on, every tick from the load step to the end.
    let after_load = from(8_000, u64::MAX);
    assert!(
        after_load
            .iter()
            .all(|r| r.daemon_state() == DaemonState::Running && r.pwm)
    );
    // i_p,ref across the switch: the largest step between consecutive
    // samples in the 0.1 s after the push against the band the reference
    // already swept in the grid cycle before it (the improved scheme's
    // 100 Hz ripple, which the notch removes): bumpless means the switch
    // lands the reference inside that band, not outside it.
    let steps = |w: &[vsc_payload::TickRecord]| {
        w.windows(2)
            .map(|p| (p[1].ip_ref - p[0].ip_ref).abs())
            .fold(0.0, f64::max)
    };
    let cycle_before = from(SWITCH_AT - CYCLE, SWITCH_AT + 1);
    let before = steps(&cycle_before);
    let (lo, hi) = cycle_before
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), r| {
            (l.min(r.ip_ref), h.max(r.ip_ref))
        });
    let ripple_pp = hi - lo;
    let across = steps(&from(SWITCH_AT, SWITCH_AT + 2_000));
    // v_o around the switch, mean over each grid cycle.
    let vo_dev = (SWITCH_AT / CYCLE..(SWITCH_AT + 8_000) / CYCLE)
        .map(|k| {
            let c = from(k * CYCLE, (k + 1) * CYCLE);
            (c.iter().map(|r| r.v_o).sum::<f64>() / c.len() as f64 - 400.0).abs()
        })
        .fold(0.0, f64::max);
    let i3 = |a: u64| {
        let w = from(a, a + 10 * CYCLE + 1);
        line_current_spectrum(&w, 50.0, 50e-6)
            .expect("a whole cycle of current")
            .pct(3)
    };
    let (i3_before, i3_after) = (i3(SWITCH_AT - 10 * CYCLE - 1), i3(32_000 - 10 * CYCLE - 1));
    eprintln!(
        "improved -> notch at 960 W: largest i_p,ref step {across:.4} A across the switch, {before:.4} A per sample and {ripple_pp:.4} A peak to peak in the cycle before; \
         cycle-mean v_o within {vo_dev:.3} V of 400 V for 0.4 s; %I3 {i3_before:.3} before, {i3_after:.3} 0.6 s after"
    );
    assert!(
        across <= ripple_pp,
        "i_p,ref jumps {across:.4} A at the switch, outside the {ripple_pp:.4} A \
         its ripple swept in the cycle before"
    );
    assert!(vo_dev < 1.0, "cycle-mean v_o {vo_dev:.3} V off 400 V");
    assert!(i3_before > 1.0, "the improved scheme's %I3 {i3_before:.3}");
    assert!(i3_after < 0.5, "the notch's %I3 {i3_after:.3}");
}
