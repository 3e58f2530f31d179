//! vscd's integration tests that talk zenoh (remote sets and commands,
//! late joiners, a fleet behind a router, published gaps, the state after
//! a stop, recording failures), one test binary: each binary links zenoh
//! and the daemon, and six of them cost a CI build about two minutes more
//! than one. The tests run one at a time ([`serial`], [`serial_lock`]): each is a
//! daemon run on a 2-core machine, as when they were binaries of their own.

mod fleet;
mod gaps_published;
mod peer;
mod python_late_joiner;
mod recording_failure;
mod state_after_stop;
mod telemetry;

pub use vsc_telemetry::fixtures::{serial, serial_lock};

/// A TCP port free on 127.0.0.1 now.
pub fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("addr").port()
}

/// The number after `prefix` in the daemon's summary (`telemetry: N
/// sample batches (M samples)`).
pub fn figure_after(text: &str, prefix: &str) -> u64 {
    let i = text
        .find(prefix)
        .unwrap_or_else(|| panic!("no {prefix:?} in:\n{text}"));
    text[i + prefix.len()..]
        .split_whitespace()
        .next()
        .and_then(|w| w.trim_start_matches('(').parse().ok())
        .unwrap_or_else(|| panic!("no number after {prefix:?} in:\n{text}"))
}
