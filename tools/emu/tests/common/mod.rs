//! Shared set-up of the emulator tests: design example 2 (the paper's
//! improved PI + LPF, Co = 1.1 mF) as the plant and the controller.

#![allow(dead_code)]

use std::path::PathBuf;

use vsc_config::SimConfig;
use vsc_emu::testing::PeerEvent;
use vsc_emu::{EmuClock, EmuConfig};
use vsc_plant::{Fidelity, PAPER_LOAD_OHM};
use vsc_proto::{CanBase, EmuCommand, EmuFault};

/// `config/<name>` of the workspace.
pub fn config_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../config")
        .join(name)
}

/// Example 2 with the switched model (as its scenario asks).
pub fn example2() -> SimConfig {
    let mut cfg = vsc_config::load_file(&config_path("example2.toml")).expect("example2 is valid");
    cfg.plant.fidelity = Fidelity::Switched;
    cfg
}

/// The daemon's tick of `cfg` (controller and supervisor), as `vsc sim`
/// runs it.
pub fn controller(cfg: &SimConfig) -> vsc_tick::tick::Tick {
    cfg.tick().expect("example controller is valid")
}

/// The daemon's tick of `cfg` in the split topology (the DC-bus loop on
/// the stage's reports, behind the supervisor).
pub fn split_tick(cfg: &SimConfig) -> vsc_tick::tick::Tick {
    let mut c = cfg.clone();
    c.topology = vsc_config::Topology::Split;
    c.tick().expect("example controller is valid")
}

/// A controller of `cfg` that latches nothing (see
/// [`vsc_emu::testing::Unlatched`]): the peer of the stage-recovery tests.
pub fn unlatched(cfg: &SimConfig) -> vsc_emu::testing::Unlatched {
    vsc_emu::testing::Unlatched(
        vsc_control::Controller::new(&cfg.controller).expect("example controller is valid"),
    )
}

/// Emulator settings for `cfg` (initial v_o from the scenario).
pub fn emu_config(cfg: &SimConfig, clock: EmuClock, pwm_timeout_ns: u64) -> EmuConfig {
    let mut e = EmuConfig::new(cfg.plant);
    e.vo0_v = cfg.scenario.as_ref().map_or(e.vo0_v, |s| s.vo_init_v);
    e.clock = clock;
    e.pwm_timeout_ns = pwm_timeout_ns;
    e
}

/// The paper's load as a command: connected (960 W at 400 V) or not.
pub fn load_cmd(connect: bool) -> EmuCommand {
    EmuCommand {
        load_connect: connect,
        load_resistance: if connect { PAPER_LOAD_OHM } else { 0.0 },
        ..EmuCommand::default()
    }
}

/// A fault command (no load, nominal grid) acting before sample `at_sample`.
pub fn fault(at_sample: u64, fault: EmuFault, fault_param: u16) -> PeerEvent {
    PeerEvent {
        at_sample,
        cmd: EmuCommand {
            fault,
            fault_param,
            ..EmuCommand::default()
        },
    }
}

/// The scenario's events of `cfg` up to `n` samples, as peer commands
/// (a load event at t acts before sample round(t / Ts), as in `vsc-sim`).
pub fn scenario_events(cfg: &SimConfig, n: u64) -> Vec<PeerEvent> {
    let ts = cfg.plant.sampling_period_s();
    let sc = cfg.scenario.as_ref().expect("example2 has a scenario");
    sc.events
        .iter()
        .filter_map(|ev| {
            let at_sample = (ev.t_s / ts).round() as u64;
            let cmd = match ev.action {
                vsc_config::Action::LoadResistor(ohm) => EmuCommand {
                    load_connect: true,
                    load_resistance: ohm,
                    ..EmuCommand::default()
                },
                vsc_config::Action::LoadOpen => load_cmd(false),
                _ => return None,
            };
            (at_sample < n).then_some(PeerEvent { at_sample, cmd })
        })
        .collect()
}

/// Mean of `v[a..b]`.
pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Sample index of time `t` \[s\].
pub fn idx(cfg: &SimConfig, t: f64) -> usize {
    (t / cfg.plant.sampling_period_s()).round() as usize
}

/// The DBC base used everywhere in the tests.
pub const BASE: CanBase = CanBase::DEFAULT;
