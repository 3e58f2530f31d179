//! Loads against closed-form bus discharges, and scheduled events applied
//! at their exact time. The grid is switched off (GridScale(0) at t = 0) or
//! the bus kept above its peak, with PWM disabled, so only the load acts on
//! Co and the closed forms are exact.

mod common;

use common::{OFF, TS};
use vsc_plant::{
    CONSTANT_POWER_FLOOR_V, Event, Load, PAPER_LOAD_OHM, Plant, PlantParams, Schedule,
};

const CO: f64 = 1.1e-3;

fn dead_grid(extra: Vec<(f64, Event)>) -> Schedule {
    let mut v = vec![(0.0, Event::GridScale(0.0))];
    v.extend(extra);
    Schedule::new(v).expect("valid")
}

fn run(plant: &mut Plant, steps: usize) {
    for _ in 0..steps {
        plant.step(OFF, TS);
    }
}

#[test]
fn load_switched_in_at_an_exact_time_between_samples() {
    let t_e = 0.0123456; // not a multiple of Ts
    let r = PAPER_LOAD_OHM;
    let sched = dead_grid(vec![(t_e, Event::SetLoad(Load::Resistor { ohm: r }))]);
    let mut plant = Plant::new(&PlantParams::table1(), 400.0, Load::Open, sched).expect("valid");
    assert_eq!(plant.state().grid_scale, 0.0, "t = 0 events apply at once");
    run(&mut plant, 400); // 20 ms
    let want = 400.0 * (-(0.02 - t_e) / (r * CO)).exp();
    let got = plant.sample().v_o;
    // Applied at the enclosing sample instant instead, the error would be up
    // to Ts/(RC) = 2.7e-4 relative.
    assert!((got / want - 1.0).abs() < 1e-10, "{got} vs {want}");
    assert_eq!(plant.load(), Load::Resistor { ohm: r });
}

#[test]
fn constant_power_discharge_follows_v2_minus_2pt_over_c() {
    let w = 500.0;
    let p = PlantParams::table1();
    let mut plant =
        Plant::new(&p, 400.0, Load::ConstantPower { w }, dead_grid(vec![])).expect("valid");
    for k in 1..=400 {
        plant.step(OFF, TS);
        let t = k as f64 * TS;
        let want = (400.0f64.powi(2) - 2.0 * w * t / CO).sqrt();
        assert!((plant.sample().v_o / want - 1.0).abs() < 1e-10, "t = {t}");
    }
    // Energy drawn = w t exactly.
    assert!((plant.state().energy.load_j - w * 0.02).abs() < 1e-9);
}

#[test]
fn constant_power_becomes_a_resistor_below_the_floor() {
    // 60 V, 100 W: constant power down to 50 V at
    // t_f = Co (60^2 - 50^2) / (2 w) = 6.05 ms, then R = 50^2 / w = 25 ohm.
    let w = 100.0;
    let floor = CONSTANT_POWER_FLOOR_V;
    let t_f = CO * (60.0f64.powi(2) - floor * floor) / (2.0 * w);
    let rc = floor * floor / w * CO;
    let mut plant = Plant::new(
        &PlantParams::table1(),
        60.0,
        Load::ConstantPower { w },
        dead_grid(vec![]),
    )
    .expect("valid");
    let mut worst: f64 = 0.0;
    for k in 1..=4000 {
        plant.step(OFF, TS);
        let t = k as f64 * TS;
        let want = if t < t_f {
            (3600.0 - 2.0 * w * t / CO).sqrt()
        } else {
            floor * (-(t - t_f) / rc).exp()
        };
        let got = plant.sample().v_o;
        assert!(got.is_finite() && got > 0.0);
        worst = worst.max((got - want).abs() / want);
    }
    println!("worst relative error across the floor: {worst:.2e}");
    assert!(worst < 1e-9, "{worst}");
    // After 0.2 s = 7.3 RC the bus is near 0 V and still decaying smoothly.
    assert!(plant.sample().v_o < 0.05);
    assert_eq!(Load::ConstantPower { w }.current(0.0), 0.0);
    assert!((Load::ConstantPower { w }.current(floor) - w / floor).abs() < 1e-12);
}

#[test]
fn short_circuit_is_resolved_by_stiff_substeps() {
    // 0.05 ohm on 1.1 mF: RC = 55 us, about one sampling period; the
    // substep is capped at RC/10 (RK4 error ~(0.1)^5/120 per substep).
    let ohm = 0.05;
    let mut plant = Plant::new(
        &PlantParams::table1(),
        400.0,
        Load::Open,
        dead_grid(vec![(0.001, Event::SetLoad(Load::Short { ohm }))]),
    )
    .expect("valid");
    run(&mut plant, 24); // 1.2 ms
    let want = 400.0 * (-(0.0012 - 0.001) / (ohm * CO)).exp();
    let got = plant.sample().v_o;
    assert!((got / want - 1.0).abs() < 1e-5, "{got} vs {want}");
}

#[test]
fn immediate_commands_apply_now() {
    let p = PlantParams::table1();
    let mut plant = Plant::new(&p, 400.0, Load::Open, Schedule::empty()).expect("valid");
    run(&mut plant, 10);
    plant
        .apply(Event::SetLoad(Load::Resistor { ohm: 200.0 }))
        .expect("valid");
    plant.apply(Event::GridFreq(49.0)).expect("valid");
    plant.apply(Event::GridScale(0.5)).expect("valid");
    let s = plant.state();
    assert_eq!(s.load, Load::Resistor { ohm: 200.0 });
    assert_eq!(s.f_hz, 49.0);
    assert!((s.v_s - 0.5 * 230.0 * 2f64.sqrt() * s.theta_rad.cos()).abs() < 1e-9);
    run(&mut plant, 100); // 5 ms; bus stays above the 163 V peak
    let want = 400.0 * (-0.005 / (200.0 * CO)).exp();
    assert!((plant.sample().v_o / want - 1.0).abs() < 1e-10);
}
