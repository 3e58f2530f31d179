//! vsc-telemetry's integration tests over real zenoh sessions on loopback,
//! one test binary: each binary links zenoh, and six of them cost a CI
//! build about two minutes more than one.

mod common;
mod lab_config;
mod late_joiner;
mod params;
mod router;
mod samples_at_20khz;
mod zenoh_config;
