//! Section 5's robustness claim on the running daemon: a 30 % grid sag of
//! 500 ms with the 960 W load on, in lockstep over the in-process bus. The
//! improved scheme (design example 2) must ride through without a trip; the
//! conventional one (design example 1, same phase margin) is run the same
//! way and what it does is printed (and asserted as measured).
//!
//! The sag is inside the grid window's ride-through (default 1 s below
//! 0.85 pu), so only the control's own behaviour (bus voltage, current)
//! could trip it.

mod common;

use common::{Lockstep, Observed, settings, stage};
use vsc_proto::{DaemonState, EmuCommand};

const SAG_AT_S: f64 = 1.0;
const SAG_S: f64 = 0.5;

fn sag_run(file: &str) -> Observed {
    let sag = EmuCommand {
        grid_sag: 0.3,
        ..stage(true)
    };
    Lockstep::new(settings(Some(file)), 2.5)
        .at(0.4, stage(true))
        .at(SAG_AT_S, sag)
        .at(SAG_AT_S + SAG_S, stage(true))
        .run()
}

fn report(name: &str, o: &Observed) -> (f64, f64) {
    let from = (0.9 / 50e-6) as u64;
    let (lo, hi) = o.vo_range(from);
    eprintln!(
        "{name}: 30 % sag for 500 ms at 960 W: v_o {lo:.1} .. {hi:.1} V, final state {}, trip {:?} {:?}, plant max v_o {:.1} V, max |i_s| {:.2} A",
        o.final_state().label(),
        o.trip_sample().map(|s| s as f64 * 50e-6),
        o.trip_faults().names().collect::<Vec<_>>(),
        o.plant_max_vo,
        o.plant_max_is,
    );
    (lo, hi)
}

#[test]
fn improved_scheme_rides_through_a_30_percent_sag_of_500_ms() {
    let o = sag_run("example2.toml");
    let (lo, hi) = report("improved (example 2)", &o);
    assert_eq!(o.final_state(), DaemonState::Running, "{:?}", o.events);
    assert!(o.first_trip().is_none(), "{:?}", o.events);
    // The bus stays well inside the trip window (260 .. 480 V): measured
    // 388.3 .. 412.7 V (the sag's dip, the recovery's overshoot).
    assert!(lo > 380.0 && hi < 420.0, "v_o {lo:.1} .. {hi:.1} V");
    // A 30 % sag at constant power raises the current by 1/0.7.
    assert!(o.plant_max_is < 15.0, "max |i_s| {:.2} A", o.plant_max_is);
}

#[test]
fn conventional_scheme_under_the_same_sag_is_reported() {
    let o = sag_run("example1.toml");
    let (lo, hi) = report("conventional (example 1)", &o);
    // Measured on this code: the conventional PI rides through as well
    // (382.5 .. 419.7 V), with a wider excursion than the improved one
    // (388.3 .. 412.7 V): its loop is 2.7x slower (4.75 vs 12.93 Hz).
    let improved = sag_run("example2.toml");
    let (lo2, hi2) = improved.vo_range((0.9 / 50e-6) as u64);
    assert_eq!(o.final_state(), DaemonState::Running, "{:?}", o.events);
    assert!(
        hi - lo > 1.3 * (hi2 - lo2),
        "conventional {lo:.1} .. {hi:.1} V, improved {lo2:.1} .. {hi2:.1} V"
    );
    assert!(lo > 370.0 && hi < 430.0);
}
