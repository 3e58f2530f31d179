//! One tick everywhere (issue 12 item 2): `vsc sim` and `vscd --emulate
//! --lockstep` of the same configuration give the same v_o and i_s
//! waveforms sample for sample, the start-up (WaitGrid, Ramp, Run through
//! the supervisor) included.
//!
//! The configuration is the embedded default's design (example 2, improved
//! scheme) with the sequence written twice, once for each program: the
//! `[daemon]` keys `vscd --emulate` plays (connect 160 ohm at 0.3 s,
//! disconnect at 0.6 s, from v_o = 325 V) and the same events as a
//! `[scenario]` with `sensing = "wire"` (the controller sees the samples as
//! the CAN frames carry them, as the daemon does). 160 ohm is a load the
//! `EmuCommand` frame carries exactly (0.02 ohm steps), so both plants get
//! the same resistance.
//!
//! The daemon's records are what its tick saw (decoded `Samples` or
//! `StageReport`s) and what it decided (references, modulation, Vo_ref in
//! use, state, faults, PWM); the simulation's tick records, with wire
//! sensing, must equal them field for field, to the bit, on every tick the
//! daemon ran (only the time stamps and timings, which a simulation does
//! not have, are left out). Both topologies: full (every loop in the tick,
//! 20 kHz) and split (the stage firmware's inner loops, the tick on its
//! reports at 4 kHz), from the first tick to the last.

use vsc_config::Topology;
use vsc_proto::{DaemonState, TickRecord};
use vscd::emulate::{self, EmulateOptions};
use vscd::session::Signals;

const CONFIG: &str = r#"
name = "sim-equality"

[plant]
co_f = 1.1e-3

[control]
scheme = "improved"
voltage_divider = 5
natural_freq_hz = 12.93
phase_margin_deg = 45.0

[scenario]
model = "switched"
sensing = "wire"
duration_s = 0.9
vo_init_v = 325.0
analysis_window_s = [0.4, 0.6]
events = [
    { t_s = 0.3, action = "load_resistor", value = 160.0 },
    { t_s = 0.6, action = "load_open" },
]

[daemon]
vo_init_v = 325.0
load_ohm = 160.0
connect_s = 0.3
disconnect_s = 0.6
duration_s = 0.9
"#;

fn settings(text: &str) -> vscd::config::Settings {
    let mut s = vscd::config::from_str(text, "sim-equality").expect("the test config is valid");
    s.file.telemetry.enabled = false;
    s.file.rt.priority = None;
    s.file.rt.mlockall = false;
    s
}

/// What a simulation has of a record: no clock.
fn untimed(r: &TickRecord) -> TickRecord {
    TickRecord {
        t_ns: 0,
        wake_ns: 0,
        exec_ns: 0,
        response_ns: 0,
        ..*r
    }
}

/// Runs both programs on `text` and compares their ticks up to
/// `until_tick` (exclusive); returns the ticks compared, the tick at which
/// the daemon reached Run, and both reports' deviations at connect and
/// disconnect \[V\] (vscd's summary, vsc sim's report).
fn same_run(text: &str, ticks_min: usize, until_tick: u64) -> (usize, u64, [[f64; 2]; 2]) {
    let opts = EmulateOptions {
        lockstep: true,
        keep_records: 1 << 20,
        ..Default::default()
    };
    let daemon = emulate::run(&settings(text), opts, Signals::default()).expect("vscd runs");
    assert_eq!(daemon.run.outcome.state_at_stop, DaemonState::Running);
    let recs = &daemon.run.records;
    assert!(recs.len() >= ticks_min, "{} ticks", recs.len());

    let cfg = vsc_config::parse_str(text, "sim-equality").expect("the test config is valid");
    let (report, w) = vsc_sim::run(&cfg).expect("vsc sim runs");
    assert_eq!(report.sensing, "wire");
    assert!(report.faults.is_empty(), "{:?}", report.faults);

    let mut compared = 0;
    for r in recs.iter().take_while(|r| r.seq < until_tick) {
        let Some(s) = w.ticks.get(r.seq as usize) else {
            break;
        };
        assert_eq!(
            untimed(r),
            untimed(s),
            "tick {}: vscd (left) and vsc sim (right) differ",
            r.seq
        );
        compared += 1;
    }
    assert!(compared >= ticks_min, "{compared} ticks compared");

    // The start-up through the supervisor, on the same ticks.
    let at = |to: DaemonState| {
        daemon
            .run
            .events
            .iter()
            .find(|e| e.transition.to == to)
            .map(|e| e.seq)
            .expect("the daemon's start-up")
    };
    let running = at(DaemonState::Running);
    assert!(at(DaemonState::Ramp) < running);
    let tick_s = w.dt * (w.v_o.len() as f64 / w.ticks.len() as f64).round();
    assert_eq!(
        report.running_at_s.map(|t| (t / tick_s).round() as u64),
        Some(running),
        "Run reached at tick {running} by vscd"
    );
    // Run reached before the load: the sequence is measured at Vo_ref.
    assert!((running as f64) * tick_s < 0.3);
    let d = daemon.run.summary.as_ref().expect("summary");
    let dv = [
        [
            d.connect.expect("connect").deviation_v,
            d.disconnect.expect("disconnect").deviation_v,
        ],
        [
            report.connect.expect("connect").deviation_v,
            report.disconnect.expect("disconnect").deviation_v,
        ],
    ];
    eprintln!(
        "{:?}: {compared} ticks equal; Run at tick {running} ({:.4} s); dV connect {:.3} / {:.3} V, disconnect {:.3} / {:.3} V (vscd / vsc sim)",
        cfg.topology,
        running as f64 * tick_s,
        dv[0][0],
        dv[1][0],
        dv[0][1],
        dv[1][1],
    );
    (compared, running, dv)
}

#[test]
fn full_topology_vsc_sim_and_vscd_lockstep_agree_tick_for_tick() {
    let (compared, _, dv) = same_run(CONFIG, 17_990, u64::MAX);
    assert_eq!(dv[0], dv[1], "the same ticks give the same figures");

    // The comparison can fail: with ideal sensing (the paper's simulation,
    // unquantised) the same configuration parts from the daemon's run.
    let cfg = vsc_config::parse_str(CONFIG, "sim-equality").expect("valid");
    let mut ideal = cfg.clone();
    if let Some(sc) = ideal.scenario.as_mut() {
        sc.sensing = vsc_config::Sensing::Ideal;
    }
    let (_, wire) = vsc_sim::run(&cfg).expect("vsc sim runs");
    let (_, wi) = vsc_sim::run(&ideal).expect("vsc sim runs");
    let differ = wire
        .ticks
        .iter()
        .zip(&wi.ticks)
        .filter(|(a, b)| a.v_o.to_bits() != b.v_o.to_bits())
        .count();
    assert!(differ > compared / 2, "{differ} of {compared} differ");
}

#[test]
fn split_topology_vsc_sim_and_vscd_lockstep_agree_report_for_report() {
    // The DC-bus loop at 4 kHz on the stage's reports (0.9 s: 3600), the
    // stage firmware's inner loops at 20 kHz. The emulated stage applies
    // the load steps by its period count, at the sample the scenario puts
    // them (6000 and 12 000, between reports 1200 and 2400), so every
    // report is the same, the steps and the recovery included. The
    // daemon's summary measures on its reports (4 kHz) and the simulation
    // on the plant's samples (20 kHz): the figures within 1 %.
    let text = vscd::config::in_topology(CONFIG, Topology::Split, 5);
    assert_eq!(emulate::acting_tick(0.3, 1.0 / 20_000.0, 5), 1200);
    let (compared, _, dv) = same_run(&text, 3_590, u64::MAX);
    assert!(compared >= 3_590, "{compared}");
    for (d, s) in dv[0].iter().zip(&dv[1]) {
        assert!(
            (d - s).abs() < 0.01 * s,
            "dV vscd {d:.3} V, vsc sim {s:.3} V"
        );
    }
}

/// After a setpoint change everything follows it: a scenario's `vo_ref_v`
/// event is the remote set of the same key, redesign included (section 4's
/// procedure for the new Vo_ref: the plant gain `V1 / (2 Vo_ref Co)` moves
/// with it). The design the event carries is, to the bit, the one the
/// daemon's `params/set` makes; the simulated bus settles at the new
/// setpoint with it; and an event whose design would trip on the full-load
/// disconnection is refused by the validation with the reason the daemon
/// refuses the set with.
#[test]
fn a_vo_ref_event_is_redesigned_as_the_remote_set_is() {
    let text = CONFIG.replace(
        "events = [\n",
        "events = [\n    { t_s = 0.1, action = \"vo_ref_v\", value = 420.0 },\n",
    );
    let cfg = vsc_config::parse_str(&text, "sim-equality").expect("valid");
    let events = &cfg.scenario.as_ref().expect("scenario").events;
    let vsc_config::Action::VoRefV(v, design) = events[0].action else {
        panic!("{:?}", events[0]);
    };
    assert_eq!(v, 420.0);

    let mut s = settings(&text);
    s.file.remote.allow_set = true;
    let (next, update) = vscd::params::ParamsCore::new(&s.file)
        .prepare(br#"{"vo_ref_v": 420}"#)
        .expect("the set is accepted");
    // Debug prints each f64 exactly (shortest round trip), NaN (the
    // improved scheme's unused xi) included, which `==` would refuse.
    let exact = |d: &vsc_control::DcBusDesign| format!("{d:?}");
    assert_eq!(
        update.design.as_ref().map(exact),
        Some(exact(&design)),
        "the daemon's redesign"
    );
    assert_eq!(exact(next.design()), exact(&design));
    assert_eq!(design.plant.vo_ref, 420.0);
    // Same targets (%I3 and phase margin), new plant gain: new gains.
    assert!((design.phase_margin_deg - cfg.design.phase_margin_deg).abs() < 1e-12);
    assert!(
        design.kp != cfg.design.kp,
        "{} {}",
        design.kp,
        cfg.design.kp
    );
    assert!(
        (next.report().i3_percent() - cfg.report.i3_percent()).abs() < 1e-6,
        "%I3 {} for {}",
        next.report().i3_percent(),
        cfg.report.i3_percent()
    );

    // The run: Vo_ref slews to 420 V, the load steps are measured there.
    let (report, w) = vsc_sim::run(&cfg).expect("vsc sim runs");
    assert!(report.faults.is_empty(), "{:?}", report.faults);
    assert!(
        (report.vo_mean_v - 420.0).abs() < 0.5,
        "mean v_o {:.3} V under load",
        report.vo_mean_v
    );
    assert!(w.ticks.last().is_some_and(|r| r.vo_ref == 420.0));
    let connect = report.connect.expect("connect measured");
    assert!(connect.settling_s.is_some(), "{connect:?} against 420 V");

    // A setpoint whose design trips: refused by `vsc sim`'s validation as
    // the daemon refuses the set. At 470 V the redesigned loop's overshoot
    // after the full-load disconnection (160 ohm at 470 V: 1381 W) passes
    // the 480 V trip.
    let bad = text.replace("value = 420.0", "value = 470.0");
    let e = vsc_config::parse_str(&bad, "bad").expect_err("refused");
    let msg = e.to_string();
    let mut s = settings(&text);
    s.file.remote.allow_set = true;
    s.file.remote.vo_ref_max_v = 475.0;
    let daemon = vscd::params::ParamsCore::new(&s.file)
        .prepare(br#"{"vo_ref_v": 470}"#)
        .expect_err("the daemon refuses the set");
    assert!(
        msg.contains("scenario.events[0].value")
            && msg.contains("470")
            && msg.contains("full-load disconnection")
            && msg.contains("protect.vo_max_v = 480.0"),
        "{msg}"
    );
    assert!(daemon.contains("not feasible"), "{daemon}");
    assert_eq!(
        msg.rsplit(": ").next(),
        daemon.rsplit(": ").next(),
        "same reason: {msg} / {daemon}"
    );
}
