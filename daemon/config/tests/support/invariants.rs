//! Checks that a configuration which validated is inside the documented
//! ranges of `config/README.md`, shared by `tests/no_panic.rs` and the
//! `config_toml` fuzz target (`fuzz/fuzz_targets/config_toml.rs` includes
//! this file by path, so it uses only `vsc_config` and `std`).
//!
//! Each check returns the first violated invariant as text, so a property
//! test can report it and a fuzz target can panic with it.

use vsc_config::daemon::{DaemonFile, MAX_BASE_ID};
use vsc_config::{Rig, SimConfig};

fn ensure(ok: bool, what: impl FnOnce() -> String) -> Result<(), String> {
    if ok { Ok(()) } else { Err(what()) }
}

fn in_range(name: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
    ensure(v.is_finite() && (lo..=hi).contains(&v), || {
        format!("{name} = {v} outside {lo} ..= {hi}")
    })
}

/// `[plant]` and `[control]` as the design, the controller and the plant got them.
pub fn check_rig(rig: &Rig) -> Result<(), String> {
    let (p, c) = (&rig.plant, &rig.controller);
    in_range("plant.f_sw_hz", p.f_sw_hz, 1e3, 1e5)?;
    in_range("plant.grid_freq_hz", p.grid.f_hz, 40.0, 70.0)?;
    in_range("plant.grid_rms_v", p.grid.v_rms, 1.0, 1000.0)?;
    in_range("plant.ls_h", p.ls_h, 1e-5, 1.0)?;
    in_range("plant.co_f", p.co_f, 1e-6, 10.0)?;
    in_range("plant.rs_ohm", p.rs_ohm, 0.0, 10.0)?;
    in_range("control.f_sample_hz", c.f_sample_hz, 1e3, 2e5)?;
    ensure(
        (c.f_sample_hz - 2.0 * p.f_sw_hz).abs() <= 1e-6 * c.f_sample_hz,
        || format!("f_sample {} != 2 * f_sw {}", c.f_sample_hz, p.f_sw_hz),
    )?;
    ensure((1..=1000).contains(&c.voltage_divider), || {
        format!("control.voltage_divider = {}", c.voltage_divider)
    })?;
    in_range("control.ip_limit_a", c.ip_limit_a, 0.1, 1e3)?;
    in_range("control.q_ref_var", c.q_ref_var, -1e5, 1e5)?;
    let v1_peak = p.grid.v_rms * core::f64::consts::SQRT_2;
    ensure(c.vo_ref_v.is_finite() && c.vo_ref_v > v1_peak, || {
        format!(
            "control.vo_ref_v = {} not above the grid peak {v1_peak}",
            c.vo_ref_v
        )
    })?;
    in_range(
        "control.current_bandwidth_hz",
        c.current.bandwidth_hz,
        10.0,
        c.f_sample_hz / 10.0,
    )?;
    let d = &rig.design;
    ensure(
        [d.kp, d.ti, d.omega_n].iter().all(|x| x.is_finite()) && d.ti > 0.0 && d.omega_n > 0.0,
        || format!("design not finite/positive: {d:?}"),
    )
}

/// A whole simulation configuration, scenario included.
pub fn check_sim(c: &SimConfig) -> Result<(), String> {
    check_rig(&Rig {
        design_spec: c.design_spec,
        design: c.design,
        controller: c.controller,
        plant: c.plant,
        topology: c.topology,
    })?;
    let Some(s) = &c.scenario else { return Ok(()) };
    in_range("scenario.duration_s", s.duration_s, 1e-3, 3600.0)?;
    in_range("scenario.vo_init_v", s.vo_init_v, 0.0, 1000.0)?;
    let [a, b] = s.analysis_window_s;
    let cycle = 1.0 / c.plant.grid.f_hz;
    ensure(
        a >= -1e-9 && b <= s.duration_s && b - a >= cycle * (1.0 - 1e-6),
        || {
            format!(
                "analysis window [{a}, {b}] in {} s, cycle {cycle}",
                s.duration_s
            )
        },
    )?;
    let mut last = 0.0;
    for (i, e) in s.events.iter().enumerate() {
        ensure(e.t_s >= last && e.t_s <= s.duration_s, || {
            format!("scenario.events[{i}].t_s = {} (previous {last})", e.t_s)
        })?;
        last = e.t_s;
    }
    Ok(())
}

/// The feasibility figures of an accepted design (config/README.md,
/// "Designs checked as a whole").
fn check_feasibility(
    d: &vsc_config::feasibility::Feasibility,
    vo_max_v: f64,
    ts_s: f64,
    tf: f64,
    ti: f64,
) -> Result<(), String> {
    in_range("feasibility %I3", d.i3_percent, 0.0, 50.0)?;
    ensure(tf == 0.0 || tf >= ts_s, || format!("Tf {tf} < T_v {ts_s}"))?;
    ensure(ti >= ts_s, || format!("Ti {ti} < T_v {ts_s}"))?;
    // A peak at the trip is accepted for a file, but always reported.
    ensure(d.disconnection.max_v < vo_max_v || d.trip.is_some(), || {
        format!(
            "peak {} >= vo_max_v {vo_max_v} not reported",
            d.disconnection.max_v
        )
    })
}

/// A whole daemon configuration.
pub fn check_daemon(f: &DaemonFile) -> Result<(), String> {
    check_rig(&f.rig)?;
    check_feasibility(
        &f.report.feasibility,
        f.protect.vo_max_v,
        f.loop_context.ts_s,
        f.rig.design.tf,
        f.rig.design.ti,
    )?;
    let d = &f.daemon;
    ensure(
        (1..=64).contains(&d.rig_id.len()) && !d.rig_id.chars().any(char::is_control),
        || format!("daemon.rig_id = {:?}", d.rig_id),
    )?;
    in_range("daemon.load_ohm", d.load_ohm, 1.0, 1310.0)?;
    in_range("daemon.status_hz", d.status_hz, 0.0, 50.0)?;
    in_range("daemon.vo_init_v", d.vo_init_v, 0.0, 1000.0)?;
    ensure(d.connect_s >= 0.0 && d.disconnect_s > d.connect_s, || {
        format!(
            "daemon.connect_s {} / disconnect_s {}",
            d.connect_s, d.disconnect_s
        )
    })?;
    if let Some(t) = d.duration_s {
        ensure(t > d.disconnect_s && t <= 1e7, || {
            format!("daemon.duration_s = {t}")
        })?;
    }
    ensure(d.emulate_duration_s() > d.disconnect_s, || {
        format!("emulate duration {} <= disconnect", d.emulate_duration_s())
    })?;
    let rt = &f.rt;
    ensure(rt.priority.is_none_or(|p| (1..=99).contains(&p)), || {
        format!("rt.priority = {:?}", rt.priority)
    })?;
    ensure(rt.cpu.is_none_or(|c| c < 1024), || {
        format!("rt.cpu = {:?}", rt.cpu)
    })?;
    ensure(rt.overrun_limit <= 1_000_000, || {
        format!("rt.overrun_limit = {}", rt.overrun_limit)
    })?;
    let b = &f.bus;
    ensure(
        (1..=15).contains(&b.interface.len()) && !b.interface.contains(['/', ' ', '\0']),
        || format!("bus.interface = {:?}", b.interface),
    )?;
    ensure(u32::from(b.base_id) <= MAX_BASE_ID, || {
        format!("bus.base_id = {:#x}", b.base_id)
    })?;
    ensure(
        b.bitrate == 0 || (10_000..=1_000_000).contains(&b.bitrate),
        || format!("bus.bitrate = {}", b.bitrate),
    )?;
    ensure(
        b.fd_data_bitrate == 0
            || (b.bitrate != 0 && (b.bitrate..=8_000_000).contains(&b.fd_data_bitrate)),
        || {
            format!(
                "bus.fd_data_bitrate = {} (bitrate {})",
                b.fd_data_bitrate, b.bitrate
            )
        },
    )?;
    ensure(
        b.max_bus_load.is_finite() && b.max_bus_load > 0.0 && b.max_bus_load <= 1.0,
        || format!("bus.max_bus_load = {}", b.max_bus_load),
    )?;
    ensure((4096..=64 << 20).contains(&b.rx_buffer_bytes), || {
        format!("bus.rx_buffer_bytes = {}", b.rx_buffer_bytes)
    })?;
    ensure((2..=100_000).contains(&b.can_timeout_periods), || {
        format!("bus.can_timeout_periods = {}", b.can_timeout_periods)
    })
}
