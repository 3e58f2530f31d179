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
    // 0.05 s beyond the last window: the harness pushes a set when the
    // daemon has seen `at` samples, a few to a few hundred samples later on
    // a loaded box (it polls the wall clock), and the loop applies it at
    // its next voltage-loop tick.
    let end = sets.last().expect("sets").0 + SEGMENT + 1_000;
    let mut l = Lockstep::new(s, end as f64 * 50e-6);
    if load {
        l = l.at(0.3, stage(true));
    }
    l.commands_at = commands;
    let o = l.run();
    let tag = if load { "960 W" } else { "no load" };

    assert_eq!(o.first_trip().map(|e| e.seq), None, "{tag}: {:?}", o.events);
    assert!(o.outcome.faults_seen.is_empty(), "{tag}: {:?}", o.events);
    assert_eq!(o.outcome.updates_applied, sets.len() as u64, "{tag}");
    // The sample each set took effect at (its q_ref first in a record).
    let mut applied = Vec::new();
    for (k, &(at, q)) in sets.iter().enumerate() {
        let from = applied.last().copied().unwrap_or(0);
        let a = o
            .records
            .iter()
            .find(|r| r.seq >= at.max(from) && r.q_ref == q)
            .map(|r| r.seq)
            .unwrap_or_else(|| panic!("{tag}: set {k}: q_ref {q} never applied"));
        applied.push(a);
    }
    let last_seq = o.records.last().expect("records").seq;
    for (k, &(at, q)) in sets.iter().enumerate() {
        let a = applied[k];
        // 0.3 s from the tick it took effect: running, PWM on, every tick.
        assert!(
            last_seq >= a + SEGMENT,
            "{tag}: set {k}: run ended at {last_seq}"
        );
        let window: Vec<_> = o
            .records
            .iter()
            .filter(|r| r.seq >= a && r.seq < a + SEGMENT)
            .collect();
        // Lockstep ticks every sample but a stale one (a loaded box).
        assert!(
            window.len() as u64 >= SEGMENT * 9 / 10,
            "{tag}: set {k}: {} records",
            window.len()
        );
        let not_running = window
            .iter()
            .filter(|r| r.daemon_state() != DaemonState::Running || !r.pwm)
            .count();
        assert_eq!(not_running, 0, "{tag}: set {k} (q {q}): left running");
        // The stage draws the reactive current: 2 Q / V1 = 3.1 A peak at
        // 500 var (q = 0: the active current only, 0 at no load), over the
        // last two grid cycles before the next set.
        let next = applied.get(k + 1).copied().unwrap_or(last_seq + 1);
        assert!(next >= a + 1_600, "{tag}: sets {k} and {} too close", k + 1);
        let settled: Vec<_> = o
            .records
            .iter()
            .filter(|r| r.seq + 800 >= next && r.seq < next)
            .collect();
        let is_peak = settled.iter().map(|r| r.i_s.abs()).fold(0.0, f64::max);
        let iq_peak = settled.iter().map(|r| r.iq_ref.abs()).fold(0.0, f64::max);
        eprintln!(
            "{tag}: set {k} q {q:+} var took effect {} samples after its push sample, running for the {} records of the next 0.3 s, then |i_s| peak {is_peak:.2} A, |i_q,ref| {iq_peak:.2} A",
            a - at,
            window.len()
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
