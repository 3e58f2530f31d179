//! The split topology in lockstep over the in-process bus: the emulator
//! runs `vsc-stage` (PLL, current loop, trips, reference watchdog) and a
//! test-side `OuterLoop` answers each `StageReport` with a `Reference`.
//!
//! - The paper's sequence of design example 2 (960 W connected at 0.8 s,
//!   disconnected at 1.6 s) at outer rates of 4 kHz (divider 5) and 2 kHz
//!   (divider 10): v_o settles at 400 V, and the deviations at connect and
//!   disconnect and %I3 stay within 1 V and 0.2 pp of the full topology's
//!   lockstep run of the same configuration.
//! - References stop: the stage's watchdog turns PWM off exactly
//!   `ref_timeout_ticks` after the last Reference (answer wait shorter than
//!   a period), or after the first unanswered report when the lockstep wait
//!   is longer than the timeout (the wait counts on the watchdog).
//! - Dropped reports count plant time on the watchdog only.
//! - A bridge short: the stage trips on its own tick and reports
//!   `stage_fault`.

mod common;

use std::sync::atomic::AtomicBool;
use std::thread;

use common::*;
use vsc_bus::{Bus, BusError, LoopbackBus};
use vsc_config::SimConfig;
use vsc_control::spectrum::spectrum;
use vsc_emu::testing::{
    OuterLog, OuterPeerConfig, PeerConfig, PeerEvent, run_controller_peer, run_outer_peer,
};
use vsc_emu::{EmuClock, EmuError, EmuStats, Emulator, StageParams, Topology};
#[allow(unused_imports)]
use vsc_proto::Counter;
use vsc_proto::{E2eStatus, EmuFault, Faults};
use vsc_sim::metrics;

/// A long answer wait: lockstep must never give up on a loaded machine.
const LONG_WAIT_NS: u64 = 2_000_000_000;

/// What a run recorded, one entry per period: the plant's sample the stage
/// (or the controller) took, and the duty chosen for the next period.
#[derive(Default)]
struct Trace {
    v_o: Vec<f64>,
    i_s: Vec<f64>,
    next_pwm: Vec<bool>,
    stats: EmuStats,
}

/// Runs `n` periods one at a time, applying `events` on their samples
/// (`Emulator::command`, the same in both topologies).
fn drive<B: Bus>(emu: &mut Emulator, bus: &mut B, n: u64, events: &[PeerEvent]) -> Trace {
    let stop = AtomicBool::new(false);
    let cap = usize::try_from(n).unwrap_or(0);
    let mut t = Trace {
        v_o: Vec::with_capacity(cap),
        i_s: Vec::with_capacity(cap),
        next_pwm: Vec::with_capacity(cap),
        ..Trace::default()
    };
    for k in 0..n {
        for ev in events.iter().filter(|e| e.at_sample == k) {
            emu.command(&ev.cmd).expect("valid command");
        }
        let s = emu.plant().sample();
        t.v_o.push(s.v_o);
        t.i_s.push(s.i_s);
        emu.run_periods(bus, &stop, 1)
            .expect("loopback does not fail");
        t.next_pwm.push(emu.next_duty().enable);
    }
    t.stats = emu.stats();
    t
}

fn with_divider(divider: u32) -> SimConfig {
    let mut cfg = example2();
    cfg.controller.voltage_divider = divider;
    cfg
}

fn stage_params(cfg: &SimConfig) -> StageParams {
    let d = cfg.controller.voltage_divider;
    StageParams::new(cfg.controller.inner(), d)
}

fn split_emulator(cfg: &SimConfig, p: StageParams) -> Emulator {
    let mut e = emu_config(cfg, EmuClock::Lockstep, LONG_WAIT_NS);
    e.topology = Topology::Split(p);
    Emulator::new(&e).expect("valid split emulator")
}

/// The full topology: the controller peer answers every Samples.
fn run_full(cfg: &SimConfig, n: u64, events: &[PeerEvent]) -> Trace {
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(64);
    let mut ctl = controller(cfg);
    let pc = PeerConfig::new(BASE, n);
    let peer = thread::spawn(move || run_controller_peer(&mut peer_bus, &mut ctl, &pc));
    let mut emu =
        Emulator::new(&emu_config(cfg, EmuClock::Lockstep, LONG_WAIT_NS)).expect("valid emulator");
    let t = drive(&mut emu, &mut emu_bus, n, events);
    let log = peer.join().expect("peer thread").expect("peer bus");
    assert!(log.completed);
    assert_eq!((t.stats.duty_ok, t.stats.pwm_timeouts), (n, 0));
    t
}

/// The split topology with the outer-loop peer; `answer_below` reports.
fn run_split(
    cfg: &SimConfig,
    p: StageParams,
    n: u64,
    events: &[PeerEvent],
    answer_below: u64,
    mut at: impl FnMut(u64, &mut Emulator),
) -> (Trace, OuterLog, Emulator) {
    let divider = u64::from(p.report_divider);
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(64);
    let mut outer = split_tick(cfg);
    let mut pc = OuterPeerConfig::new(BASE, n.div_ceil(divider));
    pc.answer_below = answer_below;
    let peer = thread::spawn(move || run_outer_peer(&mut peer_bus, &mut outer, &pc));
    let mut emu = split_emulator(cfg, p);
    let stop = AtomicBool::new(false);
    let mut t = Trace::default();
    let last_report = (n.div_ceil(divider) - 1) * divider;
    for k in 0..n {
        at(k, &mut emu);
        for ev in events.iter().filter(|e| e.at_sample == k) {
            emu.command(&ev.cmd).expect("valid command");
        }
        let s = emu.plant().sample();
        t.v_o.push(s.v_o);
        t.i_s.push(s.i_s);
        match emu.run_periods(&mut emu_bus, &stop, 1) {
            Ok(_) => {}
            // The peer returns after the last report; the periods after it
            // poll a closed bus (the plant has stepped by then).
            Err(EmuError::Bus(BusError::Closed)) if k >= last_report => {}
            Err(e) => panic!("period {k}: {e}"),
        }
        t.next_pwm.push(emu.next_duty().enable);
    }
    t.stats = emu.stats();
    let log = peer.join().expect("peer thread").expect("peer bus");
    (t, log, emu)
}

struct Figures {
    dv_connect: f64,
    dv_disconnect: f64,
    i3: f64,
    vo_loaded: f64,
    vo_end: f64,
}

fn figures(cfg: &SimConfig, t: &Trace, events: &[PeerEvent]) -> Figures {
    let dt = cfg.plant.sampling_period_s();
    let half_cycle = (0.5 / (cfg.plant.grid.f_hz * dt)).round() as usize;
    let avg = metrics::moving_average(&t.v_o, half_cycle);
    let (c, d) = (events[0].at_sample as usize, events[1].at_sample as usize);
    let vo_ref = cfg.controller.vo_ref_v;
    let con = metrics::step_metrics(&avg, dt, c, d, vo_ref, 0.005);
    let dis = metrics::step_metrics(&avg, dt, d, t.v_o.len(), vo_ref, 0.005);
    let (a, b) = (idx(cfg, 1.2), idx(cfg, 1.6));
    let h = spectrum(&t.i_s[a..b], 1.0 / (cfg.plant.grid.f_hz * dt)).expect("20 grid cycles");
    Figures {
        dv_connect: con.deviation_v,
        dv_disconnect: dis.deviation_v,
        i3: h.pct(3),
        vo_loaded: mean(&t.v_o[a..b]),
        vo_end: mean(&t.v_o[idx(cfg, 2.2)..idx(cfg, 2.4)]),
    }
}

#[test]
fn paper_sequence_in_split_topology_matches_the_full_topology() {
    for divider in [5u32, 10] {
        let cfg = with_divider(divider);
        let duration = cfg.scenario.as_ref().expect("scenario").duration_s;
        let n = idx(&cfg, duration) as u64;
        let events = scenario_events(&cfg, n);
        assert_eq!(events.len(), 2, "connect and disconnect");

        let full = run_full(&cfg, n, &events);
        let (split, log, emu) =
            run_split(&cfg, stage_params(&cfg), n, &events, u64::MAX, |_, _| {});
        let f = figures(&cfg, &full, &events);
        let s = figures(&cfg, &split, &events);
        println!(
            "divider {divider} ({:.0} Hz outer): full dV connect {:.2} V disconnect {:.2} V \
             %I3 {:.3} v_o {:.2}/{:.2} V | split dV connect {:.2} V disconnect {:.2} V \
             %I3 {:.3} v_o {:.2}/{:.2} V; split stats {:?}",
            cfg.controller.f_sample_hz / f64::from(divider),
            f.dv_connect,
            f.dv_disconnect,
            f.i3,
            f.vo_loaded,
            f.vo_end,
            s.dv_connect,
            s.dv_disconnect,
            s.i3,
            s.vo_loaded,
            s.vo_end,
            split.stats.stage
        );
        // Every report answered, nothing refused, no trip.
        let reports = n.div_ceil(u64::from(divider));
        assert!(log.completed);
        assert_eq!(log.reports.len() as u64, reports);
        assert_eq!(split.stats.reports_sent, reports);
        assert_eq!(split.stats.samples_sent, 0);
        let c = split.stats.stage;
        assert_eq!((c.refs_ok, c.refs_bad, c.refs_stale), (reports, 0, 0));
        assert_eq!((c.watchdog_expiries, c.overcurrent_trips), (0, 0));
        assert_eq!(split.stats.unanswered_periods, 0);
        assert_eq!(split.stats.commands_applied, 2);
        assert!(log.e2e_status.iter().skip(1).all(|s| *s == E2eStatus::Ok));
        let enabled_at = log.enabled_at.expect("PLL locked");
        assert!(enabled_at * u64::from(divider) < idx(&cfg, 0.2) as u64);
        assert!(split.next_pwm.last().copied().unwrap_or(false));
        assert!(emu.faults().is_empty(), "{:?}", emu.faults());

        for v in [s.vo_loaded, s.vo_end, f.vo_loaded, f.vo_end] {
            assert!(
                (v - 400.0).abs() < 2.0,
                "v_o mean {v} V outside 400 V +- 0.5 %"
            );
        }
        // The paper's Table 2 gives 23.1 V for example 2 at 4 kHz.
        assert!((15.0..35.0).contains(&s.dv_connect), "dV {}", s.dv_connect);
        assert!(
            (s.dv_connect - f.dv_connect).abs() < 1.0,
            "connect: split {} V, full {} V",
            s.dv_connect,
            f.dv_connect
        );
        assert!(
            (s.dv_disconnect - f.dv_disconnect).abs() < 1.0,
            "disconnect: split {} V, full {} V",
            s.dv_disconnect,
            f.dv_disconnect
        );
        assert!(
            (s.i3 - f.i3).abs() < 0.2,
            "%I3: split {}, full {}",
            s.i3,
            f.i3
        );
    }
}

/// Example 2 at divider 5 without load events, `n` periods, references
/// answered below report `answer_below`, `at` called before each period.
fn unloaded_split(
    n: u64,
    answer_below: u64,
    at: impl FnMut(u64, &mut Emulator),
) -> (Trace, OuterLog, Emulator) {
    let cfg = with_divider(5);
    run_split(&cfg, stage_params(&cfg), n, &[], answer_below, at)
}

#[test]
fn watchdog_turns_pwm_off_exactly_ref_timeout_after_the_last_reference() {
    // Reports every 5 ticks; the last one answered is number 999 (tick
    // 4995). From tick 5000 on the answer wait is 1 ns (no lockstep
    // stretching), so the watchdog counts plant ticks only.
    let (t, log, emu) = unloaded_split(5200, 1000, |k, emu| {
        if k == 5000 {
            emu.set_answer_wait_ns(1);
        }
    });
    let timeout = emu.stage().expect("split").ref_timeout_ticks() as usize;
    assert_eq!(timeout, 20, "1 ms at 20 kHz");
    let first_off = t.next_pwm.iter().rposition(|&on| on).map(|i| i + 1);
    assert_eq!(first_off, Some(4995 + timeout));
    assert!(t.next_pwm[2000..4995 + timeout].iter().all(|&on| on));
    assert!(t.next_pwm[4995 + timeout..].iter().all(|&on| !on));
    // The reports say so: the one at tick 5010 still switching, 5015 not.
    let r = &log.reports;
    assert!(r[1002].pwm_active && !r[1002].ref_timeout);
    assert!(!r[1003].pwm_active && r[1003].ref_timeout && !r[1003].stage_fault);
    let st = t.stats;
    assert_eq!((st.pwm_timeouts, st.stage.watchdog_expiries), (1, 1));
    assert_eq!(st.unanswered_periods, 40);
    assert_eq!(log.refs_sent, 1000);
    assert!(emu.faults().contains(Faults::PWM_WATCHDOG));
}

#[test]
fn an_unanswered_lockstep_wait_longer_than_the_timeout_fires_the_watchdog() {
    // As in the full topology: a report period that waited 50 ms of wall
    // time for its answer counts 50 ms on the watchdog (1 ms timeout).
    let (t, log, _emu) = unloaded_split(5012, 1000, |k, emu| {
        if k == 5000 {
            emu.set_answer_wait_ns(50_000_000);
        }
    });
    assert!(t.next_pwm[4990..=5000].iter().all(|&on| on));
    assert!(t.next_pwm[5001..].iter().all(|&on| !on));
    assert!(log.reports[1001].ref_timeout && !log.reports[1001].pwm_active);
    assert_eq!(t.stats.stage.watchdog_expiries, 1);
    // Reports 1000 and 1001 waited in vain; the wait for the last one
    // (1002) ends when the peer, done, closes the bus.
    assert_eq!(t.stats.unanswered_periods, 2);
}

#[test]
fn dropped_reports_count_plant_time_on_the_watchdog() {
    let (t, log, emu) = unloaded_split(6100, u64::MAX, |k, emu| {
        if k == 5000 {
            emu.inject(EmuFault::DropSamples, 2).expect("valid");
        }
        if k == 6000 {
            emu.inject(EmuFault::DropSamples, 4).expect("valid");
        }
    });
    // Two lost reports: 15 ticks without a Reference, below the 20.
    assert!(t.next_pwm[2000..6015].iter().all(|&on| on));
    // Four: the 20th tick (6015) is off. The next report carries the
    // stage's ref_timeout; the daemon's tick latches stage_fault on it and
    // answers enable = false from then on, which (after the stage's quiet
    // ticks) clears the stage's latch: PWM stays off, held by the daemon.
    assert!(t.next_pwm[6015..].iter().all(|&on| !on));
    let st = t.stats;
    assert_eq!(st.samples_dropped, 6);
    assert_eq!(st.unanswered_periods, 6);
    assert_eq!(st.stage.watchdog_expiries, 1);
    assert_eq!(st.reports_sent, 6100 / 5 - 6);
    let first = log
        .reports
        .iter()
        .position(|r| r.ref_timeout)
        .expect("a report says the watchdog fired");
    assert!(log.reports[first..].iter().all(|r| !r.pwm_active));
    assert!(log.refs[first..].iter().all(|r| r.ip_ref == 0.0));
    assert_eq!(emu.stage().expect("split").counters().trips_cleared, 1);
    // The peer sees the gaps as lost frames.
    let lost: Vec<E2eStatus> = log
        .e2e_status
        .iter()
        .copied()
        .filter(|s| matches!(s, E2eStatus::OkSomeLost { .. }))
        .collect();
    assert_eq!(
        lost,
        [
            E2eStatus::OkSomeLost { lost: 2 },
            E2eStatus::OkSomeLost { lost: 4 }
        ]
    );
    assert!(log.reports.last().is_some_and(|r| !r.pwm_active));
}

#[test]
fn a_bridge_short_trips_the_stage_on_its_own_tick() {
    let (t, log, emu) = unloaded_split(10_300, u64::MAX, |k, emu| {
        if k == 10_000 {
            emu.inject(EmuFault::ShortCircuit, 0).expect("valid");
        }
    });
    let i_trip = vsc_stage::DEFAULT_I_TRIP_A;
    let k_trip = (10_000..t.i_s.len())
        .find(|&k| t.i_s[k].abs() > i_trip)
        .expect("the short drives the current past the trip");
    println!(
        "short at sample 10000: |i_s| {:.2} A > {i_trip} A at sample {k_trip}",
        t.i_s[k_trip].abs()
    );
    // Within a grid half cycle, and one tick's rise (|v_s| / Ls < 2 A per
    // 50 us) above the trip.
    assert!(k_trip - 10_000 < 200, "tripped at {k_trip}");
    assert!(t.i_s[k_trip].abs() < i_trip + 2.0);
    // PWM on until the tick before, off from that very tick on.
    assert!(t.next_pwm[2000..k_trip].iter().all(|&on| on));
    assert!(t.next_pwm[k_trip..].iter().all(|&on| !on));
    // The first report at or after the trip tick says stage_fault.
    let j = k_trip.div_ceil(5);
    assert!(log.reports[..j].iter().all(|r| !r.stage_fault));
    assert!(
        log.reports[j..]
            .iter()
            .all(|r| r.stage_fault && !r.pwm_active)
    );
    assert!(log.reports[j].is_peak > i_trip);
    let st = emu.stage().expect("split");
    assert!(st.overcurrent() && !st.ref_timeout());
    assert_eq!(t.stats.stage.overcurrent_trips, 1);
    assert!(
        emu.faults()
            .contains(Faults::OVERCURRENT | Faults::EMU_INJECTED)
    );
}

#[test]
fn corrupted_reports_go_unanswered_and_frozen_ones_are_not_waited_for() {
    // Reports at ticks 5000 and 5005 corrupted: the peer cannot decode
    // them, the emulator waits 200 ms for each (then the long wait again),
    // and that wait fires the 1 ms watchdog at once. Report 6000 is sent
    // with the counter of report 5995: the peer discards it (Repeated),
    // the emulator does not wait, and 10 ticks without a Reference are no
    // trip.
    let (t, log, emu) = unloaded_split(6100, u64::MAX, |k, emu| {
        if k == 5000 {
            emu.inject(EmuFault::CorruptCrc, 2).expect("valid");
            emu.set_answer_wait_ns(200_000_000);
        }
        if k == 5006 {
            emu.set_answer_wait_ns(LONG_WAIT_NS);
        }
        if k == 6000 {
            emu.inject(EmuFault::FreezeCounter, 1).expect("valid");
        }
    });
    let st = t.stats;
    assert_eq!((st.samples_corrupted, st.samples_repeated), (2, 1));
    let count = |want: E2eStatus| log.e2e_status.iter().filter(|s| **s == want).count();
    assert_eq!(count(E2eStatus::WrongCrc), 2);
    assert_eq!(count(E2eStatus::Repeated), 1);
    // The two corrupted reports; the frozen one is withheld from waiting.
    assert_eq!(st.unanswered_periods, 3);
    assert_eq!(st.stage.watchdog_expiries, 1);
    assert!(t.next_pwm[2000..=5000].iter().all(|&on| on));
    assert!(t.next_pwm[5001..].iter().all(|&on| !on));
    // The daemon's tick latched the stage's fault and its enable = false
    // answers cleared the stage's latch once (see the test above).
    let stage = emu.stage().expect("split");
    assert!(!stage.overcurrent());
    assert_eq!(stage.counters().trips_cleared, 1);
    assert!(log.reports.iter().any(|r| r.ref_timeout));
    // 6100 / 5 reports, two of them undecodable by the peer, one repeated.
    assert_eq!(log.reports.len(), 6100 / 5 - 2);
    assert_eq!(stage.counters().refs_ok, 6100 / 5 - 3);
}

#[test]
fn realtime_split_run_takes_references_as_they_arrive() {
    // Not a timing test: the fixed-rate clock on a shared machine overruns
    // at times; only what holds regardless is asserted.
    let cfg = with_divider(5);
    let n = idx(&cfg, 0.4) as u64;
    let (mut emu_bus, mut peer_bus) = LoopbackBus::pair(256);
    let mut outer = split_tick(&cfg);
    // One report more than come: the peer returns idle, after the run,
    // with the emulator's end still open.
    let mut pc = OuterPeerConfig::new(BASE, n / 5 + 1);
    pc.idle_timeout_ns = 300_000_000;
    let peer = thread::spawn(move || run_outer_peer(&mut peer_bus, &mut outer, &pc));
    let mut e = emu_config(&cfg, EmuClock::Realtime, 1_000_000);
    e.topology = Topology::Split(stage_params(&cfg));
    let mut emu = Emulator::new(&e).expect("valid");
    let stop = AtomicBool::new(false);
    let stats = emu.run_periods(&mut emu_bus, &stop, n).expect("loopback");
    let log = peer.join().expect("peer thread").expect("peer bus");
    // References the peer sent after the emulator's last period (a peer
    // that lags on a loaded machine: 35 of 1600 seen) are still queued.
    let mut in_flight = 0u64;
    while let Ok(Some(rx)) = emu_bus.try_recv() {
        if rx.frame.id == BASE.id(vsc_proto::MsgKind::Reference) {
            in_flight += 1;
        }
    }
    drop(emu_bus);
    println!("realtime split: {stats:?}; {in_flight} references after the run");
    assert_eq!(stats.periods, n);
    assert_eq!(stats.reports_sent, n / 5);
    assert_eq!(log.reports.len() as u64, n / 5);
    let c = stats.stage;
    assert_eq!(c.refs_bad, 0);
    // Every Reference sent is either taken by the stage or still queued.
    assert_eq!(c.refs_ok + in_flight, log.refs_sent);
    assert!(c.refs_ok > 0);
    assert!(emu.stage().expect("split").inner().pll().locked());
}
