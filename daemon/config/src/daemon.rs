//! Validation of the daemon's tables (`[daemon]`, `[rt]`, `[bus]`) into the
//! typed settings `vscd` runs with.
//!
//! Invariant: a [`DaemonFile`] that exists is fully valid: its [`Rig`] passed
//! [`validate_rig`], every daemon value is inside its documented range, and
//! the `--emulate` sequence is in time order inside the run, and the DC-bus
//! design passed [`feasibility::check`] in its [`loop_context`]. The CAN
//! bus-load budget needs the wire format and is checked by `vscd` itself
//! (vsc-proto's `check_loop_rate`), after this.
//!
//! The `[scenario]` table is accepted (so a design example is also a daemon
//! configuration) but the daemon does not use it.

use std::path::Path;

use crate::raw::{RawBus, RawDaemon, RawFile, RawProtect, RawRt, RawSupervisor};
use crate::telemetry::{
    RecordParams, RemoteParams, TelemetryParams, record_params, remote_params, telemetry_params,
};
use crate::validate::{
    ConfigError, Rig, Shown, Topology, brief, design_inputs, out_of_range, validate_rig, within,
};
use vsc_control::feasibility::{self, Infeasible, LoopContext};
use vsc_control::report::DesignReport;
pub use vsc_tick::params::{ProtectParams, RtParams, SupervisorParams, Timing};

/// Highest CAN id base that leaves room for the highest message offset
/// (0x20, EmuCommand) in the 11-bit id space; vsc-proto's `CanBase::new`
/// checks the same bound.
pub const MAX_BASE_ID: u32 = 0x7FF - 0x20;

/// `[daemon]`, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct DaemonParams {
    /// Rig identifier.
    pub rig_id: String,
    /// Run length \[s\]; `None` = until a signal (rig) or the sequence's end (`--emulate`).
    pub duration_s: Option<f64>,
    /// Initial bus voltage of the emulated stage \[V\].
    pub vo_init_v: f64,
    /// Load of the `--emulate` sequence \[ohm\].
    pub load_ohm: f64,
    /// Load connection time \[s\].
    pub connect_s: f64,
    /// Load disconnection time \[s\].
    pub disconnect_s: f64,
    /// Live status line rate \[Hz\]; 0 = off.
    pub status_hz: f64,
}

impl DaemonParams {
    /// Length of an `--emulate` run \[s\]: `duration_s`, or the
    /// disconnection plus as long again as the load was on (at least 0.5 s),
    /// so the recovery is recorded.
    pub fn emulate_duration_s(&self) -> f64 {
        self.duration_s
            .unwrap_or_else(|| self.disconnect_s + (self.disconnect_s - self.connect_s).max(0.5))
    }
}

/// `[bus]`, validated.
#[derive(Clone, Debug, PartialEq)]
pub struct BusParams {
    /// SocketCAN interface.
    pub interface: String,
    /// CAN id base.
    pub base_id: u16,
    /// Nominal bit rate \[bit/s\]; 0 = virtual.
    pub bitrate: u32,
    /// CAN FD data bit rate \[bit/s\]; 0 = classic.
    pub fd_data_bitrate: u32,
    /// Bus-load ceiling, (0, 1].
    pub max_bus_load: f64,
    /// Socket receive buffer \[bytes\].
    pub rx_buffer_bytes: u32,
    /// Sampling periods without a fresh sample before a CAN timeout.
    pub can_timeout_periods: u32,
}

/// A validated daemon configuration file.
#[derive(Clone, Debug)]
pub struct DaemonFile {
    /// Name (from the file, or the given default).
    pub name: String,
    /// Controller, design and plant (`[plant]`, `[control]`).
    pub rig: Rig,
    /// `[daemon]`.
    pub daemon: DaemonParams,
    /// `[rt]`.
    pub rt: RtParams,
    /// `[bus]`.
    pub bus: BusParams,
    /// `[supervisor]`.
    pub supervisor: SupervisorParams,
    /// `[protect]`.
    pub protect: ProtectParams,
    /// `[telemetry]`.
    pub telemetry: TelemetryParams,
    /// `[remote]`.
    pub remote: RemoteParams,
    /// `[record]`.
    pub record: RecordParams,
    /// Where the DC-bus design runs: what its feasibility is judged
    /// against (also for a remote redesign).
    pub loop_context: LoopContext,
    /// The configured design's figures (with what it was judged feasible
    /// by): the one owner of its gains' figures and %I3.
    pub report: DesignReport,
    /// What is accepted but worth saying (every program prints these on
    /// stderr): a full-load step of the `--emulate` sequence that reaches a
    /// trip of `[protect]`.
    pub warnings: Vec<String>,
}

/// The context the DC-bus design is judged in ([`feasibility::check`]):
/// the voltage-loop period, the transport delay of the topology (one outer
/// period in the split one), the clamp, the current loop, the full load
/// (`daemon.load_ohm`) and the DC-bus trips.
pub fn loop_context(rig: &Rig, daemon: &DaemonParams, protect: &ProtectParams) -> LoopContext {
    let c = &rig.controller;
    LoopContext {
        ts_s: f64::from(c.voltage_divider) / c.f_sample_hz,
        delay_periods: match rig.topology {
            Topology::Full => 0,
            Topology::Split => 1,
        },
        ip_limit_a: c.ip_limit_a,
        current_bandwidth_hz: c.current.bandwidth_hz,
        load_ohm: daemon.load_ohm,
        vo_max_v: protect.vo_max_v,
        vo_min_v: protect.vo_min_v,
    }
}

/// Read and validate a daemon configuration file.
pub fn load_daemon_file(path: &Path) -> Result<DaemonFile, ConfigError> {
    let (text, stem) = crate::validate::read_file(path)?;
    parse_daemon_str(&text, &stem)
}

/// Parse and validate daemon configuration text.
pub fn parse_daemon_str(text: &str, default_name: &str) -> Result<DaemonFile, ConfigError> {
    let raw: RawFile = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
    validate_daemon(&raw, default_name)
}

/// Validate the daemon's view of a parsed file.
pub fn validate_daemon(raw: &RawFile, default_name: &str) -> Result<DaemonFile, ConfigError> {
    let rig = validate_rig(&raw.plant, &raw.control)?;
    let v1_peak = rig.design.plant.v1_peak;
    let daemon = daemon_params(&raw.daemon.clone().unwrap_or_default(), v1_peak)?;
    let rt = rt_params(&raw.rt.clone().unwrap_or_default())?;
    let bus = bus_params(&raw.bus.clone().unwrap_or_default())?;
    let vo_ref = rig.controller.vo_ref_v;
    let f_grid = rig.plant.grid.f_hz;
    let supervisor =
        supervisor_params(&raw.supervisor.clone().unwrap_or_default(), v1_peak, vo_ref)?;
    let protect = protect_params(
        &raw.protect.clone().unwrap_or_default(),
        v1_peak,
        vo_ref,
        f_grid,
        rig.controller.f_sample_hz,
    )?;
    if supervisor.precharge_v <= protect.vo_min_v {
        return Err(out_of_range(
            "supervisor.precharge_v",
            supervisor.precharge_v,
            format!("> protect.vo_min_v = {}", protect.vo_min_v),
        ));
    }
    let telemetry = telemetry_params(&raw.telemetry.clone().unwrap_or_default())?;
    let remote = remote_params(
        &raw.remote.clone().unwrap_or_default(),
        v1_peak,
        vo_ref,
        protect.vo_max_v,
    )?;
    let record = record_params(&raw.record.clone().unwrap_or_default())?;
    let loop_context = loop_context(&rig, &daemon, &protect);
    let report = feasibility::check(&rig.design, &loop_context)
        .and_then(|f| Ok(DesignReport::new(rig.design, f)?))
        .map_err(|reason| infeasible(&rig, &daemon, &protect, reason))?;
    let warnings = report
        .feasibility
        .trip
        .map(|t| {
            format!(
                "{} trips on a full-load step of the --emulate sequence: {t}{}",
                design_inputs(&rig.design_spec),
                judged_with(&rig, &daemon, &protect, &t)
            )
        })
        .into_iter()
        .collect();
    Ok(DaemonFile {
        name: file_name_key(raw.name.clone().unwrap_or_else(|| default_name.to_string()))?,
        rig,
        daemon,
        rt,
        bus,
        supervisor,
        protect,
        telemetry,
        remote,
        record,
        loop_context,
        report,
        warnings,
    })
}

/// Longest accepted `name`.
pub const MAX_NAME_LEN: usize = 128;

/// `name` names output files (`vsc sim`: `<out>/<name>.csv`), so it is one
/// file-name component: 1 ..= 128 characters, no path separator, no control
/// character, not `.` or `..`. A name that could leave `--out` is refused.
fn file_name_key(name: String) -> Result<String, ConfigError> {
    let ok = (1..=MAX_NAME_LEN).contains(&name.chars().count())
        && name != "."
        && name != ".."
        && !name
            .chars()
            .any(|c| c == '/' || c == '\\' || c.is_control());
    if ok {
        Ok(name)
    } else {
        Err(out_of_range(
            "name",
            format!("{name:?}"),
            "1 ..= 128 characters without '/', '\\' or control characters, not \".\" or \"..\" (a file name inside the output folder)",
        ))
    }
}

/// The error for the rig's design refused by [`feasibility::check`]: the
/// design's keys with their values, the reason, and the other keys the
/// reason depends on.
fn infeasible(
    rig: &Rig,
    daemon: &DaemonParams,
    protect: &ProtectParams,
    reason: Infeasible,
) -> ConfigError {
    ConfigError::Infeasible {
        design: design_inputs(&rig.design_spec),
        reason,
        context: judged_with(rig, daemon, protect, &reason),
    }
}

/// `; judged with KEY = VALUE, ...`: the keys besides the design's that a
/// feasibility reason depends on (empty when none).
fn judged_with(
    rig: &Rig,
    daemon: &DaemonParams,
    protect: &ProtectParams,
    reason: &Infeasible,
) -> String {
    let c = &rig.controller;
    let period = format!(
        "control.f_sample_hz = {}, control.voltage_divider = {}",
        c.f_sample_hz.shown(),
        c.voltage_divider
    );
    match reason {
        Infeasible::TfBelowPeriod { .. }
        | Infeasible::TiBelowPeriod { .. }
        | Infeasible::CrossoverAboveSampling { .. } => format!("; judged with {period}"),
        Infeasible::CrossoverAboveRipple { .. } | Infeasible::I3TooHigh { .. } => String::new(),
        Infeasible::Overvoltage { .. }
        | Infeasible::Undervoltage { .. }
        | Infeasible::NotSettled { .. }
        | Infeasible::Context { .. }
        | Infeasible::Analysis(_) => format!(
            "; judged with {period}, control.topology = {:?}, control.ip_limit_a = {}, control.current_bandwidth_hz = {}, daemon.load_ohm = {} (the full load), protect.vo_max_v = {}, protect.vo_min_v = {}",
            rig.topology.label(),
            brief(c.ip_limit_a),
            brief(c.current.bandwidth_hz),
            brief(daemon.load_ohm),
            brief(protect.vo_max_v),
            brief(protect.vo_min_v),
        ),
    }
}

fn supervisor_params(
    s: &RawSupervisor,
    v1_peak: f64,
    vo_ref: f64,
) -> Result<SupervisorParams, ConfigError> {
    let precharge_v = s.precharge_v.unwrap_or(0.9 * v1_peak);
    let precharge_v = within("supervisor.precharge_v", precharge_v, 0.0, vo_ref)?;
    let restarts = s.bus_off_restarts.unwrap_or(0);
    if restarts > 100 {
        return Err(out_of_range(
            "supervisor.bus_off_restarts",
            restarts,
            "0 (latch) ..= 100",
        ));
    }
    Ok(SupervisorParams {
        precharge_v,
        ramp_v_per_s: within(
            "supervisor.ramp_v_per_s",
            s.ramp_v_per_s.unwrap_or(1000.0),
            1.0,
            1e5,
        )?,
        safe_hold_s: within(
            "supervisor.safe_hold_s",
            s.safe_hold_s.unwrap_or(0.05),
            0.0,
            10.0,
        )?,
        bus_off_restarts: restarts,
        restart_delay_s: within(
            "supervisor.restart_delay_s",
            s.restart_delay_s.unwrap_or(1.0),
            0.0,
            3600.0,
        )?,
    })
}

fn protect_params(
    p: &RawProtect,
    v1_peak: f64,
    vo_ref: f64,
    f_grid: f64,
    f_sample: f64,
) -> Result<ProtectParams, ConfigError> {
    // The wire format's Samples ranges bound what can be measured at all.
    let vo_max_v = within(
        "protect.vo_max_v",
        p.vo_max_v.unwrap_or(1.2 * vo_ref),
        vo_ref * 1.01,
        1300.0,
    )?;
    let vo_min_v = within(
        "protect.vo_min_v",
        p.vo_min_v.unwrap_or(0.8 * v1_peak),
        0.0,
        vo_ref * 0.99,
    )?;
    let i_max_a = within("protect.i_max_a", p.i_max_a.unwrap_or(25.0), 0.1, 65.0)?;
    let v_min = within(
        "protect.grid_v_min_pu",
        p.grid_v_min_pu.unwrap_or(0.85),
        0.0,
        1.0,
    )?;
    let v_max = within(
        "protect.grid_v_max_pu",
        p.grid_v_max_pu.unwrap_or(1.15),
        1.0,
        2.0,
    )?;
    let f_min = within(
        "protect.grid_f_min_hz",
        p.grid_f_min_hz.unwrap_or(f_grid - 3.0),
        0.5 * f_grid,
        f_grid,
    )?;
    let f_max = within(
        "protect.grid_f_max_hz",
        p.grid_f_max_hz.unwrap_or(f_grid + 3.0),
        f_grid,
        1.5 * f_grid,
    )?;
    let window = p
        .e2e_window_periods
        .unwrap_or((0.1 * f_sample).round() as u32);
    if !(10..=10_000_000).contains(&window) {
        return Err(out_of_range(
            "protect.e2e_window_periods",
            window,
            "10 ..= 10000000",
        ));
    }
    let max_errors = p.e2e_max_errors.unwrap_or(window / 100);
    if max_errors >= window || max_errors > 10_000 {
        return Err(out_of_range(
            "protect.e2e_max_errors",
            max_errors,
            format!("0 ..= 10000 and < protect.e2e_window_periods = {window}"),
        ));
    }
    Ok(ProtectParams {
        vo_max_v,
        vo_min_v,
        i_max_a,
        grid_v_min_v: v_min * v1_peak,
        grid_v_max_v: v_max * v1_peak,
        grid_f_min_hz: f_min,
        grid_f_max_hz: f_max,
        ride_through_s: within(
            "protect.ride_through_s",
            p.ride_through_s.unwrap_or(1.0),
            0.0,
            60.0,
        )?,
        pll_unlock_s: within(
            "protect.pll_unlock_s",
            p.pll_unlock_s.unwrap_or(0.1),
            0.0,
            60.0,
        )?,
        e2e_max_errors: max_errors,
        e2e_window_periods: window,
        stuck_s: within("protect.stuck_s", p.stuck_s.unwrap_or(0.02), 0.0, 1.0)?,
        stuck_current_s: within(
            "protect.stuck_current_s",
            p.stuck_current_s.unwrap_or(0.002),
            0.0,
            1.0,
        )?,
    })
}

fn daemon_params(d: &RawDaemon, v1_peak: f64) -> Result<DaemonParams, ConfigError> {
    // The rig id is a zenoh key chunk (vsc/<rig-id>/...) and part of MCAP
    // file names: no '/', '*', '$', '?', '#' or spaces.
    if d.rig_id.is_empty()
        || d.rig_id.len() > 64
        || !d
            .rig_id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        return Err(out_of_range(
            "daemon.rig_id",
            format!("{:?}", d.rig_id),
            "1 ..= 64 characters of A-Z a-z 0-9 - _ .",
        ));
    }
    let duration = within("daemon.duration_s", d.duration_s, 0.0, 1e7)?;
    let vo_init_v = match d.vo_init_v {
        Some(v) => within("daemon.vo_init_v", v, 0.0, 1000.0)?,
        None => v1_peak,
    };
    let load_ohm = within("daemon.load_ohm", d.load_ohm, 1.0, 1310.0)?;
    let connect_s = within("daemon.connect_s", d.connect_s, 0.0, 1e6)?;
    let disconnect_s = within("daemon.disconnect_s", d.disconnect_s, 0.0, 1e6)?;
    if disconnect_s <= connect_s {
        return Err(out_of_range(
            "daemon.disconnect_s",
            disconnect_s,
            format!("> daemon.connect_s = {connect_s}"),
        ));
    }
    if duration > 0.0 && duration <= disconnect_s {
        return Err(out_of_range(
            "daemon.duration_s",
            duration,
            format!("0 (until the end of the sequence) or > daemon.disconnect_s = {disconnect_s}"),
        ));
    }
    Ok(DaemonParams {
        rig_id: d.rig_id.clone(),
        duration_s: (duration > 0.0).then_some(duration),
        vo_init_v,
        load_ohm,
        connect_s,
        disconnect_s,
        status_hz: within("daemon.status_hz", d.status_hz, 0.0, 50.0)?,
    })
}

fn rt_params(r: &RawRt) -> Result<RtParams, ConfigError> {
    let priority = match r.priority {
        0 => None,
        p @ 1..=99 => Some(p as u8),
        p => {
            return Err(out_of_range(
                "rt.priority",
                p,
                "0 (normal scheduler) ..= 99",
            ));
        }
    };
    let cpu = match r.cpu {
        Some(c) if c >= 1024 => return Err(out_of_range("rt.cpu", c, "0 ..= 1023")),
        c => c.map(|c| c as usize),
    };
    let timing = match r.timing.as_str() {
        "timer" => Timing::Timer,
        "sample" => Timing::Sample,
        other => {
            return Err(out_of_range(
                "rt.timing",
                format!("\"{other}\""),
                "\"timer\" or \"sample\"",
            ));
        }
    };
    if r.overrun_limit > 1_000_000 {
        return Err(out_of_range(
            "rt.overrun_limit",
            r.overrun_limit,
            "0 (never a fault) ..= 1000000",
        ));
    }
    Ok(RtParams {
        priority,
        cpu,
        mlockall: r.mlockall,
        timing,
        overrun_limit: r.overrun_limit,
        cpu_dma_latency_zero: r.cpu_dma_latency_zero,
    })
}

fn bus_params(b: &RawBus) -> Result<BusParams, ConfigError> {
    // IFNAMSIZ is 16 including the terminating NUL.
    if b.interface.is_empty() || b.interface.len() > 15 || b.interface.contains(['/', ' ', '\0']) {
        return Err(out_of_range(
            "bus.interface",
            format!("{:?}", b.interface),
            "a network interface name of 1 ..= 15 characters without '/' or spaces",
        ));
    }
    if b.base_id > MAX_BASE_ID {
        return Err(out_of_range(
            "bus.base_id",
            format!("{:#05x}", b.base_id),
            format!("0 ..= {MAX_BASE_ID:#05x} (base + 0x20 must be an 11-bit id)"),
        ));
    }
    if b.bitrate != 0 && !(10_000..=1_000_000).contains(&b.bitrate) {
        return Err(out_of_range(
            "bus.bitrate",
            b.bitrate,
            "0 (virtual, vcan) or 10000 ..= 1000000 bit/s",
        ));
    }
    if b.fd_data_bitrate != 0 {
        if b.bitrate == 0 {
            return Err(out_of_range(
                "bus.fd_data_bitrate",
                b.fd_data_bitrate,
                "0 when bus.bitrate = 0 (a virtual bus has no data phase)",
            ));
        }
        if !(b.bitrate..=8_000_000).contains(&b.fd_data_bitrate) {
            return Err(out_of_range(
                "bus.fd_data_bitrate",
                b.fd_data_bitrate,
                format!(
                    "0 (classic CAN) or bus.bitrate = {} ..= 8000000 bit/s",
                    b.bitrate
                ),
            ));
        }
    }
    let max_bus_load = b.max_bus_load;
    if !(max_bus_load.is_finite() && max_bus_load > 0.0 && max_bus_load <= 1.0) {
        return Err(out_of_range(
            "bus.max_bus_load",
            max_bus_load,
            "0 < load <= 1",
        ));
    }
    if !(4096..=(64 << 20)).contains(&b.rx_buffer_bytes) {
        return Err(out_of_range(
            "bus.rx_buffer_bytes",
            b.rx_buffer_bytes,
            "4096 ..= 67108864",
        ));
    }
    if !(2..=100_000).contains(&b.can_timeout_periods) {
        return Err(out_of_range(
            "bus.can_timeout_periods",
            b.can_timeout_periods,
            "2 ..= 100000",
        ));
    }
    Ok(BusParams {
        interface: b.interface.clone(),
        base_id: b.base_id as u16,
        bitrate: b.bitrate,
        fd_data_bitrate: b.fd_data_bitrate,
        max_bus_load,
        rx_buffer_bytes: b.rx_buffer_bytes,
        can_timeout_periods: b.can_timeout_periods,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "[control]\nnatural_freq_hz = 12.93\n";

    fn err(extra: &str) -> String {
        match parse_daemon_str(&format!("{BASE}{extra}"), "t") {
            Ok(_) => panic!("accepted: {extra}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn defaults_are_the_paper_sequence_on_vcan0() {
        let f = parse_daemon_str(BASE, "t").expect("valid");
        assert_eq!(f.bus.interface, "vcan0");
        assert_eq!(f.bus.base_id, 0x100);
        assert_eq!(f.rt.timing, Timing::Sample);
        assert_eq!(f.rt.priority, Some(80));
        assert!((f.daemon.vo_init_v - 230.0 * 2f64.sqrt()).abs() < 1e-9);
        assert!((f.daemon.load_ohm - 166.667).abs() < 1e-3);
        // Disconnect at 1.6 s plus the 0.8 s the load was on.
        assert!((f.daemon.emulate_duration_s() - 2.4).abs() < 1e-12);
    }

    #[test]
    fn errors_name_key_value_and_range() {
        let e = err("[rt]\npriority = 120\n");
        assert!(
            e.contains("rt.priority") && e.contains("120") && e.contains("99"),
            "{e}"
        );
        let e = err("[rt]\ntiming = \"fast\"\n");
        assert!(e.contains("rt.timing") && e.contains("fast"), "{e}");
        let e = err("[bus]\nbase_id = 0x7f0\n");
        assert!(e.contains("bus.base_id") && e.contains("0x7f0"), "{e}");
        let e = err("[bus]\nbitrate = 5\n");
        assert!(e.contains("bus.bitrate") && e.contains("10000"), "{e}");
        let e = err("[bus]\nmax_bus_load = 1.5\n");
        assert!(e.contains("bus.max_bus_load") && e.contains("1.5"), "{e}");
        let e = err("[daemon]\nconnect_s = 2.0\n");
        assert!(
            e.contains("daemon.disconnect_s") && e.contains("connect_s = 2"),
            "{e}"
        );
        let e = err("[bus]\nspeed = 1\n");
        assert!(e.contains("speed"), "{e}");
        let e = err("[protect]\nvo_max_v = 390\n");
        assert!(
            e.contains("protect.vo_max_v") && e.contains("390") && e.contains("404"),
            "{e}"
        );
        let e = err("[protect]\ni_max_a = 80\n");
        assert!(e.contains("protect.i_max_a") && e.contains("65"), "{e}");
        let e = err("[protect]\ne2e_window_periods = 100\ne2e_max_errors = 100\n");
        assert!(
            e.contains("protect.e2e_max_errors") && e.contains("100"),
            "{e}"
        );
        let e = err("[supervisor]\nprecharge_v = 250\n");
        assert!(
            e.contains("supervisor.precharge_v") && e.contains("vo_min_v"),
            "{e}"
        );
        let e = err("[supervisor]\nramp_v_per_s = 0\n");
        assert!(
            e.contains("supervisor.ramp_v_per_s") && e.contains("1 ..="),
            "{e}"
        );
        let e = err("[protect]\nvo_limit = 1\n");
        assert!(e.contains("vo_limit"), "{e}");
    }

    #[test]
    fn protection_defaults_follow_the_rig() {
        let f = parse_daemon_str(BASE, "t").expect("valid");
        let peak = 230.0 * 2f64.sqrt();
        let p = f.protect;
        assert!((p.vo_max_v - 480.0).abs() < 1e-9);
        assert!((p.vo_min_v - 0.8 * peak).abs() < 1e-9);
        assert!((p.grid_v_min_v - 0.85 * peak).abs() < 1e-9);
        assert_eq!((p.grid_f_min_hz, p.grid_f_max_hz), (47.0, 53.0));
        // 0.1 s at 20 kHz, 1 % of it.
        assert_eq!((p.e2e_window_periods, p.e2e_max_errors), (2000, 20));
        assert!((f.supervisor.precharge_v - 0.9 * peak).abs() < 1e-9);
        assert_eq!(f.supervisor.bus_off_restarts, 0);
    }
}
