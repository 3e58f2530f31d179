//! The grid source: closed-form waveform, harmonic content (Table 7),
//! phase continuity across frequency steps, sag/swell.

mod common;

use common::{OFF, TS};
use core::f64::consts::{PI, SQRT_2, TAU};
use vsc_plant::{Event, GridParams, Harmonic, Harmonics, Load, Plant, PlantParams, Schedule};

/// Closed-form v_s for a grid at phase `theta`.
fn v_closed(g: &GridParams, scale: f64, theta: f64) -> f64 {
    let mut s = theta.cos();
    for h in g.harmonics.as_slice() {
        s += h.percent / 100.0 * (f64::from(h.order) * theta + h.phase_rad).cos();
    }
    SQRT_2 * g.v_rms * scale * s
}

/// A plant that only measures the grid (PWM off, bus well above the peak so
/// nothing conducts).
fn grid_plant(grid: GridParams, schedule: Schedule) -> Plant {
    let p = PlantParams {
        grid,
        ..PlantParams::table1()
    };
    Plant::new(&p, 1000.0, Load::Open, schedule).expect("valid")
}

#[test]
fn waveform_matches_closed_form_for_ten_seconds() {
    // Harmonics with non-zero phases and a high order exercise the phasor
    // rotations and their periodic resynchronisation.
    let mut grid = GridParams::table7();
    grid.phase0_rad = 0.7;
    grid.harmonics
        .push(Harmonic {
            order: 49,
            percent: 0.5,
            phase_rad: -1.2,
        })
        .expect("valid");
    let mut plant = grid_plant(grid, Schedule::empty());
    let mut worst: f64 = 0.0;
    for k in 0..200_000u64 {
        let t = k as f64 * TS;
        assert!((plant.time() - t).abs() < 1e-12);
        let theta = 0.7 + TAU * 50.0 * t;
        worst = worst.max((plant.sample().v_s - v_closed(&grid, 1.0, theta)).abs());
        plant.step(OFF, TS);
    }
    println!("max |v_s - closed form| over 10 s: {worst:.3e} V");
    // theta is accumulated over 2e5 steps: ~1e-9 rad of rounding at most.
    assert!(worst < 1e-6, "{worst}");
}

#[test]
fn table7_harmonic_content_by_dft() {
    let grid = GridParams::table7();
    let mut plant = grid_plant(grid, Schedule::empty());
    let n = 400; // one 50 Hz cycle at 20 kHz
    let v: Vec<f64> = (0..n)
        .map(|_| {
            let v = plant.sample().v_s;
            plant.step(OFF, TS);
            v
        })
        .collect();
    let amp = |k: usize| {
        let (mut re, mut im) = (0.0, 0.0);
        for (j, x) in v.iter().enumerate() {
            let a = TAU * (k * j) as f64 / n as f64;
            re += x * a.cos();
            im += x * a.sin();
        }
        2.0 * (re * re + im * im).sqrt() / n as f64
    };
    let v1 = amp(1);
    assert!((v1 / SQRT_2 - 229.1).abs() < 1e-9, "{}", v1 / SQRT_2);
    for (k, pct) in [(3, 0.3), (5, 1.6), (7, 0.1), (9, 0.3)] {
        assert!((100.0 * amp(k) / v1 - pct).abs() < 1e-9, "h{k}");
    }
    assert!(100.0 * amp(11) / v1 < 1e-9);
}

#[test]
fn frequency_step_keeps_phase_continuous() {
    // A step at a time that is not a sampling instant.
    let t_e = 0.100013;
    let sched = Schedule::new(vec![(t_e, Event::GridFreq(51.0))]).expect("valid");
    let grid = GridParams {
        harmonics: Harmonics::new(),
        ..GridParams::table1()
    };
    let mut plant = grid_plant(grid, sched);
    let mut worst: f64 = 0.0;
    for k in 0..6000u64 {
        let t = k as f64 * TS;
        let theta = if t <= t_e {
            TAU * 50.0 * t
        } else {
            TAU * (50.0 * t_e + 51.0 * (t - t_e))
        };
        let s = plant.state();
        worst = worst.max((s.v_s - v_closed(&grid, 1.0, theta)).abs());
        let want_f = if t <= t_e { 50.0 } else { 51.0 };
        assert_eq!(s.f_hz, want_f, "t = {t}");
        let d_theta = (s.theta_rad - theta + PI).rem_euclid(TAU) - PI;
        assert!(d_theta.abs() < 1e-9, "t = {t}: {} vs {theta}", s.theta_rad);
        assert!((0.0..TAU).contains(&s.theta_rad));
        plant.step(OFF, TS);
    }
    // Applying the step at the sampling instant instead would shift the
    // phase by 2 pi * 1 Hz * 13 us = 8e-5 rad, i.e. ~0.03 V.
    assert!(worst < 1e-8, "{worst}");
}

#[test]
fn sag_and_swell_scale_the_amplitude() {
    let sched = Schedule::new(vec![
        (0.02, Event::GridScale(0.7)),
        (0.04, Event::GridScale(1.1)),
    ])
    .expect("valid");
    let grid = GridParams::table7();
    let mut plant = grid_plant(grid, sched);
    for k in 0..1200u64 {
        let t = k as f64 * TS;
        let scale = if t < 0.02 - 1e-12 {
            1.0
        } else if t < 0.04 - 1e-12 {
            0.7
        } else {
            1.1
        };
        let s = plant.state();
        assert_eq!(s.grid_scale, scale);
        let want = v_closed(&grid, scale, TAU * 50.0 * t);
        assert!((s.v_s - want).abs() < 1e-9, "t = {t}: {} vs {want}", s.v_s);
        plant.step(OFF, TS);
    }
}
