//! The daemon's configuration: the file (or the embedded default, design
//! example 2) validated by `vsc_config::daemon`, then the CAN bus-load
//! budget (vsc-proto) checked against the sampling rate.
//!
//! Invariant: a [`Settings`] that exists has a loop rate the configured bus
//! carries under `bus.max_bus_load` (a virtual bus, bitrate 0, carries any).

use std::path::Path;

use vsc_config::ConfigError;
use vsc_config::Topology;
use vsc_config::daemon::{DaemonFile, parse_daemon_str};
use vsc_proto::{
    BaseError, Bitrate, BusLoad, BusLoadError, CanBase, check_loop_rate, check_outer_rate,
};

/// `config/example2.toml`: design example 2 and the paper's sequence, in the
/// full topology at the paper's rates (voltage loop 4 kHz).
pub const EXAMPLE2: &str = include_str!("../../../config/example2.toml");

/// Name of the embedded default.
pub const DEFAULT_NAME: &str = "example2-split (embedded)";

/// The voltage-loop divider of the embedded default: 20 kHz / 10 = 2 kHz,
/// the outer rate classic CAN at 1 Mbit/s carries (56.7 % load).
pub const DEFAULT_DIVIDER: u32 = 10;

/// `text` (a configuration whose `[control]` table has no `topology` and
/// sets `voltage_divider = 5`, as the examples do) in `topology` with the
/// voltage loop at f_sample / `divider`. The one place that rewrites an
/// example's rates, for the embedded default, the tests and benchmarks.
pub fn in_topology(text: &str, topology: Topology, divider: u32) -> String {
    let name = match topology {
        Topology::Full => "full",
        Topology::Split => "split",
    };
    let out = text
        .replacen(
            "[control]\n",
            &format!("[control]\ntopology = \"{name}\"\n"),
            1,
        )
        .replacen(
            "\nvoltage_divider = 5",
            &format!("\nvoltage_divider = {divider}"),
            1,
        );
    assert!(
        out.contains("topology = ") && out.contains(&format!("voltage_divider = {divider}")),
        "in_topology: the text has no [control] table with voltage_divider = 5"
    );
    out
}

/// The configuration `vscd --emulate` uses without a file: design example 2
/// and the paper's sequence in the split topology at 2 kHz, the topology a
/// physical rig runs and the one that held in real time on a 2-core machine
/// (20 of 20 runs within bounds, none tripped, against 15 of 20 and 4 trips
/// for the full topology: README, real time).
pub fn default_config() -> String {
    in_topology(EXAMPLE2, Topology::Split, DEFAULT_DIVIDER)
}

/// Design example 2 exactly as `config/example2.toml` says (full topology),
/// for runs that need the daemon's own current loop (%I3 from the daemon).
pub fn example2() -> Result<Settings, SettingsError> {
    from_str(EXAMPLE2, "example2")
}

/// A configuration problem (exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum SettingsError {
    /// Parse or range error of the file (names key, value and range).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The loop's traffic does not fit on the configured bus.
    #[error("bus.bitrate = {bitrate}{fd}: {source}")]
    BusLoad {
        /// Nominal bit rate.
        bitrate: u32,
        /// ", bus.fd_data_bitrate = N" or empty.
        fd: String,
        /// The budget error (names the highest sampling rate that fits).
        source: BusLoadError,
    },
    /// The CAN id base is outside the 11-bit space.
    #[error("bus.base_id: {0}")]
    Base(#[from] BaseError),
}

impl SettingsError {
    /// The highest loop rate that fits, for a bus-load error \[Hz\].
    pub fn max_rate_hz(&self) -> Option<f64> {
        match self {
            SettingsError::BusLoad {
                source:
                    BusLoadError::TooHigh { max_rate_hz, .. }
                    | BusLoadError::OuterRateTooHigh { max_rate_hz, .. },
                ..
            } => Some(*max_rate_hz),
            _ => None,
        }
    }
}

/// Everything the daemon runs with.
#[derive(Clone, Debug)]
pub struct Settings {
    /// The validated file.
    pub file: DaemonFile,
    /// CAN id base.
    pub base: CanBase,
    /// The bus as the budget sees it.
    pub bitrate: Bitrate,
    /// Planned load of the loop's traffic (0 on a virtual bus).
    pub bus_load: BusLoad,
    /// The configuration text as read (recorded with the run).
    pub text: String,
}

impl Settings {
    /// Sampling period \[ns\] ([`vsc_config::Rig::period_ns`]).
    pub fn period_ns(&self) -> u64 {
        self.file.rig.period_ns()
    }

    /// Period of the daemon's RT loop \[ns\]
    /// ([`vsc_config::Rig::loop_period_ns`]).
    pub fn loop_period_ns(&self) -> u64 {
        self.file.rig.loop_period_ns()
    }
}

/// Reads and validates `path`, or the embedded default when `None`.
pub fn load(path: Option<&Path>) -> Result<Settings, SettingsError> {
    match path {
        None => from_str(&default_config(), DEFAULT_NAME),
        Some(p) => {
            let (text, stem) = vsc_config::validate::read_file(p)?;
            from_str(&text, &stem)
        }
    }
}

/// Validates configuration text.
pub fn from_str(text: &str, default_name: &str) -> Result<Settings, SettingsError> {
    let file = parse_daemon_str(text, default_name)?;
    let base = CanBase::new(file.bus.base_id)?;
    let bitrate = Bitrate::from_rates(file.bus.bitrate, file.bus.fd_data_bitrate);
    let c = &file.rig.controller;
    let budget = match file.rig.topology {
        // Samples + Duty every sampling period.
        Topology::Full => check_loop_rate(bitrate, c.f_sample_hz, file.bus.max_bus_load),
        // StageReport + Reference every outer period.
        Topology::Split => check_outer_rate(
            bitrate,
            c.f_sample_hz / f64::from(c.voltage_divider),
            file.bus.max_bus_load,
        ),
    };
    let bus_load = budget.map_err(|source| SettingsError::BusLoad {
        bitrate: file.bus.bitrate,
        fd: if file.bus.fd_data_bitrate > 0 {
            format!(", bus.fd_data_bitrate = {}", file.bus.fd_data_bitrate)
        } else {
            String::new()
        },
        source,
    })?;
    Ok(Settings {
        file,
        base,
        bitrate,
        bus_load,
        text: text.to_string(),
    })
}

/// Test only (`vscd --emulate --force-bus-budget`): as [`load`], but a loop
/// rate the configured bus cannot carry is let through (`bus_load` then
/// holds the planned load, above the ceiling), so an emulated run on a
/// modelled bus shows what the budget prevents. Every other check stands.
#[doc(hidden)]
pub fn load_over_budget(path: Option<&Path>) -> Result<Settings, SettingsError> {
    let (text, name) = match path {
        None => (default_config(), DEFAULT_NAME.to_string()),
        Some(p) => vsc_config::validate::read_file(p)?,
    };
    match from_str(&text, &name) {
        Err(SettingsError::BusLoad { .. }) => {
            let file = parse_daemon_str(&text, &name)?;
            let base = CanBase::new(file.bus.base_id)?;
            let bitrate = Bitrate::from_rates(file.bus.bitrate, file.bus.fd_data_bitrate);
            let c = &file.rig.controller;
            let traffic = match file.rig.topology {
                Topology::Full => vsc_proto::busload::loop_traffic(c.f_sample_hz),
                Topology::Split => {
                    vsc_proto::busload::split_traffic(c.f_sample_hz / f64::from(c.voltage_divider))
                }
            };
            Ok(Settings {
                bus_load: vsc_proto::bus_load(bitrate, &traffic),
                file,
                base,
                bitrate,
                text,
            })
        }
        r => r,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_default_is_design_example_2_split_at_2_khz_on_a_virtual_bus() {
        let s = load(None).expect("embedded default is valid");
        assert_eq!(s.file.name, "example2");
        assert!((s.file.rig.design.omega_n / core::f64::consts::TAU - 12.93).abs() < 1e-9);
        assert_eq!(s.file.rig.topology, Topology::Split);
        assert_eq!(s.bitrate, Bitrate::Virtual);
        assert_eq!(s.bus_load.load, 0.0);
        assert_eq!(s.period_ns(), 50_000);
        assert_eq!(s.loop_period_ns(), 500_000);
        // The same design as the file's (the rates aside): the gains agree.
        let full = example2().expect("example2.toml is valid");
        assert_eq!(full.file.rig.topology, Topology::Full);
        assert_eq!(full.loop_period_ns(), 50_000);
        assert_eq!(full.file.rig.design.kp, s.file.rig.design.kp);
        assert_eq!(full.file.rig.design.ti, s.file.rig.design.ti);
        assert_eq!(full.file.rig.design.tf, s.file.rig.design.tf);
        // 2 kHz split fits the classic 1 Mbit/s bus a rig would use.
        let on_bus = from_str(
            &format!("{}\n[bus]\nbitrate = 1000000\n", default_config()),
            "t",
        )
        .expect("the default fits 1 Mbit/s");
        assert!(on_bus.bus_load.load < 0.6, "{}", on_bus.bus_load.load);
    }

    #[test]
    fn classic_1_mbit_refuses_20_khz_and_names_the_rate_that_fits() {
        let text = format!("{EXAMPLE2}\n[bus]\nbitrate = 1000000\n");
        let e = from_str(&text, "t").expect_err("20 kHz does not fit on 1 Mbit/s");
        // 135-bit worst-case frames: (0.8 - 200 * 135e-6) / (2 * 135e-6) = 2863 Hz.
        let max = e.max_rate_hz().expect("a bus-load error");
        assert!((max - 2862.96).abs() < 0.1, "{max}");
        let msg = e.to_string();
        assert!(
            msg.contains("bus.bitrate = 1000000") && msg.contains("2863 Hz"),
            "{msg}"
        );
        // CAN FD 1/5 Mbit/s does not carry it either (about 7.1 kHz at 80 %).
        let fd = format!("{EXAMPLE2}\n[bus]\nbitrate = 1000000\nfd_data_bitrate = 5000000\n");
        let e = from_str(&fd, "t").expect_err("FD 1/5 does not carry 20 kHz");
        let max = e.max_rate_hz().expect("a bus-load error");
        assert!(max > 6_000.0 && max < 8_000.0, "{max}");
    }

    #[test]
    fn split_fits_classic_1_mbit_at_2_khz_and_fd_at_4_khz() {
        let split = |divider: u32, bus: &str| {
            let text = in_topology(EXAMPLE2, Topology::Split, divider);
            from_str(&format!("{text}\n[bus]\n{bus}"), "t")
        };
        // 2 kHz: 2 x 2000 + 200 frames/s of 135 bits = 56.7 % of 1 Mbit/s.
        let s = split(10, "bitrate = 1000000\n").expect("2 kHz split fits 1 Mbit/s");
        assert!(
            (s.bus_load.load - 0.567).abs() < 1e-3,
            "{}",
            s.bus_load.load
        );
        assert_eq!(s.loop_period_ns(), 500_000);
        // 4 kHz does not fit classic 1 Mbit/s: the error names 2863 Hz.
        let e = split(5, "bitrate = 1000000\n").expect_err("4 kHz split on 1 Mbit/s");
        let max = e.max_rate_hz().expect("a bus-load error");
        assert!((max - 2862.96).abs() < 0.1, "{max}");
        // 4 kHz fits CAN FD 1/5 Mbit/s, and 1 kHz fits classic 500 kbit/s.
        let s = split(5, "bitrate = 1000000\nfd_data_bitrate = 5000000\n").expect("FD 4 kHz");
        assert!(s.bus_load.load < 0.8, "{}", s.bus_load.load);
        split(20, "bitrate = 500000\n").expect("1 kHz split fits 500 kbit/s");
        // An unknown topology names the key, the value and the choices.
        let bad = EXAMPLE2.replace("[control]\n", "[control]\ntopology = \"half\"\n");
        let msg = from_str(&bad, "t")
            .expect_err("unknown topology")
            .to_string();
        assert!(
            msg.contains("control.topology")
                && msg.contains("\"half\"")
                && msg.contains("\"split\""),
            "{msg}"
        );
    }

    #[test]
    fn load_over_budget_lets_only_the_budget_through() {
        let dir = std::env::temp_dir().join(format!("vscd-over-budget-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let over = dir.join("over.toml");
        std::fs::write(&over, format!("{EXAMPLE2}\n[bus]\nbitrate = 1000000\n")).expect("write");
        assert!(load(Some(&over)).is_err());
        let s = load_over_budget(Some(&over)).expect("the budget is forced");
        assert_eq!(s.bitrate, Bitrate::Classic { bps: 1_000_000 });
        // 20 kHz x 2 x 135 us + 200 Hz x 135 us = 542.7 %.
        assert!(
            (s.bus_load.load - 5.427).abs() < 1e-9,
            "{}",
            s.bus_load.load
        );
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, format!("{EXAMPLE2}\n[bus]\nbitrate = 5\n")).expect("write");
        assert!(matches!(
            load_over_budget(Some(&bad)),
            Err(SettingsError::Config(_))
        ));
        assert_eq!(
            load_over_budget(None).expect("default").bitrate,
            Bitrate::Virtual
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
