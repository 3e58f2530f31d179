//! The switched model's modulator: unipolar PWM against a symmetric
//! triangular carrier, regular-sampled with double update.

mod common;

use common::{TS, open_loop_duty, params};
use vsc_control::Duty;
use vsc_plant::{Fidelity, GridParams, Load, Plant, PlantParams, Schedule};

const LS: f64 = 8.2e-3;

/// A plant whose inductor current integrates only the bridge voltage:
/// no grid, no resistance, a huge capacitor so v_o stays at 400 V.
fn bare_bridge() -> Plant {
    let p = PlantParams {
        rs_ohm: 0.0,
        co_f: 10.0,
        grid: GridParams {
            v_rms: 0.0,
            ..GridParams::table1()
        },
        ..PlantParams::table1()
    };
    Plant::new(&p, 400.0, Load::Open, Schedule::empty()).expect("valid")
}

fn pwm(m: f64) -> Duty {
    Duty { m, enable: true }
}

#[test]
fn one_centred_pulse_per_half_period_with_closed_form_edges() {
    let mut plant = bare_bridge();
    let fine = 200;
    let dt = TS / fine as f64;
    let slope = 400.0 / LS;
    let mut i_start = 0.0;
    // Two half periods (carrier peak->valley, valley->peak), new duty each.
    for m in [0.3f64, -0.6] {
        let w = m.abs() * TS;
        let p0 = 0.5 * (TS - w);
        for k in 1..=fine {
            plant.step(pwm(m), dt);
            let t = k as f64 * dt;
            // Both legs switch inside the pulse: v_b = sign(m) v_o only
            // while |carrier| < |m|, i.e. for |t - Ts/2| < |m| Ts / 2.
            let on = (t - p0).clamp(0.0, w);
            let want = i_start - m.signum() * slope * on;
            let got = plant.sample().i_s;
            assert!(
                (got - want).abs() < 1e-6,
                "m = {m}, t = {t}: {got} vs {want}"
            );
        }
        // Volt-seconds of the half period: m v_o Ts.
        let di = plant.sample().i_s - i_start;
        assert!((di + m * 400.0 * TS / LS).abs() < 1e-6, "{di}");
        i_start = plant.sample().i_s;
        assert!(
            plant.carrier_offset_s() == 0.0,
            "back at a carrier extremum"
        );
    }
}

#[test]
fn one_call_per_period_equals_many_small_calls() {
    let mut coarse = bare_bridge();
    let mut fine = bare_bridge();
    for m in [0.37, -0.81, 1.0, 0.0, 0.05] {
        coarse.step(pwm(m), TS);
        for _ in 0..7 {
            fine.step(pwm(m), TS / 7.0);
        }
        let (a, b) = (coarse.sample(), fine.sample());
        assert!((a.i_s - b.i_s).abs() < 1e-9, "{} vs {}", a.i_s, b.i_s);
        assert!((a.v_o - b.v_o).abs() < 1e-9);
        assert!((coarse.time() - fine.time()).abs() < 1e-15);
    }
}

#[test]
fn duty_is_clamped_and_nan_is_zero() {
    let mut a = bare_bridge();
    let mut b = bare_bridge();
    a.step(pwm(1.7), TS);
    b.step(pwm(1.0), TS);
    assert_eq!(a.sample(), b.sample());
    assert!((a.sample().i_s + 400.0 * TS / LS).abs() < 1e-6);
    let mut c = bare_bridge();
    c.step(pwm(f64::NAN), TS);
    assert_eq!(c.sample().i_s, 0.0);
}

#[test]
fn samples_at_carrier_extremes_see_the_ripple_free_current() {
    // For a centred pulse and locally constant slopes, the half-period mean
    // of i_s equals the mean of its values at the two carrier extremes, so
    // the sampled current carries no switching-ripple error. What remains is
    // the smooth curvature of i_s from the grid voltage's slope,
    // mean - chord = -Ts^2 i''/12 with i'' ~ (dv_s/dt - Rs di_s/dt)/Ls.
    let p = params(Fidelity::Switched, 12.5e-6);
    let mut plant = common::run_open_loop(&p, 800, Schedule::empty());
    let fine = 1000;
    let mut worst: f64 = 0.0;
    let mut max_ripple: f64 = 0.0;
    for _ in 0..400 {
        let d = open_loop_duty(&plant);
        let (i0, vs0) = (plant.sample().i_s, plant.sample().v_s);
        let mut traj = Vec::with_capacity(fine + 1);
        traj.push(i0);
        for _ in 0..fine {
            plant.step(d, TS / fine as f64);
            traj.push(plant.sample().i_s);
        }
        let (i1, vs1) = (plant.sample().i_s, plant.sample().v_s);
        let mean = (traj.iter().sum::<f64>() - 0.5 * (i0 + i1)) / fine as f64;
        let ripple = traj
            .iter()
            .enumerate()
            .map(|(k, i)| (i - (i0 + (i1 - i0) * k as f64 / fine as f64)).abs())
            .fold(0.0, f64::max);
        max_ripple = max_ripple.max(ripple);
        let di_dt2 = ((vs1 - vs0) / TS - 0.68 * (i1 - i0) / TS) / LS;
        let curvature = -TS * TS * di_dt2 / 12.0;
        worst = worst.max((mean - 0.5 * (i0 + i1) - curvature).abs());
    }
    println!("max ripple {max_ripple:.3} A, worst |mean - chord - curvature| = {worst:.2e} A");
    // Ripple about the chord at ~420 V, 8.2 mH, 20 kHz: at most
    // v_o Ts / (8 Ls) = 0.32 A (at |m| = 0.5).
    assert!(max_ripple > 0.2 && max_ripple < 0.33, "{max_ripple}");
    // What is left (Rs acting on the ripple itself, ~(Rs/Ls) Ts ripple) is
    // below 0.1 % of the ripple; sampling anywhere else would err by up to
    // the ripple itself.
    assert!(worst < 3e-4, "{worst}");
}
