//! Fuzz target: a stream of frames and receive times into one
//! `E2eReceiver`, with timeout checks in between.
//!
//! Input: a header of 6 bytes (kind mod 5, max_delta 1..=14, timeout as a
//! u32 + 1 ns) and then records of 12 bytes: time step (2, LE, scaled by
//! `1 << (flags >> 5)` ns), flags (1), length (1), data (8). Flags: bit 0
//! makes the CRC right, bit 1 clears a counter nibble of 15, bit 2 calls
//! `check_timeout` after the frame, bit 3 steps time backwards, bit 4 keeps
//! the fuzzed length (else 8).
//!
//! Checks: nothing panics; each `check` adds exactly one to the per-class
//! counters (so they sum to the frames fed) and never a timeout; usable
//! frames restart the timeout; the lost count is within 1..=13 per
//! `OkSomeLost`; `OkSomeLost`/`WrongSequence` respect `max_delta`; timeouts
//! and `Initial` frames alternate (each differs from the other by at most 1).

#![no_main]

use libfuzzer_sys::fuzz_target;
use vsc_proto::crc::e2e_crc;
use vsc_proto::{E2eConfig, E2eCounters, E2eReceiver, E2eStatus, Frame, MsgKind};

fn frames(c: &E2eCounters) -> u64 {
    c.initial + c.ok + c.ok_some_lost + c.repeated + c.wrong_sequence + c.wrong_crc + c.malformed
}

fuzz_target!(|input: &[u8]| {
    if input.len() < 6 {
        return;
    }
    let kind = MsgKind::ALL[usize::from(input[0]) % MsgKind::ALL.len()];
    let max_delta = 1 + input[1] % 14;
    let timeout_ns = u64::from(u32::from_le_bytes([input[2], input[3], input[4], input[5]])) + 1;
    let cfg = E2eConfig::new(max_delta, timeout_ns).expect("1..=14 and > 0");
    let def = kind.def();
    let mut now: u64 = 1 << 40;
    let mut rx = E2eReceiver::new(kind, cfg, now);
    let (mut fed, mut usable, mut timeout_calls) = (0u64, 0u64, 0u64);
    for rec in input[6..].chunks(12) {
        let mut r = [0u8; 12];
        r[..rec.len()].copy_from_slice(rec);
        let flags = r[2];
        let dt = u64::from(u16::from_le_bytes([r[0], r[1]])) << (flags >> 5);
        now = if flags & 8 != 0 {
            now.wrapping_sub(dt)
        } else {
            now.wrapping_add(dt)
        };
        let len = if flags & 16 != 0 { r[3] } else { 8 };
        let mut data = [0u8; 8];
        data.copy_from_slice(&r[4..12]);
        if flags & 2 != 0 && data[1] & 0x0F == 0x0F {
            data[1] &= 0xF0;
        }
        if flags & 1 != 0 {
            data[0] = e2e_crc(def.data_id, &data[1..]);
        }
        let f = Frame { id: 0, len, data };
        let before = *rx.counters();
        let st = rx.check(&f, now);
        fed += 1;
        let after = *rx.counters();
        assert_eq!(frames(&after), frames(&before) + 1, "{st:?}");
        assert_eq!(after.timeouts, before.timeouts);
        match st {
            E2eStatus::OkSomeLost { lost } => assert!((1..max_delta).contains(&lost)),
            E2eStatus::WrongSequence { delta } => assert!(delta > max_delta && delta <= 14),
            E2eStatus::Malformed => assert!(len != 8 || data[1] & 0x0F == 0x0F),
            _ => {}
        }
        if st.is_usable() {
            usable += 1;
            assert_eq!(rx.last_fresh_ns(), now);
            assert!(!rx.is_timed_out());
        }
        if flags & 4 != 0 {
            timeout_calls += 1;
            assert_eq!(rx.check_timeout(now), rx.is_timed_out());
        }
    }
    let c = rx.counters();
    assert_eq!(frames(c), fed);
    assert_eq!(c.initial + c.ok + c.ok_some_lost, usable);
    assert_eq!(c.errors(), fed - usable);
    assert!(
        c.lost >= c.ok_some_lost && c.lost <= 13 * c.ok_some_lost,
        "{c:?}"
    );
    assert!(c.timeouts <= timeout_calls);
    assert!(
        c.timeouts <= c.initial + 1 && c.initial <= c.timeouts + 1,
        "{c:?}"
    );
});
