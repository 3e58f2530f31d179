//! vsc-config: the configuration files of vsc-hil, parsed strictly and then
//! validated into the typed values the programs use.
//!
//! Two stages, as everywhere in the project:
//! 1. [`raw`]: serde structs that mirror the TOML exactly, with
//!    `deny_unknown_fields`, so a misspelt key is an error naming the key;
//! 2. [`validate`]: checks every value against its accepted range and builds
//!    the typed parameters of the controller ([`vsc_control::ControllerParams`]),
//!    the plant ([`plant::PlantParams`]) and the simulation scenario.
//!
//! [`daemon`] validates the daemon's own tables (`[daemon]`, `[rt]`, `[bus]`,
//! `[supervisor]`, `[protect]`), [`telemetry`] its non-RT ones
//! (`[telemetry]`, `[remote]`, `[record]`), and checks the DC-bus design as
//! a whole in its loop context ([`feasibility`]). One validation path:
//! [`parse_str`] (`vsc design`, `vsc sim`) goes through
//! [`daemon::validate_daemon`] (`vscd --check-config`), so every program
//! refuses the same files.
//!
//! Every error names the key, the value and the accepted range
//! ([`ConfigError`]). Every key is documented in `config/README.md` and in the
//! example files of `config/`.

pub mod daemon;
pub mod plant;
pub mod raw;
pub mod telemetry;
pub mod validate;

/// The feasibility check every validated design passed (re-exported: its
/// figures are part of [`SimConfig`] and [`daemon::DaemonFile`]).
pub use vsc_control::feasibility;

pub use validate::{
    Action, ConfigError, Event, ModelKind, Rig, Scenario, Sensing, SimConfig, Topology, load_file,
    parse_str, validate_rig,
};
