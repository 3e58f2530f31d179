//! CAN bus-load budget: worst-case frame lengths, bus load of a message set,
//! and the highest control-loop rate a bus carries.
//!
//! # Frame length formulas
//!
//! All for 11-bit identifiers, `n` data bytes, including the 3-bit
//! intermission between frames (the bus is never idle under full load).
//!
//! **Classic CAN** (Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN)
//! schedulability analysis: Refuted, revisited and revised", Real-Time
//! Systems 35, 2007, eq. 1 with g = 34):
//!
//! ```text
//! bits = 8n + 44 + floor((34 + 8n - 1) / 4) + 3
//! ```
//!
//! 44 = SOF 1, id 11, RTR 1, IDE 1, r0 1, DLC 4, CRC 15, CRC delimiter 1,
//! ACK 2 and EOF 7; the 34 + 8n bits from SOF to the end of the CRC are
//! subject to bit stuffing, worst case one stuff bit per 4 bits after the
//! first. `n = 8`: 135 bits; without stuffing 111 bits.
//!
//! **CAN FD** (ISO 11898-1:2015 field sizes, as tabulated in Linux
//! `include/linux/can/length.h`), bit-rate switch on. Arbitration phase at the
//! nominal rate: SOF, id 11, RRS, IDE, FDF, res, BRS = 17 bits plus their
//! worst-case stuff bits floor((17 - 1) / 4) = 4, then after the data phase the
//! CRC delimiter 1, ACK 2, EOF 7 and intermission 3. Data phase at the data
//! rate: ESI 1 + DLC 4 + 8n data bits + the remaining dynamic stuff bits
//! (floor((22 + 8n - 1) / 4) - 4 over the 22 + 8n bits from SOF to the end of
//! the data), stuff count 4, CRC 17 (n <= 16) or 21, and the fixed stuff bits
//! of the CRC field, 6 or 7 (one per 4 bits of stuff count + CRC).
//!
//! ```text
//! t = (34 or 30 without stuffing) / nominal_bps
//!   + (5 + 8n + stuff_data + 4 + crc + fixed) / data_bps
//! ```
//!
//! `n = 8` at 1/5 Mbit/s: 34 nominal + 113 data bits = 56.6 us (17.7k
//! frames/s); without dynamic stuffing 30 + 96 bits = 49.2 us (20.3k/s).
//! FD lengths that are not valid data lengths round up to the next one
//! (12, 16, 20, 24, 32, 48, 64).
//!
//! **Virtual** (vcan) has no bit time: its load is 0 and any rate fits.
//!
//! Everything here is plain arithmetic on the configuration path; nothing on
//! the real-time path calls it.

use crate::layout::MsgKind;

/// Default ceiling for the planned bus load (leaves room for error frames,
/// retransmissions and other traffic).
pub const DEFAULT_MAX_BUS_LOAD: f64 = 0.8;

/// The bus the messages go over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Bitrate {
    /// Classic CAN.
    Classic {
        /// Bit rate, bit/s.
        bps: u32,
    },
    /// CAN FD with bit-rate switching.
    Fd {
        /// Arbitration-phase bit rate, bit/s.
        nominal_bps: u32,
        /// Data-phase bit rate, bit/s.
        data_bps: u32,
    },
    /// vcan: no bit time, unlimited.
    Virtual,
}

impl Bitrate {
    /// From the configuration's two rates: `nominal_bps` 0 is a virtual bus
    /// (vcan), `data_bps` 0 is classic CAN, both set is CAN FD.
    pub const fn from_rates(nominal_bps: u32, data_bps: u32) -> Self {
        match (nominal_bps, data_bps) {
            (0, _) => Bitrate::Virtual,
            (bps, 0) => Bitrate::Classic { bps },
            (nominal_bps, data_bps) => Bitrate::Fd {
                nominal_bps,
                data_bps,
            },
        }
    }
}

/// Dynamic bit-stuffing assumption.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stuffing {
    /// Worst case: one stuff bit per 4 bits (used for every budget here).
    WorstCase,
    /// No dynamic stuff bits (CAN FD's fixed stuff bits still count).
    None,
}

/// A periodic message: its data length and rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MsgRate {
    /// Data length, bytes.
    pub len: u8,
    /// Frames per second.
    pub rate_hz: f64,
}

/// Load of a message set on a bus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BusLoad {
    /// Fraction of bus time occupied (1.0 = saturated), worst-case stuffing.
    pub load: f64,
    /// Frames per second.
    pub frames_per_s: f64,
}

/// Error of [`check_loop_rate`].
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum BusLoadError {
    /// The loop traffic does not fit under the load ceiling.
    #[error(
        "CAN bus load {:.1} % at a {:.0} Hz sampling rate exceeds the {:.0} % budget; the highest sampling rate that fits is {:.0} Hz",
        .load * 100.0, .rate_hz, .max * 100.0, .max_rate_hz
    )]
    TooHigh {
        /// Load the requested rate would cause.
        load: f64,
        /// Load ceiling.
        max: f64,
        /// Requested sampling rate, Hz.
        rate_hz: f64,
        /// Highest sampling rate under the ceiling, Hz.
        max_rate_hz: f64,
    },
    /// The ceiling must be in (0, 1].
    #[error("bus load ceiling {max} is outside (0, 1]")]
    InvalidMaxLoad {
        /// Requested ceiling.
        max: f64,
    },
}

/// Bits of a classic CAN frame with an 11-bit id and `len` (clamped to 8)
/// data bytes, including the 3-bit intermission.
pub const fn classic_frame_bits(len: u8, stuffing: Stuffing) -> u32 {
    let n = if len > 8 { 8 } else { len as u32 };
    let stuff = match stuffing {
        Stuffing::WorstCase => (34 + 8 * n - 1) / 4,
        Stuffing::None => 0,
    };
    8 * n + 44 + stuff + 3
}

/// Bits of a CAN FD frame split by bit rate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FdFrameBits {
    /// Bits at the nominal (arbitration) rate, intermission included.
    pub nominal: u32,
    /// Bits at the data rate.
    pub data: u32,
}

/// The smallest valid CAN FD data length >= `len` (64 at most).
pub const fn fd_data_len(len: u8) -> u8 {
    match len {
        0..=8 => len,
        9..=12 => 12,
        13..=16 => 16,
        17..=20 => 20,
        21..=24 => 24,
        25..=32 => 32,
        33..=48 => 48,
        _ => 64,
    }
}

/// Bits of a CAN FD frame (11-bit id, bit-rate switch) with `len` data bytes.
pub const fn fd_frame_bits(len: u8, stuffing: Stuffing) -> FdFrameBits {
    let n = fd_data_len(len) as u32;
    // SOF, id, RRS, IDE, FDF, res, BRS.
    const ARBITRATION: u32 = 17;
    // CRC delimiter, ACK slot, ACK delimiter, EOF, intermission.
    const TAIL: u32 = 1 + 2 + 7 + 3;
    let dynamic_bits = 22 + 8 * n;
    let (stuff_arb, stuff_data) = match stuffing {
        Stuffing::WorstCase => {
            let arb = (ARBITRATION - 1) / 4;
            (arb, (dynamic_bits - 1) / 4 - arb)
        }
        Stuffing::None => (0, 0),
    };
    let (crc, fixed) = if n <= 16 { (17, 6) } else { (21, 7) };
    FdFrameBits {
        nominal: ARBITRATION + stuff_arb + TAIL,
        data: 5 + 8 * n + stuff_data + 4 + crc + fixed,
    }
}

/// Time one frame of `len` bytes occupies the bus, seconds (0 for vcan).
pub fn frame_time_s(bitrate: Bitrate, len: u8, stuffing: Stuffing) -> f64 {
    match bitrate {
        Bitrate::Classic { bps } => f64::from(classic_frame_bits(len, stuffing)) / f64::from(bps),
        Bitrate::Fd {
            nominal_bps,
            data_bps,
        } => {
            let b = fd_frame_bits(len, stuffing);
            f64::from(b.nominal) / f64::from(nominal_bps) + f64::from(b.data) / f64::from(data_bps)
        }
        Bitrate::Virtual => 0.0,
    }
}

/// Back-to-back frames of `len` bytes per second at 100 % load (infinite for vcan).
pub fn max_frame_rate(bitrate: Bitrate, len: u8, stuffing: Stuffing) -> f64 {
    1.0 / frame_time_s(bitrate, len, stuffing)
}

/// Worst-case-stuffed load of `msgs` on `bitrate`.
pub fn bus_load(bitrate: Bitrate, msgs: &[MsgRate]) -> BusLoad {
    let mut load = 0.0;
    let mut frames_per_s = 0.0;
    for m in msgs {
        load += m.rate_hz * frame_time_s(bitrate, m.len, Stuffing::WorstCase);
        frames_per_s += m.rate_hz;
    }
    BusLoad { load, frames_per_s }
}

fn rate_of(kind: MsgKind) -> MsgRate {
    let def = kind.def();
    MsgRate {
        len: def.len,
        rate_hz: if def.cycle_us == 0 {
            0.0
        } else {
            1e6 / f64::from(def.cycle_us)
        },
    }
}

/// Traffic of the control loop at sampling rate `rate_hz`: one Samples and one
/// Duty frame per period, plus both heartbeats at their table cycle (100 Hz).
/// EmuCommand is sporadic and left out.
pub fn loop_traffic(rate_hz: f64) -> [MsgRate; 4] {
    let per_period = |kind: MsgKind| MsgRate {
        len: kind.def().len,
        rate_hz,
    };
    [
        per_period(MsgKind::Samples),
        per_period(MsgKind::Duty),
        rate_of(MsgKind::StageStatus),
        rate_of(MsgKind::DaemonStatus),
    ]
}

fn valid_max(max_bus_load: f64) -> Result<f64, BusLoadError> {
    if max_bus_load > 0.0 && max_bus_load <= 1.0 {
        Ok(max_bus_load)
    } else {
        Err(BusLoadError::InvalidMaxLoad { max: max_bus_load })
    }
}

/// Highest sampling rate whose [`loop_traffic`] stays at or under
/// `max_bus_load`, Hz. Infinite on vcan; 0 when the heartbeats alone exceed
/// the ceiling.
pub fn max_loop_rate(bitrate: Bitrate, max_bus_load: f64) -> Result<f64, BusLoadError> {
    let max = valid_max(max_bus_load)?;
    if bitrate == Bitrate::Virtual {
        return Ok(f64::INFINITY);
    }
    let fixed = bus_load(bitrate, &loop_traffic(0.0)).load;
    let per_period = frame_time_s(bitrate, MsgKind::Samples.def().len, Stuffing::WorstCase)
        + frame_time_s(bitrate, MsgKind::Duty.def().len, Stuffing::WorstCase);
    Ok(((max - fixed) / per_period).max(0.0))
}

/// Load of the control loop at `rate_hz`, or [`BusLoadError::TooHigh`] naming
/// the highest rate that fits under `max_bus_load`.
pub fn check_loop_rate(
    bitrate: Bitrate,
    rate_hz: f64,
    max_bus_load: f64,
) -> Result<BusLoad, BusLoadError> {
    let max = valid_max(max_bus_load)?;
    let load = bus_load(bitrate, &loop_traffic(rate_hz));
    if load.load.is_nan() || load.load > max {
        return Err(BusLoadError::TooHigh {
            load: load.load,
            max,
            rate_hz,
            max_rate_hz: max_loop_rate(bitrate, max)?,
        });
    }
    Ok(load)
}
