//! Classic CAN frame, the configurable id base and the E2E alive counter.
//!
//! Invariants: a [`CanBase`] always leaves room for every message id in the
//! 11-bit space (`base + MAX_ID_OFFSET <= 0x7FF`); a [`Counter`] is always in
//! `0..=14`, the range of AUTOSAR E2E profile 1 (15 is never sent).

use crate::layout::{MAX_ID_OFFSET, MsgKind};

/// Highest 11-bit (standard) CAN identifier.
pub const MAX_STANDARD_ID: u16 = 0x7FF;

/// A classic CAN data frame with an 11-bit identifier.
///
/// `len` is the data length (0..=8); bytes of `data` past `len` are not sent.
/// The layout matches what a SocketCAN adapter needs and nothing more, so the
/// codec stays free of I/O types.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct Frame {
    /// 11-bit CAN identifier.
    pub id: u16,
    /// Data length in bytes, 0..=8.
    pub len: u8,
    /// Payload; byte 0 is the E2E CRC, the low nibble of byte 1 the alive counter.
    pub data: [u8; 8],
}

impl Frame {
    /// The E2E CRC byte (byte 0).
    #[inline]
    pub const fn crc(&self) -> u8 {
        self.data[0]
    }

    /// The raw alive counter nibble (low nibble of byte 1); 15 marks a bad frame.
    #[inline]
    pub const fn counter(&self) -> u8 {
        self.data[1] & 0x0F
    }

    /// The bytes that are sent (`data[..len]`, `len` clamped to 8).
    #[inline]
    pub fn payload(&self) -> &[u8] {
        let n = usize::from(self.len).min(8);
        &self.data[..n]
    }
}

/// Error of [`CanBase::new`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BaseError {
    /// The highest message id would not be an 11-bit identifier.
    #[error(
        "CAN id base {base:#05x} + highest message offset {max_offset:#04x} = {highest:#05x} exceeds the 11-bit id space (max 0x7ff)"
    )]
    OutOfRange {
        /// The requested base.
        base: u16,
        /// The highest id offset of the message set.
        max_offset: u16,
        /// `base + max_offset` (saturating).
        highest: u16,
    },
}

/// Validated CAN id base: message ids are `base + offset` (offsets in [`crate::layout`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct CanBase(u16);

impl CanBase {
    /// The base the DBC file is written with (0x100).
    pub const DEFAULT: CanBase = CanBase(0x100);

    /// Validates `base` so that every message id is a standard 11-bit id.
    pub const fn new(base: u16) -> Result<Self, BaseError> {
        let highest = base.saturating_add(MAX_ID_OFFSET);
        if highest > MAX_STANDARD_ID {
            Err(BaseError::OutOfRange {
                base,
                max_offset: MAX_ID_OFFSET,
                highest,
            })
        } else {
            Ok(CanBase(base))
        }
    }

    /// The base value.
    #[inline]
    pub const fn get(self) -> u16 {
        self.0
    }

    /// CAN id of `kind` under this base.
    #[inline]
    pub const fn id(self, kind: MsgKind) -> u16 {
        self.0 + kind.def().id_offset
    }

    /// The message kind that `id` carries under this base, if any.
    #[inline]
    pub const fn kind_of(self, id: u16) -> Option<MsgKind> {
        match id.checked_sub(self.0) {
            Some(offset) => MsgKind::from_offset(offset),
            None => None,
        }
    }
}

impl Default for CanBase {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// E2E alive counter, always in `0..=14`; wraps from 14 to 0.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, PartialOrd, Ord)]
pub struct Counter(u8);

impl Counter {
    /// Highest counter value (15 is reserved as invalid, as in E2E profile 1).
    pub const MAX: u8 = 14;
    /// Number of distinct counter values.
    pub const MODULUS: u8 = 15;
    /// Counter value 0.
    pub const ZERO: Counter = Counter(0);

    /// `Some` if `value <= 14`.
    #[inline]
    pub const fn new(value: u8) -> Option<Self> {
        if value <= Self::MAX {
            Some(Counter(value))
        } else {
            None
        }
    }

    /// `value` reduced modulo 15, for counters derived from a wider sequence number.
    #[inline]
    pub const fn wrapping(value: u64) -> Self {
        Counter((value % Self::MODULUS as u64) as u8)
    }

    /// The counter value, `0..=14`.
    #[inline]
    pub const fn get(self) -> u8 {
        self.0
    }

    /// The next counter value (14 -> 0).
    #[inline]
    #[must_use]
    pub const fn next(self) -> Self {
        if self.0 >= Self::MAX {
            Counter(0)
        } else {
            Counter(self.0 + 1)
        }
    }

    /// Forward distance from `earlier` to `self` modulo 15 (0 = same value).
    #[inline]
    pub const fn delta_from(self, earlier: Counter) -> u8 {
        (self.0 + Self::MODULUS - earlier.0) % Self::MODULUS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_must_leave_room_for_the_highest_offset() {
        assert_eq!(CanBase::new(0x100).map(CanBase::get), Ok(0x100));
        let top = MAX_STANDARD_ID - MAX_ID_OFFSET;
        assert!(CanBase::new(top).is_ok());
        assert_eq!(
            CanBase::new(top + 1),
            Err(BaseError::OutOfRange {
                base: top + 1,
                max_offset: MAX_ID_OFFSET,
                highest: MAX_STANDARD_ID + 1
            })
        );
        assert!(CanBase::new(u16::MAX).is_err());
    }

    #[test]
    fn ids_map_back_to_their_kind() {
        for base in [0u16, 0x100, MAX_STANDARD_ID - MAX_ID_OFFSET] {
            let base = CanBase::new(base).expect("valid base");
            for kind in MsgKind::ALL {
                assert_eq!(base.kind_of(base.id(kind)), Some(kind));
            }
        }
        assert_eq!(CanBase::DEFAULT.kind_of(0x0FF), None);
        assert_eq!(CanBase::DEFAULT.kind_of(0x104), None);
    }

    #[test]
    fn counter_wraps_after_fourteen() {
        let mut c = Counter::ZERO;
        let mut seen = Vec::new();
        for _ in 0..30 {
            seen.push(c.get());
            c = c.next();
        }
        let want: Vec<u8> = (0..30).map(|i| (i % 15) as u8).collect();
        assert_eq!(seen, want);
        assert_eq!(Counter::new(15), None);
        assert_eq!(Counter::wrapping(29).get(), 14);
        let c3 = Counter::new(3).expect("3 is valid");
        let c13 = Counter::new(13).expect("13 is valid");
        assert_eq!(c3.delta_from(c13), 5);
        assert_eq!(c13.delta_from(c3), 10);
    }
}
