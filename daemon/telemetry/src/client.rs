//! The tools' side: a [`Client`] subscribes to one rig's telemetry or to
//! every rig's (`vsc/*/...`), decoding each payload into an [`Incoming`],
//! and gets / sets a rig's parameters or sends it a command through its
//! `vsc/<rig>/params` queryable (protocol in [`crate::publisher`]).
//!
//! Subscriptions deliver into a bounded tokio channel of
//! [`CHANNEL_CAPACITY`] messages from zenoh's callbacks, which never block:
//! when the receiver lags that far behind, messages are dropped and counted
//! ([`Client::dropped`]).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::mpsc;
use vsc_proto::telemetry::{ParamsReply, Topic, batch};
use zenoh::sample::Sample;

use crate::publisher::encoding_of;
use crate::{Incoming, TelemetryError, ZenohSettings, check_rig, zenoh_config};

/// Messages a subscription buffers before it drops (40 s of sample batches
/// of one rig at 200 batches/s).
pub const CHANNEL_CAPACITY: usize = 8192;

/// A tool's zenoh session.
pub struct Client {
    session: zenoh::Session,
    subscribers: Mutex<Vec<zenoh::pubsub::Subscriber<()>>>,
    dropped: Arc<AtomicU64>,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client")
            .field("zid", &self.session.zid())
            .field("dropped", &self.dropped())
            .finish_non_exhaustive()
    }
}

/// Decodes one sample of `topic` received at `received_ns`.
fn decode(topic: Topic, sample: &Sample, received_ns: u64) -> Incoming {
    let key = sample.key_expr().as_str();
    let undecodable = |error: String| Incoming::Undecodable {
        key: key.to_string(),
        error,
    };
    let Some(rig) = topic.rig_of(key).map(str::to_string) else {
        return undecodable(format!("key is not vsc/<rig>/{}", topic.suffix()));
    };
    let bytes = sample.payload().to_bytes();
    fn json<T: serde::de::DeserializeOwned>(b: &[u8]) -> Result<T, String> {
        serde_json::from_slice(b).map_err(|e| e.to_string())
    }
    let r = match topic {
        Topic::Samples => batch::decode(&bytes)
            .map(|records| Incoming::Samples {
                rig,
                records,
                received_ns,
            })
            .map_err(|e| e.to_string()),
        Topic::State => json(&bytes).map(|msg| Incoming::State { rig, msg }),
        Topic::Deadline => json(&bytes).map(|msg| Incoming::Deadline { rig, msg }),
        Topic::Events => json(&bytes).map(|msg| Incoming::Event { rig, msg }),
        Topic::Params => Err("params is a queryable, not a topic".to_string()),
    };
    r.unwrap_or_else(undecodable)
}

impl Client {
    /// Opens a session with `s` (usually [`ZenohSettings::tool_default`]).
    pub async fn open(s: &ZenohSettings) -> Result<Client, TelemetryError> {
        let session = zenoh::open(zenoh_config(s)?)
            .await
            .map_err(|e| TelemetryError::Open(crate::zmsg(&e)))?;
        Ok(Client {
            session,
            subscribers: Mutex::new(Vec::new()),
            dropped: Arc::new(AtomicU64::new(0)),
        })
    }

    /// The zenoh session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Messages dropped because a subscription's receiver lagged
    /// [`CHANNEL_CAPACITY`] behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Subscribes to samples, state, deadline and events of `rig` (`None`:
    /// every rig). `received_ns` of a sample batch is
    /// [`vsc_bus::monotonic_ns`] when zenoh handed it over (the clock of the
    /// records' `t_ns` on the same machine). The subscription lasts until
    /// [`Client::close`].
    pub async fn subscribe(
        &self,
        rig: Option<&str>,
    ) -> Result<mpsc::Receiver<Incoming>, TelemetryError> {
        if let Some(r) = rig {
            check_rig(r)?;
        }
        let (tx, rx) = mpsc::channel(CHANNEL_CAPACITY);
        let mut subs = Vec::new();
        for topic in [Topic::Samples, Topic::State, Topic::Deadline, Topic::Events] {
            let key = topic.key(rig.unwrap_or("*"));
            let tx = tx.clone();
            let dropped = self.dropped.clone();
            let sub = self
                .session
                .declare_subscriber(key.clone())
                .callback(move |sample: Sample| {
                    let msg = decode(topic, &sample, vsc_bus::monotonic_ns());
                    if let Err(mpsc::error::TrySendError::Full(_)) = tx.try_send(msg) {
                        dropped.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .await
                .map_err(|e| TelemetryError::Declare {
                    what: "subscriber",
                    key,
                    msg: crate::zmsg(&e),
                })?;
            subs.push(sub);
        }
        self.subscribers
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .extend(subs);
        Ok(rx)
    }

    async fn query(
        &self,
        rig: &str,
        params: Option<String>,
        payload: Option<Vec<u8>>,
        timeout: Duration,
    ) -> Result<ParamsReply, TelemetryError> {
        check_rig(rig)?;
        let key = Topic::Params.key(rig);
        let selector = match &params {
            Some(p) => format!("{key}?{p}"),
            None => key.clone(),
        };
        let mut get = self.session.get(selector.clone()).timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p).encoding(encoding_of(Topic::Params));
        }
        let replies = get.await.map_err(|e| TelemetryError::Query {
            key: selector.clone(),
            msg: crate::zmsg(&e),
        })?;
        let no_reply = || TelemetryError::NoReply {
            rig: rig.to_string(),
            key: key.clone(),
            timeout_ms: timeout.as_millis(),
        };
        // zenoh ends the reply channel at its timeout; ours is a backstop.
        let reply =
            match tokio::time::timeout(timeout + Duration::from_millis(250), replies.recv_async())
                .await
            {
                Ok(Ok(reply)) => reply,
                Ok(Err(_)) | Err(_) => return Err(no_reply()),
            };
        match reply.result() {
            Ok(sample) => serde_json::from_slice(&sample.payload().to_bytes()).map_err(|e| {
                TelemetryError::BadReply {
                    key: key.clone(),
                    msg: crate::zmsg(&e),
                }
            }),
            Err(e) => {
                let text = e.payload().try_to_string().map(|s| s.into_owned());
                Err(match text {
                    Ok(msg) if msg == "Timeout" => no_reply(),
                    Ok(msg) => TelemetryError::ReplyError { key, msg },
                    Err(_) => TelemetryError::ReplyError {
                        key,
                        msg: format!("{} bytes, not UTF-8", e.payload().len()),
                    },
                })
            }
        }
    }

    /// The parameters of `rig`.
    pub async fn params_get(
        &self,
        rig: &str,
        timeout: Duration,
    ) -> Result<ParamsReply, TelemetryError> {
        self.query(rig, None, None, timeout).await
    }

    /// Asks `rig` to apply `json` (a
    /// [`ParamsRequest`](vsc_proto::telemetry::ParamsRequest)). A refusal is
    /// an `Ok` reply with `ok = false` and the reason in `error`.
    pub async fn params_set(
        &self,
        rig: &str,
        json: &str,
        timeout: Duration,
    ) -> Result<ParamsReply, TelemetryError> {
        self.query(
            rig,
            Some("set".into()),
            Some(json.as_bytes().to_vec()),
            timeout,
        )
        .await
    }

    /// Sends `rig` the command `cmd` (`reset-fault`, `stop`).
    pub async fn command(
        &self,
        rig: &str,
        cmd: &str,
        timeout: Duration,
    ) -> Result<ParamsReply, TelemetryError> {
        if cmd.is_empty() || cmd.contains([';', '&', '=', '?', '#', ' ']) {
            return Err(TelemetryError::Query {
                key: Topic::Params.key(rig),
                msg: format!("invalid command {cmd:?}"),
            });
        }
        self.query(rig, Some(format!("cmd={cmd}")), None, timeout)
            .await
    }

    /// Undeclares the subscriptions and closes the session.
    pub async fn close(self) -> Result<(), TelemetryError> {
        let subs = std::mem::take(&mut *self.subscribers.lock().unwrap_or_else(|p| p.into_inner()));
        for s in subs {
            s.undeclare()
                .await
                .map_err(|e| TelemetryError::Close(crate::zmsg(&e)))?;
        }
        self.session
            .close()
            .await
            .map_err(|e| TelemetryError::Close(crate::zmsg(&e)))
    }
}
