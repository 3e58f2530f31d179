//! What a [`crate`] client hands to its user: one decoded message of one rig.

use vsc_proto::telemetry::{DeadlineRecord, EventMsg, StateMsg, TickRecord};

/// One message received from a rig, decoded.
#[derive(Clone, Debug, PartialEq)]
pub enum Incoming {
    /// A `telemetry/samples` batch.
    Samples {
        /// Rig id (from the key).
        rig: String,
        /// The records, in order.
        records: Vec<TickRecord>,
        /// When it was received \[ns, CLOCK_MONOTONIC of this process\].
        received_ns: u64,
    },
    /// A `telemetry/state` message.
    State {
        /// Rig id.
        rig: String,
        /// The message.
        msg: StateMsg,
    },
    /// A `deadline` message.
    Deadline {
        /// Rig id.
        rig: String,
        /// The message.
        msg: DeadlineRecord,
    },
    /// An `events` message.
    Event {
        /// Rig id.
        rig: String,
        /// The message.
        msg: EventMsg,
    },
    /// A payload that did not decode (counted; the feed goes on).
    Undecodable {
        /// The key it came on.
        key: String,
        /// Why.
        error: String,
    },
}

impl Incoming {
    /// The rig it came from (None for an undecodable payload).
    pub fn rig(&self) -> Option<&str> {
        match self {
            Incoming::Samples { rig, .. }
            | Incoming::State { rig, .. }
            | Incoming::Deadline { rig, .. }
            | Incoming::Event { rig, .. } => Some(rig),
            Incoming::Undecodable { .. } => None,
        }
    }
}
