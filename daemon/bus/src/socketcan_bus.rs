//! The bus on a real (or virtual) SocketCAN interface: a raw `CAN_RAW`
//! socket through the `socketcan` crate.
//!
//! [`SocketCanBus::open`] does, in this order:
//! 1. create the PF_CAN raw socket (EAFNOSUPPORT / EPROTONOSUPPORT ->
//!    [`BusError::NoCanInKernel`]; EPERM / EACCES -> [`BusError::PermissionDenied`]).
//!    It comes before the name lookup so that a kernel without CAN says so,
//!    rather than "no such interface";
//! 2. resolve the interface (ENODEV / ENXIO -> [`BusError::NoSuchInterface`]);
//! 3. enlarge the receive buffer (SO_RCVBUFFORCE, which needs CAP_NET_ADMIN,
//!    else SO_RCVBUF capped by `net.core.rmem_max`; the effective size is in
//!    [`SocketCanStats::rcvbuf_bytes`]), enable SO_TIMESTAMPNS, install the
//!    id filters and the error-frame filter, make the socket non-blocking;
//! 4. bind, then check IFF_UP in `/sys/class/net/<if>/flags`
//!    (down -> [`BusError::InterfaceDown`], as ENETDOWN on send).
//!
//! Receive timestamps: the kernel stamps each frame on arrival in the socket
//! layer (SO_TIMESTAMPNS, CLOCK_REALTIME). They are converted to
//! CLOCK_MONOTONIC at read time as `mono_now - (real_now - t_real)` (the two
//! clocks read back to back, bracketed, see `clock_pair`), so the age of the
//! frame is kernel-measured and a wall-clock step only matters if it lands
//! between arrival and read. With timestamps off (or a frame without
//! one) `t_rx_ns` is the monotonic time of the read.
//!
//! Error frames (all classes subscribed) are counted; one with
//! `CAN_ERR_BUSOFF` makes the receive return [`BusError::BusOff`] once and
//! latches [`SocketCanBus::is_bus_off`] until a `CAN_ERR_RESTARTED` frame.
//! Remote, extended and malformed frames are counted and skipped.
//!
//! RT path: `send` is one non-blocking `write` (EAGAIN / ENOBUFS ->
//! [`BusError::TxFull`]); `recv_until` is non-blocking `recvmsg` reads and
//! `ppoll` with a nanosecond timeout computed from the absolute deadline.
//! Neither allocates (errors are `Copy` errno values).

use std::os::fd::{AsFd, AsRawFd, OwnedFd};

use nix::poll::{PollFd, PollFlags, ppoll};
use nix::sys::time::TimeSpec;
use socketcan::{
    CanAddr, CanDataFrame, CanFilter, CanFrame, CanSocket, EmbeddedFrame, Frame as _, Socket,
    SocketOptions, StandardId,
};

use crate::{Bus, BusError, Frame, IfName, RxFrame, monotonic_ns, realtime_ns};

/// Settings of [`SocketCanBus::open`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SocketCanOptions {
    /// Requested receive buffer \[bytes\] (the kernel doubles it for
    /// bookkeeping and may cap it). At 40k frames/s a frame costs about
    /// 0.9 kB of skb, so the default 4 MiB holds ~100 ms of traffic.
    pub rcvbuf_bytes: usize,
    /// Use kernel receive timestamps (SO_TIMESTAMPNS).
    pub kernel_timestamps: bool,
    /// Standard ids to receive; empty = every standard data frame.
    pub accept_ids: Vec<u16>,
    /// Also receive our own sent frames (CAN_RAW_RECV_OWN_MSGS).
    pub recv_own_msgs: bool,
}

impl Default for SocketCanOptions {
    fn default() -> Self {
        Self {
            rcvbuf_bytes: 4 << 20,
            kernel_timestamps: true,
            accept_ids: Vec::new(),
            recv_own_msgs: false,
        }
    }
}

/// Counters of a [`SocketCanBus`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SocketCanStats {
    /// Data frames sent.
    pub tx_frames: u64,
    /// Data frames received and returned.
    pub rx_frames: u64,
    /// Error frames received.
    pub error_frames: u64,
    /// Transitions into bus-off.
    pub bus_off_events: u64,
    /// Remote, extended-id or malformed frames skipped.
    pub skipped_frames: u64,
    /// Sends refused with a full transmit queue.
    pub tx_full: u64,
    /// Effective receive buffer \[bytes\] as reported by the kernel.
    pub rcvbuf_bytes: usize,
}

/// A raw CAN socket on one interface (see the module documentation).
#[derive(Debug)]
pub struct SocketCanBus {
    sock: CanSocket,
    ifname: IfName,
    timestamps: bool,
    bus_off: bool,
    stats: SocketCanStats,
}

fn errno_of(e: &std::io::Error) -> i32 {
    e.raw_os_error().unwrap_or(libc::EIO)
}

/// Maps an errno from opening or using the socket on `ifname` to a [`BusError`].
pub fn map_errno(errno: i32, ifname: IfName) -> BusError {
    match errno {
        libc::ENODEV | libc::ENXIO => BusError::NoSuchInterface(ifname),
        libc::ENETDOWN => BusError::InterfaceDown(ifname),
        libc::EAFNOSUPPORT | libc::EPROTONOSUPPORT => BusError::NoCanInKernel,
        libc::EPERM | libc::EACCES => BusError::PermissionDenied(ifname),
        libc::EAGAIN | libc::ENOBUFS => BusError::TxFull,
        e => BusError::Io(e),
    }
}

/// A CLOCK_MONOTONIC and a CLOCK_REALTIME reading taken as close together as
/// possible: the realtime read is bracketed by two monotonic reads and the
/// tightest of three tries is kept (its midpoint), so a preemption between
/// the reads does not shift the converted timestamp.
fn clock_pair() -> (u64, u64) {
    let mut best = (u64::MAX, 0, 0);
    for _ in 0..3 {
        let m1 = monotonic_ns();
        let r = realtime_ns();
        let m2 = monotonic_ns();
        let gap = m2.saturating_sub(m1);
        if gap < best.0 {
            best = (gap, m1 + gap / 2, r);
        }
        if gap < 1_000 {
            break;
        }
    }
    (best.1, best.2)
}

/// IFF_UP from sysfs; `None` if sysfs cannot tell.
fn interface_up(ifname: &str) -> Option<bool> {
    let text = std::fs::read_to_string(format!("/sys/class/net/{ifname}/flags")).ok()?;
    let flags = u32::from_str_radix(text.trim().trim_start_matches("0x"), 16).ok()?;
    Some(flags & libc::IFF_UP as u32 != 0)
}

impl SocketCanBus {
    /// Opens and configures a raw CAN socket on `ifname` (see the module
    /// documentation for the steps and the errors).
    pub fn open(ifname: &str, opts: &SocketCanOptions) -> Result<SocketCanBus, BusError> {
        let name = IfName::new(ifname);
        let err = |e: std::io::Error| map_errno(errno_of(&e), name);
        let raw = socket2::Socket::new_raw(
            socket2::Domain::from(libc::AF_CAN),
            socket2::Type::RAW,
            Some(socket2::Protocol::from(libc::CAN_RAW)),
        )
        .map_err(err)?;
        if ifname.is_empty() || ifname.len() > 15 {
            return Err(BusError::NoSuchInterface(name));
        }
        let addr = CanAddr::from_iface(ifname).map_err(err)?;
        let sock = CanSocket::from(OwnedFd::from(raw));

        let want = i32::try_from(opts.rcvbuf_bytes).unwrap_or(i32::MAX);
        if sock
            .set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, want)
            .is_err()
        {
            // Without CAP_NET_ADMIN: as much as rmem_max allows.
            sock.set_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF, want)
                .map_err(err)?;
        }
        let rcvbuf = sock
            .get_socket_option_int(libc::SOL_SOCKET, libc::SO_RCVBUF)
            .map_err(err)?;
        if opts.kernel_timestamps {
            sock.set_recv_timestamp(true).map_err(err)?;
        }
        if opts.accept_ids.is_empty() {
            sock.set_filter_accept_all().map_err(err)?;
        } else {
            // Standard data frames only: the EFF and RTR flags are part of the mask.
            let mask = libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG;
            let filters: Vec<CanFilter> = opts
                .accept_ids
                .iter()
                .map(|&id| CanFilter::new(u32::from(id) & libc::CAN_SFF_MASK, mask))
                .collect();
            sock.set_filters(&filters).map_err(err)?;
        }
        sock.set_error_filter(libc::CAN_ERR_MASK).map_err(err)?;
        sock.set_recv_own_msgs(opts.recv_own_msgs).map_err(err)?;
        sock.set_nonblocking(true).map_err(err)?;
        sock.as_raw_socket()
            .bind(&socket2::SockAddr::from(addr))
            .map_err(err)?;
        if interface_up(ifname) == Some(false) {
            return Err(BusError::InterfaceDown(name));
        }
        Ok(SocketCanBus {
            sock,
            ifname: name,
            timestamps: opts.kernel_timestamps,
            bus_off: false,
            stats: SocketCanStats {
                rcvbuf_bytes: usize::try_from(rcvbuf).unwrap_or(0),
                ..SocketCanStats::default()
            },
        })
    }

    /// The interface name.
    pub fn ifname(&self) -> IfName {
        self.ifname
    }

    /// Counters.
    pub fn stats(&self) -> SocketCanStats {
        self.stats
    }

    /// A bus-off error frame arrived and no restart since.
    pub fn is_bus_off(&self) -> bool {
        self.bus_off
    }

    /// One non-blocking read: `Ok(None)` when nothing is queued.
    fn read_one(&mut self) -> Result<Option<RxFrame>, BusError> {
        loop {
            let read = if self.timestamps {
                self.sock
                    .read_frame_with_timestamps()
                    .map(|(f, ts)| (f, ts.socket))
            } else {
                self.sock.read_frame().map(|f| (f, None))
            };
            let (cf, ts) = match read {
                Ok(x) => x,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) if e.kind() == std::io::ErrorKind::InvalidData => {
                    self.stats.skipped_frames += 1;
                    continue;
                }
                Err(e) => return Err(map_errno(errno_of(&e), self.ifname)),
            };
            match cf {
                CanFrame::Data(d) if !d.is_extended() => {
                    let mut data = [0u8; 8];
                    let payload = d.data();
                    let n = payload.len().min(8);
                    data[..n].copy_from_slice(&payload[..n]);
                    let t_rx_ns = match ts.and_then(|t| {
                        t.duration_since(std::time::UNIX_EPOCH)
                            .ok()
                            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
                    }) {
                        Some(t_real) => {
                            let (mono, real) = clock_pair();
                            mono.saturating_sub(real.saturating_sub(t_real)).min(mono)
                        }
                        None => monotonic_ns(),
                    };
                    self.stats.rx_frames += 1;
                    return Ok(Some(RxFrame {
                        frame: Frame {
                            id: d.raw_id() as u16,
                            len: n as u8,
                            data,
                        },
                        t_rx_ns,
                    }));
                }
                CanFrame::Error(e) => {
                    self.stats.error_frames += 1;
                    let bits = e.error_bits();
                    if bits & libc::CAN_ERR_RESTARTED != 0 {
                        self.bus_off = false;
                    }
                    if bits & libc::CAN_ERR_BUSOFF != 0 && !self.bus_off {
                        self.bus_off = true;
                        self.stats.bus_off_events += 1;
                        return Err(BusError::BusOff);
                    }
                }
                _ => self.stats.skipped_frames += 1,
            }
        }
    }
}

impl Bus for SocketCanBus {
    fn error_frames(&self) -> u64 {
        self.stats.error_frames
    }

    fn send(&mut self, f: &Frame) -> Result<(), BusError> {
        let n = usize::from(f.len).min(8);
        let frame = StandardId::new(f.id)
            .and_then(|id| CanDataFrame::new(id, &f.data[..n]))
            .ok_or(BusError::Io(libc::EINVAL))?;
        match self.sock.write_frame(&CanFrame::Data(frame)) {
            Ok(()) => {
                self.stats.tx_frames += 1;
                Ok(())
            }
            Err(e) => {
                let be = map_errno(errno_of(&e), self.ifname);
                if be == BusError::TxFull {
                    self.stats.tx_full += 1;
                }
                Err(be)
            }
        }
    }

    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<RxFrame>, BusError> {
        loop {
            if let Some(rx) = self.read_one()? {
                return Ok(Some(rx));
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            let left = deadline_ns - now;
            let timeout = TimeSpec::new(
                (left / 1_000_000_000) as libc::time_t,
                (left % 1_000_000_000) as libc::c_long,
            );
            let mut fds = [PollFd::new(self.sock.as_fd(), PollFlags::POLLIN)];
            match ppoll(&mut fds, Some(timeout), None) {
                Ok(_) | Err(nix::errno::Errno::EINTR) => {}
                Err(e) => return Err(map_errno(e as i32, self.ifname)),
            }
        }
    }
}

impl AsRawFd for SocketCanBus {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.sock.as_raw_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errnos_map_to_the_documented_errors() {
        let n = IfName::new("can0");
        assert_eq!(map_errno(libc::ENODEV, n), BusError::NoSuchInterface(n));
        assert_eq!(map_errno(libc::ENXIO, n), BusError::NoSuchInterface(n));
        assert_eq!(map_errno(libc::ENETDOWN, n), BusError::InterfaceDown(n));
        assert_eq!(map_errno(libc::EAFNOSUPPORT, n), BusError::NoCanInKernel);
        assert_eq!(map_errno(libc::EPERM, n), BusError::PermissionDenied(n));
        assert_eq!(map_errno(libc::EACCES, n), BusError::PermissionDenied(n));
        assert_eq!(map_errno(libc::ENOBUFS, n), BusError::TxFull);
        assert_eq!(map_errno(libc::EIO, n), BusError::Io(libc::EIO));
    }
}
