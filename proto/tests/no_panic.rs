//! Bad bytes never panic: random ids, lengths and payloads into [`decode`]
//! give the typed error the codec documents (in its documented order), and
//! random frame streams into an [`E2eReceiver`] keep its counters consistent
//! with what was fed and with what [`decode`] says about the same frames.
//!
//! The cargo-fuzz targets in `fuzz/` check the same properties on
//! coverage-guided input; these run in the normal suite.

use proptest::prelude::*;
use vsc_proto::crc::e2e_crc;
use vsc_proto::{
    CanBase, Counter, DecodeError, E2eConfig, E2eCounters, E2eReceiver, E2eStatus, Frame, MsgKind,
    decode, encode,
};

fn base() -> impl Strategy<Value = CanBase> {
    (0u16..=0x7DF).prop_map(|b| CanBase::new(b).unwrap_or_default())
}

/// Ids over the whole u16 range, biased towards the message ids under `base`
/// (and their neighbours) so every kind is hit often.
fn id_near(base: CanBase) -> impl Strategy<Value = u16> {
    prop_oneof![
        any::<u16>(),
        0u16..=0x7FF,
        (proptest::sample::select(&MsgKind::ALL[..]), -1i32..=1)
            .prop_map(move |(k, d)| (i32::from(base.id(k)) + d).clamp(0, 0xFFFF) as u16),
    ]
}

/// The kind of `id` under `base`, computed from the documented offsets
/// (independently of `CanBase::kind_of`).
fn kind_by_offset(id: u16, base: CanBase) -> Option<MsgKind> {
    let off = id.checked_sub(base.get())?;
    MsgKind::ALL.into_iter().find(|k| k.def().id_offset == off)
}

/// A payload whose CRC byte is made right for `kind` when `fix_crc` is set.
fn with_crc(kind: MsgKind, mut data: [u8; 8], fix_crc: bool) -> [u8; 8] {
    if fix_crc {
        data[0] = e2e_crc(kind.def().data_id, &data[1..]);
    }
    data
}

fn total_frames(c: &E2eCounters) -> u64 {
    c.initial + c.ok + c.ok_some_lost + c.repeated + c.wrong_sequence + c.wrong_crc + c.malformed
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    /// Every bad frame gets exactly the error its first defect calls for, in
    /// the order the codec documents: id, length, CRC, counter, values.
    #[test]
    fn decode_gives_the_typed_error_of_the_first_defect(
        (b, id, len, data, fix_crc) in base().prop_flat_map(|b| {
            (Just(b), id_near(b), 0u8..=12, any::<[u8; 8]>(), any::<bool>())
        }),
    ) {
        // The base the id was drawn near, and the default base (where the
        // same id is mostly unknown).
        for base in [b, CanBase::DEFAULT] {
            let kind = kind_by_offset(id, base);
            let data = match kind { Some(k) => with_crc(k, data, fix_crc), None => data };
            let f = Frame { id, len, data };
            let got = decode(&f, base);
            if let Err(e) = &got {
                prop_assert!(!e.to_string().is_empty());
            }
            let Some(k) = kind else {
                prop_assert_eq!(got, Err(DecodeError::UnknownId { id, base: base.get() }));
                continue;
            };
            if len != 8 {
                prop_assert_eq!(got, Err(DecodeError::BadLength { kind: k, len, expected: 8 }));
                continue;
            }
            let computed = e2e_crc(k.def().data_id, &data[1..]);
            if computed != data[0] {
                prop_assert_eq!(got, Err(DecodeError::BadCrc { kind: k, received: data[0], computed }));
                continue;
            }
            if data[1] & 0x0F == 15 {
                prop_assert_eq!(got, Err(DecodeError::BadCounter { kind: k, counter: 15 }));
                continue;
            }
            match got {
                Ok(m) => {
                    prop_assert_eq!(m.kind(), k);
                    // Re-encoding gives the frame without its reserved bits,
                    // which decodes to the same message.
                    let c = Counter::new(data[1] & 0x0F).expect("counter checked above");
                    let again = encode(&m, c, base);
                    prop_assert!(!again.saturated.any());
                    let want = (u64::from_le_bytes(data) & !k.def().reserved_mask()).to_le_bytes();
                    prop_assert_eq!(&again.frame.data[1..], &want[1..]);
                    prop_assert_eq!((again.frame.id, again.frame.len), (id, 8));
                    prop_assert_eq!(decode(&again.frame, base), Ok(m));
                }
                Err(DecodeError::InvalidValue { kind, signal, .. }) => {
                    prop_assert_eq!(kind, k);
                    prop_assert!(k.def().signal(signal).is_some(), "unknown signal {}", signal);
                }
                Err(e) => prop_assert!(false, "unexpected error {e} for a CRC-valid frame"),
            }
        }
    }

    /// DLC 0..=7 (and > 8) on a message id is always `BadLength`, even when
    /// the bytes within the DLC would make a valid CRC.
    #[test]
    fn short_and_long_frames_are_bad_length(
        k in proptest::sample::select(&MsgKind::ALL[..]), len in (0u8..=255).prop_filter("not 8", |l| *l != 8),
        data: [u8; 8], b in base(),
    ) {
        let n = usize::from(len.min(8));
        let mut data = data;
        if n >= 1 {
            data[0] = e2e_crc(k.def().data_id, &data[1..n]);
        }
        let f = Frame { id: b.id(k), len, data };
        prop_assert_eq!(decode(&f, b), Err(DecodeError::BadLength { kind: k, len, expected: 8 }));
    }

    /// A random stream of frames (mostly CRC-valid, some short, some with
    /// counter 15, random and sometimes backwards timestamps, timeout checks
    /// in between) never panics, and the receiver's counters add up to the
    /// frames fed and agree with what `decode` says about each frame.
    #[test]
    fn e2e_receiver_counters_stay_consistent(
        k in proptest::sample::select(&MsgKind::ALL[..]),
        max_delta in 1u8..=14,
        timeout_ns in 1u64..=50_000_000,
        start_ns: u64,
        steps in proptest::collection::vec(
            (any::<[u8; 8]>(), prop_oneof![8 => Just(8u8), 1 => 0u8..=9], any::<bool>(),
             prop_oneof![4 => 0u64..100_000, 1 => 0u64..100_000_000, 1 => any::<u64>()],
             any::<bool>(), any::<bool>()),
            0..200),
    ) {
        let cfg = E2eConfig::new(max_delta, timeout_ns).expect("valid config");
        let mut rx = E2eReceiver::new(k, cfg, start_ns);
        let mut now = start_ns;
        let (mut fed, mut timeout_calls, mut usable) = (0u64, 0u64, 0u64);
        for (data, len, fix_crc, dt, backwards, check_timeout) in steps {
            now = if backwards { now.wrapping_sub(dt) } else { now.wrapping_add(dt) };
            let f = Frame { id: CanBase::DEFAULT.id(k), len, data: with_crc(k, data, fix_crc) };
            let before = *rx.counters();
            let st = rx.check(&f, now);
            fed += 1;
            let after = *rx.counters();
            prop_assert_eq!(total_frames(&after), total_frames(&before) + 1);
            prop_assert_eq!(after.timeouts, before.timeouts);
            match decode(&f, CanBase::DEFAULT) {
                Err(DecodeError::BadLength { .. }) | Err(DecodeError::BadCounter { .. }) => {
                    prop_assert_eq!(st, E2eStatus::Malformed);
                }
                Err(DecodeError::BadCrc { .. }) => prop_assert_eq!(st, E2eStatus::WrongCrc),
                Err(DecodeError::UnknownId { .. }) => prop_assert!(false, "own id unknown"),
                // A CRC-valid frame with counter 0..=14: a sequence verdict.
                Ok(_) | Err(DecodeError::InvalidValue { .. }) => prop_assert!(!matches!(
                    st, E2eStatus::Malformed | E2eStatus::WrongCrc), "{:?}", st),
            }
            match st {
                E2eStatus::OkSomeLost { lost } => prop_assert!((1..max_delta).contains(&lost)),
                E2eStatus::WrongSequence { delta } => prop_assert!(delta > max_delta && delta <= 14),
                _ => {}
            }
            if st.is_usable() {
                usable += 1;
                prop_assert_eq!(rx.last_fresh_ns(), now);
                prop_assert!(!rx.is_timed_out());
            }
            if check_timeout {
                timeout_calls += 1;
                let t = rx.check_timeout(now);
                prop_assert_eq!(t, rx.is_timed_out());
            }
        }
        let c = rx.counters();
        prop_assert_eq!(total_frames(c), fed);
        prop_assert_eq!(c.initial + c.ok + c.ok_some_lost, usable);
        prop_assert_eq!(c.errors(), fed - usable);
        prop_assert!(c.lost >= c.ok_some_lost && c.lost <= c.ok_some_lost * 13);
        prop_assert!(c.timeouts <= timeout_calls);
        // Each timeout ends at the next usable frame, which is then Initial;
        // every Initial but the first follows a timeout.
        prop_assert!(c.timeouts <= c.initial + 1, "{:?}", c);
        prop_assert!(c.initial <= c.timeouts + 1, "{:?}", c);
    }
}

/// The defect order on one concrete frame: fixing each defect in turn moves
/// the error to the next one.
#[test]
fn defects_are_reported_in_order() {
    let b = CanBase::DEFAULT;
    let good = encode(&vsc_proto::Samples::default(), Counter::ZERO, b).frame;
    assert!(decode(&good, b).is_ok());
    let f = Frame { id: 0x0FF, ..good };
    assert_eq!(
        decode(&f, b),
        Err(DecodeError::UnknownId {
            id: 0x0FF,
            base: 0x100
        })
    );
    let f = Frame { len: 7, ..good };
    assert!(matches!(
        decode(&f, b),
        Err(DecodeError::BadLength { len: 7, .. })
    ));
    let mut f = good;
    f.data[1] |= 0x0F;
    assert!(matches!(decode(&f, b), Err(DecodeError::BadCrc { .. })));
    f.data[0] = e2e_crc(MsgKind::Samples.def().data_id, &f.data[1..]);
    assert_eq!(
        decode(&f, b),
        Err(DecodeError::BadCounter {
            kind: MsgKind::Samples,
            counter: 15
        })
    );
}

/// The split-topology kinds are in the set every property above draws from,
/// and their own value checks come after the header checks.
#[test]
fn split_topology_kinds_are_fuzzed_and_checked_in_order() {
    assert!(MsgKind::ALL.contains(&MsgKind::StageReport));
    assert!(MsgKind::ALL.contains(&MsgKind::Reference));
    let b = CanBase::DEFAULT;
    assert_eq!(kind_by_offset(0x102, b), Some(MsgKind::StageReport));
    assert_eq!(kind_by_offset(0x103, b), Some(MsgKind::Reference));

    // Every StageReport payload with a valid header decodes: all raw values
    // of its scaled signals are in range.
    let data = with_crc(
        MsgKind::StageReport,
        [0, 0x0E, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF],
        true,
    );
    let got = decode(
        &Frame {
            id: 0x102,
            len: 8,
            data,
        },
        b,
    );
    let Ok(vsc_proto::Message::StageReport(r)) = got else {
        panic!("all-ones StageReport payload: {got:?}");
    };
    assert_eq!((r.v_o, r.v1), (1310.7, 511.875));
    assert!((r.grid_freq_hz - 70.94).abs() < 1e-9 && (r.is_peak - 51.1).abs() < 1e-9);

    // A Reference with ip_ref raw -32768: the CRC is checked first, then the value.
    let raw = [0, 0x00, 0x00, 0x80, 0, 0, 0, 0];
    assert!(matches!(
        decode(
            &Frame {
                id: 0x103,
                len: 8,
                data: with_crc(MsgKind::Reference, raw, false)
            },
            b
        ),
        Err(DecodeError::BadCrc {
            kind: MsgKind::Reference,
            ..
        })
    ));
    assert_eq!(
        decode(
            &Frame {
                id: 0x103,
                len: 8,
                data: with_crc(MsgKind::Reference, raw, true)
            },
            b
        ),
        Err(DecodeError::InvalidValue {
            kind: MsgKind::Reference,
            signal: "ip_ref",
            raw: -32768
        })
    );
}
