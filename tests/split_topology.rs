//! The split topology (the stage runs the PLL and the current loop, the
//! daemon the DC-bus loop) against the full one in the simulation: the
//! paper's sequence of design examples 1-4 (switched model) reproduced
//! within 1 V of the full topology's deviation at connect and disconnect
//! and within 0.2 pp of its %I3, with the DC-bus loop at 4 kHz (CAN FD's
//! budget) and 2 kHz (classic CAN 1 Mbit/s).

use vsc_config::{ModelKind, SimConfig, Topology};
use vsc_plant::Fidelity;
use vsc_sim::SimReport;
use vsc_tests::config_path;

fn run(ex: usize, topology: Topology, divider: u32) -> SimReport {
    let mut cfg: SimConfig = vsc_config::load_file(&config_path(&format!("example{ex}.toml")))
        .expect("example configs are valid");
    cfg.scenario.as_mut().expect("has a scenario").model = ModelKind::Switched;
    cfg.plant.fidelity = Fidelity::Switched;
    cfg.topology = topology;
    cfg.controller.voltage_divider = divider;
    let (r, _) = vsc_sim::run_with(
        &cfg,
        &vsc_sim::RunOptions {
            record_waveforms: false,
        },
    )
    .expect("runs");
    assert_eq!(r.topology, topology.label());
    r
}

#[test]
fn split_reproduces_the_full_topology_at_4_and_2_khz() {
    for ex in 1..=4 {
        let full = run(ex, Topology::Full, 5);
        let (fc, fd) = (full.connect.unwrap(), full.disconnect.unwrap());
        for divider in [5, 10] {
            let split = run(ex, Topology::Split, divider);
            let (sc, sd) = (split.connect.unwrap(), split.disconnect.unwrap());
            eprintln!(
                "example {ex} split at {} Hz: dV connect {:.2} (full {:.2}) V, disconnect {:.2} (full {:.2}) V, %I3 {:.3} (full {:.3})",
                20_000 / divider,
                sc.deviation_v,
                fc.deviation_v,
                sd.deviation_v,
                fd.deviation_v,
                split.harmonics.i3_percent,
                full.harmonics.i3_percent
            );
            assert!(
                (sc.deviation_v - fc.deviation_v).abs() <= 1.0,
                "example {ex}, divider {divider}: dV connect {} vs full {}",
                sc.deviation_v,
                fc.deviation_v
            );
            assert!(
                (sd.deviation_v - fd.deviation_v).abs() <= 1.0,
                "example {ex}, divider {divider}: dV disconnect {} vs full {}",
                sd.deviation_v,
                fd.deviation_v
            );
            assert!(
                (split.harmonics.i3_percent - full.harmonics.i3_percent).abs() <= 0.2,
                "example {ex}, divider {divider}: %I3 {} vs full {}",
                split.harmonics.i3_percent,
                full.harmonics.i3_percent
            );
            // Still regulating: the bus settles back at Vo_ref.
            assert!(sd.settling_s.is_some(), "example {ex}: no settling");
            assert!((split.vo_mean_v - 400.0).abs() < 2.0, "{}", split.vo_mean_v);
        }
    }
}
