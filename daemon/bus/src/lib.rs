//! vsc-bus: the CAN bus behind a trait, shared by `vscd` and `vsc-emu`.
//!
//! CONTRACT (the lead fixed these names; implementations fill them in):
//! - [`Bus`]: send a classic CAN frame; receive with an absolute monotonic
//!   deadline; both allocation-free after construction (RT path);
//! - `SocketCanBus` (module `socketcan_bus`): a raw CAN socket through the
//!   `socketcan` crate, enlarged receive buffer, kernel receive timestamps,
//!   error-frame filter, and clear errors for: no such interface, interface
//!   down, a kernel without CAN (EAFNOSUPPORT: load can/can_raw/vcan or use
//!   `--emulate`), permission denied;
//! - `LoopbackBus` (module `loopback`): an in-process pair carrying the same
//!   encoded [`Frame`]s through `ringbuf` SPSC queues, for `vscd --emulate`
//!   and the lockstep tests.
//!
//! - [`wire`]: a sans-IO model of a CAN wire (frame times from
//!   `vsc_proto::busload`, one frame at a time, arbitration by id), which
//!   [`LoopbackBus::pair_timed`] puts between the two loopback endpoints so
//!   an emulated run sees the latency and queueing of a real bit rate.
//!
//! Time is CLOCK_MONOTONIC nanoseconds everywhere ([`monotonic_ns`]).
//!
//! Implementation notes (where the contract left a choice):
//! - the loopback is lock-free on the hot path: a `ringbuf` SPSC queue per
//!   direction and thread park/unpark for blocking receives (a mutex is taken
//!   only when the receiving thread changes); see [`loopback`];
//! - the SocketCAN bus creates the PF_CAN socket before resolving the
//!   interface name, so a kernel without CAN is reported as
//!   [`BusError::NoCanInKernel`] even when the interface does not exist
//!   either; see [`socketcan_bus`].

pub mod impair;
pub mod loopback;
pub mod socketcan_bus;
mod timed;
pub mod wire;

pub use impair::{ImpairControl, ImpairStats, Impaired};
pub use loopback::{FaultFilter, LoopbackBus, LoopbackStats};
pub use socketcan_bus::{SocketCanBus, SocketCanOptions, SocketCanStats};
pub use vsc_proto::Frame;
pub use wire::{NodeStats, Transmission, TxOrder, Wire, WireError};

/// A received frame and when it arrived (kernel timestamp where the bus has
/// one, CLOCK_MONOTONIC ns).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RxFrame {
    /// The frame.
    pub frame: Frame,
    /// Arrival time \[ns, CLOCK_MONOTONIC\].
    pub t_rx_ns: u64,
}

/// Bus errors: small and `Copy`, so the RT path can count and report them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BusError {
    /// The interface does not exist.
    #[error("no CAN interface named {0}")]
    NoSuchInterface(IfName),
    /// The interface exists but is down.
    #[error("CAN interface {0} is down: ip link set up {0}")]
    InterfaceDown(IfName),
    /// The kernel has no CAN support (EAFNOSUPPORT).
    #[error(
        "this kernel has no CAN support (EAFNOSUPPORT): load the modules can, can_raw and vcan (modprobe vcan), or run with --emulate"
    )]
    NoCanInKernel,
    /// Permission denied opening or configuring the socket.
    #[error("permission denied on CAN interface {0} (need CAP_NET_RAW/CAP_NET_ADMIN?)")]
    PermissionDenied(IfName),
    /// The controller went bus-off.
    #[error("CAN bus-off")]
    BusOff,
    /// The peer end of an in-process bus is gone.
    #[error("the other end of the bus is closed")]
    Closed,
    /// The transmit queue is full (frame not sent).
    #[error("CAN transmit queue full")]
    TxFull,
    /// Any other OS error.
    #[error("CAN I/O error (errno {0})")]
    Io(i32),
}

/// An interface name stored inline (IFNAMSIZ = 16), so [`BusError`] stays `Copy`.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct IfName {
    len: u8,
    buf: [u8; 16],
}

impl IfName {
    /// From a string (truncated to 15 bytes).
    pub fn new(s: &str) -> Self {
        let mut buf = [0u8; 16];
        let n = s.len().min(15);
        buf[..n].copy_from_slice(&s.as_bytes()[..n]);
        Self { len: n as u8, buf }
    }

    /// As a string.
    pub fn as_str(&self) -> &str {
        core::str::from_utf8(&self.buf[..self.len as usize]).unwrap_or("?")
    }
}

impl core::fmt::Display for IfName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl core::fmt::Debug for IfName {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

/// A CAN bus endpoint.
pub trait Bus: Send {
    /// Send one frame (non-blocking: [`BusError::TxFull`] if it cannot be queued).
    fn send(&mut self, f: &Frame) -> Result<(), BusError>;
    /// Wait for a frame until the absolute monotonic `deadline_ns`; `Ok(None)` on timeout.
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError>;
    /// Receive a frame if one is waiting.
    fn try_recv(&mut self) -> Result<Option<RxFrame>, BusError> {
        self.recv_until(0)
    }
    /// Error frames the controller reported so far (0 where the bus has
    /// none: the in-process loopback).
    fn error_frames(&self) -> u64 {
        0
    }
}

/// CLOCK_MONOTONIC in nanoseconds (the raw clock: comparable across
/// processes, with the kernel's timers and with converted receive timestamps).
///
/// A vDSO read, no syscall and no allocation, so the RT path may call it.
pub fn monotonic_ns() -> u64 {
    clock_ns(nix::time::ClockId::CLOCK_MONOTONIC)
}

/// Sets the calling thread's timer slack to 1 ns, so that deadline waits
/// ([`Bus::recv_until`]) wake on time instead of up to 50 us late (the
/// default slack of a non-RT thread, as long as a 20 kHz period). RT
/// (SCHED_FIFO) threads get no slack anyway. Call once per thread at start-up.
pub fn set_min_timer_slack() -> Result<(), BusError> {
    nix::sys::prctl::set_timerslack(1).map_err(|e| BusError::Io(e as i32))
}

/// CLOCK_REALTIME in nanoseconds (the clock of kernel socket timestamps).
pub(crate) fn realtime_ns() -> u64 {
    clock_ns(nix::time::ClockId::CLOCK_REALTIME)
}

fn clock_ns(id: nix::time::ClockId) -> u64 {
    // clock_gettime fails only for an invalid clock id; these two always exist.
    match nix::time::clock_gettime(id) {
        Ok(t) => {
            let s = u64::try_from(t.tv_sec()).unwrap_or(0);
            let ns = u64::try_from(t.tv_nsec()).unwrap_or(0);
            s.saturating_mul(1_000_000_000).saturating_add(ns)
        }
        Err(_) => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_advances_and_matches_std_instant_rate() {
        let t0 = monotonic_ns();
        let i0 = std::time::Instant::now();
        std::thread::sleep(std::time::Duration::from_millis(20));
        let dt = monotonic_ns() - t0;
        let di = i0.elapsed().as_nanos() as u64;
        assert!(dt >= 20_000_000, "slept 20 ms, clock moved {dt} ns");
        // Instant is CLOCK_MONOTONIC too: both intervals agree to scheduling noise.
        assert!(
            dt.abs_diff(di) < 2_000_000,
            "monotonic {dt} ns vs Instant {di} ns"
        );
    }

    #[test]
    fn if_name_is_truncated_to_ifnamsiz() {
        assert_eq!(IfName::new("vcan0").as_str(), "vcan0");
        assert_eq!(IfName::new("a_very_long_interface_name").as_str().len(), 15);
        assert_eq!(
            BusError::NoSuchInterface(IfName::new("can7")).to_string(),
            "no CAN interface named can7"
        );
    }
}
