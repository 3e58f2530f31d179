//! A valid remote command never trips a protection (issue 13): `q_ref_var`
//! set to +500 and -500 var through the params path (`ParamsCore::prepare`,
//! the checked set the `params` queryable runs, then its one
//! `Command::Apply`), at no load and at 960 W, in lockstep over the
//! in-process bus. The frozen-current check used to count the identical
//! i_s samples of a still, unloaded stage and trip `sensor_fault` on the
//! tick the demand arrived. Each set is applied at a different phase of the
//! grid after 0.3 s of q = 0 (i_s still at no load); after every one the
//! daemon stays `running` for the 0.3 s until the next, the stage draws the
//! reactive current asked for, and nothing latches.

mod common;

use common::{Lockstep, settings, stage};
use vsc_proto::DaemonState;
use vscd::params::ParamsCore;
use vscd::supervisor::Command;

/// Samples of 0.3 s at 20 kHz (15 grid cycles).
const SEGMENT: u64 = 6_000;
/// First set at 0.6 s (running from about 0.2 s; the load at 0.3 s).
const FIRST: u64 = 12_000;

/// The sets in order: +500, 0, -500, 0, ... with the sample each is pushed
/// at (shifted by 53 samples each time: a different grid phase).
fn sets() -> Vec<(u64, f64)> {
    [500.0, 0.0, -500.0, 0.0, 500.0, 0.0, -500.0, 0.0]
        .into_iter()
        .enumerate()
        .map(|(k, q)| (FIRST + k as u64 * (SEGMENT + 53), q))
        .collect()
}

fn run(load: bool) {
    let mut s = settings(None);
    // As a rig that takes remote sets is configured.
    s.file.remote.allow_set = true;
    let core = ParamsCore::new(&s.file);
    let sets = sets();
    let commands: Vec<(u64, Command)> = sets
        .iter()
        .map(|&(at, q)| {
            let json = format!("{{\"q_ref_var\": {q}}}");
            let (_, update) = core
                .prepare(json.as_bytes())
                .expect("within [remote] bounds");
            (at, Command::Apply(update))
        })
        .collect();
    let end = sets.last().expect("sets").0 + SEGMENT;
    let mut l = Lockstep::new(s, end as f64 * 50e-6 + 0.01);
    if load {
        l = l.at(0.3, stage(true));
    }
    l.commands_at = commands;
    let o = l.run();
    let tag = if load { "960 W" } else { "no load" };

    assert_eq!(o.first_trip().map(|e| e.seq), None, "{tag}: {:?}", o.events);
    assert!(o.outcome.faults_seen.is_empty(), "{tag}: {:?}", o.events);
    assert_eq!(o.outcome.updates_applied, sets.len() as u64, "{tag}");
    for (k, &(at, q)) in sets.iter().enumerate() {
        // The set reaches the loop within a few samples of `at` (the
        // harness pushes it when the daemon has seen `at` samples; the loop
        // applies it at the next voltage-loop tick).
        let seg: Vec<_> = o
            .records
            .iter()
            .filter(|r| r.seq >= at && r.seq < at + SEGMENT)
            .collect();
        assert!(
            seg.len() as u64 >= SEGMENT - 10,
            "{tag}: set {k}: {} records",
            seg.len()
        );
        let not_running = seg
            .iter()
            .filter(|r| r.daemon_state() != DaemonState::Running)
            .count();
        assert_eq!(not_running, 0, "{tag}: set {k} (q {q}): left running");
        assert!(seg.iter().all(|r| r.pwm), "{tag}: set {k}: PWM off");
        let applied = seg
            .iter()
            .find(|r| r.q_ref == q)
            .map(|r| r.seq - at)
            .unwrap_or_else(|| panic!("{tag}: set {k}: q_ref {q} never applied"));
        assert!(
            applied < 100,
            "{tag}: set {k} applied {applied} samples late"
        );
        // The stage draws the reactive current: 2 Q / V1 = 3.1 A peak at
        // 500 var (q = 0: the active current only, 0 at no load).
        let last_cycles = &seg[seg.len() - 800..];
        let is_peak = last_cycles.iter().map(|r| r.i_s.abs()).fold(0.0, f64::max);
        let iq_peak = last_cycles
            .iter()
            .map(|r| r.iq_ref.abs())
            .fold(0.0, f64::max);
        eprintln!(
            "{tag}: set {k} q {q:+} var applied {applied} samples after push, running for {} samples, |i_s| peak {is_peak:.2} A, |i_q,ref| {iq_peak:.2} A",
            seg.len()
        );
        if q != 0.0 {
            assert!(is_peak > 2.5, "{tag}: set {k}: |i_s| peak {is_peak:.2} A");
        }
    }
    assert_eq!(o.final_state(), DaemonState::Running, "{tag}");
}

#[test]
fn q_ref_500_var_sets_at_no_load_never_trip() {
    run(false);
}

#[test]
fn q_ref_500_var_sets_at_960_w_never_trip() {
    run(true);
}
