//! Support code for the vcan smoke tests: which interface to use, opening it
//! with an error that says what to do when the kernel has no CAN, waiting for a
//! particular frame, and latency statistics; plus the readers the rig
//! checkers (`rig_checks.rs`) use on the files a two-process run leaves:
//! [`candump`] logs and [`dbc`]-driven decoding (the daemon's `--record` CSV
//! is read with `vscd::record_csv`, beside its writer). Those need no vcan
//! and are unit-tested by the normal `cargo test`. For the real CAN
//! controllers of the microVM (two SJA1000 on one emulated bus): [`can_pair`]
//! names them and [`link`] reads their state with iproute2.
//!
//! Invariant: nothing here ever turns "no vcan" into success. Opening a socket
//! on a kernel without CAN is an error ([`VcanError::Open`]) whose message
//! names the interface, the OS error and the harness that provides vcan.

pub mod candump;
pub mod dbc;
pub mod link;

use std::time::{Duration, Instant};

use socketcan::{CanFilter, CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions};

/// Environment variable naming the CAN interface under test.
pub const IFACE_ENV: &str = "VSC_VCAN_IF";

/// Interface used when [`IFACE_ENV`] is unset.
pub const DEFAULT_IFACE: &str = "vcan0";

/// Environment variable naming the pair of real CAN interfaces on one bus
/// (`canA,canB`), set by the harness (`can0,can1` in the microVM).
pub const PAIR_ENV: &str = "VSC_CAN_PAIR";

/// The pair of real CAN interfaces joined by one bus, from [`PAIR_ENV`].
/// Unset or malformed is an error (the tests that need it fail, never skip).
pub fn can_pair() -> Result<(String, String), VcanError> {
    let v = std::env::var(PAIR_ENV).unwrap_or_default();
    match v.split_once(',') {
        Some((a, b)) if !a.is_empty() && !b.is_empty() && a != b => {
            Ok((a.to_owned(), b.to_owned()))
        }
        _ => Err(VcanError::NoPair(v)),
    }
}

/// Errors from the vcan test support code.
#[derive(Debug, thiserror::Error)]
pub enum VcanError {
    /// The socket could not be opened or bound (no CAN in the kernel, or no such interface).
    #[error(
        "cannot open a raw CAN socket on {iface:?}: {source}. These tests need a vcan \
         interface (set {IFACE_ENV} to choose one); on a kernel without CAN run them \
         through `cargo xtask vcan`, which boots a microVM that has vcan"
    )]
    Open {
        /// Interface name that was tried.
        iface: String,
        /// The OS error (EAFNOSUPPORT without CAN, ENODEV without the interface).
        source: std::io::Error,
    },
    /// A socket option could not be set.
    #[error("setting {option} on the CAN socket for {iface:?}: {source}")]
    SocketOption {
        /// Option being set.
        option: &'static str,
        /// Interface name.
        iface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Reading or writing a frame failed.
    #[error("{op} on {iface:?}: {source}")]
    Io {
        /// What was being done.
        op: &'static str,
        /// Interface name.
        iface: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// [`PAIR_ENV`] does not name two interfaces.
    #[error(
        "{PAIR_ENV}={0:?} does not name two CAN interfaces on one bus (canA,canB); \
         `cargo xtask vcan` sets it to the microVM's emulated SJA1000 pair can0,can1"
    )]
    NoPair(String),
    /// No frame with the wanted identifier arrived in time.
    #[error("no frame with id {id:#x} on {iface:?} within {timeout:?}")]
    Timeout {
        /// Identifier waited for.
        id: u32,
        /// Interface name.
        iface: String,
        /// How long was waited.
        timeout: Duration,
    },
}

/// The interface under test: `$VSC_VCAN_IF`, or `vcan0`.
pub fn iface() -> String {
    std::env::var(IFACE_ENV)
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| DEFAULT_IFACE.to_owned())
}

/// A raw CAN socket bound to one interface, remembering the name for error messages.
#[derive(Debug)]
pub struct TestSocket {
    sock: CanSocket,
    iface: String,
}

impl TestSocket {
    /// Opens a raw socket on `iface`, receiving only standard frames whose
    /// identifier matches `id` under `mask` (so tests running in parallel on
    /// one bus do not see each other's frames).
    pub fn open(iface: &str, id: u32, mask: u32) -> Result<Self, VcanError> {
        let sock = CanSocket::open(iface).map_err(|source| VcanError::Open {
            iface: iface.to_owned(),
            source,
        })?;
        sock.set_filters(&[CanFilter::new(id, mask)])
            .map_err(|source| VcanError::SocketOption {
                option: "CAN_RAW_FILTER",
                iface: iface.to_owned(),
                source,
            })?;
        Ok(Self {
            sock,
            iface: iface.to_owned(),
        })
    }

    /// Opens a raw socket on `iface` that receives every data and remote
    /// frame, standard and extended, and, with `errors`, every error frame
    /// the driver reports (`CAN_RAW_ERR_FILTER` = all classes).
    pub fn open_all(iface: &str, errors: bool) -> Result<Self, VcanError> {
        let s = Self::open(iface, 0, 0)?;
        if errors {
            s.sock
                .set_error_filter_accept_all()
                .map_err(|source| VcanError::SocketOption {
                    option: "CAN_RAW_ERR_FILTER",
                    iface: iface.to_owned(),
                    source,
                })?;
        }
        Ok(s)
    }

    /// The next frame of any kind, or `None` if none arrives within `timeout`.
    pub fn recv_any(&self, timeout: Duration) -> Result<Option<CanFrame>, VcanError> {
        match self.sock.read_frame_timeout(timeout) {
            Ok(f) => Ok(Some(f)),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                ) =>
            {
                Ok(None)
            }
            Err(source) => Err(VcanError::Io {
                op: "read_frame",
                iface: self.iface.clone(),
                source,
            }),
        }
    }

    /// Sends one frame, waiting out a full transmit queue (ENOBUFS: the
    /// driver has one frame in flight and the qdisc holds `txqueuelen`);
    /// returns how many times it had to wait (1 ms each, at most `max_waits`).
    pub fn send_paced(&self, frame: &CanFrame, max_waits: u32) -> Result<u32, VcanError> {
        let mut waits = 0;
        loop {
            match self.sock.write_frame(frame) {
                Ok(()) => return Ok(waits),
                Err(e) if e.raw_os_error() == Some(libc::ENOBUFS) && waits < max_waits => {
                    waits += 1;
                    std::thread::sleep(Duration::from_millis(1));
                }
                Err(source) => {
                    return Err(VcanError::Io {
                        op: "write_frame",
                        iface: self.iface.clone(),
                        source,
                    });
                }
            }
        }
    }

    /// Sends one frame.
    pub fn send(&self, frame: &CanFrame) -> Result<(), VcanError> {
        self.sock
            .write_frame(frame)
            .map_err(|source| VcanError::Io {
                op: "write_frame",
                iface: self.iface.clone(),
                source,
            })
    }

    /// Waits up to `timeout` for the next frame whose identifier is `id`,
    /// discarding any other frame that passes the socket's filter.
    pub fn recv_id(&self, id: u32, timeout: Duration) -> Result<CanFrame, VcanError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(VcanError::Timeout {
                    id,
                    iface: self.iface.clone(),
                    timeout,
                });
            }
            match self.sock.read_frame_timeout(left) {
                Ok(f) if f.raw_id() == id && !f.is_extended() => return Ok(f),
                Ok(_) => continue,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => continue,
                Err(source) => {
                    return Err(VcanError::Io {
                        op: "read_frame",
                        iface: self.iface.clone(),
                        source,
                    });
                }
            }
        }
    }
}

/// Builds a standard data frame; `None` if `id` > 0x7FF or `data` > 8 bytes.
pub fn std_frame(id: u32, data: &[u8]) -> Option<CanFrame> {
    if id > 0x7FF {
        return None;
    }
    CanFrame::from_raw_id(id, data)
}

/// Latency summary of a set of samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    /// Number of samples.
    pub n: usize,
    /// Smallest sample.
    pub min: Duration,
    /// Median (mean of the two middle samples for an even count).
    pub median: Duration,
    /// 99th percentile (nearest rank).
    pub p99: Duration,
    /// Largest sample.
    pub max: Duration,
}

/// Summarises `samples` (sorted in place); `None` when empty.
pub fn stats(samples: &mut [Duration]) -> Option<Stats> {
    samples.sort_unstable();
    let n = samples.len();
    let (&min, &max) = (samples.first()?, samples.last()?);
    let median = if n % 2 == 1 {
        samples[n / 2]
    } else {
        (samples[n / 2 - 1] + samples[n / 2]) / 2
    };
    // Nearest-rank percentile: the smallest sample with at least 99 % at or below it.
    let rank = (n * 99).div_ceil(100).max(1);
    Some(Stats {
        n,
        min,
        median,
        p99: samples[rank - 1],
        max,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn us(v: &[u64]) -> Vec<Duration> {
        v.iter().map(|&x| Duration::from_micros(x)).collect()
    }

    #[test]
    fn stats_odd_count_takes_middle_sample() {
        let s = stats(&mut us(&[9, 1, 5])).expect("non-empty");
        assert_eq!(s.median, Duration::from_micros(5));
        assert_eq!(
            (s.min, s.max),
            (Duration::from_micros(1), Duration::from_micros(9))
        );
    }

    #[test]
    fn stats_even_count_averages_middle_pair() {
        let s = stats(&mut us(&[4, 1, 10, 2])).expect("non-empty");
        assert_eq!(s.median, Duration::from_micros(3));
    }

    #[test]
    fn p99_is_nearest_rank() {
        let mut v: Vec<Duration> = (1..=200).map(Duration::from_micros).collect();
        let s = stats(&mut v).expect("non-empty");
        assert_eq!(s.p99, Duration::from_micros(198));
        assert_eq!(s.n, 200);
    }

    #[test]
    fn stats_empty_is_none() {
        assert!(stats(&mut []).is_none());
    }

    #[test]
    fn std_frame_rejects_extended_ids_and_long_payloads() {
        assert!(std_frame(0x800, &[1]).is_none());
        assert!(std_frame(0x123, &[0; 9]).is_none());
        let f = std_frame(0x123, &[0xDE, 0xAD]).expect("valid frame");
        assert_eq!((f.raw_id(), f.data()), (0x123, &[0xDE, 0xAD][..]));
    }
}
