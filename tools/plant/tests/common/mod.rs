//! Helpers shared by the behaviour tests: an open-loop modulator and runners.
#![allow(dead_code)]

use vsc_control::Duty;
use vsc_plant::{Fidelity, Load, PAPER_LOAD_OHM, Plant, PlantParams, Schedule};

/// Sampling period of Table 1 (1 / 20 kHz).
pub const TS: f64 = 50e-6;

/// Open-loop sinusoidal modulation `m = amp cos(theta - delta)` from the
/// plant's true grid phase: about 1 kW into 400 V with Table 1's reactor.
pub fn open_loop_duty(p: &Plant) -> Duty {
    let theta = p.state().theta_rad;
    Duty {
        m: 0.8 * (theta - 0.05).cos(),
        enable: true,
    }
}

/// Table 1 with the given fidelity and maximum substep.
pub fn params(fidelity: Fidelity, max_substep_s: f64) -> PlantParams {
    PlantParams {
        fidelity,
        max_substep_s,
        ..PlantParams::table1()
    }
}

/// Runs `steps` sampling periods of open-loop PWM from 400 V into the
/// paper's resistor with the given schedule.
pub fn run_open_loop(p: &PlantParams, steps: usize, schedule: Schedule) -> Plant {
    let mut plant = Plant::new(
        p,
        400.0,
        Load::Resistor {
            ohm: PAPER_LOAD_OHM,
        },
        schedule,
    )
    .expect("valid test plant");
    for _ in 0..steps {
        let d = open_loop_duty(&plant);
        plant.step(d, TS);
    }
    plant
}

/// PWM off.
pub const OFF: Duty = Duty {
    m: 0.0,
    enable: false,
};
