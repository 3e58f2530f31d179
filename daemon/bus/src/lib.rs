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
//! Time is CLOCK_MONOTONIC nanoseconds everywhere ([`monotonic_ns`]).

pub use vsc_proto::Frame;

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
}

/// CLOCK_MONOTONIC in nanoseconds.
pub fn monotonic_ns() -> u64 {
    use std::sync::OnceLock;
    use std::time::Instant;
    // Instant is CLOCK_MONOTONIC on Linux; anchor it once so values are
    // comparable within the process (kernel timestamps are converted to the
    // same base by the socketcan implementation).
    static ANCHOR: OnceLock<Instant> = OnceLock::new();
    let a = *ANCHOR.get_or_init(Instant::now);
    a.elapsed().as_nanos() as u64
}
