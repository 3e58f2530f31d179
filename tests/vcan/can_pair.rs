//! The microVM's real CAN controllers: two Kvaser PCIcan boards emulated by
//! QEMU (one SJA1000 each) on one emulated `can-bus`, driven by the guest
//! kernel's own `sja1000` + `kvaser_pci` drivers, so frames go through a real
//! controller driver (TX-complete interrupts, echo, the RX FIFO, error
//! state) instead of vcan's in-kernel loopback. The pair comes from
//! `VSC_CAN_PAIR` (`can0,can1`, set up at 1 Mbit/s with restart-ms 100 and
//! txqueuelen 1000 by `tools/vm/guest-run.sh`).
//!
//! Asserted: frames of every length, standard and extended ids (each id bit
//! on its own), data and remote, cross in both directions exactly once, in
//! order, with the controllers' packet counters agreeing, when the sender
//! keeps at most [`WINDOW`] frames in flight; both controllers are
//! ERROR-ACTIVE with no error frame and no error counter moving. What QEMU
//! 7.2's SJA1000 model does, measured, recorded in `$VSC_RUN_DIR/can_pair/`
//! and asserted as far as it is exact (each test's doc says more): it has
//! no bit time (frames cross faster than the wire allows, and even between
//! controllers at different bit rates), so an unpaced sender overruns the
//! receiver's RX FIFO (lost frames, always reported as RX overruns); and it
//! completes every transmission whether anyone receives or not, so no ACK
//! error, error-passive or bus-off (nor a restart-ms restart) can be produced.
//!
//! Each test leaves the pair as it found it (a guard re-applies the set-up,
//! even on a panic), so the rig tests after it get the same bus. Built only
//! with `--features vcan`; run by `cargo xtask vcan can_pair` (in the VM).

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use socketcan::{CanFrame, EmbeddedFrame, ExtendedId, Frame, Id, StandardId};
use vsc_proto::busload::{Stuffing, classic_frame_bits};
use vsc_vcan_tests::link::{self, CanLink};
use vsc_vcan_tests::{TestSocket, VcanError, can_pair};

/// How long a receiver waits for the next frame before calling it lost.
const QUIET: Duration = Duration::from_secs(3);

fn check<T>(r: Result<T, VcanError>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

fn pair() -> (String, String) {
    check(can_pair())
}

fn show(iface: &str) -> CanLink {
    link::show(iface).unwrap_or_else(|e| panic!("{e}"))
}

fn set(iface: &str, args: &[&str]) {
    link::set(iface, args).unwrap_or_else(|e| panic!("{e}"));
}

/// The bit rate the harness gave the pair.
fn configured_bitrate() -> u32 {
    std::env::var("VSC_CAN_BITRATE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000)
}

/// Brings `iface` down, sets its bit rate (restart-ms 100) and brings it up.
fn configure(iface: &str, bitrate: u32) {
    set(iface, &["down"]);
    let rate = bitrate.to_string();
    set(
        iface,
        &["type", "can", "bitrate", &rate, "restart-ms", "100"],
    );
    set(iface, &["up"]);
}

/// Re-applies the harness's set-up of the pair when dropped (also when the
/// test panics), so a test that changes the bus cannot leak the change; an
/// interface already as set up is left alone (each set-up costs about a
/// second under TCG).
struct Restore(Vec<String>);

impl Drop for Restore {
    fn drop(&mut self) {
        for i in &self.0 {
            let as_set_up = link::show(i).is_ok_and(|l| {
                l.operstate == "UP"
                    && l.state == "ERROR-ACTIVE"
                    && l.bitrate == u64::from(configured_bitrate())
                    && l.restart_ms == 100
            });
            if as_set_up {
                continue;
            }
            // Best effort in a drop: report, do not panic while panicking.
            let rate = configured_bitrate().to_string();
            for args in [
                &["down"][..],
                &["type", "can", "bitrate", &rate, "restart-ms", "100"],
                &["up"],
            ] {
                if let Err(e) = link::set(i, args) {
                    eprintln!("restoring {i}: {e}");
                }
            }
        }
    }
}

/// `$VSC_RUN_DIR/can_pair/NAME` (or the temp dir natively without one).
fn record_path(name: &str) -> PathBuf {
    let dir = std::env::var_os("VSC_RUN_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir)
        .join("can_pair");
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    dir.join(name)
}

/// What identifies a frame on the wire: id word (with the EFF/RTR flags),
/// DLC and, for data frames, the payload.
fn key(f: &CanFrame) -> (u32, usize, Vec<u8>) {
    let data = if f.is_remote_frame() {
        Vec::new()
    } else {
        f.data().to_vec()
    };
    (f.id_word(), f.dlc(), data)
}

fn std_id(raw: u16) -> Id {
    Id::Standard(StandardId::new(raw).expect("11-bit id"))
}

fn ext_id(raw: u32) -> Id {
    Id::Extended(ExtendedId::new(raw).expect("29-bit id"))
}

/// Payload `len` bytes from `seed`, every byte different from its neighbours.
fn payload(seed: u32, len: usize) -> Vec<u8> {
    (0..len)
        .map(|i| (seed.wrapping_mul(31).wrapping_add(i as u32 * 0x3B) & 0xFF) as u8)
        .collect()
}

/// Every DLC 0..=8 for the ids 0, all ones and each single id bit, standard
/// (11 bits) and extended (29 bits), as data frames; plus remote frames on
/// the ids 0 and all ones of both formats.
///
/// The remote frames have DLC 0: QEMU 7.2's SJA1000 stores a remote frame
/// with DLC n in its 64-byte RX FIFO as n + 3 bytes (n + 5 extended) but
/// releases only 3 (5), and leaving reset mode never clears the FIFO count
/// (the mode register is written before the transition is tested), so each
/// such frame leaks n bytes of the receiver's FIFO for the rest of the VM's
/// life, and after 64 bytes every frame is an RX overrun (seen: the frame
/// set with DLC 0..8 remote frames jammed can1 for every later test).
fn frame_set() -> Vec<CanFrame> {
    let mut ids: Vec<Id> = vec![std_id(0), std_id(0x7FF)];
    ids.extend((0..11).map(|b| std_id(1 << b)));
    ids.extend([ext_id(0), ext_id(0x1FFF_FFFF)]);
    ids.extend((0..29).map(|b| ext_id(1 << b)));
    let mut frames = Vec::new();
    for (n, id) in ids.iter().enumerate() {
        for len in 0..=8usize {
            let f = CanFrame::new(*id, &payload((n * 9 + len) as u32, len)).expect("valid frame");
            frames.push(f);
        }
    }
    for id in [std_id(0), std_id(0x7FF), ext_id(0), ext_id(0x1FFF_FFFF)] {
        frames.push(CanFrame::new_remote(id, 0).expect("valid remote frame"));
    }
    frames
}

/// What one direction of a transfer saw.
#[derive(Debug)]
struct Transfer {
    /// Data/remote frames received, in order.
    got: Vec<CanFrame>,
    /// Error frames received on either side.
    error_frames: Vec<CanFrame>,
    /// From the first send to the last frame received.
    elapsed: Duration,
    /// Times the sender waited out a full queue (1 ms each).
    send_waits: u32,
}

/// Frames a paced sender lets be in flight (sent, not yet read by the
/// receiving socket). QEMU's SJA1000 hands a frame to its peers the moment
/// it is written, with no bit time, so an unpaced sender outruns the
/// receiving controller's 64-byte RX FIFO (4 extended 8-byte frames of 13
/// bytes) and the frames beyond are lost as an RX overrun; 3 in flight fit.
const WINDOW: usize = 3;

/// Sends `frames` on `tx` while a thread receives on `rx` until it has as
/// many or [`QUIET`] passes without one, then listens 200 ms more for
/// extras. With `window`, the sender keeps at most that many frames ahead
/// of what `rx` has read (flow control, as a request/response protocol
/// has); without, it writes as fast as the queue takes them. Error frames
/// on either side are collected (open both sockets with `errors`).
fn transfer(
    tx: &TestSocket,
    rx: &TestSocket,
    frames: &[CanFrame],
    window: Option<usize>,
) -> Transfer {
    let read = AtomicUsize::new(0);
    // Unpaced, frames are expected to be lost: no need to wait long for them.
    let quiet = if window.is_some() {
        QUIET
    } else {
        Duration::from_millis(500)
    };
    let t0 = Instant::now();
    let (got, rx_errors, last, send_waits) = std::thread::scope(|s| {
        let receiver = s.spawn(|| {
            let mut got = Vec::with_capacity(frames.len());
            let mut errors = Vec::new();
            let mut last = t0;
            let mut wait = quiet;
            loop {
                match check(rx.recv_any(wait)) {
                    Some(f) if f.is_error_frame() => errors.push(f),
                    Some(f) => {
                        got.push(f);
                        read.store(got.len(), Ordering::Release);
                        last = Instant::now();
                        if got.len() >= frames.len() {
                            wait = Duration::from_millis(200);
                        }
                    }
                    None => break,
                }
            }
            (got, errors, last)
        });
        let mut waits = 0;
        'send: for (i, f) in frames.iter().enumerate() {
            if let Some(w) = window {
                // A lost frame stalls the window: give up after QUIET and
                // let the count assertion report it.
                let since = Instant::now();
                while i >= read.load(Ordering::Acquire) + w {
                    if since.elapsed() > QUIET {
                        break 'send;
                    }
                    std::thread::sleep(Duration::from_micros(20));
                }
            }
            waits += check(tx.send_paced(f, 10_000));
        }
        let (got, errors, last) = receiver.join().expect("receiver thread");
        (got, errors, last, waits)
    });
    let mut error_frames = rx_errors;
    while let Some(f) = check(tx.recv_any(Duration::ZERO)) {
        if f.is_error_frame() {
            error_frames.push(f);
        }
    }
    Transfer {
        got,
        error_frames,
        elapsed: last.saturating_duration_since(t0),
        send_waits,
    }
}

/// Asserts that `t` received exactly `sent`, in order, with no error frame.
fn assert_exact(what: &str, sent: &[CanFrame], t: &Transfer) {
    assert!(
        t.error_frames.is_empty(),
        "{what}: {} of {} frames received, error frames {:?}",
        t.got.len(),
        sent.len(),
        t.error_frames
    );
    let first_diff = sent.iter().zip(&t.got).position(|(a, b)| key(a) != key(b));
    assert_eq!(
        first_diff,
        None,
        "{what}: frame {first_diff:?} differs: sent {:?}, got {:?}",
        first_diff.map(|i| sent[i]),
        first_diff.map(|i| t.got[i])
    );
    assert_eq!(t.got.len(), sent.len(), "{what}: frames received");
}

/// Counter deltas of one link between two snapshots.
fn delta(before: &CanLink, after: &CanLink) -> (u64, u64, u64, u64) {
    (
        after.stats.tx_packets - before.stats.tx_packets,
        after.stats.rx_packets - before.stats.rx_packets,
        after.stats.rx_over_errors - before.stats.rx_over_errors,
        after.stats.tx_errors + after.stats.rx_errors
            - before.stats.tx_errors
            - before.stats.rx_errors,
    )
}

/// Error frames reporting an RX overrun of the controller
/// (`CAN_ERR_CRTL` with `CAN_ERR_CRTL_RX_OVERFLOW` in data\[1\]).
fn rx_overflows(errors: &[CanFrame]) -> usize {
    const CAN_ERR_CRTL: u32 = 0x0000_0004;
    const CAN_ERR_CRTL_RX_OVERFLOW: u8 = 0x01;
    errors
        .iter()
        .filter(|f| {
            f.id_word() & CAN_ERR_CRTL != 0
                && f.data()
                    .get(1)
                    .is_some_and(|b| b & CAN_ERR_CRTL_RX_OVERFLOW != 0)
        })
        .count()
}

#[test]
fn every_frame_kind_crosses_both_ways_exactly_once() {
    let (a, b) = pair();
    let sa = check(TestSocket::open_all(&a, true));
    let sb = check(TestSocket::open_all(&b, true));
    let set = frame_set();
    let burst: Vec<CanFrame> = (0..500u32)
        .map(|i| CanFrame::new(std_id(0x123), &payload(i, 8)).expect("valid frame"))
        .collect();
    for (tx_if, tx, rx_if, rx) in [(&a, &sa, &b, &sb), (&b, &sb, &a, &sa)] {
        for (what, frames) in [("frame set", &set), ("8-byte frames", &burst)] {
            let (t0, r0) = (show(tx_if), show(rx_if));
            let t = transfer(tx, rx, frames, Some(WINDOW));
            let (t1, r1) = (show(tx_if), show(rx_if));
            let label = format!("{what} {tx_if} -> {rx_if}");
            println!(
                "{label}: {} of {} frames, {WINDOW} in flight, in {:.1} ms ({:.0} frames/s)",
                t.got.len(),
                frames.len(),
                t.elapsed.as_secs_f64() * 1e3,
                t.got.len() as f64 / t.elapsed.as_secs_f64(),
            );
            assert_exact(&label, frames, &t);
            let n = frames.len() as u64;
            let (tx_sent, _, _, tx_err) = delta(&t0, &t1);
            let (_, rx_got, rx_over, rx_err) = delta(&r0, &r1);
            assert_eq!(tx_sent, n, "{label}: {tx_if} tx_packets");
            assert_eq!(rx_got, n, "{label}: {rx_if} rx_packets");
            assert_eq!((rx_over, tx_err, rx_err), (0, 0, 0), "{label}: errors");
        }
    }
}

/// Without flow control the sender outruns the receiving controller (QEMU
/// delivers at once, no bit time, into a 64-byte RX FIFO): frames are lost
/// as RX overruns (of 1000: 97-966 lost by the controller, as the two
/// vCPUs are scheduled). What must hold, and does: the frames that arrive
/// are the sent ones in order, none corrupt or repeated, every one was
/// transmitted, and a loss by the controller is never silent: it reports
/// the overrun (an error frame with CAN_ERR_CRTL_RX_OVERFLOW, rx_over_errors
/// counted). The reading socket's queue may drop more when the reader
/// falls behind (seen: 949 taken by the controller, 381 read).
#[test]
fn an_unpaced_burst_is_lost_only_as_reported_rx_overruns() {
    let (a, b) = pair();
    let sa = check(TestSocket::open_all(&a, true));
    let sb = check(TestSocket::open_all(&b, true));
    const N: u32 = 1000;
    let frames: Vec<CanFrame> = (0..N)
        .map(|i| CanFrame::new(ext_id(0x0AB0_0000 + i), &payload(i, 8)).expect("valid frame"))
        .collect();
    let (t0, r0) = (show(&a), show(&b));
    let t = transfer(&sa, &sb, &frames, None);
    let (t1, r1) = (show(&a), show(&b));
    let (tx_sent, _, _, _) = delta(&t0, &t1);
    let (_, rx_got, rx_over, _) = delta(&r0, &r1);
    let lost = frames.len() - t.got.len();
    let overflow_frames = rx_overflows(&t.error_frames);
    let line = format!(
        "unpaced burst of {N} extended 8-byte frames {a} -> {b}: {} received in {:.1} ms ({:.0} frames/s), \
         {lost} lost; {b} took {rx_got} (rx_packets), reported {overflow_frames} RX-overflow error \
         frames, rx_over_errors +{rx_over}; sender waited {} x 1 ms for its queue\n",
        t.got.len(),
        t.elapsed.as_secs_f64() * 1e3,
        t.got.len() as f64 / t.elapsed.as_secs_f64(),
        t.send_waits
    );
    print!("{line}");
    let path = record_path("overrun.txt");
    std::fs::write(&path, &line).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(tx_sent, u64::from(N), "{a} transmitted every frame");
    // The socket's own queue may drop too when the reader falls behind
    // (seen: 949 taken by the controller, 381 read): the controller's
    // count is what the overrun accounting below is about.
    assert!(
        rx_got >= t.got.len() as u64,
        "{b} rx_packets {rx_got} < {} frames read",
        t.got.len()
    );
    // In order, none repeated or corrupted: a subsequence of what was sent.
    let mut next = frames.iter();
    for (k, g) in t.got.iter().enumerate() {
        assert!(
            next.any(|f| key(f) == key(g)),
            "received frame {k} {g:?} is not the next of the sent sequence"
        );
    }
    assert_eq!(
        t.error_frames.len(),
        overflow_frames,
        "error frames other than RX overflow: {:?}",
        t.error_frames
    );
    if rx_got < u64::from(N) {
        assert!(
            overflow_frames > 0 && rx_over > 0,
            "{} frames lost by {b} without an RX overrun reported",
            u64::from(N) - rx_got
        );
    }
    for (iface, l) in [(&a, &t1), (&b, &r1)] {
        assert_eq!(
            l.state, "ERROR-ACTIVE",
            "{iface}: an overrun is no bus error"
        );
    }
}

#[test]
fn both_controllers_are_error_active_and_stay_so_under_traffic() {
    let (a, b) = pair();
    let rate = u64::from(configured_bitrate());
    let before = [show(&a), show(&b)];
    for l in &before {
        println!(
            "{}: {} {} at {} bit/s, restart-ms {}, txqueuelen {}, tec {:?} rec {:?}, {:?}",
            l.iface,
            l.operstate,
            l.state,
            l.bitrate,
            l.restart_ms,
            l.txqlen,
            l.tec,
            l.rec,
            l.xstats
        );
        assert_eq!(l.operstate, "UP", "{}", l.iface);
        assert_eq!(l.state, "ERROR-ACTIVE", "{}", l.iface);
        assert_eq!(l.bitrate, rate, "{}", l.iface);
        assert_eq!(l.restart_ms, 100, "{}", l.iface);
        assert!(l.txqlen >= 1000, "{}: txqueuelen {}", l.iface, l.txqlen);
        assert_eq!(
            (l.tec, l.rec),
            (Some(0), Some(0)),
            "{}: error counters",
            l.iface
        );
    }
    let sa = check(TestSocket::open_all(&a, true));
    let sb = check(TestSocket::open_all(&b, true));
    let frames: Vec<CanFrame> = (0..200u32)
        .map(|i| CanFrame::new(ext_id(0x1000 + i), &payload(i, (i % 9) as usize)).expect("frame"))
        .collect();
    assert_exact(
        "a -> b",
        &frames,
        &transfer(&sa, &sb, &frames, Some(WINDOW)),
    );
    assert_exact(
        "b -> a",
        &frames,
        &transfer(&sb, &sa, &frames, Some(WINDOW)),
    );
    for (l0, iface) in before.iter().zip([&a, &b]) {
        let l1 = show(iface);
        assert_eq!(l1.state, "ERROR-ACTIVE", "{iface} after traffic");
        assert_eq!(l1.xstats, l0.xstats, "{iface}: CAN error statistics moved");
        assert_eq!(
            (l1.tec, l1.rec),
            (Some(0), Some(0)),
            "{iface}: error counters"
        );
    }
}

/// Bit time: 1000 8-byte frames (3 in flight) at 125 kbit/s and at 1
/// Mbit/s, against the time the wire needs (111-135 bits a frame: 0.888 s
/// at 125 kbit/s). Recorded, not judged (a loaded host could make even an
/// unmodelled bus slow); the README quotes the figures: QEMU does not model
/// bit time. Asserted, because it is exact: the frames cross intact at
/// both rates, and they cross even with the two controllers at different
/// bit rates (125 kbit/s and 1 Mbit/s), which on a wire is nothing but
/// bus errors: QEMU's bus passes frames, not bits, and ignores the timing
/// registers.
#[test]
fn qemu_models_no_bit_time() {
    let (a, b) = pair();
    let _restore = Restore(vec![a.clone(), b.clone()]);
    const N: u32 = 1000;
    let frames: Vec<CanFrame> = (0..N)
        .map(|i| CanFrame::new(std_id(0x555), &payload(i, 8)).expect("valid frame"))
        .collect();
    let mut report = String::new();
    let mut at: Vec<(u32, f64)> = Vec::new();
    let mut measure = |bitrate: u32, report: &mut String| {
        let sa = check(TestSocket::open_all(&a, true));
        let sb = check(TestSocket::open_all(&b, true));
        let t = transfer(&sa, &sb, &frames, Some(WINDOW));
        assert_exact(&format!("{N} frames at {bitrate} bit/s"), &frames, &t);
        let wire_min =
            f64::from(N) * f64::from(classic_frame_bits(8, Stuffing::None)) / f64::from(bitrate);
        let wire_max = f64::from(N) * f64::from(classic_frame_bits(8, Stuffing::WorstCase))
            / f64::from(bitrate);
        let s = t.elapsed.as_secs_f64();
        let line = format!(
            "{N} x 8-byte frames ({WINDOW} in flight) at {bitrate} bit/s: {s:.3} s; the wire needs \
             {wire_min:.3}-{wire_max:.3} s ({:.2} x the minimum)\n",
            s / wire_min
        );
        print!("{line}");
        report.push_str(&line);
        at.push((bitrate, s));
    };
    // Twice at each rate (the best counts), so a slow moment of the host
    // does not pass for bit time; between the two rates, the controllers at
    // different rates (one set-up costs about a second under TCG).
    configure(&a, 125_000);
    configure(&b, 125_000);
    measure(125_000, &mut report);
    measure(125_000, &mut report);

    configure(&b, 1_000_000);
    let sa = check(TestSocket::open_all(&a, true));
    let sb = check(TestSocket::open_all(&b, true));
    let few = &frames[..100];
    assert_exact(
        &format!("{a} at 125 kbit/s -> {b} at 1 Mbit/s"),
        few,
        &transfer(&sa, &sb, few, Some(WINDOW)),
    );
    assert_exact(
        &format!("{b} at 1 Mbit/s -> {a} at 125 kbit/s"),
        few,
        &transfer(&sb, &sa, few, Some(WINDOW)),
    );
    for iface in [&a, &b] {
        let l = show(iface);
        assert_eq!(
            (l.state.as_str(), l.xstats.bus_error),
            ("ERROR-ACTIVE", 0),
            "{iface} with mismatched bit rates"
        );
    }
    drop((sa, sb));

    configure(&a, 1_000_000);
    measure(1_000_000, &mut report);
    measure(1_000_000, &mut report);
    let best = |rate: u32| {
        at.iter()
            .filter(|(r, _)| *r == rate)
            .map(|(_, s)| *s)
            .fold(f64::INFINITY, f64::min)
    };
    let line = format!(
        "best of two: 125 kbit/s {:.3} s, 1 Mbit/s {:.3} s: {:.2} x (the wire: 8 x)\n",
        best(125_000),
        best(1_000_000),
        best(125_000) / best(1_000_000)
    );
    print!("{line}");
    report.push_str(&line);
    let line = "100 frames each way with the controllers at 125 kbit/s and 1 Mbit/s: all crossed, \
                both ERROR-ACTIVE, no bus error\n";
    print!("{line}");
    report.push_str(line);
    let path = record_path("bit_time.txt");
    std::fs::write(&path, &report).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// Bus-off through the real driver: the receiving controller down, so no
/// node acknowledges the sender's frames; on a wire the sender would count
/// ACK errors (TEC + 8 each) to error-passive (128) and, with the bus alone,
/// stay there retransmitting (the rule that spares a lone node bus-off). QEMU
/// 7.2's SJA1000 completes every transmission whether or not anyone
/// receives: the frames are counted as sent, the state stays ERROR-ACTIVE
/// with both error counters 0, no error frame, no restart, and the frames
/// are gone (the peer, brought up again, receives none). So bus-off and
/// restart-ms cannot be produced through this driver under QEMU; this test
/// asserts exactly that, so that a QEMU that starts modelling it fails here
/// and tells. (The daemon's bus-off handling is tested with an injected
/// bus-off error frame on vcan instead: kill_tests.)
#[test]
fn frames_nobody_receives_still_complete_without_errors() {
    let (a, b) = pair();
    let _restore = Restore(vec![a.clone(), b.clone()]);
    let sa = check(TestSocket::open_all(&a, true));
    set(&b, &["down"]);
    let before = show(&a);
    const N: u32 = 200;
    let t0 = Instant::now();
    let mut waits = 0;
    for i in 0..N {
        let f = CanFrame::new(std_id(0x321), &payload(i, 8)).expect("valid frame");
        waits += check(sa.send_paced(&f, 2000));
    }
    let sent_s = t0.elapsed().as_secs_f64();
    let mut errors = Vec::new();
    while let Some(f) = check(sa.recv_any(Duration::from_millis(300))) {
        if f.is_error_frame() {
            errors.push(f);
        }
    }
    let after = show(&a);
    set(&b, &["up"]);
    let sb = check(TestSocket::open_all(&b, true));
    let mut late = 0;
    while check(sb.recv_any(Duration::from_millis(300))).is_some() {
        late += 1;
    }
    let report = format!(
        "{N} frames on {a} with {b} down: written in {sent_s:.3} s ({waits} x 1 ms queue waits); \
         {a} tx_packets +{}, tx_errors +{}, state {} -> {}, tec {:?} rec {:?}, restarts +{}, \
         bus-off +{}, error-passive +{}, {} error frames; {b} received {late} of them once up\n",
        after.stats.tx_packets - before.stats.tx_packets,
        after.stats.tx_errors - before.stats.tx_errors,
        before.state,
        after.state,
        after.tec,
        after.rec,
        after.xstats.restarts - before.xstats.restarts,
        after.xstats.bus_off - before.xstats.bus_off,
        after.xstats.error_passive - before.xstats.error_passive,
        errors.len()
    );
    print!("{report}");
    let path = record_path("no_ack.txt");
    std::fs::write(&path, &report).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(
        after.stats.tx_packets - before.stats.tx_packets,
        u64::from(N),
        "every frame completed"
    );
    assert_eq!(after.stats.tx_errors, before.stats.tx_errors, "tx_errors");
    assert_eq!(
        after.state, "ERROR-ACTIVE",
        "{a} with nobody to acknowledge"
    );
    assert_eq!((after.tec, after.rec), (Some(0), Some(0)), "error counters");
    assert_eq!(after.xstats, before.xstats, "CAN error statistics");
    assert!(errors.is_empty(), "error frames {errors:?}");
    assert_eq!(late, 0, "frames sent while {b} was down arrive later");
}
