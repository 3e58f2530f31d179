//! `vsc bus-load CONFIG`: the worst-case (bit-stuffed) CAN load of the
//! control loop's traffic for a configuration's `[bus]` and topology, the
//! same check `vscd` makes at start-up: Samples + Duty every sampling
//! period (full), StageReport + Reference every outer period (split), plus
//! both 100 Hz heartbeats.

use std::path::Path;

use anyhow::{Result, bail};
use serde::Serialize;
use vsc_config::Topology;
use vsc_proto::busload::{loop_traffic, split_traffic};
use vsc_proto::{Bitrate, bus_load, max_loop_rate, max_outer_rate};

#[derive(Serialize)]
struct Out {
    /// "full" or "split".
    topology: &'static str,
    bitrate_bps: u32,
    fd_data_bitrate_bps: u32,
    /// Rate of the loop that crosses the bus: the sampling rate (full) or
    /// the outer rate (split).
    sampling_rate_hz: f64,
    frames_per_s: f64,
    load: f64,
    max_bus_load: f64,
    /// Highest sampling rate under `max_bus_load` (null on a virtual bus: unlimited).
    max_sampling_rate_hz: Option<f64>,
    fits: bool,
}

/// Run `vsc bus-load`. Exits with an error (code 2) when the load is above
/// the budget, naming the highest loop rate that fits.
pub fn run(path: &Path, json: bool) -> Result<()> {
    let f = vsc_config::daemon::load_daemon_file(path)?;
    let bitrate = Bitrate::from_rates(f.bus.bitrate, f.bus.fd_data_bitrate);
    let c = &f.rig.controller;
    let (rate, load, max_rate) = match f.rig.topology {
        Topology::Full => (
            c.f_sample_hz,
            bus_load(bitrate, &loop_traffic(c.f_sample_hz)),
            max_loop_rate(bitrate, f.bus.max_bus_load)?,
        ),
        Topology::Split => {
            let r = c.f_sample_hz / f64::from(c.voltage_divider);
            (
                r,
                bus_load(bitrate, &split_traffic(r)),
                max_outer_rate(bitrate, f.bus.max_bus_load)?,
            )
        }
    };
    let out = Out {
        topology: f.rig.topology.label(),
        bitrate_bps: f.bus.bitrate,
        fd_data_bitrate_bps: f.bus.fd_data_bitrate,
        sampling_rate_hz: rate,
        frames_per_s: load.frames_per_s,
        load: load.load,
        max_bus_load: f.bus.max_bus_load,
        max_sampling_rate_hz: max_rate.is_finite().then_some(max_rate),
        fits: load.load <= f.bus.max_bus_load,
    };
    if json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        let bus = match bitrate {
            Bitrate::Virtual => "virtual bus (vcan, no bitrate)".to_string(),
            Bitrate::Classic { bps } => format!("classic CAN {} kbit/s", bps / 1000),
            Bitrate::Fd {
                nominal_bps,
                data_bps,
            } => format!("CAN FD {}/{} kbit/s", nominal_bps / 1000, data_bps / 1000),
        };
        println!(
            "{}: {bus}, {} topology, {rate:.0} Hz loop on the bus: {:.0} frames/s, worst-case load {:.1} % (budget {:.0} %)",
            f.name,
            out.topology,
            out.frames_per_s,
            out.load * 100.0,
            out.max_bus_load * 100.0
        );
        match out.max_sampling_rate_hz {
            Some(r) => println!("  highest loop rate within the budget: {r:.0} Hz"),
            None => println!("  highest loop rate within the budget: unlimited"),
        }
    }
    if !out.fits {
        bail!(
            "CAN bus load {:.1} % at a {rate:.0} Hz loop rate ({} topology) exceeds bus.max_bus_load = {}; the highest loop rate that fits is {:.0} Hz",
            out.load * 100.0,
            out.topology,
            out.max_bus_load,
            max_rate
        );
    }
    Ok(())
}
