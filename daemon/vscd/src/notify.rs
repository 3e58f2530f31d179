//! systemd service notification (`sd_notify(3)`) and the watchdog feeder.
//!
//! Under `systemd/vscd.service` (`Type=notify`, `WatchdogSec=`) the daemon
//! tells the service manager:
//! - `READY=1` (with a `STATUS=` line) once the RT loop has run its first
//!   tick, so `systemctl start` returns when the controller is live, not
//!   when the process exists;
//! - `WATCHDOG=1` only while the RT loop's tick counter advances: a stuck RT
//!   thread (or a stage that stopped sending Samples in sample timing)
//!   stops the feeding and systemd kills the daemon after `WatchdogSec=`;
//! - `STOPPING=1` when the stop flag goes up (signal, run length, end of an
//!   emulated sequence) or the loop ends by itself.
//!
//! Pure core + thin shell:
//! - [`WatchdogFeeder`] decides *when* to send `WATCHDOG=1` from the tick
//!   counter and a monotonic time given by the caller (no clock, no I/O),
//!   so it is unit-tested here; [`watchdog_interval`] and [`notify_address`]
//!   parse the environment as `sd_watchdog_enabled(3)` and `sd_notify(3)` do;
//!   [`Lifecycle`] sequences READY / WATCHDOG / STOPPING over a run;
//! - [`Notifier`] owns the datagram socket. Without `NOTIFY_SOCKET` every
//!   call is a no-op; send failures are reported once on stderr and never
//!   panic or stop the daemon. [`ServiceLink`] joins the two for the
//!   supervision loop (`poll` every iteration, `finish` after it).
//!
//! Own implementation rather than the `sd-notify` crate (0.5): that crate
//! `connect`s `NOTIFY_SOCKET` as a path, so an abstract address (`@name`,
//! which service managers in containers and tests use) does not work; std's
//! `SocketAddrExt::from_abstract_name` does it without `unsafe`.
//!
//! Only the main (supervision) thread of [`crate::session`] uses this; the
//! RT thread never makes these syscalls.

use std::cell::Cell;
use std::ffi::OsStr;
use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::path::PathBuf;
use std::time::Duration;

/// Environment variable naming the service manager's notification socket.
pub const NOTIFY_SOCKET: &str = "NOTIFY_SOCKET";
/// Environment variable with the watchdog interval \[us\].
pub const WATCHDOG_USEC: &str = "WATCHDOG_USEC";
/// Environment variable with the PID the watchdog applies to.
pub const WATCHDOG_PID: &str = "WATCHDOG_PID";

/// Where `NOTIFY_SOCKET` points.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum NotifyAddr {
    /// A socket file (`/run/systemd/notify`).
    Path(PathBuf),
    /// A Linux abstract socket: the name after the leading `@`.
    Abstract(Vec<u8>),
}

/// Parses a `NOTIFY_SOCKET` value: an absolute path, or `@name` for an
/// abstract socket. Anything else (empty, relative, `vsock:`) is `None`,
/// as libsystemd refuses it too.
pub fn notify_address(value: &OsStr) -> Option<NotifyAddr> {
    let bytes = value.as_bytes();
    match bytes.first()? {
        b'@' if bytes.len() > 1 => Some(NotifyAddr::Abstract(bytes[1..].to_vec())),
        b'/' => Some(NotifyAddr::Path(PathBuf::from(value))),
        _ => None,
    }
}

/// The watchdog interval from `WATCHDOG_USEC` and `WATCHDOG_PID`, as
/// `sd_watchdog_enabled(3)`: `None` when the interval is missing, not a
/// positive integer, or when `WATCHDOG_PID` is set and is not `own_pid`
/// (the watchdog belongs to another process) or does not parse.
pub fn watchdog_interval(usec: Option<&str>, pid: Option<&str>, own_pid: u32) -> Option<Duration> {
    let usec: u64 = usec?.trim().parse().ok().filter(|&u| u > 0)?;
    if let Some(p) = pid {
        let p: u32 = p.trim().parse().ok()?;
        if p != own_pid {
            return None;
        }
    }
    Some(Duration::from_micros(usec))
}

/// A `STATUS=` message; line breaks become spaces (one datagram carries one
/// assignment per line).
pub fn status_message(text: &str) -> String {
    let mut m = String::with_capacity(7 + text.len());
    m.push_str("STATUS=");
    m.extend(
        text.chars()
            .map(|c| if c == '\n' || c == '\r' { ' ' } else { c }),
    );
    m
}

/// Decides when to send `WATCHDOG=1`: at most once per half interval, and
/// only if the RT loop's tick counter has advanced since the last feed.
///
/// When the ticks stall the feeder stops feeding, and systemd kills the
/// daemon at most 1.5 intervals after the last tick (the ticks may have
/// advanced just after a feed, which lets one more feed through half an
/// interval later; the interval then runs from that feed).
#[derive(Clone, Debug)]
pub struct WatchdogFeeder {
    period: Duration,
    last_feed: Option<Duration>,
    ticks_at_feed: u64,
}

impl WatchdogFeeder {
    /// A feeder for systemd's watchdog `interval` (`WatchdogSec=`, as
    /// `WATCHDOG_USEC`); it feeds every `interval / 2`.
    pub fn new(interval: Duration) -> Self {
        Self {
            period: (interval / 2).max(Duration::from_micros(1)),
            last_feed: None,
            ticks_at_feed: 0,
        }
    }

    /// The shortest time between two feeds (half the interval).
    pub fn period(&self) -> Duration {
        self.period
    }

    /// `true` when `WATCHDOG=1` should be sent now: `ticks` (the loop's
    /// counter, starting at 0) is above its value at the last feed (0 before
    /// the first), and at least [`WatchdogFeeder::period`] has passed since
    /// the last feed. `now` is a monotonic time from any fixed origin.
    pub fn poll(&mut self, ticks: u64, now: Duration) -> bool {
        if ticks <= self.ticks_at_feed {
            return false;
        }
        if let Some(last) = self.last_feed
            && now.saturating_sub(last) < self.period
        {
            return false;
        }
        self.last_feed = Some(now);
        self.ticks_at_feed = ticks;
        true
    }
}

/// The notification socket of the service manager, or nothing.
///
/// Every method is a no-op without `NOTIFY_SOCKET`; none panics. Sends are
/// non-blocking: a full socket drops the message rather than stall the
/// supervision loop.
#[derive(Debug)]
pub struct Notifier {
    target: Option<(UnixDatagram, SocketAddr)>,
    watchdog: Option<Duration>,
    warned: Cell<bool>,
}

impl Notifier {
    /// A notifier that sends nothing.
    pub fn disabled() -> Self {
        Self {
            target: None,
            watchdog: None,
            warned: Cell::new(false),
        }
    }

    /// From `NOTIFY_SOCKET`, `WATCHDOG_USEC` and `WATCHDOG_PID`. A value that
    /// cannot be used is reported once on stderr and disables notification.
    pub fn from_env() -> Self {
        let Some(value) = std::env::var_os(NOTIFY_SOCKET) else {
            return Self::disabled();
        };
        let target = match Self::open(&value) {
            Ok(t) => t,
            Err(e) => {
                crate::session::say(format_args!(
                    "vscd: {NOTIFY_SOCKET}={}: {e}; no systemd notifications",
                    value.to_string_lossy()
                ));
                return Self::disabled();
            }
        };
        let usec = std::env::var(WATCHDOG_USEC).ok();
        let pid = std::env::var(WATCHDOG_PID).ok();
        Self {
            target: Some(target),
            watchdog: watchdog_interval(usec.as_deref(), pid.as_deref(), std::process::id()),
            warned: Cell::new(false),
        }
    }

    fn open(value: &OsStr) -> io::Result<(UnixDatagram, SocketAddr)> {
        let addr = match notify_address(value) {
            Some(NotifyAddr::Path(p)) => SocketAddr::from_pathname(p)?,
            Some(NotifyAddr::Abstract(name)) => SocketAddr::from_abstract_name(name)?,
            None => {
                return Err(io::Error::new(
                    io::ErrorKind::InvalidInput,
                    "neither an absolute path nor @abstract",
                ));
            }
        };
        let sock = UnixDatagram::unbound()?;
        sock.set_nonblocking(true)?;
        Ok((sock, addr))
    }

    /// `NOTIFY_SOCKET` was set and usable.
    pub fn is_enabled(&self) -> bool {
        self.target.is_some()
    }

    /// The watchdog interval systemd asked for (`None`: no watchdog).
    pub fn watchdog_interval(&self) -> Option<Duration> {
        self.watchdog
    }

    /// A feeder for the watchdog, when there is one to feed.
    pub fn feeder(&self) -> Option<WatchdogFeeder> {
        self.target.as_ref()?;
        self.watchdog.map(WatchdogFeeder::new)
    }

    /// Sends one datagram of `KEY=VALUE` lines (no-op when disabled).
    pub fn send(&self, msg: &str) -> io::Result<()> {
        let Some((sock, addr)) = &self.target else {
            return Ok(());
        };
        let n = sock.send_to_addr(msg.as_bytes(), addr)?;
        if n != msg.len() {
            return Err(io::Error::new(io::ErrorKind::WriteZero, "short datagram"));
        }
        Ok(())
    }

    /// Sends `msg`; the first failure is reported on stderr, the rest are
    /// ignored (notification must never stop the daemon).
    fn send_or_warn(&self, msg: &str) {
        if let Err(e) = self.send(msg)
            && !self.warned.replace(true)
        {
            crate::session::say(format_args!(
                "vscd: sd_notify failed ({e}); further failures not reported"
            ));
        }
    }

    /// `READY=1`: start-up is complete.
    pub fn ready(&self) {
        self.send_or_warn("READY=1");
    }

    /// `READY=1` and `STATUS=text` in one datagram.
    pub fn ready_with_status(&self, text: &str) {
        self.send_or_warn(&format!("READY=1\n{}", status_message(text)));
    }

    /// `WATCHDOG=1`: still alive (send it when [`WatchdogFeeder::poll`] says so).
    pub fn watchdog(&self) {
        self.send_or_warn("WATCHDOG=1");
    }

    /// `STATUS=text`: the line `systemctl status` shows.
    pub fn status(&self, text: &str) {
        self.send_or_warn(&status_message(text));
    }

    /// `STOPPING=1`: shutting down (PWM off, summary).
    pub fn stopping(&self) {
        self.send_or_warn("STOPPING=1");
    }
}

/// What the supervision loop owes systemd after one poll: the pure
/// sequencing of `READY=1`, `WATCHDOG=1` and `STOPPING=1`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Due {
    /// Send `READY=1` (with a status line).
    pub ready: bool,
    /// Send `WATCHDOG=1`.
    pub watchdog: bool,
    /// Send `STOPPING=1`.
    pub stopping: bool,
}

/// The sequencing of one run's notifications (pure): `READY=1` once, at the
/// first poll that sees a tick; `WATCHDOG=1` as the [`WatchdogFeeder`] says,
/// only between READY and STOPPING; `STOPPING=1` once, at the first poll
/// that sees the stop flag (or at [`Lifecycle::finish`]).
#[derive(Clone, Debug)]
pub struct Lifecycle {
    feeder: Option<WatchdogFeeder>,
    ready: bool,
    stopping: bool,
}

impl Lifecycle {
    /// With `feeder` when systemd runs a watchdog.
    pub fn new(feeder: Option<WatchdogFeeder>) -> Self {
        Self {
            feeder,
            ready: false,
            stopping: false,
        }
    }

    /// One poll of the supervision loop: the RT loop's tick counter, whether
    /// the stop flag is up, and a monotonic time.
    pub fn poll(&mut self, ticks: u64, stop: bool, now: Duration) -> Due {
        let mut due = Due::default();
        if !self.ready && !self.stopping && ticks > 0 {
            self.ready = true;
            due.ready = true;
        }
        if !self.stopping && stop {
            self.stopping = true;
            due.stopping = true;
        }
        if self.ready
            && !self.stopping
            && let Some(f) = self.feeder.as_mut()
        {
            due.watchdog = f.poll(ticks, now);
        }
        due
    }

    /// The loop has ended: `STOPPING=1` is due unless already sent.
    pub fn finish(&mut self) -> Due {
        let stopping = !self.stopping;
        self.stopping = true;
        Due {
            stopping,
            ..Due::default()
        }
    }
}

/// [`Lifecycle`] wired to a [`Notifier`]: what `session::run`'s supervision
/// loop calls.
#[derive(Debug)]
pub struct ServiceLink {
    notifier: Notifier,
    life: Lifecycle,
}

impl ServiceLink {
    /// From the environment ([`Notifier::from_env`]).
    pub fn from_env() -> Self {
        Self::new(Notifier::from_env())
    }

    /// Around `notifier`.
    pub fn new(notifier: Notifier) -> Self {
        let life = Lifecycle::new(notifier.feeder());
        Self { notifier, life }
    }

    /// One poll (see [`Lifecycle::poll`]); `status` makes the `STATUS=` line
    /// sent with `READY=1` (called only then).
    pub fn poll(&mut self, ticks: u64, stop: bool, now: Duration, status: impl FnOnce() -> String) {
        if !self.notifier.is_enabled() {
            return;
        }
        let due = self.life.poll(ticks, stop, now);
        if due.ready {
            self.notifier.ready_with_status(&status());
        }
        if due.watchdog {
            self.notifier.watchdog();
        }
        if due.stopping {
            self.notifier.stopping();
        }
    }

    /// The loop has ended: `STOPPING=1` unless already sent.
    pub fn finish(&mut self) {
        if self.notifier.is_enabled() && self.life.finish().stopping {
            self.notifier.stopping();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    /// Polls every 5 ms (as the supervision loop) from `from` to `to` with
    /// `ticks(t_ms)`; returns the times of the feeds [ms].
    fn feeds(f: &mut WatchdogFeeder, from: u64, to: u64, ticks: impl Fn(u64) -> u64) -> Vec<u64> {
        (from..=to)
            .step_by(5)
            .filter(|&t| f.poll(ticks(t), ms(t)))
            .collect()
    }

    #[test]
    fn feeds_every_half_interval_while_ticks_advance() {
        let mut f = WatchdogFeeder::new(ms(200));
        assert_eq!(f.period(), ms(100));
        // 20 ticks per ms from t = 0.
        let got = feeds(&mut f, 0, 1000, |t| 20 * t + 1);
        assert_eq!(
            got,
            vec![0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000]
        );
    }

    #[test]
    fn no_feed_before_the_first_tick() {
        let mut f = WatchdogFeeder::new(ms(200));
        assert_eq!(feeds(&mut f, 0, 500, |_| 0), Vec::<u64>::new());
        // The first tick at 500 ms feeds at once.
        assert!(f.poll(1, ms(505)));
        assert!(!f.poll(2, ms(600)));
        assert!(f.poll(3, ms(605)));
    }

    #[test]
    fn stalled_ticks_stop_the_feeding_and_it_resumes_when_they_move() {
        let mut f = WatchdogFeeder::new(ms(200));
        // Ticks advance until 330 ms, then stall at 6600 until 1000 ms.
        let ticks = |t: u64| if t < 330 { 20 * t + 1 } else { 6601 };
        let got = feeds(&mut f, 0, 1000, ticks);
        // 300: fed with ticks 6001; 400: 6601 > 6001, fed (the last ticks
        // came after the 300 ms feed); from then on nothing.
        assert_eq!(got, vec![0, 100, 200, 300, 400]);
        // systemd kills at 400 + 200 = 600 ms: 270 ms after the last tick,
        // below 1.5 intervals.
        let last_feed = *got.last().unwrap();
        assert!(last_feed + 200 - 330 <= 300);
        // If the loop came back, feeding resumes at once.
        assert!(f.poll(6602, ms(1005)));
        assert!(!f.poll(6603, ms(1010)));
    }

    #[test]
    fn a_single_tick_does_not_buy_more_than_one_feed() {
        let mut f = WatchdogFeeder::new(ms(100));
        assert!(f.poll(7, ms(0)));
        for t in (5..1000).step_by(5) {
            assert!(!f.poll(7, ms(t)), "fed at {t} ms without a new tick");
        }
    }

    #[test]
    fn a_time_going_backwards_never_feeds_early() {
        let mut f = WatchdogFeeder::new(ms(200));
        assert!(f.poll(1, ms(1000)));
        assert!(!f.poll(2, ms(500)));
        assert!(!f.poll(3, ms(1099)));
        assert!(f.poll(4, ms(1100)));
    }

    #[test]
    fn tiny_intervals_still_make_a_positive_period() {
        let f = WatchdogFeeder::new(Duration::from_micros(1));
        assert_eq!(f.period(), Duration::from_micros(1));
    }

    #[test]
    fn watchdog_interval_follows_sd_watchdog_enabled() {
        let us = Duration::from_micros;
        assert_eq!(
            watchdog_interval(Some("2000000"), None, 42),
            Some(us(2_000_000))
        );
        assert_eq!(
            watchdog_interval(Some("200000"), Some("42"), 42),
            Some(us(200_000))
        );
        // Another process's watchdog.
        assert_eq!(watchdog_interval(Some("200000"), Some("41"), 42), None);
        assert_eq!(watchdog_interval(Some("200000"), Some("x"), 42), None);
        assert_eq!(watchdog_interval(None, Some("42"), 42), None);
        assert_eq!(watchdog_interval(Some("0"), None, 42), None);
        assert_eq!(watchdog_interval(Some("-5"), None, 42), None);
        assert_eq!(watchdog_interval(Some("2s"), None, 42), None);
    }

    #[test]
    fn notify_address_forms() {
        assert_eq!(
            notify_address(OsStr::new("/run/systemd/notify")),
            Some(NotifyAddr::Path("/run/systemd/notify".into()))
        );
        assert_eq!(
            notify_address(OsStr::new("@vscd-test")),
            Some(NotifyAddr::Abstract(b"vscd-test".to_vec()))
        );
        assert_eq!(notify_address(OsStr::new("")), None);
        assert_eq!(notify_address(OsStr::new("@")), None);
        assert_eq!(notify_address(OsStr::new("run/notify")), None);
        assert_eq!(notify_address(OsStr::new("vsock:2:1234")), None);
    }

    #[test]
    fn lifecycle_ready_once_watchdog_between_ready_and_stopping() {
        let mut l = Lifecycle::new(Some(WatchdogFeeder::new(ms(200))));
        // No tick yet: nothing, not even a watchdog.
        assert_eq!(l.poll(0, false, ms(0)), Due::default());
        assert_eq!(l.poll(0, false, ms(300)), Due::default());
        // First tick: READY and the first feed together.
        let d = l.poll(5, false, ms(305));
        assert!(d.ready && d.watchdog && !d.stopping, "{d:?}");
        assert_eq!(l.poll(10, false, ms(310)), Due::default());
        let d = l.poll(2000, false, ms(405));
        assert!(!d.ready && d.watchdog, "{d:?}");
        // Stop flag: STOPPING once, no feed from then on.
        let d = l.poll(4000, true, ms(505));
        assert!(d.stopping && !d.watchdog && !d.ready, "{d:?}");
        assert_eq!(l.poll(9000, true, ms(1000)), Due::default());
        assert_eq!(l.finish(), Due::default());
    }

    #[test]
    fn lifecycle_without_watchdog_and_loop_ending_by_itself() {
        let mut l = Lifecycle::new(None);
        let d = l.poll(1, false, ms(5));
        assert!(d.ready && !d.watchdog, "{d:?}");
        assert_eq!(l.poll(100_000, false, ms(10_000)), Due::default());
        assert!(l.finish().stopping);
        assert_eq!(l.finish(), Due::default());
    }

    #[test]
    fn lifecycle_stopped_before_any_tick_is_never_ready() {
        let mut l = Lifecycle::new(Some(WatchdogFeeder::new(ms(200))));
        let d = l.poll(0, true, ms(5));
        assert!(d.stopping && !d.ready && !d.watchdog, "{d:?}");
        assert_eq!(l.poll(10, true, ms(500)), Due::default());
    }

    #[test]
    fn status_lines_stay_on_one_line() {
        assert_eq!(status_message("a\nb\rc"), "STATUS=a b c");
    }

    #[test]
    fn disabled_notifier_sends_nothing_and_has_no_feeder() {
        let n = Notifier::disabled();
        assert!(!n.is_enabled());
        assert!(n.feeder().is_none());
        assert!(n.send("READY=1").is_ok());
        n.ready();
        n.watchdog();
        n.status("x");
        n.stopping();
    }

    #[test]
    fn messages_reach_an_abstract_socket() {
        let name = format!("vscd-notify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let server = UnixDatagram::bind_addr(&addr).unwrap();
        server
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        let n = Notifier {
            target: Some((UnixDatagram::unbound().unwrap(), addr)),
            watchdog: Some(ms(200)),
            warned: Cell::new(false),
        };
        assert_eq!(n.feeder().map(|f| f.period()), Some(ms(100)));
        n.ready_with_status("running\nnow");
        n.watchdog();
        n.stopping();
        let mut buf = [0u8; 256];
        let mut got = Vec::new();
        for _ in 0..3 {
            let k = server.recv(&mut buf).unwrap();
            got.push(String::from_utf8_lossy(&buf[..k]).into_owned());
        }
        assert_eq!(
            got,
            ["READY=1\nSTATUS=running now", "WATCHDOG=1", "STOPPING=1"]
        );
    }

    #[test]
    fn a_missing_socket_is_reported_not_fatal() {
        let path = std::env::temp_dir().join(format!("vscd-no-such-{}", std::process::id()));
        let n = Notifier {
            target: Some((
                UnixDatagram::unbound().unwrap(),
                SocketAddr::from_pathname(&path).unwrap(),
            )),
            watchdog: None,
            warned: Cell::new(false),
        };
        assert!(n.send("READY=1").is_err());
        n.ready();
        assert!(n.warned.get());
        n.ready();
    }
}
