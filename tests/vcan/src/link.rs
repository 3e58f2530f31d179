//! The state of a real CAN interface as the kernel reports it, read from
//! `ip -details -statistics -json link show dev IF` (iproute2): the
//! controller's error state, bit rate, `restart-ms`, error counters, the
//! CAN device statistics (restarts, bus errors, state changes) and the
//! packet counters; plus [`set`], which runs `ip link set dev IF ...`.
//!
//! Used by the real-controller tests (`can_pair.rs`, the emulated SJA1000
//! pair of the microVM). Parsing is separate from running `ip`, so it is
//! unit-tested by the normal `cargo test` on a captured output.
//!
//! Invariant: a field the kernel did not report is an error naming it, never
//! a default: a test cannot pass on a zero that was never measured.

use std::process::Command;

use serde_json::Value;

/// Errors reading or changing an interface with `ip`.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// `ip` could not be started.
    #[error("running ip {args}: {source}")]
    Spawn {
        /// The arguments.
        args: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// `ip` exited non-zero.
    #[error("ip {args} failed ({status}): {stderr}")]
    Failed {
        /// The arguments.
        args: String,
        /// Its exit status.
        status: std::process::ExitStatus,
        /// What it printed on stderr.
        stderr: String,
    },
    /// The JSON did not parse or lacks a field.
    #[error("ip -json link show of {iface}: {what}")]
    Parse {
        /// Interface name.
        iface: String,
        /// What is wrong.
        what: String,
    },
}

/// One snapshot of a CAN interface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CanLink {
    /// Interface name.
    pub iface: String,
    /// `operstate` (`UP`, `DOWN`, ...).
    pub operstate: String,
    /// Transmit queue length.
    pub txqlen: u64,
    /// Controller state: `ERROR-ACTIVE`, `ERROR-WARNING`, `ERROR-PASSIVE`,
    /// `BUS-OFF`, `STOPPED`, `SLEEPING`.
    pub state: String,
    /// Nominal bit rate, bit/s.
    pub bitrate: u64,
    /// Automatic restart delay after bus-off, ms (0 = manual).
    pub restart_ms: u64,
    /// Transmit error counter (TEC), if the driver reports it.
    pub tec: Option<u64>,
    /// Receive error counter (REC), if the driver reports it.
    pub rec: Option<u64>,
    /// CAN device statistics (`info_xstats`).
    pub xstats: CanXstats,
    /// Packet counters (`stats64`).
    pub stats: PacketStats,
}

/// The CAN device statistics (`struct can_device_stats`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CanXstats {
    /// Restarts after bus-off.
    pub restarts: u64,
    /// Bus errors.
    pub bus_error: u64,
    /// Arbitrations lost.
    pub arbitration_lost: u64,
    /// Changes to error-warning.
    pub error_warning: u64,
    /// Changes to error-passive.
    pub error_passive: u64,
    /// Changes to bus-off.
    pub bus_off: u64,
}

/// Interface packet counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PacketStats {
    /// Frames received.
    pub rx_packets: u64,
    /// Receive errors.
    pub rx_errors: u64,
    /// Frames dropped on receive.
    pub rx_dropped: u64,
    /// Receive overruns (the controller's FIFO was full).
    pub rx_over_errors: u64,
    /// Frames transmitted (confirmed by the controller).
    pub tx_packets: u64,
    /// Transmit errors.
    pub tx_errors: u64,
    /// Frames dropped on transmit.
    pub tx_dropped: u64,
}

fn run_ip(args: &[&str]) -> Result<Vec<u8>, LinkError> {
    let joined = args.join(" ");
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|source| LinkError::Spawn {
            args: joined.clone(),
            source,
        })?;
    if !out.status.success() {
        return Err(LinkError::Failed {
            args: joined,
            status: out.status,
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_owned(),
        });
    }
    Ok(out.stdout)
}

/// Reads the current state of `iface`.
pub fn show(iface: &str) -> Result<CanLink, LinkError> {
    let out = run_ip(&[
        "-details",
        "-statistics",
        "-json",
        "link",
        "show",
        "dev",
        iface,
    ])?;
    parse(iface, &out)
}

/// Runs `ip link set dev IFACE ARGS...` (e.g. `["down"]`, `["type", "can",
/// "bitrate", "125000"]`).
pub fn set(iface: &str, args: &[&str]) -> Result<(), LinkError> {
    let mut all = vec!["link", "set", "dev", iface];
    all.extend_from_slice(args);
    run_ip(&all).map(drop)
}

/// Parses the JSON `ip -details -statistics -json link show dev IFACE` printed.
pub fn parse(iface: &str, json: &[u8]) -> Result<CanLink, LinkError> {
    let err = |what: String| LinkError::Parse {
        iface: iface.to_owned(),
        what,
    };
    let v: Value = serde_json::from_slice(json).map_err(|e| err(e.to_string()))?;
    let link = v
        .as_array()
        .and_then(|a| a.first())
        .ok_or_else(|| err("not a one-element array".into()))?;
    let at = |path: &[&str]| -> Result<&Value, LinkError> {
        let mut x = link;
        for k in path {
            x = x
                .get(*k)
                .ok_or_else(|| err(format!("no {}", path.join("."))))?;
        }
        Ok(x)
    };
    let num = |path: &[&str]| -> Result<u64, LinkError> {
        at(path)?
            .as_u64()
            .ok_or_else(|| err(format!("{} is not a count", path.join("."))))
    };
    let text = |path: &[&str]| -> Result<String, LinkError> {
        at(path)?
            .as_str()
            .map(str::to_owned)
            .ok_or_else(|| err(format!("{} is not a string", path.join("."))))
    };
    let data = ["linkinfo", "info_data"];
    let xs = ["linkinfo", "info_xstats"];
    let kind = text(&["linkinfo", "info_kind"])?;
    if kind != "can" {
        return Err(err(format!("info_kind {kind:?}, not a CAN controller")));
    }
    let berr = |k: &str| num(&["linkinfo", "info_data", "berr_counter", k]).ok();
    Ok(CanLink {
        iface: text(&["ifname"])?,
        operstate: text(&["operstate"])?,
        txqlen: num(&["txqlen"])?,
        state: text(&[data[0], data[1], "state"])?,
        bitrate: num(&[data[0], data[1], "bittiming", "bitrate"])?,
        restart_ms: num(&[data[0], data[1], "restart_ms"])?,
        tec: berr("tx"),
        rec: berr("rx"),
        xstats: CanXstats {
            restarts: num(&[xs[0], xs[1], "restarts"])?,
            bus_error: num(&[xs[0], xs[1], "bus_error"])?,
            arbitration_lost: num(&[xs[0], xs[1], "arbitration_lost"])?,
            error_warning: num(&[xs[0], xs[1], "error_warning"])?,
            error_passive: num(&[xs[0], xs[1], "error_passive"])?,
            bus_off: num(&[xs[0], xs[1], "bus_off"])?,
        },
        stats: PacketStats {
            rx_packets: num(&["stats64", "rx", "packets"])?,
            rx_errors: num(&["stats64", "rx", "errors"])?,
            rx_dropped: num(&["stats64", "rx", "dropped"])?,
            rx_over_errors: num(&["stats64", "rx", "over_errors"])?,
            tx_packets: num(&["stats64", "tx", "packets"])?,
            tx_errors: num(&["stats64", "tx", "errors"])?,
            tx_dropped: num(&["stats64", "tx", "dropped"])?,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `ip -details -statistics -json link show dev can0` of the microVM's
    /// SJA1000 (iproute2 6.1, kernel 6.1) as set up by guest-run.sh; the
    /// packet counts edited to tell rx from tx.
    const CAN0: &str = r#"[{"ifindex":2,"ifname":"can0","flags":["NOARP","UP","LOWER_UP","ECHO"],"mtu":16,"qdisc":"pfifo_fast","operstate":"UP","linkmode":"DEFAULT","group":"default","txqlen":1000,"link_type":"can","promiscuity":0,"allmulti":0,"min_mtu":0,"max_mtu":0,"linkinfo":{"info_kind":"can","info_data":{"ctrlmode_supported":["LOOPBACK","LISTEN-ONLY","TRIPLE-SAMPLING","ONE-SHOT","BERR-REPORTING","PRESUME-ACK","CC-LEN8-DLC"],"state":"ERROR-ACTIVE","berr_counter":{"tx":0,"rx":0},"restart_ms":100,"bittiming":{"bitrate":1000000,"sample_point":"0.750","tq":125,"prop_seg":2,"phase_seg1":3,"phase_seg2":2,"sjw":1,"brp":1},"bittiming_const":{"name":"sja1000","tseg1":{"min":1,"max":16},"tseg2":{"min":1,"max":8},"sjw":{"min":1,"max":4},"brp":{"min":1,"max":64},"brp_inc":1},"clock":8000000},"info_xstats":{"restarts":0,"bus_error":0,"arbitration_lost":0,"error_warning":0,"error_passive":0,"bus_off":0}},"num_tx_queues":1,"num_rx_queues":1,"gso_max_size":65536,"gso_max_segs":65535,"tso_max_size":65536,"tso_max_segs":65535,"gro_max_size":65536,"parentbus":"pci","parentdev":"0000:00:03.0","stats64":{"rx":{"bytes":0,"packets":7,"errors":0,"dropped":0,"over_errors":0,"multicast":0},"tx":{"bytes":0,"packets":5,"errors":0,"dropped":0,"carrier_errors":0,"collisions":0}}}]"#;

    #[test]
    fn parses_the_state_counters_and_statistics() {
        let l = parse("can0", CAN0.as_bytes()).expect("valid");
        assert_eq!(l.iface, "can0");
        assert_eq!(l.state, "ERROR-ACTIVE");
        assert_eq!((l.bitrate, l.restart_ms, l.txqlen), (1_000_000, 100, 1000));
        assert_eq!((l.tec, l.rec), (Some(0), Some(0)));
        assert_eq!(l.xstats, CanXstats::default());
        assert_eq!((l.stats.rx_packets, l.stats.tx_packets), (7, 5));
        assert_eq!(l.operstate, "UP");
    }

    #[test]
    fn a_missing_field_is_an_error_naming_it() {
        let text = CAN0.replace(r#""restart_ms":100,"#, "");
        let e = parse("can0", text.as_bytes()).expect_err("no restart_ms");
        assert!(e.to_string().contains("restart_ms"), "{e}");
        let vcan = r#"[{"ifname":"vcan0","operstate":"UNKNOWN","txqlen":1000,"linkinfo":{"info_kind":"vcan"}}]"#;
        let e = parse("vcan0", vcan.as_bytes()).expect_err("not CAN");
        assert!(e.to_string().contains("vcan"), "{e}");
    }
}
