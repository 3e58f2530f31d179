//! The binary layout of a `telemetry/samples` payload: a batch of
//! [`TickRecord`]s, little-endian, fixed size per record, so a subscriber in
//! any language reads it with one struct definition.
//!
//! ```text
//! header, 16 bytes:
//!   0  magic      4 x u8  "VSB1"
//!   4  version    u16     1
//!   6  count      u16     records that follow (1..=65535)
//!   8  rec_len    u16     bytes per record (112)
//!  10  reserved   u16     0
//!  12  reserved   u32     0
//! record, 112 bytes, at 16 + i * rec_len:
//!   0  seq    u64      8  t_ns   u64 (CLOCK_MONOTONIC of the daemon)
//!  16  v_s    f64     24  i_s    f64     32  v_o    f64
//!  40  ip_ref f64     48  iq_ref f64     56  theta  f64
//!  64  omega  f64     72  v1     f64     80  m      f64
//!  88  vo_ref f64     96  q_ref  f64
//! 104  faults u16    106  state  u8     107  pwm    u8 (0/1)
//! 108  reserved u32
//! ```
//!
//! A reader accepts `rec_len >= 112` (fields appended later are skipped).

use super::TickRecord;

/// Magic of a batch.
pub const MAGIC: [u8; 4] = *b"VSB1";
/// Layout version.
pub const VERSION: u16 = 1;
/// Header length \[bytes\].
pub const HEADER_LEN: usize = 16;
/// Record length of this version \[bytes\].
pub const RECORD_LEN: usize = 112;

/// Why a payload is not a batch.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BatchError {
    /// Shorter than its header says.
    #[error("sample batch truncated: {len} bytes, {need} needed")]
    Truncated {
        /// Bytes received.
        len: usize,
        /// Bytes the header asks for.
        need: usize,
    },
    /// Not `VSB1`.
    #[error("sample batch: bad magic {0:02x?} (expected \"VSB1\")")]
    Magic([u8; 4]),
    /// Unknown version.
    #[error("sample batch: version {0} (this reader knows 1)")]
    Version(u16),
    /// Record length below this version's.
    #[error("sample batch: record length {0} < 112")]
    RecordLen(u16),
    /// More than 65535 records (encode).
    #[error("sample batch: {0} records (accepted 1..=65535)")]
    Count(usize),
}

/// Encoded length of `n` records.
pub const fn encoded_len(n: usize) -> usize {
    HEADER_LEN + n * RECORD_LEN
}

/// Appends the batch of `records` to `out` (cleared first).
pub fn encode_into(records: &[TickRecord], out: &mut Vec<u8>) -> Result<(), BatchError> {
    if records.is_empty() || records.len() > usize::from(u16::MAX) {
        return Err(BatchError::Count(records.len()));
    }
    out.clear();
    out.reserve(encoded_len(records.len()));
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(records.len() as u16).to_le_bytes());
    out.extend_from_slice(&(RECORD_LEN as u16).to_le_bytes());
    out.extend_from_slice(&[0; 6]);
    for r in records {
        out.extend_from_slice(&r.seq.to_le_bytes());
        out.extend_from_slice(&r.t_ns.to_le_bytes());
        for v in [
            r.v_s, r.i_s, r.v_o, r.ip_ref, r.iq_ref, r.theta, r.omega, r.v1, r.m, r.vo_ref, r.q_ref,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&r.faults.to_le_bytes());
        out.push(r.state);
        out.push(u8::from(r.pwm));
        out.extend_from_slice(&[0; 4]);
    }
    Ok(())
}

/// The batch of `records` as a new buffer.
pub fn encode(records: &[TickRecord]) -> Result<Vec<u8>, BatchError> {
    let mut v = Vec::new();
    encode_into(records, &mut v)?;
    Ok(v)
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

fn u64_at(b: &[u8], i: usize) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[i..i + 8]);
    u64::from_le_bytes(a)
}

/// Decodes a batch, appending its records to `out`; returns how many.
pub fn decode_into(bytes: &[u8], out: &mut Vec<TickRecord>) -> Result<usize, BatchError> {
    if bytes.len() < HEADER_LEN {
        return Err(BatchError::Truncated {
            len: bytes.len(),
            need: HEADER_LEN,
        });
    }
    let magic = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if magic != MAGIC {
        return Err(BatchError::Magic(magic));
    }
    let version = u16_at(bytes, 4);
    if version != VERSION {
        return Err(BatchError::Version(version));
    }
    let count = usize::from(u16_at(bytes, 6));
    let rec_len = u16_at(bytes, 8);
    if usize::from(rec_len) < RECORD_LEN {
        return Err(BatchError::RecordLen(rec_len));
    }
    let need = HEADER_LEN + count * usize::from(rec_len);
    if bytes.len() < need {
        return Err(BatchError::Truncated {
            len: bytes.len(),
            need,
        });
    }
    out.reserve(count);
    for i in 0..count {
        let b = &bytes[HEADER_LEN + i * usize::from(rec_len)..];
        let f = |k: usize| f64::from_bits(u64_at(b, 16 + 8 * k));
        out.push(TickRecord {
            seq: u64_at(b, 0),
            t_ns: u64_at(b, 8),
            v_s: f(0),
            i_s: f(1),
            v_o: f(2),
            ip_ref: f(3),
            iq_ref: f(4),
            theta: f(5),
            omega: f(6),
            v1: f(7),
            m: f(8),
            vo_ref: f(9),
            q_ref: f(10),
            faults: u16_at(b, 104),
            state: b[106],
            pwm: b[107] != 0,
        });
    }
    Ok(count)
}

/// Decodes a batch into a new vector.
pub fn decode(bytes: &[u8]) -> Result<Vec<TickRecord>, BatchError> {
    let mut v = Vec::new();
    decode_into(bytes, &mut v)?;
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(i: u64) -> TickRecord {
        TickRecord {
            seq: i,
            t_ns: 1_000_000_000 + 50_000 * i,
            v_s: 325.27 * (i as f64 * 0.1).cos(),
            i_s: -5.97 + i as f64,
            v_o: 400.0 - i as f64 * 1e-3,
            ip_ref: 5.97,
            iq_ref: -6.15,
            theta: 1.25,
            omega: 314.159,
            v1: 325.27,
            m: -0.75,
            vo_ref: 400.0,
            q_ref: 1000.0,
            faults: 0x4001,
            state: 3,
            pwm: i.is_multiple_of(2),
        }
    }

    #[test]
    fn round_trip_is_exact() {
        let recs: Vec<_> = (0..100).map(rec).collect();
        let b = encode(&recs).unwrap();
        assert_eq!(b.len(), 16 + 100 * 112);
        assert_eq!(&b[..4], b"VSB1");
        assert_eq!(decode(&b).unwrap(), recs);
    }

    #[test]
    fn field_offsets_are_the_documented_ones() {
        let b = encode(&[rec(7)]).unwrap();
        let r = &b[HEADER_LEN..];
        assert_eq!(u64_at(r, 0), 7);
        assert_eq!(f64::from_bits(u64_at(r, 32)), rec(7).v_o);
        assert_eq!(f64::from_bits(u64_at(r, 96)), 1000.0);
        assert_eq!(u16_at(r, 104), 0x4001);
        assert_eq!((r[106], r[107]), (3, 0));
    }

    #[test]
    fn bad_payloads_are_refused() {
        let b = encode(&[rec(1), rec(2)]).unwrap();
        assert_eq!(
            decode(&b[..b.len() - 1]),
            Err(BatchError::Truncated {
                len: b.len() - 1,
                need: b.len()
            })
        );
        let mut m = b.clone();
        m[0] = b'X';
        assert!(matches!(decode(&m), Err(BatchError::Magic(_))));
        let mut v = b.clone();
        v[4] = 2;
        assert_eq!(decode(&v), Err(BatchError::Version(2)));
        let mut l = b;
        l[8] = 100;
        assert_eq!(decode(&l), Err(BatchError::RecordLen(100)));
        assert_eq!(encode(&[]), Err(BatchError::Count(0)));
        assert!(decode(&[1, 2]).is_err());
    }

    #[test]
    fn a_longer_record_from_a_later_version_is_read() {
        let mut b = encode(&[rec(3), rec(4)]).unwrap();
        // Widen each record by 8 bytes.
        let mut w = b[..HEADER_LEN].to_vec();
        w[8] = 120;
        for i in 0..2 {
            w.extend_from_slice(&b[HEADER_LEN + i * 112..HEADER_LEN + (i + 1) * 112]);
            w.extend_from_slice(&[0xAA; 8]);
        }
        b = w;
        assert_eq!(decode(&b).unwrap(), vec![rec(3), rec(4)]);
    }
}
