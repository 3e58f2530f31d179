//! Where a session connects and listens: [`ZenohSettings`] and the zenoh
//! [`Config`](zenoh::Config) built from them by [`zenoh_config`].
//!
//! The rules, in order:
//!
//! 1. the JSON5 file of [`ZenohSettings::config_file`], when given, is the
//!    base (zenoh's own schema, see zenoh's `DEFAULT_CONFIG.json5`);
//!    otherwise zenoh's defaults;
//! 2. `mode` is always set from [`ZenohSettings::mode`];
//! 3. `listen/endpoints` and `connect/endpoints` are replaced by
//!    [`ZenohSettings::listen`] / [`ZenohSettings::connect`] when those are
//!    non-empty. Without a config file an empty `listen` means *listen
//!    nowhere*: zenoh's default for a peer or a router would be
//!    `tcp/[::]:0` / `tcp/[::]:7447`, every interface, which a lab rig must
//!    not do unasked;
//! 4. multicast scouting (`scouting/multicast/enabled`) is **always** forced
//!    off, whatever the file says: rigs and tools find each other only
//!    through the endpoints given, never by UDP multicast on the lab network.
//!    Gossip scouting (over the sessions already open) stays as configured.

use std::path::PathBuf;
use std::str::FromStr;

use crate::TelemetryError;

/// The zenoh role of a session.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Mode {
    /// A peer: talks to the peers it connects to or accepts.
    #[default]
    Peer,
    /// A client: one session to a router or a peer, no listening.
    Client,
    /// A router: routes between clients, peers and routers.
    Router,
}

impl Mode {
    /// zenoh's name of the mode (`peer`, `client`, `router`).
    pub const fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "peer" => Ok(Mode::Peer),
            "client" => Ok(Mode::Client),
            "router" => Ok(Mode::Router),
            _ => Err(format!("unknown zenoh mode {s:?} (peer, client or router)")),
        }
    }
}

/// Where a zenoh session listens and connects.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ZenohSettings {
    /// The role.
    pub mode: Mode,
    /// Endpoints to listen on, e.g. `tcp/127.0.0.1:7447`.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// A zenoh JSON5 configuration file applied first.
    pub config_file: Option<PathBuf>,
}

/// The default endpoint of the lab: loopback, zenoh's port.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

impl ZenohSettings {
    /// The daemon's default: a peer listening on `tcp/127.0.0.1:7447`,
    /// connecting nowhere.
    pub fn loopback_default() -> Self {
        ZenohSettings {
            mode: Mode::Peer,
            listen: vec![DEFAULT_ENDPOINT.to_string()],
            connect: Vec::new(),
            config_file: None,
        }
    }

    /// The tools' default: a client connecting to `tcp/127.0.0.1:7447`
    /// (the daemon's peer or a `vsc router`), listening nowhere.
    pub fn tool_default() -> Self {
        ZenohSettings {
            mode: Mode::Client,
            listen: Vec::new(),
            connect: vec![DEFAULT_ENDPOINT.to_string()],
            config_file: None,
        }
    }

    /// A client connecting to `connect` (the tools' default when empty).
    pub fn client(connect: &[String]) -> Self {
        let mut s = Self::tool_default();
        if !connect.is_empty() {
            s.connect = connect.to_vec();
        }
        s
    }
}

fn json_list(v: &[String]) -> Result<String, TelemetryError> {
    Ok(serde_json::to_string(v)?)
}

fn insert(c: &mut zenoh::Config, key: &str, value: &str) -> Result<(), TelemetryError> {
    c.insert_json5(key, value)
        .map_err(|e| TelemetryError::Config {
            what: format!("{key} = {value}"),
            msg: crate::zmsg(&e),
        })
}

/// The zenoh configuration of `s` (see the [module docs](self) for the
/// rules; multicast scouting is always off).
pub fn zenoh_config(s: &ZenohSettings) -> Result<zenoh::Config, TelemetryError> {
    let mut c = match &s.config_file {
        Some(path) => {
            let text =
                std::fs::read_to_string(path).map_err(|source| TelemetryError::ConfigFile {
                    path: path.clone(),
                    source,
                })?;
            zenoh::Config::from_json5(&text).map_err(|e| TelemetryError::Config {
                what: format!("file {}", path.display()),
                msg: crate::zmsg(&e),
            })?
        }
        None => zenoh::Config::default(),
    };
    insert(&mut c, "mode", &format!("\"{}\"", s.mode.as_str()))?;
    if !s.listen.is_empty() || s.config_file.is_none() {
        insert(&mut c, "listen/endpoints", &json_list(&s.listen)?)?;
    }
    if !s.connect.is_empty() {
        insert(&mut c, "connect/endpoints", &json_list(&s.connect)?)?;
    }
    insert(&mut c, "scouting/multicast/enabled", "false")?;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(c: &zenoh::Config, key: &str) -> String {
        c.get_json(key).unwrap()
    }

    #[test]
    fn defaults_listen_only_where_asked_and_never_multicast() {
        let c = zenoh_config(&ZenohSettings::loopback_default()).unwrap();
        assert_eq!(get(&c, "scouting/multicast/enabled"), "false");
        assert_eq!(get(&c, "listen/endpoints"), r#"["tcp/127.0.0.1:7447"]"#);
        let t = zenoh_config(&ZenohSettings::tool_default()).unwrap();
        assert_eq!(get(&t, "mode"), "\"client\"");
        assert_eq!(get(&t, "listen/endpoints"), "[]");
        assert_eq!(get(&t, "scouting/multicast/enabled"), "false");
    }

    #[test]
    fn bad_inputs_are_refused_with_the_key() {
        let s = ZenohSettings {
            connect: vec!["no-protocol".into()],
            ..ZenohSettings::tool_default()
        };
        let e = zenoh_config(&s).unwrap_err().to_string();
        assert!(e.contains("connect/endpoints"), "{e}");
        let s = ZenohSettings {
            config_file: Some("/nonexistent/zenoh.json5".into()),
            ..ZenohSettings::tool_default()
        };
        let e = zenoh_config(&s).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/zenoh.json5"), "{e}");
        assert_eq!("router".parse::<Mode>(), Ok(Mode::Router));
        assert!("hub".parse::<Mode>().is_err());
    }
}
