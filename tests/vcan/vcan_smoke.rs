//! Raw SocketCAN on a real vcan interface: frames sent on one socket arrive on
//! a second one unchanged and in order, and the send->receive round trip is
//! measured (median printed; DESIGN.md §5 saw about 8 µs under TCG).
//!
//! Needs vcan: without it every test here fails with [`VcanError::Open`]'s
//! message. Built only with `--features vcan`; run by `cargo xtask vcan`.

use std::time::{Duration, Instant};

use socketcan::{EmbeddedFrame, Frame};
use vsc_vcan_tests::{TestSocket, VcanError, iface, stats, std_frame};

const RECV_TIMEOUT: Duration = Duration::from_secs(2);

fn open(id: u32, mask: u32) -> TestSocket {
    match TestSocket::open(&iface(), id, mask) {
        Ok(s) => s,
        Err(e) => panic!("{e}"),
    }
}

fn check<T>(r: Result<T, VcanError>) -> T {
    r.unwrap_or_else(|e| panic!("{e}"))
}

/// Payload derived from a sequence number so every frame's content differs.
fn payload(seq: u32, len: usize) -> Vec<u8> {
    let mut p = seq.to_le_bytes().to_vec();
    p.extend_from_slice(&(!seq).to_le_bytes());
    p.truncate(len);
    p
}

#[test]
fn every_dlc_round_trips_with_id_and_payload_intact() {
    let tx = open(0x7FF, 0x7FF);
    let rx = open(0x200, 0x7F0);
    for len in 0..=8usize {
        let id = 0x200 + len as u32;
        let data = payload(0xA5A5_0000 + len as u32, len);
        let frame = std_frame(id, &data).expect("id <= 0x7FF, len <= 8");
        check(tx.send(&frame));
        let got = check(rx.recv_id(id, RECV_TIMEOUT));
        assert_eq!(got.raw_id(), id);
        assert_eq!(got.dlc(), len, "dlc of frame {id:#x}");
        assert_eq!(got.data(), &data[..], "payload of frame {id:#x}");
        assert!(!got.is_extended() && !got.is_remote_frame());
    }
}

#[test]
fn a_burst_arrives_complete_and_in_order() {
    const N: u32 = 64;
    let tx = open(0x7FF, 0x7FF);
    let rx = open(0x310, 0x7FF);
    for seq in 0..N {
        check(tx.send(&std_frame(0x310, &payload(seq, 8)).expect("valid frame")));
    }
    for seq in 0..N {
        let got = check(rx.recv_id(0x310, RECV_TIMEOUT));
        assert_eq!(got.data(), &payload(seq, 8)[..], "frame {seq} of the burst");
    }
}

#[test]
fn raw_send_to_recv_round_trip() {
    const WARMUP: u32 = 50;
    const N: u32 = 2000;
    let tx = open(0x7FF, 0x7FF);
    let rx = open(0x100, 0x7FF);
    let mut rtt = Vec::with_capacity(N as usize);
    for seq in 0..WARMUP + N {
        let data = payload(seq, 8);
        let frame = std_frame(0x100, &data).expect("valid frame");
        let t0 = Instant::now();
        check(tx.send(&frame));
        let got = check(rx.recv_id(0x100, RECV_TIMEOUT));
        let dt = t0.elapsed();
        assert_eq!(got.data(), &data[..], "round-trip frame {seq}");
        if seq >= WARMUP {
            rtt.push(dt);
        }
    }
    let s = stats(&mut rtt).expect("N > 0 samples");
    println!(
        "vcan raw round trip on {}: n={} min={:.1?} median={:.1?} p99={:.1?} max={:.1?}",
        iface(),
        s.n,
        s.min,
        s.median,
        s.p99,
        s.max
    );
    // A loose sanity bound only: vcan delivers inside the send syscall, so even
    // under TCG a median in milliseconds means something is badly wrong.
    assert!(
        s.median < Duration::from_millis(5),
        "median round trip {:?}",
        s.median
    );
}
