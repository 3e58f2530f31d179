//! E2E receiver state: classifies each received frame of one message as
//! AUTOSAR E2E profile 1 does, and watches for timeouts.
//!
//! One [`E2eReceiver`] per received message kind. It owns no clock: the caller
//! passes the receive time to [`E2eReceiver::check`] and the current time to
//! [`E2eReceiver::check_timeout`] (nanoseconds on any monotonic clock). It is
//! `Copy`, allocates nothing and keeps a `u64` counter per outcome.
//!
//! Classification of a frame, in order:
//! 1. wrong length or counter nibble 15 -> [`E2eStatus::Malformed`];
//! 2. CRC mismatch -> [`E2eStatus::WrongCrc`] (the frame is not trusted, so the
//!    reference counter does not move);
//! 3. first frame, or first after a timeout -> [`E2eStatus::Initial`];
//! 4. delta = (counter - last counter) mod 15:
//!    0 -> [`E2eStatus::Repeated`]; 1 -> [`E2eStatus::Ok`];
//!    2..=max_delta -> [`E2eStatus::OkSomeLost`];
//!    otherwise -> [`E2eStatus::WrongSequence`], and the receiver re-synchronises
//!    on the new counter so that the next consecutive frame is `Ok` again.
//!
//! Only `Initial`, `Ok` and `OkSomeLost` frames carry fresh data: they alone
//! restart the timeout. A sender stuck on one counter therefore times out.

use crate::crc::e2e_crc;
use crate::frame::{Counter, Frame};
use crate::layout::MsgKind;

/// Error of [`E2eConfig::new`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum E2eConfigError {
    /// `max_delta` must be in 1..=14 (a delta of 15 is indistinguishable from 0).
    #[error("E2E max counter delta {max_delta} is outside 1..=14")]
    BadMaxDelta {
        /// Requested value.
        max_delta: u8,
    },
    /// A zero timeout would time out between any two frames.
    #[error("E2E timeout must be positive")]
    ZeroTimeout,
}

/// Receiver settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct E2eConfig {
    max_delta: u8,
    timeout_ns: u64,
}

impl E2eConfig {
    /// `max_delta`: the largest accepted counter jump (1 = no frame may be
    /// lost, right for 20 kHz traffic); `timeout_ns`: longest gap between
    /// fresh frames.
    pub const fn new(max_delta: u8, timeout_ns: u64) -> Result<Self, E2eConfigError> {
        if max_delta == 0 || max_delta > Counter::MAX {
            return Err(E2eConfigError::BadMaxDelta { max_delta });
        }
        if timeout_ns == 0 {
            return Err(E2eConfigError::ZeroTimeout);
        }
        Ok(E2eConfig {
            max_delta,
            timeout_ns,
        })
    }

    /// Largest accepted counter jump.
    pub const fn max_delta(&self) -> u8 {
        self.max_delta
    }

    /// Timeout, ns.
    pub const fn timeout_ns(&self) -> u64 {
        self.timeout_ns
    }
}

/// Outcome of [`E2eReceiver::check`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum E2eStatus {
    /// First valid frame (or first after a timeout): accepted, sequence set.
    Initial,
    /// Next counter value: accepted.
    Ok,
    /// Counter jumped by 2..=max_delta: accepted, `lost` frames missing.
    OkSomeLost {
        /// Frames missing in between.
        lost: u8,
    },
    /// Same counter as the last frame: stale data, discard.
    Repeated,
    /// Counter jumped by more than max_delta: discard (receiver re-synchronised).
    WrongSequence {
        /// The jump, 2..=14.
        delta: u8,
    },
    /// CRC mismatch: discard.
    WrongCrc,
    /// Wrong length or counter 15: discard.
    Malformed,
}

impl E2eStatus {
    /// The frame's data may be used.
    #[inline]
    pub const fn is_usable(self) -> bool {
        matches!(
            self,
            E2eStatus::Initial | E2eStatus::Ok | E2eStatus::OkSomeLost { .. }
        )
    }
}

/// How many frames fell into each class, and how many timeouts occurred.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct E2eCounters {
    /// [`E2eStatus::Initial`] frames.
    pub initial: u64,
    /// [`E2eStatus::Ok`] frames.
    pub ok: u64,
    /// [`E2eStatus::OkSomeLost`] frames.
    pub ok_some_lost: u64,
    /// Frames reported lost by `OkSomeLost` (sum of `lost`).
    pub lost: u64,
    /// [`E2eStatus::Repeated`] frames.
    pub repeated: u64,
    /// [`E2eStatus::WrongSequence`] frames.
    pub wrong_sequence: u64,
    /// [`E2eStatus::WrongCrc`] frames.
    pub wrong_crc: u64,
    /// [`E2eStatus::Malformed`] frames.
    pub malformed: u64,
    /// Transitions into the timed-out state.
    pub timeouts: u64,
}

impl E2eCounters {
    /// Frames that were discarded for an E2E reason.
    pub const fn errors(&self) -> u64 {
        self.repeated + self.wrong_sequence + self.wrong_crc + self.malformed
    }
}

/// E2E receive state of one message kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct E2eReceiver {
    kind: MsgKind,
    config: E2eConfig,
    last: Option<Counter>,
    last_fresh_ns: u64,
    timed_out: bool,
    counters: E2eCounters,
}

impl E2eReceiver {
    /// A receiver for `kind` whose timeout runs from `now_ns`.
    pub const fn new(kind: MsgKind, config: E2eConfig, now_ns: u64) -> Self {
        E2eReceiver {
            kind,
            config,
            last: None,
            last_fresh_ns: now_ns,
            timed_out: false,
            counters: E2eCounters {
                initial: 0,
                ok: 0,
                ok_some_lost: 0,
                lost: 0,
                repeated: 0,
                wrong_sequence: 0,
                wrong_crc: 0,
                malformed: 0,
                timeouts: 0,
            },
        }
    }

    /// The alive counter of the frame classified last, if it had a valid
    /// CRC and counter: after a usable status, that frame's counter (so a
    /// receiver reads the counter once, here).
    pub const fn last_counter(&self) -> Option<Counter> {
        self.last
    }

    /// Classifies `frame`, received at `now_ns`. The caller routes frames by id;
    /// this checks length, CRC (with the kind's data ID) and counter.
    pub fn check(&mut self, frame: &Frame, now_ns: u64) -> E2eStatus {
        let status = self.classify(frame);
        let c = &mut self.counters;
        match status {
            E2eStatus::Initial => c.initial += 1,
            E2eStatus::Ok => c.ok += 1,
            E2eStatus::OkSomeLost { lost } => {
                c.ok_some_lost += 1;
                c.lost += u64::from(lost);
            }
            E2eStatus::Repeated => c.repeated += 1,
            E2eStatus::WrongSequence { .. } => c.wrong_sequence += 1,
            E2eStatus::WrongCrc => c.wrong_crc += 1,
            E2eStatus::Malformed => c.malformed += 1,
        }
        if status.is_usable() {
            self.last_fresh_ns = now_ns;
            self.timed_out = false;
        }
        status
    }

    fn classify(&mut self, frame: &Frame) -> E2eStatus {
        let def = self.kind.def();
        if frame.len != def.len {
            return E2eStatus::Malformed;
        }
        if e2e_crc(def.data_id, &frame.data[1..usize::from(def.len)]) != frame.data[0] {
            return E2eStatus::WrongCrc;
        }
        let Some(counter) = Counter::new(frame.counter()) else {
            return E2eStatus::Malformed;
        };
        let last = match self.last {
            Some(last) if !self.timed_out => last,
            _ => {
                self.last = Some(counter);
                return E2eStatus::Initial;
            }
        };
        let delta = counter.delta_from(last);
        self.last = Some(counter);
        match delta {
            0 => E2eStatus::Repeated,
            1 => E2eStatus::Ok,
            d if d <= self.config.max_delta => E2eStatus::OkSomeLost { lost: d - 1 },
            d => E2eStatus::WrongSequence { delta: d },
        }
    }

    /// True while no fresh frame has arrived for longer than the timeout as of
    /// `now_ns`. Counts each transition into the timed-out state once; the
    /// next valid frame after a timeout is `Initial`.
    pub fn check_timeout(&mut self, now_ns: u64) -> bool {
        if !self.timed_out && now_ns.saturating_sub(self.last_fresh_ns) > self.config.timeout_ns {
            self.timed_out = true;
            self.counters.timeouts += 1;
        }
        self.timed_out
    }

    /// Timed out at the last [`Self::check_timeout`].
    pub const fn is_timed_out(&self) -> bool {
        self.timed_out
    }

    /// Per-class counters.
    pub const fn counters(&self) -> &E2eCounters {
        &self.counters
    }

    /// The message kind this receiver checks.
    pub const fn kind(&self) -> MsgKind {
        self.kind
    }

    /// Receive time of the last fresh frame (or the construction time).
    pub const fn last_fresh_ns(&self) -> u64 {
        self.last_fresh_ns
    }
}
