//! Energy balance: grid energy = Rs losses + load energy + change of the
//! energy stored in Co and Ls, for every bridge mode.

mod common;

use common::{OFF, TS, open_loop_duty, params};
use vsc_plant::{Event, Fidelity, GridParams, Load, PAPER_LOAD_OHM, Plant, Schedule};

/// Residual relative to the grid energy, computed from the counters and
/// the stored energies recomputed here from the state.
fn relative_residual(plant: &Plant, vo0: f64) -> (f64, f64) {
    let p = plant.params();
    let s = plant.state();
    let stored = 0.5 * p.co_f * s.v_o * s.v_o + 0.5 * p.ls_h * s.i_s * s.i_s;
    let stored0 = 0.5 * p.co_f * vo0 * vo0;
    let e = s.energy;
    let residual = e.grid_j - e.resistive_j - e.load_j - (stored - stored0);
    assert!((residual - e.residual_j()).abs() < 1e-9);
    (residual / e.grid_j.abs(), e.grid_j)
}

fn eventful_schedule() -> Schedule {
    Schedule::new(vec![
        (0.02, Event::SetLoad(Load::ConstantPower { w: 600.0 })),
        (0.05003, Event::GridScale(0.85)),
        (0.07, Event::GridFreq(50.5)),
        (0.09, Event::SetLoad(Load::Open)),
        (0.11, Event::GridScale(1.1)),
    ])
    .expect("valid")
}

#[test]
fn pwm_energy_balance_in_both_fidelities() {
    for fidelity in [Fidelity::Switched, Fidelity::Averaged] {
        let mut p = params(fidelity, 12.5e-6);
        p.grid = GridParams::table7();
        let plant = common::run_open_loop(&p, 3000, eventful_schedule()); // 0.15 s
        let (rel, eg) = relative_residual(&plant, 400.0);
        let e = plant.state().energy;
        println!(
            "{fidelity:?}: grid {eg:.3} J, Rs {:.3} J, load {:.3} J, residual {rel:.2e} of grid",
            e.resistive_j, e.load_j
        );
        assert!(eg > 50.0, "the run moves real energy");
        assert!(e.resistive_j > 0.1 && e.load_j > 10.0);
        assert!(rel.abs() < 1e-4, "{fidelity:?}: {rel}");
    }
}

#[test]
fn diode_energy_balance_through_discontinuous_conduction() {
    for fidelity in [Fidelity::Switched, Fidelity::Averaged] {
        let p = params(fidelity, 12.5e-6);
        let load = Load::Resistor {
            ohm: PAPER_LOAD_OHM,
        };
        let mut plant = Plant::new(&p, 0.0, load, Schedule::empty()).expect("valid");
        for _ in 0..4000 {
            plant.step(OFF, TS);
        }
        let (rel, eg) = relative_residual(&plant, 0.0);
        println!("diode {fidelity:?}: grid {eg:.3} J, residual {rel:.2e} of grid");
        assert!(eg > 100.0);
        assert!(rel.abs() < 1e-4, "{rel}");
    }
}

#[test]
fn enable_toggling_keeps_the_balance() {
    // PWM on and off repeatedly, including turn-off with current flowing.
    let p = params(Fidelity::Switched, 12.5e-6);
    let mut plant = Plant::new(
        &p,
        380.0,
        Load::Resistor {
            ohm: PAPER_LOAD_OHM,
        },
        Schedule::empty(),
    )
    .expect("valid");
    for k in 0..4000 {
        let d = if (k / 137) % 2 == 0 {
            open_loop_duty(&plant)
        } else {
            OFF
        };
        plant.step(d, TS);
    }
    let (rel, eg) = relative_residual(&plant, 380.0);
    println!("toggling: grid {eg:.3} J, residual {rel:.2e}");
    assert!(rel.abs() < 1e-4, "{rel}");
}
