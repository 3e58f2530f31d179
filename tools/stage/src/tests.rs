//! Unit tests of the stage: regulation in closed loop with an [`OuterLoop`]
//! on the averaged converter of design example 2, the watchdog's exact
//! timing, the overcurrent trip on its tick, E2E refusal, the trip-clearing
//! rule, and the parameter checks.

extern crate std;

use std::vec::Vec;

use super::*;
use vsc_control::controller::{CurrentLoopParams, PllParams};
use vsc_control::{DcBusDesign, DcBusPlant, OuterLoop, OuterParams, Scheme, TAU};
use vsc_proto::{Reference, StageReport};

use vsc_control::testing::{AveragedRig as Rig, CO, FS, LS, R_LOAD, RS, TS, V1, VO};
const BASE: CanBase = CanBase::DEFAULT;

/// Design example 2 (improved, beta = 5.8284, w_n = 2 pi 12.93), eqs. 22/27.
fn ex2() -> DcBusDesign {
    let (beta, wn) = (5.8284f64, TAU * 12.93);
    let tf = 1.0 / (beta.sqrt() * wn);
    DcBusDesign {
        scheme: Scheme::Improved,
        plant: DcBusPlant {
            v1_peak: V1,
            vo_ref: VO,
            co: CO,
            grid_freq_hz: 50.0,
        },
        phase_margin_deg: 45.0,
        beta,
        xi: f64::NAN,
        omega_n: wn,
        kp: 1.0 / (beta.sqrt() * tf) * 2.0 * VO * CO / V1,
        ti: beta * tf,
        tf,
        notch_q: f64::NAN,
    }
}

fn inner() -> InnerParams {
    InnerParams {
        f_sample_hz: FS,
        retune_divider: 5,
        current: CurrentLoopParams {
            ls_h: LS,
            rs_ohm: RS,
            bandwidth_hz: 1000.0,
            grid_freq_hz: 50.0,
            harmonics: [false; 3],
            feedforward: true,
        },
        pll: PllParams {
            grid_freq_hz: 50.0,
            v1_nominal: V1,
        },
    }
}

fn stage(divider: u32) -> Stage {
    Stage::new(&StageParams::new(inner(), divider)).expect("valid stage")
}

fn outer(divider: u32) -> OuterLoop {
    OuterLoop::new(&OuterParams {
        ts_s: TS * f64::from(divider),
        dc_bus: ex2(),
        vo_ref_v: VO,
        q_ref_var: 0.0,
        ip_limit_a: 15.0,
        v1_nominal: V1,
    })
    .expect("valid outer loop")
}

/// The daemon's side, in miniature: answers each report with the outer
/// loop's references, enabling once the stage's PLL is locked.
struct Daemon {
    outer: OuterLoop,
    counter: Counter,
    enable: bool,
    /// Enabling allowed (false during the PLL warm-up).
    allow: bool,
    reports: Vec<StageReport>,
}

impl Daemon {
    fn new(divider: u32) -> Daemon {
        Daemon {
            outer: outer(divider),
            counter: Counter::ZERO,
            enable: false,
            allow: false,
            reports: Vec::new(),
        }
    }

    fn answer(&mut self, f: &Frame) -> Frame {
        let Ok(Message::StageReport(r)) = decode(f, BASE) else {
            panic!("not a StageReport: {f:?}");
        };
        self.reports.push(r);
        self.outer.apply_pending();
        if self.allow && r.pll_locked && !r.stage_fault && !r.ref_timeout {
            self.enable = true;
        }
        let refs = if self.enable {
            self.outer.step(r.v_o, r.v1)
        } else {
            self.outer.hold_reset();
            CurrentRefs::default()
        };
        let c = Counter::new(f.counter()).expect("valid counter");
        reference(&mut self.counter, c, refs.ip_ref, refs.iq_ref, self.enable)
    }
}

fn reference(counter: &mut Counter, answers: Counter, ip: f64, iq: f64, enable: bool) -> Frame {
    let msg = Reference {
        report_counter: answers,
        ip_ref: ip,
        iq_ref: iq,
        enable,
    };
    let f = encode(&msg, *counter, BASE).frame;
    *counter = counter.next();
    f
}

/// Runs the stage against the rig for `run_s` after a 100 ms PLL warm-up
/// (plant frozen at 400 V, no current); returns the mean v_o of the last
/// `window_s` and the fundamental i_s projected on cos / -sin of the grid.
fn closed_loop(divider: u32, run_s: f64, window_s: f64) -> (f64, f64, f64, Stage) {
    let mut st = stage(divider);
    let mut d = Daemon::new(divider);
    let phase0 = 0.7;
    let mut rig = Rig::new(phase0);
    for _ in 0..2000 {
        let out = st.tick(&rig.samples());
        assert!(!out.duty.enable, "PWM off while disabled");
        if let Some(f) = out.report {
            let r = d.answer(&f);
            st.on_frame(&r);
        }
        rig.t += TS;
    }
    assert!(st.inner().pll().locked(), "PLL locked within 100 ms");
    d.allow = true;
    // The first tick after the warm-up reports (2000 is a multiple of the
    // divider); its Reference enables from the next tick.
    let out = st.tick(&rig.samples());
    assert!(!out.duty.enable);
    let r = d.answer(&out.report.expect("report tick"));
    st.on_frame(&r);
    let mut m_prev = 0.0;
    rig.advance(0.0);
    let n = (run_s * FS) as usize;
    let n_win = (window_s * FS) as usize;
    let (mut vo_sum, mut sc, mut ss) = (0.0, 0.0, 0.0);
    for k in 0..n {
        let s = rig.samples();
        let out = st.tick(&s);
        assert!(out.duty.enable && out.duty.m.abs() <= 1.0, "tick {k}");
        if let Some(f) = out.report {
            let r = d.answer(&f);
            st.on_frame(&r);
        }
        if k >= n - n_win {
            let th = TAU * 50.0 * rig.t + phase0;
            vo_sum += s.v_o;
            sc += s.i_s * th.cos();
            ss += s.i_s * th.sin();
        }
        rig.advance(m_prev);
        m_prev = out.duty.m;
    }
    let w = n_win as f64;
    (vo_sum / w, 2.0 * sc / w, -2.0 * ss / w, st)
}

#[test]
fn regulates_the_bus_at_960_w_with_an_outer_loop_at_4_and_2_khz() {
    for divider in [5, 10] {
        let (vo, ip, iq, st) = closed_loop(divider, 1.5, 0.2);
        let p = V1 * ip / 2.0;
        let phase = iq.atan2(ip).to_degrees();
        std::eprintln!(
            "divider {divider}: v_o mean {vo:.3} V, i_p {ip:.3} A, i_q {iq:.4} A, \
             phase {phase:.3} deg, P {p:.0} W"
        );
        assert!((vo - VO).abs() < 0.005 * VO, "v_o mean {vo}");
        assert!(phase.abs() < 2.0, "phase {phase} deg");
        let p_load = VO * VO / R_LOAD;
        let p_cu = RS * ip * ip / 2.0;
        assert!((p - p_load - p_cu).abs() < 0.02 * p_load, "P = {p} W");
        let c = st.counters();
        let ticks = 2000 + 1 + 30_000;
        assert_eq!(c.ticks, ticks);
        assert_eq!(c.reports, ticks.div_ceil(u64::from(divider)));
        assert_eq!((c.refs_ok, c.refs_bad, c.refs_stale), (c.reports, 0, 0));
        assert_eq!((c.watchdog_expiries, c.overcurrent_trips), (0, 0));
    }
}

/// A steady sample (the loops run on it; nothing trips).
const STEADY: Samples = Samples {
    v_s: 100.0,
    i_s: 1.0,
    v_o: VO,
};

/// Ticks `n` times on `s`, answering each report with `enable`.
fn run_answered(st: &mut Stage, n: u32, s: &Samples, ctr: &mut Counter, enable: bool) {
    for _ in 0..n {
        if let Some(f) = st.tick(s).report {
            let c = Counter::new(f.counter()).expect("counter");
            st.on_frame(&reference(ctr, c, 2.0, 0.0, enable));
        }
    }
}

#[test]
fn watchdog_turns_pwm_off_exactly_ref_timeout_ticks_after_the_last_reference() {
    let mut st = stage(5);
    let mut ctr = Counter::ZERO;
    run_answered(&mut st, 50, &STEADY, &mut ctr, true);
    assert!(st.pwm_active());
    // Stop answering: the last Reference came after tick 46 (a report tick).
    let timeout = 20;
    let mut off_at = None;
    for k in 1..=30u32 {
        let out = st.tick(&STEADY);
        if !out.duty.enable && off_at.is_none() {
            off_at = Some(k + 4);
        }
        if let Some(f) = out.report {
            let r = decode(&f, BASE);
            if let Ok(Message::StageReport(r)) = r {
                assert_eq!(r.ref_timeout, k + 4 >= timeout, "tick {k}");
                assert_eq!(r.pwm_active, k + 4 < timeout);
                assert!(!r.stage_fault);
            }
        }
    }
    // Ticks counted from the last Reference (received after tick 50's
    // report at tick 46, four ticks before the loop started).
    assert_eq!(
        off_at,
        Some(timeout),
        "first PWM-off tick after the last Reference"
    );
    assert!(st.ref_timeout());
    let c = st.counters();
    assert_eq!(c.watchdog_expiries, 1);
    let status = st.status();
    assert_eq!(status.state, StageState::Fault);
    assert_eq!(status.faults, Faults::PWM_WATCHDOG);

    // enable = true during the trip only feeds the watchdog.
    run_answered(&mut st, 10, &STEADY, &mut ctr, true);
    assert!(!st.pwm_active() && st.ref_timeout());
    // Reports at ticks 81 and 86; four ticks since.
    assert_eq!(st.ticks_since_reference(), 4);
    // enable = false clears it (once |i_s| has been under the trip for
    // 25 ms: 500 ticks, counted from the start here); PWM stays off until
    // enable = true again.
    run_answered(&mut st, 420, &STEADY, &mut ctr, false);
    assert!(!st.ref_timeout() && !st.pwm_active());
    assert_eq!(st.counters().trips_cleared, 1);
    assert_eq!(st.status().state, StageState::Standby);
    run_answered(&mut st, 6, &STEADY, &mut ctr, true);
    assert!(st.pwm_active());
    assert_eq!(st.counters().watchdog_expiries, 1);
}

#[test]
fn no_watchdog_before_the_first_reference_and_elapse_counts_waits() {
    let mut st = stage(5);
    for _ in 0..100 {
        assert!(!st.tick(&STEADY).duty.enable);
    }
    assert!(!st.ref_timeout(), "not armed before the first Reference");
    st.elapse_watchdog(1000);
    assert!(!st.ref_timeout());
    let mut ctr = Counter::ZERO;
    run_answered(&mut st, 10, &STEADY, &mut ctr, true);
    assert!(st.pwm_active());
    // 4 ticks since the last Reference (reports at ticks 101 and 106), a
    // lockstep wait of 11 ticks, then the 5th tick run makes 20: fires.
    assert_eq!(st.ticks_since_reference(), 4);
    st.elapse_watchdog(11);
    assert!(!st.ref_timeout());
    for k in 1..=5 {
        let out = st.tick(&STEADY);
        assert_eq!(out.duty.enable, k < 5, "tick {k}");
    }
    assert!(st.ref_timeout());
}

#[test]
fn overcurrent_turns_pwm_off_on_that_very_tick_and_latches() {
    let mut st = stage(5);
    let mut ctr = Counter::ZERO;
    run_answered(&mut st, 20, &STEADY, &mut ctr, true);
    assert!(st.pwm_active());
    let hot = Samples {
        i_s: -25.5,
        ..STEADY
    };
    // Tick 21 is a report tick: the report shows the trip and the peak.
    let out = st.tick(&hot);
    assert_eq!(out.duty, Duty::OFF);
    let Some(f) = out.report else {
        panic!("tick 21 reports")
    };
    let Ok(Message::StageReport(r)) = decode(&f, BASE) else {
        panic!("report decodes")
    };
    assert!(r.stage_fault && !r.pwm_active && !r.ref_timeout);
    assert!((r.is_peak - 25.5).abs() < 0.051, "is_peak {}", r.is_peak);
    assert_eq!(st.status().faults, Faults::OVERCURRENT);
    assert_eq!(st.status().state, StageState::Fault);
    assert_eq!(st.counters().overcurrent_trips, 1);
    let c = Counter::new(f.counter()).expect("counter");
    // enable = false while the current is still above the trip: stays.
    st.on_frame(&reference(&mut ctr, c, 0.0, 0.0, false));
    assert!(st.overcurrent());
    // Current back below the trip, references with enable: stays.
    run_answered(&mut st, 10, &STEADY, &mut ctr, true);
    assert!(st.overcurrent() && !st.pwm_active());
    // enable = false, the current under the trip for less than the 25 ms
    // clear time (15 ticks): stays.
    run_answered(&mut st, 5, &STEADY, &mut ctr, false);
    assert!(st.overcurrent());
    // ... and for 25 ms (500 ticks): cleared, then re-enabled.
    run_answered(&mut st, 500, &STEADY, &mut ctr, false);
    assert!(!st.overcurrent());
    assert_eq!(st.counters().trips_cleared, 1);
    run_answered(&mut st, 6, &STEADY, &mut ctr, true);
    assert!(st.pwm_active());
    // Exactly at the trip level does not trip; a NaN current does.
    assert!(
        st.tick(&Samples {
            i_s: 25.0,
            ..STEADY
        })
        .duty
        .enable
    );
    assert!(
        !st.tick(&Samples {
            i_s: f64::NAN,
            ..STEADY
        })
        .duty
        .enable
    );
    assert!(st.overcurrent());
    assert_eq!(st.counters().overcurrent_trips, 2);
    assert_eq!(st.counters().bad_samples, 1);
}

#[test]
fn a_reference_with_a_bad_crc_is_refused_and_counted() {
    let mut st = stage(5);
    let out = st.tick(&STEADY);
    let c = Counter::new(out.report.expect("first tick reports").counter()).expect("counter");
    let mut ctr = Counter::ZERO;
    let mut f = reference(&mut ctr, c, 3.0, 1.0, true);
    f.data[0] ^= 0x01;
    st.on_frame(&f);
    let k = st.counters();
    assert_eq!((k.refs_ok, k.refs_bad), (0, 1));
    assert_eq!(st.refs(), CurrentRefs::default());
    assert_eq!(st.status().duty_rx_errors, 1);
    for _ in 0..4 {
        assert!(!st.tick(&STEADY).duty.enable, "not enabled by a bad frame");
    }
    // A Reference under another message's id fails its CRC too.
    let mut g = reference(&mut ctr, c, 3.0, 1.0, true);
    g.id = BASE.id(MsgKind::Duty);
    st.on_frame(&g);
    assert_eq!(st.counters().refs_bad, 1, "other ids are not References");
    // The good one, answering a report that is not the last: used, stale.
    let out = st.tick(&STEADY);
    assert!(out.report.is_some());
    st.on_frame(&reference(&mut ctr, c, 3.0, 1.0, true));
    let k = st.counters();
    assert_eq!((k.refs_ok, k.refs_bad, k.refs_stale), (1, 1, 1));
    assert_eq!(
        st.refs(),
        CurrentRefs {
            ip_ref: 3.0,
            iq_ref: 1.0
        }
    );
    assert!(st.tick(&STEADY).duty.enable);
    // A repeated alive counter is refused.
    let mut same = ctr;
    let r1 = reference(&mut same, c, 1.0, 0.0, true);
    st.on_frame(&r1);
    st.on_frame(&r1);
    assert_eq!(st.counters().refs_bad, 2);
    assert_eq!(st.refs().ip_ref, 1.0);
}

#[test]
fn reports_every_divider_ticks_with_the_peak_current_since_the_last() {
    let mut st = stage(4);
    let currents = [1.0, -3.0, 2.0, 0.5, 0.25, -0.75, 0.0, 0.0, 4.0];
    let mut got = Vec::new();
    for (k, &i) in currents.iter().enumerate() {
        let out = st.tick(&Samples { i_s: i, ..STEADY });
        if let Some(f) = out.report {
            let Ok(Message::StageReport(r)) = decode(&f, BASE) else {
                panic!("decodes")
            };
            got.push((k, f.counter(), r.is_peak, r.v_o));
        }
    }
    // Ticks 0, 4, 8 (the first tick reports); peaks over (..0], (0..4], (4..8].
    assert_eq!(got.len(), 3);
    let want = [(0, 0, 1.0), (4, 1, 3.0), (8, 2, 4.0)];
    for ((k, c, pk, vo), (wk, wc, wpk)) in got.iter().zip(want) {
        assert_eq!((*k, *c), (wk, wc));
        assert!((pk - wpk).abs() < 1e-9, "peak {pk} want {wpk}");
        assert!((vo - VO).abs() < 0.011);
    }
    assert_eq!(st.last_report_counter(), Counter::new(2));
}

#[test]
fn parameters_are_checked_by_name() {
    type Case = (fn(&mut StageParams), &'static str);
    let cases: [Case; 6] = [
        (|p| p.report_divider = 0, "report_divider"),
        (|p| p.report_divider = 1001, "report_divider"),
        (|p| p.ref_timeout_ticks = 0, "ref_timeout_ticks"),
        (|p| p.i_trip_a = f64::NAN, "i_trip_a"),
        (|p| p.i_trip_a = 0.0, "i_trip_a"),
        (|p| p.inner.f_sample_hz = 10.0, "f_sample_hz"),
    ];
    for (f, want) in cases {
        let mut p = StageParams::new(inner(), 5);
        f(&mut p);
        match Stage::new(&p) {
            Err(StageError::OutOfRange { name, .. }) => assert_eq!(name, want),
            Err(StageError::Inner(ControlError::OutOfRange { name, .. })) => {
                assert_eq!(name, want)
            }
            other => panic!("{want}: {other:?}"),
        }
    }
    let p = StageParams::new(inner(), 10);
    assert_eq!((p.ref_timeout_ticks, p.inner.retune_divider), (20, 10));
    assert_eq!(p.trip_clear_ticks, 500);
    assert!(Stage::new(&p).is_ok());
    // A watchdog time in seconds, rounded to ticks of 50 us.
    let w = |s: f64| p.with_ref_timeout_s(s).map(|q| q.ref_timeout_ticks);
    assert_eq!(w(1e-3), Ok(20));
    assert_eq!(w(0.05), Ok(1000));
    assert_eq!(w(26e-6), Ok(1));
    assert_eq!(w(50.0), Ok(1_000_000));
    for bad in [0.0, 24e-6, -1.0, 51.0, f64::NAN, f64::INFINITY] {
        match w(bad) {
            Err(StageError::OutOfRange { name, .. }) => assert_eq!(name, "ref_timeout_s"),
            other => panic!("{bad}: {other:?}"),
        }
    }
    let mut q = p;
    q.trip_clear_ticks = 0;
    assert!(Stage::new(&q).is_err());
}

#[test]
fn heartbeat_frames_and_the_daemon_status_are_kept() {
    let mut st = stage(5);
    assert_eq!(st.daemon_state(), None);
    let ds = vsc_proto::DaemonStatus {
        state: DaemonState::WaitGrid,
        ..vsc_proto::DaemonStatus::default()
    };
    st.on_frame(&encode(&ds, Counter::ZERO, BASE).frame);
    assert_eq!(st.daemon_state(), Some(DaemonState::WaitGrid));
    // A corrupted one is not taken.
    let mut bad = encode(
        &vsc_proto::DaemonStatus {
            state: DaemonState::Running,
            ..ds
        },
        Counter::new(1).expect("1"),
        BASE,
    )
    .frame;
    bad.data[0] ^= 0x80;
    st.on_frame(&bad);
    assert_eq!(st.daemon_state(), Some(DaemonState::WaitGrid));
    assert_eq!(st.counters().daemon_status, 1);
    // Heartbeats: the status, with their own alive counter.
    for want in 0..3u8 {
        let f = st.status_frame();
        assert_eq!(f.id, BASE.id(MsgKind::StageStatus));
        assert_eq!(f.counter(), want);
        assert_eq!(decode(&f, BASE), Ok(Message::StageStatus(st.status())));
    }
    assert_eq!(st.status().state, StageState::Standby);
    // Frames of other kinds change nothing.
    let before = st.counters();
    st.on_frame(&encode(&vsc_proto::Duty::default(), Counter::ZERO, BASE).frame);
    assert_eq!(st.counters(), before);
}

#[test]
fn a_persistent_ac_short_stays_latched_through_its_zero_crossings() {
    // A bridge short driven by the grid: 40 A peak at 50 Hz, under the
    // 25 A trip for about a third of each half cycle. The daemon, in Fault,
    // answers every report with enable = false. The latch must hold for
    // the whole 0.2 s (one trip, no clear), then clear once the current has
    // stayed under the trip for 25 ms.
    let mut st = stage(10);
    let mut ctr = Counter::ZERO;
    run_answered(&mut st, 40, &STEADY, &mut ctr, true);
    assert!(st.pwm_active());
    let mut reports_with_fault = 0;
    for k in 0..4000u32 {
        let t = f64::from(k) * TS;
        let s = Samples {
            i_s: 40.0 * (TAU * 50.0 * t + 1.0).sin(),
            ..STEADY
        };
        let out = st.tick(&s);
        assert!(!out.duty.enable, "PWM on under the short at tick {k}");
        if let Some(f) = out.report {
            let Ok(Message::StageReport(r)) = decode(&f, BASE) else {
                panic!("report decodes")
            };
            assert!(r.stage_fault, "stage_fault dropped at tick {k}");
            reports_with_fault += 1;
            let c = Counter::new(f.counter()).expect("counter");
            st.on_frame(&reference(&mut ctr, c, 0.0, 0.0, false));
        }
    }
    assert_eq!(reports_with_fault, 400);
    let c = st.counters();
    assert_eq!((c.overcurrent_trips, c.trips_cleared), (1, 0), "{c:?}");
    // The short is gone: 25 ms (500 ticks) later a disabled Reference clears.
    run_answered(&mut st, 490, &STEADY, &mut ctr, false);
    assert!(st.overcurrent(), "cleared before 25 ms under the trip");
    run_answered(&mut st, 20, &STEADY, &mut ctr, false);
    assert!(!st.overcurrent());
    assert_eq!(st.counters().trips_cleared, 1);
}
