//! Fuzz target: one arbitrary frame into `vsc_proto::decode` and an
//! `E2eReceiver`.
//!
//! Input bytes (missing ones read as 0): `id` (2, LE), `len` (1), `data` (8),
//! `base` (2, LE, reduced to a valid base), `flags` (1): bit 0 makes the CRC
//! right for the id's kind, bit 1 clears a counter nibble of 15, bit 2 puts
//! the id on the message `flags >> 3` (mod 5) under `base`. The flags let the
//! fuzzer past the CRC to the signal decoding without guessing CRC-8s.
//!
//! Checks, under the fuzzed base and the default one:
//! - `decode` never panics; an error is the one for the first defect (id,
//!   length, CRC, counter, value) and has a non-empty message;
//! - a decoded message re-encodes, without saturation, to the same frame
//!   with its reserved bits cleared, and that frame decodes to the same
//!   message (exactly: decode's values are on the codec's grid);
//! - `E2eReceiver::check` on the same frame agrees with `decode` (Malformed
//!   for a bad length or counter, WrongCrc for a bad CRC, a sequence verdict
//!   otherwise) and counts exactly one frame.

#![no_main]

use libfuzzer_sys::fuzz_target;
use vsc_proto::crc::e2e_crc;
use vsc_proto::{
    CanBase, Counter, DecodeError, E2eConfig, E2eReceiver, E2eStatus, Frame, MsgKind, decode,
    encode,
};

fn byte(input: &[u8], i: usize) -> u8 {
    input.get(i).copied().unwrap_or(0)
}

fn check(f: &Frame, base: CanBase) {
    let kind = base.kind_of(f.id);
    let got = decode(f, base);
    if let Err(e) = &got {
        assert!(!e.to_string().is_empty(), "empty message for {e:?}");
    }
    let Some(k) = kind else {
        assert_eq!(
            got,
            Err(DecodeError::UnknownId {
                id: f.id,
                base: base.get()
            })
        );
        return;
    };
    let def = k.def();
    let mut rx = E2eReceiver::new(k, E2eConfig::new(1, 1_000_000).expect("valid"), 0);
    let st = rx.check(f, 0);
    let c = rx.counters();
    let fed = c.initial
        + c.ok
        + c.ok_some_lost
        + c.repeated
        + c.wrong_sequence
        + c.wrong_crc
        + c.malformed;
    assert_eq!(fed, 1, "{c:?}");
    if f.len != def.len {
        assert_eq!(
            got,
            Err(DecodeError::BadLength {
                kind: k,
                len: f.len,
                expected: def.len
            })
        );
        assert_eq!(st, E2eStatus::Malformed);
        return;
    }
    let computed = e2e_crc(def.data_id, &f.data[1..]);
    if computed != f.data[0] {
        assert_eq!(
            got,
            Err(DecodeError::BadCrc {
                kind: k,
                received: f.data[0],
                computed
            })
        );
        assert_eq!(st, E2eStatus::WrongCrc);
        return;
    }
    let Some(counter) = Counter::new(f.counter()) else {
        assert_eq!(
            got,
            Err(DecodeError::BadCounter {
                kind: k,
                counter: f.counter()
            })
        );
        assert_eq!(st, E2eStatus::Malformed);
        return;
    };
    // A fresh receiver: the first valid frame is Initial, whatever its values.
    assert_eq!(st, E2eStatus::Initial);
    match got {
        Ok(m) => {
            assert_eq!(m.kind(), k);
            let again = encode(&m, counter, base);
            assert!(!again.saturated.any(), "{m:?} saturates on re-encode");
            assert_eq!((again.frame.id, again.frame.len), (f.id, f.len));
            let want = (u64::from_le_bytes(f.data) & !def.reserved_mask()).to_le_bytes();
            assert_eq!(&again.frame.data[1..], &want[1..], "{m:?}");
            assert_eq!(decode(&again.frame, base), Ok(m));
        }
        Err(DecodeError::InvalidValue { kind, signal, .. }) => {
            assert_eq!(kind, k);
            assert!(def.signal(signal).is_some(), "unknown signal {signal}");
        }
        Err(e) => panic!("unexpected {e:?} for a CRC-valid frame"),
    }
}

fuzz_target!(|input: &[u8]| {
    let mut id = u16::from_le_bytes([byte(input, 0), byte(input, 1)]);
    let len = byte(input, 2);
    let mut data = [0u8; 8];
    for (i, d) in data.iter_mut().enumerate() {
        *d = byte(input, 3 + i);
    }
    let raw_base = u16::from_le_bytes([byte(input, 11), byte(input, 12)]);
    let base = CanBase::new(raw_base % 0x7E0).expect("0..=0x7df is a valid base");
    let flags = byte(input, 13);
    if flags & 4 != 0 {
        id = base.id(MsgKind::ALL[usize::from(flags >> 3) % MsgKind::ALL.len()]);
    }
    if flags & 2 != 0 && data[1] & 0x0F == 0x0F {
        data[1] &= 0xF0;
    }
    if flags & 1 != 0
        && let Some(k) = base.kind_of(id)
    {
        let n = usize::from(len.clamp(1, 8));
        data[0] = e2e_crc(k.def().data_id, &data[1..n]);
    }
    let f = Frame { id, len, data };
    check(&f, base);
    check(&f, CanBase::DEFAULT);
});
