//! Every fault we inject, in lockstep over the in-process bus (the
//! `common` harness: the daemon's real RT loop against the emulated stage
//! on design example 2 with the 960 W load, the fault from 0.6 s, after the
//! start-up ramp). For each: the daemon reaches the expected state within a
//! stated bound, latches the right fault bits, never sends enabled PWM after
//! the trip, and the plant's true v_o never exceeded the configured limit.
//!
//! Bounds are in plant time (samples) for what the daemon sees in the
//! samples, and in wall time for the CAN timeout (the only wall-clock
//! protection; lockstep plant time stops when the frames do).

mod common;

use common::{ImpairAction, Lockstep, Observed, inject, settings, stage};
use vsc_bus::impair::ImpairControl;
use vsc_proto::{DaemonState, EmuCommand, EmuFault, Faults};

/// Sampling period [s].
const TS: f64 = 50e-6;
/// The fault starts at this plant time [s] (sample 12 000).
const FAULT_AT_S: f64 = 0.6;
const FAULT_SAMPLE: u64 = 12_000;
/// Overvoltage trip of the default configuration (1.2 x 400 V).
const VO_MAX_V: f64 = 480.0;
/// The CAN timeout of these runs [ns]: well above this box's stalls.
const CAN_TIMEOUT_NS: u64 = 200_000_000;

fn run(fault: EmuCommand, duration_s: f64) -> Observed {
    base(duration_s).at(FAULT_AT_S, fault).run()
}

fn base(duration_s: f64) -> Lockstep {
    let mut l = Lockstep::new(settings(None), duration_s).at(0.3, stage(true));
    l.can_timeout_ns = CAN_TIMEOUT_NS;
    l
}

/// The common assertions; returns the trip's delay after the fault [s] of
/// plant time.
fn tripped(o: &Observed, expected: Faults, within_s: f64) -> f64 {
    let d = tripped_on_one_of(o, expected, within_s);
    assert_eq!(o.trip_faults(), expected, "events {:?}", o.events);
    d
}

/// As [`tripped`], where the first trip may latch any non-empty subset of
/// `allowed` (a fault that more than one protection can catch first).
fn tripped_on_one_of(o: &Observed, allowed: Faults, within_s: f64) -> f64 {
    let seq = o
        .trip_sample()
        .unwrap_or_else(|| panic!("no trip; events {:?}", o.events));
    let got = o.trip_faults();
    assert!(
        !got.is_empty() && allowed.contains(got),
        "tripped on {:?}, expected one of {:?}; events {:?}",
        got.names().collect::<Vec<_>>(),
        allowed.names().collect::<Vec<_>>(),
        o.events
    );
    let delay = (seq as f64 - FAULT_SAMPLE as f64) * TS;
    assert!(
        (0.0..=within_s).contains(&delay),
        "tripped {delay:.4} s after the fault, bound {within_s} s"
    );
    assert_eq!(o.final_state(), DaemonState::Fault, "latched to the end");
    assert!(o.outcome.latched_at_stop.contains(got));
    // Every Duty the stage got after the trip was stamped (the trip tick's
    // own Duty included) has PWM off.
    assert_eq!(o.enabled_after_trip_time(), 0, "enabled PWM after the trip");
    assert!(
        o.plant_max_vo <= VO_MAX_V,
        "plant v_o reached {:.1} V",
        o.plant_max_vo
    );
    eprintln!(
        "{:?}: trip after {:.2} ms, plant max v_o {:.1} V, max |i_s| {:.2} A, wall {:.2} s",
        got.names().collect::<Vec<_>>(),
        delay * 1e3,
        o.plant_max_vo,
        o.plant_max_is,
        o.wall.as_secs_f64()
    );
    delay
}

fn rode_through(o: &Observed) {
    assert!(o.first_trip().is_none(), "tripped: {:?}", o.events);
    assert_eq!(o.final_state(), DaemonState::Running);
    let (lo, hi) = o.vo_range(FAULT_SAMPLE);
    assert!(lo > 360.0 && hi < 440.0, "v_o {lo:.1} .. {hi:.1} V");
    assert!(o.plant_max_vo <= VO_MAX_V);
}

#[test]
fn a_bridge_short_trips_overcurrent_on_the_tick_that_shows_it() {
    let o = run(inject(true, EmuFault::ShortCircuit, 0), 0.8);
    tripped(&o, Faults::OVERCURRENT, 0.002);
    // The same tick: the first recorded sample above 25 A is the trip's.
    let first = o
        .records
        .iter()
        .find(|r| r.i_s.abs() > 25.0)
        .expect("a sample above the trip");
    assert_eq!(Some(first.seq), o.trip_sample());
    assert_eq!(first.m, 0.0, "that tick's duty already has PWM off");
}

#[test]
fn a_stage_trip_is_latched_as_a_stage_fault() {
    let o = run(inject(true, EmuFault::OvervoltageTrip, 0), 0.8);
    tripped(&o, Faults::STAGE_FAULT, 0.0001);
}

#[test]
fn overvoltage_trips_at_the_threshold_and_the_bus_stops_there() {
    // Disconnecting 960 W overshoots about 23 V (Table 2); with the trip at
    // 410 V it must trip, on the first sample above 410 V.
    let mut s = settings(None);
    s.file.protect.vo_max_v = 410.0;
    let mut l = Lockstep::new(s, 1.0)
        .at(0.3, stage(true))
        .at(FAULT_AT_S, stage(false));
    l.can_timeout_ns = CAN_TIMEOUT_NS;
    let o = l.run();
    let seq = o.trip_sample().expect("tripped");
    assert_eq!(o.trip_faults(), Faults::OVERVOLTAGE);
    let first = o
        .records
        .iter()
        .find(|r| r.v_o > 410.0)
        .expect("above 410 V");
    assert_eq!(first.seq, seq);
    assert!(((seq - FAULT_SAMPLE) as f64 * TS) < 0.05);
    assert_eq!(o.enabled_after(seq), 0);
    // PWM off at no load: the diodes cannot charge a bus above the grid
    // peak, so it stays within one sample's rise of the threshold.
    assert!(o.plant_max_vo < 410.5, "plant v_o {:.2} V", o.plant_max_vo);
}

#[test]
fn a_frozen_grid_voltage_sensor_is_a_sensor_fault() {
    let o = run(inject(true, EmuFault::StuckSensor, 0), 0.8);
    tripped(&o, Faults::SENSOR_FAULT, 0.021);
}

#[test]
fn a_frozen_current_sensor_is_a_sensor_fault_before_the_loop_winds_up() {
    // Blind, the current loop winds up: without the 2 ms current window the
    // bus collapsed to the undervoltage trip 6.4 ms after the fault and the
    // inductor then dumped its energy into it (489.5 V).
    let o = run(inject(true, EmuFault::StuckSensor, 1), 0.8);
    tripped(&o, Faults::SENSOR_FAULT, 0.0021);
}

#[test]
fn a_frozen_bus_voltage_sensor_is_a_sensor_fault() {
    let o = run(inject(true, EmuFault::StuckSensor, 2), 0.8);
    tripped(&o, Faults::SENSOR_FAULT, 0.021);
}

#[test]
fn a_deep_sag_rides_through_for_its_time_then_trips_the_grid_window() {
    let sag = EmuCommand {
        grid_sag: 0.5,
        ..stage(true)
    };
    let o = run(sag, 2.0);
    // ride_through_s = 1 s below 0.85 pu, plus the PLL's amplitude settling.
    let d = tripped(&o, Faults::GRID_FAULT, 1.05);
    assert!(d >= 1.0, "tripped after {d:.3} s, before the ride-through");
}

#[test]
fn a_swell_above_the_window_trips_after_the_ride_through() {
    let swell = EmuCommand {
        grid_sag: -0.2,
        ..stage(true)
    };
    let o = run(swell, 2.0);
    let d = tripped(&o, Faults::GRID_FAULT, 1.05);
    assert!(d >= 1.0, "tripped after {d:.3} s");
}

#[test]
fn a_frequency_step_out_of_the_window_trips_and_one_inside_does_not() {
    let out = EmuCommand {
        freq_step: 4.0,
        ..stage(true)
    };
    let o = run(out, 2.0);
    let d = tripped(&o, Faults::GRID_FAULT, 1.05);
    assert!(d >= 1.0, "tripped after {d:.3} s");
    let inside = EmuCommand {
        freq_step: 2.0,
        ..stage(true)
    };
    rode_through(&run(inside, 1.2));
}

#[test]
fn a_load_open_circuit_is_ridden_through() {
    // The whole 960 W lost at once: the paper's disconnection step.
    rode_through(&run(stage(false), 1.2));
}

#[test]
fn a_30_percent_sag_of_500_ms_is_ridden_through() {
    let o = base(1.5)
        .at(
            FAULT_AT_S,
            EmuCommand {
                grid_sag: 0.3,
                ..stage(true)
            },
        )
        .at(FAULT_AT_S + 0.5, stage(true))
        .run();
    rode_through(&o);
}

#[test]
fn a_crc_corruption_rate_above_the_limit_trips_and_one_below_does_not() {
    // 5 % corrupted: the 21st error within 2000 samples trips (about 21 ms).
    let ctl = ImpairControl::new();
    let mut l = base(1.0);
    l.stage_impair = Some(ctl);
    l.impair_at = vec![(FAULT_SAMPLE, ImpairAction::StageCorruptPpm(50_000))];
    let o = l.run();
    tripped(&o, Faults::E2E_ERRORS, 0.06);
    // 0.5 %: 10 per window on average, half the limit.
    let mut l = base(1.2);
    l.stage_impair = Some(ImpairControl::new());
    l.impair_at = vec![(FAULT_SAMPLE, ImpairAction::StageCorruptPpm(5_000))];
    rode_through(&l.run());
}

#[test]
fn dropped_duty_frames_are_ridden_through() {
    // 1 % of the daemon's Duty frames lost: the stage holds its last duty.
    let mut l = base(1.2);
    l.daemon_impair = Some(ImpairControl::new());
    l.impair_at = vec![(FAULT_SAMPLE, ImpairAction::DaemonDropPpm(10_000))];
    let o = l.run();
    rode_through(&o);
    assert!(o.emu.unanswered_periods > 50, "{:?}", o.emu);
}

#[test]
fn a_frozen_stage_trips_the_can_timeout_within_its_time() {
    // The stage's transmissions stop (frozen bus) for 0.5 s of wall time.
    let ctl = ImpairControl::new();
    let mut l = base(0.8);
    l.stage_impair = Some(ctl);
    l.impair_at = vec![(
        FAULT_SAMPLE,
        ImpairAction::FreezeStageFor(std::time::Duration::from_millis(500)),
    )];
    l.answer_wait_ns = Some(25_000_000);
    let o = l.run();
    let ev = o
        .first_trip()
        .unwrap_or_else(|| panic!("no trip: {:?}\n{:?}", o.emu, o.events));
    assert_eq!(ev.transition.cause.faults(), Faults::CAN_TIMEOUT);
    // Wall time from the last sample before the freeze to the trip.
    let last = o
        .records
        .iter()
        .rev()
        .find(|r| r.seq < FAULT_SAMPLE)
        .expect("samples before the freeze");
    let took_ns = ev.t_ns - last.t_ns;
    eprintln!(
        "frozen stage: CAN timeout trip {:.1} ms after the last sample",
        took_ns as f64 * 1e-6
    );
    assert!(
        (CAN_TIMEOUT_NS..CAN_TIMEOUT_NS + 50_000_000).contains(&took_ns),
        "{took_ns} ns"
    );
    assert_eq!(o.final_state(), DaemonState::Fault);
    assert_eq!(o.enabled_after_trip_time(), 0);
    assert!(o.plant_max_vo <= VO_MAX_V);
}

#[test]
fn delayed_samples_beyond_the_can_timeout_trip_it() {
    // Every Samples frame held 300 ms (> the 200 ms timeout) from 0.6 s.
    let mut l = base(0.62);
    l.stage_impair = Some(ImpairControl::new());
    l.impair_at = vec![(FAULT_SAMPLE, ImpairAction::StageDelayNs(300_000_000))];
    let o = l.run();
    let ev = o.first_trip().expect("tripped");
    assert_eq!(ev.transition.cause.faults(), Faults::CAN_TIMEOUT);
    assert_eq!(o.final_state(), DaemonState::Fault);
    assert_eq!(o.enabled_after_trip_time(), 0);
}

#[test]
fn a_stage_bus_off_trips_the_daemon_and_the_stage_watchdog_stops_its_pwm() {
    // The stage stays off the bus for 300 ms of plant time: it withholds
    // its frames (no waiting in lockstep), so it never gets the daemon's
    // PWM-off answer and holds its last duty until its own PWM watchdog
    // (1 ms, vsc-emu's default) gates the PWM. That watchdog is what bounds
    // the bus voltage meanwhile (with 10 ms the held duty pumps the bus to
    // 681 V: a stage's watchdog must be short).
    let mut l = base(1.2);
    l.pwm_timeout_ns = 1_000_000;
    l.events.push(vsc_emu::sequence::SeqEvent {
        t_s: FAULT_AT_S,
        command: inject(true, EmuFault::BusOff, 300),
    });
    let o = l.run();
    let ev = o.first_trip().expect("tripped");
    assert!(
        ev.transition.cause.faults().contains(Faults::CAN_TIMEOUT)
            || ev.transition.cause.faults().contains(Faults::STAGE_FAULT),
        "{:?}",
        o.events
    );
    assert!(o.emu.pwm_timeouts >= 1, "{:?}", o.emu);
    assert_eq!(o.final_state(), DaemonState::Fault);
    assert_eq!(o.enabled_after_trip_time(), 0);
    eprintln!(
        "bus-off: plant max v_o {:.1} V, max |i_s| {:.2} A",
        o.plant_max_vo, o.plant_max_is
    );
    assert!(
        o.plant_max_vo <= VO_MAX_V,
        "{:.1} V: {:?}\n{:?}",
        o.plant_max_vo,
        o.emu,
        o.events
    );
}

#[test]
fn a_grid_loss_under_load_trips_undervoltage_on_the_first_sample_below() {
    // v_s = 0 with 960 W on: the bus gives the load its energy, about
    // 960 W / (1.1 mF x 400 V) = 2.2 kV/s, and reaches the 260.2 V trip in
    // some 70 ms, before the PLL's 0.1 s unlock ride-through ends.
    let o = run(inject(true, EmuFault::GridLoss, 300), 1.2);
    let d = tripped(&o, Faults::UNDERVOLTAGE, 0.1);
    assert!(d > 0.04, "tripped after {d:.4} s");
    let first = o
        .records
        .iter()
        .find(|r| r.seq > FAULT_SAMPLE && r.v_o < 260.2)
        .expect("below the trip");
    assert_eq!(Some(first.seq), o.trip_sample());
}

#[test]
fn a_grid_loss_at_no_load_trips_the_pll_lock() {
    // v_s = 0 for 300 ms, no load (the bus holds its charge): the PLL
    // loses lock and pll_unlock_s = 0.1 s later the daemon trips.
    let mut l =
        Lockstep::new(settings(None), 1.2).at(FAULT_AT_S, inject(false, EmuFault::GridLoss, 300));
    l.can_timeout_ns = CAN_TIMEOUT_NS;
    let o = l.run();
    let d = tripped(&o, Faults::PLL_UNLOCKED, 0.15);
    assert!(
        d >= 0.1,
        "tripped {d:.4} s after the loss, before pll_unlock_s"
    );
}

#[test]
fn consecutive_deadline_overruns_trip_at_the_limit() {
    // From 0.6 s every send of the daemon blocks 200 us, four periods:
    // every tick overruns, and the 100th in a row trips.
    let mut s = settings(None);
    s.file.rt.overrun_limit = 100;
    let mut l = base(1.0);
    l.settings = s;
    l.impair_at = vec![(FAULT_SAMPLE, ImpairAction::DaemonStallNs(200_000))];
    let o = l.run();
    let seq = o.trip_sample().expect("tripped");
    assert_eq!(o.trip_faults(), Faults::DEADLINE_OVERRUN, "{:?}", o.events);
    let after = seq.saturating_sub(FAULT_SAMPLE);
    // The first stalled answer is the one to sample 12 000 (the first the
    // stage sends after the count): from there every tick overruns, and an
    // overrun is seen by the next tick's supervisor, so the 100th in a row
    // trips at 12 100. Ticks just before that overran on their own (the
    // harness wakes at that count; a shared machine) join the run and trip
    // it that many earlier: those whose answer came within 20 us of the
    // period's end are counted as possibly overrunning.
    let period_ns = 50_000;
    let stalled = |r: &&vsc_proto::TickRecord| r.seq >= FAULT_SAMPLE && r.seq < seq;
    assert!(
        o.records
            .iter()
            .filter(stalled)
            .all(|r| u64::from(r.response_ns) >= 200_000),
        "a stalled tick answered within the stall"
    );
    let lead = o
        .records
        .iter()
        .rev()
        .filter(|r| r.seq < FAULT_SAMPLE)
        .take_while(|r| u64::from(r.response_ns) + 20_000 >= period_ns)
        .count() as u64;
    assert!(
        (100u64.saturating_sub(lead)..=130).contains(&after),
        "tripped at sample {seq}, {after} after the stall at {FAULT_SAMPLE} \
         ({lead} possibly overrunning just before): {:?}",
        o.events
    );
    assert_eq!(o.enabled_after_trip_time(), 0);
    assert!(o.outcome.latched_at_stop.contains(Faults::DEADLINE_OVERRUN));
}
