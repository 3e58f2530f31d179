//! The notch scheme (PI + adaptive notch at 2 f_grid, section 7's ref. [10])
//! through the same cascade as the paper's two schemes, and the comparison
//! the paper did not make, asserted on orderings (not digits):
//!
//! - `config/notch.toml` runs in both topologies (the split one with the
//!   DC-bus loop at 4 and 2 kHz) with the line current's %I3 below 0.5 %
//!   and a smaller deviation than the improved scheme's example 2;
//! - the three schemes at PM 45 deg and Co 1.1 / 0.47 mF (averaged model,
//!   `vsc_sim::comparison`; `vsc repro` prints the switched-model table):
//!   who has the smallest dV and the fastest settling, who stays within
//!   its phase-margin target at V1 x 0.7 / 1.3, who rides through the
//!   30 % sag, and the adaptive notch against a fixed one at +-1 Hz.

use vsc_config::{SimConfig, Topology};
use vsc_plant::Fidelity;
use vsc_sim::comparison::{self, Row};
use vsc_tests::config_path;

fn load(name: &str) -> SimConfig {
    vsc_config::load_file(&config_path(name)).expect("valid config")
}

fn run(cfg: &SimConfig) -> vsc_sim::SimReport {
    vsc_sim::run_with(
        cfg,
        &vsc_sim::RunOptions {
            record_waveforms: false,
        },
    )
    .expect("runs")
    .0
}

#[test]
fn notch_config_runs_in_both_topologies_and_beats_example_2() {
    let ex2 = run(&load("example2.toml"));
    let ex2_dv = ex2.disconnect.unwrap().deviation_v;
    for (topology, divider) in [
        (Topology::Full, 5),
        (Topology::Split, 5),
        (Topology::Split, 10),
    ] {
        let mut cfg = load("notch.toml");
        assert_eq!(cfg.design.scheme, vsc_control::Scheme::Notch);
        cfg.topology = topology;
        cfg.controller.voltage_divider = divider;
        let r = run(&cfg);
        assert_eq!(r.scheme, "notch");
        let (c, d) = (r.connect.unwrap(), r.disconnect.unwrap());
        eprintln!(
            "notch {} /{divider}: dV connect {:.2} V, disconnect {:.2} V, %I3 {:.3}, THD {:.3}",
            topology.label(),
            c.deviation_v,
            d.deviation_v,
            r.harmonics.i3_percent,
            r.harmonics.thd_percent
        );
        assert!(r.harmonics.i3_percent < 0.5, "{}", r.harmonics.i3_percent);
        assert!(
            d.deviation_v < 0.5 * ex2_dv,
            "{} vs {ex2_dv}",
            d.deviation_v
        );
        assert!(c.settling_s.is_some() && d.settling_s.is_some());
        assert!(r.compliance.pass, "{:?}", r.compliance);
    }
}

fn rows(co: f64) -> [Row; 3] {
    let base = load("example2.toml");
    let rows = comparison::compare(&base, &[co], Fidelity::Averaged).expect("compares");
    let [a, b, c]: [Row; 3] = rows.try_into().expect("three rows");
    assert_eq!(
        (a.scheme, b.scheme, c.scheme),
        ("conventional", "improved", "notch")
    );
    [a, b, c]
}

#[test]
fn three_schemes_compared_at_1_1_and_0_47_mf() {
    let t0 = std::time::Instant::now();
    for co in [1.1e-3, 0.47e-3] {
        let [conv, imp, notch] = rows(co);
        for r in [&conv, &imp, &notch] {
            eprintln!("{r:?}");
        }
        // dV and settling at disconnect: notch < improved < conventional.
        assert!(notch.dv_disconnect_v < imp.dv_disconnect_v);
        assert!(imp.dv_disconnect_v < conv.dv_disconnect_v);
        assert!(notch.dv_connect_v < imp.dv_connect_v && imp.dv_connect_v < conv.dv_connect_v);
        let s = |r: &Row| r.settle_disconnect_s.expect("settles");
        assert!(imp.tripped.is_empty() && notch.tripped.is_empty());
        if co > 1e-3 {
            assert!(conv.tripped.is_empty(), "{:?}", conv.tripped);
            assert!(s(&notch) < s(&imp) && s(&imp) < s(&conv));
        } else {
            // At 0.47 mF the conventional PI overshoots past
            // protect.vo_max_v (1.2 Vo_ref = 480 V) at the disconnect
            // (about 98 V without the trip) and the supervisor the
            // simulation runs latches overvoltage: PWM off, no settling.
            assert_eq!(conv.tripped, ["overvoltage"]);
            assert!(conv.settle_disconnect_s.is_none());
            assert!(conv.dv_disconnect_v > 79.0, "{}", conv.dv_disconnect_v);
            assert!(s(&notch) < s(&imp));
        }
        // %I3: the first two at their 2 % design point, the notch far below.
        assert!(notch.i3579[0] < 0.25 * imp.i3579[0].min(conv.i3579[0]));
        assert!((1.8..2.3).contains(&imp.i3579[0]) && (1.8..2.3).contains(&conv.i3579[0]));
        // Phase margin at V1 x 0.7 / 1.3 against the 45 deg target: the
        // improved scheme stays within 1.2 deg of it at both extremes (SO),
        // the conventional loses more than 5 deg at the sag end, the notch
        // more than 2 deg at the swell end.
        assert!(
            imp.pm_deg.iter().all(|p| (p - 45.0).abs() < 1.2),
            "{:?}",
            imp.pm_deg
        );
        assert!(conv.pm_deg[0] < 40.0, "{:?}", conv.pm_deg);
        assert!(
            notch.pm_deg[2] < 43.0 && notch.pm_deg[0] > 45.0,
            "{:?}",
            notch.pm_deg
        );
        // Everyone rides through the 30 % sag of 500 ms at 960 W, the
        // notch with the smallest bus excursion.
        assert!(conv.sag_rides_through && imp.sag_rides_through && notch.sag_rides_through);
        let span = |r: &Row| r.sag_vo_range_v[1] - r.sag_vo_range_v[0];
        assert!(span(&notch) < span(&imp) && span(&imp) < span(&conv));
        // +-1 Hz: the adaptive notch keeps %I3 below a quarter of what a
        // fixed notch at 100 Hz would let through.
        let fixed = notch.fixed_notch_i3_at_51_49.expect("notch row");
        for i in 0..2 {
            assert!(fixed[i] > 0.5, "{fixed:?}");
            assert!(
                notch.i3_at_51_49[i] < 0.25 * fixed[i],
                "{:?}",
                notch.i3_at_51_49
            );
        }
        // The step itself is harmless for all three.
        for r in [&conv, &imp, &notch] {
            assert!(r.freq_step_dv_v.iter().all(|&v| v < 2.0), "{r:?}");
        }
    }
    eprintln!(
        "comparison (averaged, 2 x 3 schemes) took {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}
