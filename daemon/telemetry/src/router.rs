//! A zenoh router inside the process (`vsc router`): rigs and tools in
//! client mode connect to it instead of to each other, for a fleet of rigs
//! and monitors. Multicast scouting is off, like every session of this crate.

use crate::config::DEFAULT_ENDPOINT;
use crate::{Mode, TelemetryError, ZenohSettings, zenoh_config};

/// A running router (a zenoh session in router mode).
pub struct Router {
    session: zenoh::Session,
    listen: Vec<String>,
}

impl std::fmt::Debug for Router {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Router")
            .field("zid", &self.session.zid())
            .field("listen", &self.listen)
            .finish()
    }
}

impl Router {
    /// Starts a router listening on `listen` (`tcp/127.0.0.1:7447` when
    /// empty). Fails when an endpoint cannot be bound.
    pub async fn start(listen: &[String]) -> Result<Router, TelemetryError> {
        let listen = if listen.is_empty() {
            vec![DEFAULT_ENDPOINT.to_string()]
        } else {
            listen.to_vec()
        };
        let s = ZenohSettings {
            mode: Mode::Router,
            listen: listen.clone(),
            connect: Vec::new(),
            config_file: None,
        };
        let session = zenoh::open(zenoh_config(&s)?)
            .await
            .map_err(|e| TelemetryError::Open(crate::zmsg(&e)))?;
        Ok(Router { session, listen })
    }

    /// The endpoints it listens on.
    pub fn listen(&self) -> &[String] {
        &self.listen
    }

    /// Its zenoh id.
    pub fn zid(&self) -> String {
        self.session.zid().to_string()
    }

    /// Stops it (closes its sessions with clients and peers).
    pub async fn close(self) -> Result<(), TelemetryError> {
        self.session
            .close()
            .await
            .map_err(|e| TelemetryError::Close(crate::zmsg(&e)))
    }
}
