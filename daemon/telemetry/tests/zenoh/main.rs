//! vsc-telemetry's integration tests over real zenoh sessions on loopback,
//! one test binary: each binary links zenoh, and six of them cost a CI
//! build about two minutes more than one. The zenoh tests run one at a
//! time ([`serial`]): two of them in one process at once aborted it once
//! (SIGILL, in a quiet `cargo xtask test`), which as binaries of their own
//! they never were.

mod common;
mod lab_config;
mod late_joiner;
mod params;
mod router;
mod samples_at_20khz;
mod zenoh_config;

pub use vsc_telemetry::fixtures::{serial, serial_lock};
