//! PWM disabled: the bridge is a diode rectifier with discontinuous
//! conduction.

mod common;

use common::{OFF, TS, open_loop_duty};
use vsc_plant::{Load, PAPER_LOAD_OHM, Plant, PlantParams, Schedule};

fn peak() -> f64 {
    PlantParams::table1().grid.peak_v()
}

#[test]
fn precharge_from_zero_at_the_voltage_peak_approaches_but_never_exceeds_it() {
    // Table 1 grid starts at its peak (eq. 1, phase 0).
    let p = PlantParams::table1();
    let mut plant = Plant::new(&p, 0.0, Load::Open, Schedule::empty()).expect("valid");
    let mut v_prev = 0.0;
    let mut v_max: f64 = 0.0;
    let mut zero_samples = 0;
    let n = 10_000; // 0.5 s
    for k in 0..n {
        plant.step(OFF, TS);
        let s = plant.sample();
        // With no load the bus can only charge.
        assert!(s.v_o >= v_prev, "k = {k}: {} < {v_prev}", s.v_o);
        v_prev = s.v_o;
        v_max = v_max.max(s.v_o);
        if s.i_s == 0.0 {
            zero_samples += 1;
        }
        if k == 2000 {
            assert!(s.v_o > 315.0, "after 0.1 s: {}", s.v_o);
        }
    }
    println!("v_o after 0.5 s: {v_prev:.4} V (peak {:.4} V)", peak());
    assert!(v_max <= peak(), "{v_max} > {}", peak());
    assert!(v_prev > 320.0 && v_prev < peak() - 0.1, "{v_prev}");
    // Discontinuous conduction: the diodes block most of the time.
    assert!(zero_samples > n * 8 / 10, "{zero_samples}");
}

#[test]
fn switch_on_at_a_zero_crossing_overcharges_through_the_lc_resonance() {
    // Without a precharge resistor the series Ls-Co (53 Hz) rings: switched
    // on at the rising zero crossing the bus ends well above the peak.
    let mut p = PlantParams::table1();
    p.grid.phase0_rad = -core::f64::consts::FRAC_PI_2;
    let mut plant = Plant::new(&p, 0.0, Load::Open, Schedule::empty()).expect("valid");
    for _ in 0..4000 {
        plant.step(OFF, TS);
    }
    let v = plant.sample().v_o;
    println!("v_o after zero-crossing switch-on: {v:.2} V");
    assert!(v > 1.2 * peak() && v < 2.0 * peak(), "{v}");
}

#[test]
fn bus_above_the_peak_blocks_all_current() {
    let p = PlantParams::table1();
    let mut plant = Plant::new(&p, 400.0, Load::Open, Schedule::empty()).expect("valid");
    for _ in 0..4000 {
        plant.step(OFF, TS);
        let s = plant.sample();
        assert_eq!(s.i_s, 0.0);
        assert_eq!(s.v_o, 400.0);
    }
    assert_eq!(plant.state().energy.grid_j, 0.0);
}

#[test]
fn loaded_bus_discharges_exponentially_then_the_diodes_conduct() {
    let p = PlantParams::table1();
    let rc = PAPER_LOAD_OHM * p.co_f;
    let load = Load::Resistor {
        ohm: PAPER_LOAD_OHM,
    };
    let mut plant = Plant::new(&p, 400.0, load, Schedule::empty()).expect("valid");
    // Until v_o falls to the peak (t = RC ln(400/325.3) = 37.9 ms) nothing
    // conducts and v_o = 400 exp(-t/RC).
    for k in 1..=600 {
        plant.step(OFF, TS);
        let t = k as f64 * TS;
        let s = plant.sample();
        assert_eq!(s.i_s, 0.0, "t = {t}");
        let want = 400.0 * (-t / rc).exp();
        assert!((s.v_o / want - 1.0).abs() < 1e-10, "t = {t}");
    }
    // Then a loaded diode rectifier: two current pulses per cycle, each
    // in the direction of v_s, separated by exact zeros.
    let mut prev = plant.sample().i_s;
    let (mut pos, mut neg, mut zero) = (0, 0, 0);
    for k in 0..8000 {
        plant.step(OFF, TS);
        let s = plant.sample();
        assert!(prev * s.i_s >= 0.0, "reversal without a zero at k = {k}");
        prev = s.i_s;
        if k >= 4000 {
            assert!(s.v_o < peak(), "k = {k}: {}", s.v_o);
            match s.i_s {
                i if i > 0.0 => pos += 1,
                i if i < 0.0 => neg += 1,
                _ => zero += 1,
            }
        }
    }
    println!("last 0.2 s: {pos} positive, {neg} negative, {zero} zero samples");
    assert!(pos > 200 && neg > 200, "both half-cycles conduct");
    assert!(zero > 1000, "conduction is discontinuous");
    let v = plant.sample().v_o;
    // 960 W-class resistor on a capacitor-input rectifier: the bus sags
    // below the peak by the reactor drop and the ripple.
    assert!(v > 250.0 && v < peak(), "{v}");
}

#[test]
fn disabling_pwm_with_current_flowing_lets_it_decay_to_zero_and_block() {
    let p = PlantParams::table1();
    let mut plant = Plant::new(&p, 400.0, Load::Open, Schedule::empty()).expect("valid");
    for _ in 0..1000 {
        let d = open_loop_duty(&plant);
        plant.step(d, TS);
    }
    let i_on = plant.sample().i_s;
    assert!(i_on.abs() > 1.0, "{i_on}");
    // The bus is charged above the grid peak, so once the diodes have
    // carried the inductor current to zero they block for good.
    assert!(plant.sample().v_o > peak());
    let mut steps_to_zero = None;
    for k in 0..2000 {
        plant.step(OFF, TS);
        let i = plant.sample().i_s;
        match steps_to_zero {
            None if i == 0.0 => steps_to_zero = Some(k),
            Some(_) => assert_eq!(i, 0.0, "k = {k}"),
            None => assert!(i * i_on > 0.0, "the current keeps its sign until zero"),
        }
    }
    // |i| <= 15 A falls at >= (v_o - peak)/Ls ~ 1e4 A/s: well within 2 ms.
    let k = steps_to_zero.expect("current reaches zero");
    assert!(k < 40, "{k}");
}
