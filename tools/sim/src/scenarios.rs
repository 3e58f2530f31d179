//! Scenario variants derived from a design example, for the paper's Table 6
//! comparison (grid with background harmonics, active and reactive power
//! set points) — shared by `vsc repro` and the tests so both run the same thing.

use vsc_config::{Action, Event, SimConfig};
use vsc_plant::GridParams;

/// The Table 6 variant of a design example: the grid of Table 7 when
/// `table7_grid`, Q_ref = `q_var` from the start, and a resistive load drawing
/// `p_w` at Vo_ref connected at 0.8 s (none when `p_w` is 0). Runs 1.6 s and
/// analyses the steady state over [1.2, 1.6] s.
pub fn table6_variant(base: &SimConfig, p_w: f64, q_var: f64, table7_grid: bool) -> SimConfig {
    let mut cfg = base.clone();
    if table7_grid {
        cfg.plant.grid = GridParams::table7();
    }
    cfg.controller.q_ref_var = q_var;
    let vo_ref = cfg.controller.vo_ref_v;
    if let Some(sc) = cfg.scenario.as_mut() {
        sc.duration_s = 1.6;
        sc.analysis_window_s = [1.2, 1.6];
        sc.events.clear();
        if p_w > 0.0 {
            sc.events.push(Event {
                t_s: 0.8,
                action: Action::LoadResistor(vo_ref * vo_ref / p_w),
            });
        }
    }
    cfg.name = format!(
        "{}-P{:.0}-Q{:.0}{}",
        base.name,
        p_w,
        q_var,
        if table7_grid { "-table7" } else { "" }
    );
    cfg
}
