//! The daemon's side: a [`Publisher`] puts the rig's telemetry on zenoh
//! (`vsc/<rig>/telemetry/samples`, `telemetry/state`, `deadline`, `events`)
//! and answers the `vsc/<rig>/params` queryable through a
//! [`ParamsHandler`] the daemon supplies.
//!
//! Quality of service per topic:
//!
//! | topic | congestion control | priority | why |
//! |---|---|---|---|
//! | samples | `Drop` | `Data` | bulk; a slow subscriber must never stall the daemon |
//! | state, deadline | `Drop` | `Data` | periodic, the next one supersedes it |
//! | events | `Block` | `DataHigh` | every transition, never dropped |
//!
//! All are reliable (zenoh's default `Reliability::Reliable`; the setter is
//! behind zenoh's `unstable` feature, not enabled here).
//!
//! The params protocol on `vsc/<rig>/params` (replies are [`ParamsReply`]
//! JSON, `application/json;vsc.params.v1`, refusals included):
//!
//! | selector | handler call |
//! |---|---|
//! | `vsc/<rig>/params` | [`ParamsHandler::get`] |
//! | `vsc/<rig>/params?set` + JSON payload ([`ParamsRequest`](vsc_proto::telemetry::ParamsRequest)) | [`ParamsHandler::set`] with the raw bytes |
//! | `vsc/<rig>/params?cmd=reset-fault` (or `cmd=stop`) | [`ParamsHandler::command`] |
//!
//! Any other parameter is answered `ok = false` with the current params.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;
use vsc_proto::telemetry::{
    DeadlineRecord, EventMsg, ParamsReply, StateMsg, TickRecord, Topic, batch,
};
use zenoh::bytes::Encoding;
use zenoh::qos::{CongestionControl, Priority};

use crate::{TelemetryError, ZenohSettings, check_rig, zenoh_config};

/// What the daemon does with a params query. Called from a blocking-pool
/// thread (never the RT thread); it may take a lock shared with the non-RT
/// side but should answer within milliseconds.
pub trait ParamsHandler: Send + Sync + 'static {
    /// The current parameters (`ok = true`).
    fn get(&self) -> ParamsReply;
    /// A set request: the raw payload (a
    /// [`ParamsRequest`](vsc_proto::telemetry::ParamsRequest) JSON, which
    /// the daemon parses and validates, all-or-nothing).
    fn set(&self, json: &[u8]) -> ParamsReply;
    /// A command (`reset-fault`, `stop`; the handler refuses others).
    fn command(&self, cmd: &str) -> ParamsReply;
}

/// Counts of what a [`Publisher`] sent.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PublisherStats {
    /// Sample batches put.
    pub sample_batches: u64,
    /// Records in those batches.
    pub sample_records: u64,
    /// State messages put.
    pub states: u64,
    /// Deadline messages put.
    pub deadlines: u64,
    /// Events put.
    pub events: u64,
    /// Params queries answered.
    pub queries: u64,
    /// Failed puts or replies.
    pub errors: u64,
}

#[derive(Default)]
struct Counters {
    sample_batches: AtomicU64,
    sample_records: AtomicU64,
    states: AtomicU64,
    deadlines: AtomicU64,
    events: AtomicU64,
    queries: AtomicU64,
    errors: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

/// The encoding of a topic's payload (`application/octet-stream;vsc.samples.v1`,
/// `application/json;vsc.state.v1`, ...).
pub fn encoding_of(topic: Topic) -> Encoding {
    match topic {
        Topic::Samples => Encoding::APPLICATION_OCTET_STREAM.with_schema(topic.schema()),
        _ => Encoding::APPLICATION_JSON.with_schema(topic.schema()),
    }
}

/// A rig's telemetry publisher and params queryable on one zenoh session.
pub struct Publisher {
    session: zenoh::Session,
    rig: String,
    samples: zenoh::pubsub::Publisher<'static>,
    state: zenoh::pubsub::Publisher<'static>,
    deadline: zenoh::pubsub::Publisher<'static>,
    events: zenoh::pubsub::Publisher<'static>,
    params_task: tokio::task::JoinHandle<()>,
    counters: Arc<Counters>,
}

impl std::fmt::Debug for Publisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("rig", &self.rig)
            .field("stats", &self.stats())
            .finish_non_exhaustive()
    }
}

async fn declare(
    session: &zenoh::Session,
    topic: Topic,
    rig: &str,
    cc: CongestionControl,
    priority: Priority,
) -> Result<zenoh::pubsub::Publisher<'static>, TelemetryError> {
    let key = topic.key(rig);
    session
        .declare_publisher(key.clone())
        .encoding(encoding_of(topic))
        .congestion_control(cc)
        .priority(priority)
        .await
        .map_err(|e| TelemetryError::Declare {
            what: "publisher",
            key,
            msg: crate::zmsg(&e),
        })
}

/// Dispatches one params query to the handler (see the module docs).
fn dispatch(
    h: &dyn ParamsHandler,
    params: &zenoh::query::Parameters,
    payload: &[u8],
) -> ParamsReply {
    if let Some(cmd) = params.get("cmd") {
        h.command(cmd)
    } else if params.contains_key("set") {
        h.set(payload)
    } else if params.is_empty() {
        h.get()
    } else {
        let mut r = h.get();
        r.ok = false;
        r.error = Some(format!(
            "unknown params request {:?} (expected none, \"set\" or \"cmd=reset-fault|stop\")",
            params.as_str()
        ));
        r
    }
}

impl Publisher {
    /// Opens a session with `s` and declares the publishers of `rig_id` and
    /// its params queryable, answered by `handler`. Must be called within a
    /// tokio runtime (the queryable runs on a task of it).
    pub async fn open(
        s: &ZenohSettings,
        rig_id: &str,
        handler: Arc<dyn ParamsHandler>,
    ) -> Result<Publisher, TelemetryError> {
        check_rig(rig_id)?;
        let session = zenoh::open(zenoh_config(s)?)
            .await
            .map_err(|e| TelemetryError::Open(crate::zmsg(&e)))?;
        let d = CongestionControl::Drop;
        let b = CongestionControl::Block;
        // Samples block rather than drop: the daemon publishes them from a
        // task of their own behind a bounded queue (vscd's hub), so a slow
        // link costs batches there, counted, and never stalls the RT loop.
        let samples = declare(&session, Topic::Samples, rig_id, b, Priority::Data).await?;
        let state = declare(&session, Topic::State, rig_id, d, Priority::Data).await?;
        let deadline = declare(&session, Topic::Deadline, rig_id, d, Priority::Data).await?;
        let events = declare(&session, Topic::Events, rig_id, b, Priority::DataHigh).await?;
        let key = Topic::Params.key(rig_id);
        let queryable =
            session
                .declare_queryable(key.clone())
                .await
                .map_err(|e| TelemetryError::Declare {
                    what: "queryable",
                    key: key.clone(),
                    msg: crate::zmsg(&e),
                })?;
        let counters = Arc::new(Counters::default());
        let c = counters.clone();
        let params_task = tokio::spawn(async move {
            while let Ok(q) = queryable.recv_async().await {
                let h = handler.clone();
                let params = q.parameters().clone();
                let payload = q
                    .payload()
                    .map(|p| p.to_bytes().into_owned())
                    .unwrap_or_default();
                let reply =
                    tokio::task::spawn_blocking(move || dispatch(&*h, &params, &payload)).await;
                let sent = match reply {
                    Ok(r) => match serde_json::to_vec(&r) {
                        Ok(json) => q
                            .reply(key.clone(), json)
                            .encoding(encoding_of(Topic::Params))
                            .await
                            .is_ok(),
                        Err(_) => false,
                    },
                    // The handler panicked: say so rather than time out.
                    Err(e) => {
                        let _ = q.reply_err(format!("params handler failed: {e}")).await;
                        false
                    }
                };
                bump(if sent { &c.queries } else { &c.errors });
            }
        });
        Ok(Publisher {
            session,
            rig: rig_id.to_string(),
            samples,
            state,
            deadline,
            events,
            params_task,
            counters,
        })
    }

    /// The rig id.
    pub fn rig(&self) -> &str {
        &self.rig
    }

    /// The zenoh session (e.g. for its id).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    async fn put(
        &self,
        p: &zenoh::pubsub::Publisher<'static>,
        payload: Vec<u8>,
        counter: &AtomicU64,
    ) -> Result<(), TelemetryError> {
        match p.put(payload).await {
            Ok(()) => {
                bump(counter);
                Ok(())
            }
            Err(e) => {
                bump(&self.counters.errors);
                Err(TelemetryError::Put {
                    key: p.key_expr().to_string(),
                    msg: crate::zmsg(&e),
                })
            }
        }
    }

    async fn put_json<T: Serialize>(
        &self,
        p: &zenoh::pubsub::Publisher<'static>,
        m: &T,
        counter: &AtomicU64,
    ) -> Result<(), TelemetryError> {
        let json = serde_json::to_vec(m)?;
        self.put(p, json, counter).await
    }

    /// Puts one batch of records on `telemetry/samples` ([`batch`] layout).
    /// Congestion control `Block`: under back-pressure the call waits for
    /// room (the caller decides what to drop; vscd's hub drops, and counts,
    /// at its own bounded queue).
    pub async fn samples(&self, batch: &[TickRecord]) -> Result<(), TelemetryError> {
        let bytes = batch::encode(batch).inspect_err(|_| bump(&self.counters.errors))?;
        self.put(&self.samples, bytes, &self.counters.sample_batches)
            .await?;
        self.counters
            .sample_records
            .fetch_add(batch.len() as u64, Ordering::Relaxed);
        Ok(())
    }

    /// Puts a `telemetry/state` message (JSON).
    pub async fn state(&self, m: &StateMsg) -> Result<(), TelemetryError> {
        self.put_json(&self.state, m, &self.counters.states).await
    }

    /// Puts a `deadline` message (JSON).
    pub async fn deadline(&self, d: &DeadlineRecord) -> Result<(), TelemetryError> {
        self.put_json(&self.deadline, d, &self.counters.deadlines)
            .await
    }

    /// Puts an `events` message (JSON; congestion control `Block`, never
    /// dropped).
    pub async fn event(&self, e: &EventMsg) -> Result<(), TelemetryError> {
        self.put_json(&self.events, e, &self.counters.events).await
    }

    /// What was sent so far.
    pub fn stats(&self) -> PublisherStats {
        let c = &self.counters;
        let l = |a: &AtomicU64| a.load(Ordering::Relaxed);
        PublisherStats {
            sample_batches: l(&c.sample_batches),
            sample_records: l(&c.sample_records),
            states: l(&c.states),
            deadlines: l(&c.deadlines),
            events: l(&c.events),
            queries: l(&c.queries),
            errors: l(&c.errors),
        }
    }

    /// Undeclares everything and closes the session.
    pub async fn close(self) -> Result<(), TelemetryError> {
        self.params_task.abort();
        let _ = self.params_task.await;
        for p in [self.samples, self.state, self.deadline, self.events] {
            p.undeclare()
                .await
                .map_err(|e| TelemetryError::Close(crate::zmsg(&e)))?;
        }
        self.session
            .close()
            .await
            .map_err(|e| TelemetryError::Close(crate::zmsg(&e)))
    }
}
