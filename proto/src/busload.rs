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
//! # Topologies
//!
//! Full ([`loop_traffic`]): one Samples and one Duty frame per sampling
//! period. Split ([`split_traffic`]): one StageReport and one Reference per
//! outer period, the stage closing its inner loops at the base (sampling)
//! rate and reporting every `N` base ticks, so the outer rates a
//! configuration can choose are `base / N` ([`max_divided_outer_rate`]).
//! Both add the two heartbeats at their table cycle (100 Hz).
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
    /// The split topology's outer-loop traffic does not fit under the ceiling.
    #[error(
        "CAN bus load {:.1} % at a {:.0} Hz outer rate (split topology) exceeds the {:.0} % budget; the highest outer rate that fits is {:.0} Hz",
        .load * 100.0, .rate_hz, .max * 100.0, .max_rate_hz
    )]
    OuterRateTooHigh {
        /// Load the requested outer rate would cause.
        load: f64,
        /// Load ceiling.
        max: f64,
        /// Requested outer rate, Hz.
        rate_hz: f64,
        /// Highest outer rate under the ceiling, Hz.
        max_rate_hz: f64,
    },
    /// No `base / N` outer rate fits: the heartbeats alone reach the ceiling
    /// (or the divider would exceed `u32`).
    #[error(
        "no outer rate {base_rate_hz} Hz / N fits the {:.0} % bus-load budget: the highest outer rate that fits is {max_rate_hz} Hz",
        .max * 100.0
    )]
    NoOuterRate {
        /// Base (sampling) rate, Hz.
        base_rate_hz: f64,
        /// Load ceiling.
        max: f64,
        /// Highest outer rate under the ceiling, Hz.
        max_rate_hz: f64,
    },
    /// The base rate must be positive and finite.
    #[error("base rate {base_rate_hz} Hz is not a positive finite rate")]
    InvalidBaseRate {
        /// Requested base rate, Hz.
        base_rate_hz: f64,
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

/// Traffic of the split topology at outer rate `outer_rate_hz`: one
/// StageReport and one Reference frame per outer period, plus both heartbeats
/// at their table cycle (100 Hz). EmuCommand is sporadic and left out.
pub fn split_traffic(outer_rate_hz: f64) -> [MsgRate; 4] {
    let per_period = |kind: MsgKind| MsgRate {
        len: kind.def().len,
        rate_hz: outer_rate_hz,
    };
    [
        per_period(MsgKind::StageReport),
        per_period(MsgKind::Reference),
        rate_of(MsgKind::StageStatus),
        rate_of(MsgKind::DaemonStatus),
    ]
}

/// Highest outer rate whose [`split_traffic`] stays at or under
/// `max_bus_load`, Hz. Infinite on vcan; 0 when the heartbeats alone exceed
/// the ceiling.
pub fn max_outer_rate(bitrate: Bitrate, max_bus_load: f64) -> Result<f64, BusLoadError> {
    let max = valid_max(max_bus_load)?;
    if bitrate == Bitrate::Virtual {
        return Ok(f64::INFINITY);
    }
    let fixed = bus_load(bitrate, &split_traffic(0.0)).load;
    let per_period = frame_time_s(bitrate, MsgKind::StageReport.def().len, Stuffing::WorstCase)
        + frame_time_s(bitrate, MsgKind::Reference.def().len, Stuffing::WorstCase);
    Ok(((max - fixed) / per_period).max(0.0))
}

/// Load of the split topology at outer rate `rate_hz`, or
/// [`BusLoadError::OuterRateTooHigh`] naming the highest outer rate that fits
/// under `max_bus_load`.
pub fn check_outer_rate(
    bitrate: Bitrate,
    rate_hz: f64,
    max_bus_load: f64,
) -> Result<BusLoad, BusLoadError> {
    let max = valid_max(max_bus_load)?;
    let load = bus_load(bitrate, &split_traffic(rate_hz));
    if load.load.is_nan() || load.load > max {
        return Err(BusLoadError::OuterRateTooHigh {
            load: load.load,
            max,
            rate_hz,
            max_rate_hz: max_outer_rate(bitrate, max)?,
        });
    }
    Ok(load)
}

/// An outer rate of the form `base_rate_hz / divider`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DividedRate {
    /// Base ticks per outer period, >= 1 (the configuration's `outer_divider`).
    pub divider: u32,
    /// `base_rate_hz / divider`, Hz.
    pub rate_hz: f64,
    /// The split topology's load at that rate.
    pub load: BusLoad,
}

/// The highest outer rate `base_rate_hz / N` (integer `N >= 1`) whose
/// [`split_traffic`] fits under `max_bus_load`: the smallest such `N`.
/// The rate it returns passes [`check_outer_rate`]; `N - 1` does not.
pub fn max_divided_outer_rate(
    bitrate: Bitrate,
    base_rate_hz: f64,
    max_bus_load: f64,
) -> Result<DividedRate, BusLoadError> {
    let max = valid_max(max_bus_load)?;
    if !(base_rate_hz.is_finite() && base_rate_hz > 0.0) {
        return Err(BusLoadError::InvalidBaseRate { base_rate_hz });
    }
    let max_rate_hz = max_outer_rate(bitrate, max)?;
    let none = BusLoadError::NoOuterRate {
        base_rate_hz,
        max,
        max_rate_hz,
    };
    if max_rate_hz <= 0.0 {
        return Err(none);
    }
    let at = |n: u32| {
        let rate_hz = base_rate_hz / f64::from(n);
        check_outer_rate(bitrate, rate_hz, max)
            .ok()
            .map(|load| DividedRate {
                divider: n,
                rate_hz,
                load,
            })
    };
    // The closed form, then a step either way in case rounding put the
    // boundary on the other side of it (the load check is what decides).
    // libm: no_std has no f64::ceil; ceil is exact, so the result is std's.
    let estimate = libm::ceil(base_rate_hz / max_rate_hz).max(1.0);
    if estimate > f64::from(u32::MAX - 1) {
        return Err(none);
    }
    // In 1..=u32::MAX - 1 (checked above): the cast is exact.
    let mut n = estimate as u32;
    while n > 1 && at(n - 1).is_some() {
        n -= 1;
    }
    loop {
        if let Some(found) = at(n) {
            return Ok(found);
        }
        if n == u32::MAX {
            return Err(none);
        }
        n += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CLASSIC_500K: Bitrate = Bitrate::Classic { bps: 500_000 };
    const CLASSIC_1M: Bitrate = Bitrate::Classic { bps: 1_000_000 };
    const FD_1_5: Bitrate = Bitrate::Fd {
        nominal_bps: 1_000_000,
        data_bps: 5_000_000,
    };
    const BASE: f64 = 20_000.0;

    fn close(got: f64, want: f64, what: &str) {
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1.0),
            "{what}: got {got}, want {want}"
        );
    }

    #[test]
    fn split_traffic_is_two_frames_per_outer_period_and_the_heartbeats() {
        let t = split_traffic(2_000.0);
        assert_eq!(t.map(|m| m.rate_hz), [2_000.0, 2_000.0, 100.0, 100.0]);
        assert_eq!(t.map(|m| m.len), [8; 4]);
        // (2 x 2000 + 200) frames/s x 135 bits on 1 Mbit/s = 0.567.
        let l = bus_load(CLASSIC_1M, &t);
        close(l.load, 4_200.0 * 135e-6, "load at 2 kHz");
        assert_eq!(l.frames_per_s, 4_200.0);
    }

    /// Worst-case stuffed 8-byte frames: classic 135 bits (270 us at
    /// 500 kbit/s, 135 us at 1 Mbit/s), FD 1/5 Mbit/s 34 / 1e6 + 113 / 5e6 =
    /// 56.6 us. Highest outer rate = (0.8 - 200 t) / (2 t).
    #[test]
    fn highest_outer_rates_by_hand() {
        let cases = [
            // (0.8 - 0.054) / 540e-6
            (CLASSIC_500K, 270e-6, 1_381.481_481_481_481_5),
            // (0.8 - 0.027) / 270e-6
            (CLASSIC_1M, 135e-6, 2_862.962_962_962_963),
            // (0.8 - 0.01132) / 113.2e-6
            (FD_1_5, 56.6e-6, 6_967.137_809_187_279),
        ];
        for (bus, t, want) in cases {
            close(frame_time_s(bus, 8, Stuffing::WorstCase), t, "frame time");
            let got = max_outer_rate(bus, DEFAULT_MAX_BUS_LOAD).expect("valid ceiling");
            close(got, want, "highest outer rate");
            close(got, (0.8 - 200.0 * t) / (2.0 * t), "closed form");
            // Same frame lengths as Samples and Duty: the full-topology figure.
            close(
                got,
                max_loop_rate(bus, DEFAULT_MAX_BUS_LOAD).expect("valid"),
                "vs full",
            );
        }
        assert_eq!(max_outer_rate(Bitrate::Virtual, 0.8), Ok(f64::INFINITY));
    }

    #[test]
    fn highest_20k_over_n_by_hand() {
        // 20000 / 1381.48 = 14.48 -> N 15; 20000 / 2862.96 = 6.99 -> N 7;
        // 20000 / 6967.14 = 2.87 -> N 3.
        let cases = [
            (
                CLASSIC_500K,
                15,
                20_000.0 / 15.0,
                (40_000.0 / 15.0 + 200.0) * 270e-6,
            ),
            (
                CLASSIC_1M,
                7,
                20_000.0 / 7.0,
                (40_000.0 / 7.0 + 200.0) * 135e-6,
            ),
            (
                FD_1_5,
                3,
                20_000.0 / 3.0,
                (40_000.0 / 3.0 + 200.0) * 56.6e-6,
            ),
        ];
        for (bus, n, rate, load) in cases {
            let got = max_divided_outer_rate(bus, BASE, DEFAULT_MAX_BUS_LOAD).expect("fits");
            assert_eq!(got.divider, n, "{bus:?}");
            close(got.rate_hz, rate, "rate");
            close(got.load.load, load, "load");
            assert!(got.load.load <= 0.8);
            // N - 1 is over the budget and names the same ceiling rate.
            let over = check_outer_rate(bus, BASE / f64::from(n - 1), 0.8);
            assert!(
                matches!(over, Err(BusLoadError::OuterRateTooHigh { .. })),
                "{bus:?} N-1: {over:?}"
            );
        }
        // 500 kbit/s at N 15 is 0.774, at N 14 0.825.
        close(
            bus_load(CLASSIC_500K, &split_traffic(BASE / 14.0)).load,
            (40_000.0 / 14.0 + 200.0) * 270e-6,
            "500k N 14",
        );
        let v = max_divided_outer_rate(Bitrate::Virtual, BASE, 0.8).expect("vcan fits");
        assert_eq!((v.divider, v.rate_hz, v.load.load), (1, 20_000.0, 0.0));
    }

    #[test]
    fn the_base_rate_is_a_parameter() {
        // 16 kHz on 1 Mbit/s: 16000 / 2862.96 = 5.59 -> N 6, 2666.67 Hz.
        let r = max_divided_outer_rate(CLASSIC_1M, 16_000.0, 0.8).expect("fits");
        assert_eq!(r.divider, 6);
        close(r.rate_hz, 16_000.0 / 6.0, "16k / 6");
        // A base rate under the ceiling rate is taken as it is.
        let r = max_divided_outer_rate(CLASSIC_1M, 2_000.0, 0.8).expect("fits");
        assert_eq!((r.divider, r.rate_hz), (1, 2_000.0));
        // Exactly on the boundary: 0.5 load = 200 x 135 us + 2 f 135 us at
        // f = 1751.85; a base of twice that fits with N = 2.
        let edge = max_outer_rate(CLASSIC_1M, 0.5).expect("valid");
        let r = max_divided_outer_rate(CLASSIC_1M, 2.0 * edge, 0.5).expect("fits");
        assert_eq!(r.divider, 2, "{r:?}");
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(
                    max_divided_outer_rate(CLASSIC_1M, bad, 0.8),
                    Err(BusLoadError::InvalidBaseRate { .. })
                ),
                "{bad}"
            );
        }
    }

    #[test]
    fn errors_name_the_rates() {
        let err = check_outer_rate(CLASSIC_1M, 4_000.0, 0.8).expect_err("4 kHz is over");
        let BusLoadError::OuterRateTooHigh {
            load, max_rate_hz, ..
        } = err
        else {
            panic!("{err:?}");
        };
        close(load, 8_200.0 * 135e-6, "load at 4 kHz");
        close(max_rate_hz, 2_862.962_962_962_963, "ceiling");
        let msg = err.to_string();
        assert!(
            msg.contains("110.7 %") && msg.contains("4000 Hz outer") && msg.contains("2863 Hz"),
            "{msg}"
        );

        // 10 kbit/s: the heartbeats alone are 200 x 13.5 ms = 2.7 > 0.8.
        let slow = Bitrate::Classic { bps: 10_000 };
        let err = max_divided_outer_rate(slow, BASE, 0.8).expect_err("nothing fits");
        assert_eq!(
            err,
            BusLoadError::NoOuterRate {
                base_rate_hz: BASE,
                max: 0.8,
                max_rate_hz: 0.0
            }
        );
        assert!(err.to_string().contains("20000 Hz / N"), "{err}");
        assert!(matches!(
            max_divided_outer_rate(CLASSIC_1M, BASE, 1.5),
            Err(BusLoadError::InvalidMaxLoad { .. })
        ));
    }
}
