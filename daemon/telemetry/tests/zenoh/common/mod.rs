//! Shared pieces of the integration tests: free loopback ports, a fake
//! params handler with the daemon's refusal rules for `vo_ref_v`, synthetic
//! records.

#![allow(dead_code)]

use vsc_payload::{Params, TickRecord};

/// A loopback endpoint on a port that was free a moment ago.
pub fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    drop(l);
    format!("tcp/127.0.0.1:{port}")
}

/// The parameters the fake rig starts with.
pub fn initial_params() -> Params {
    vsc_telemetry::fixtures::params(true)
}

/// The fake rig's params handler (shared with `examples/fake_rig.rs`).
pub use vsc_telemetry::fixtures::FakeRig as FakeHandler;

/// A synthetic record: every field a function of `seq`, so a receiver can
/// check it is intact.
pub fn record(seq: u64, t_ns: u64) -> TickRecord {
    let x = seq as f64;
    TickRecord {
        seq,
        t_ns,
        v_s: 325.27 * (x * 0.0157).sin(),
        i_s: 5.97 * (x * 0.0157).sin(),
        v_o: 400.0 + (x * 1e-3).sin(),
        ip_ref: 5.97,
        iq_ref: -x * 1e-6,
        theta: (x * 0.0157) % std::f64::consts::TAU,
        omega: 314.159,
        v1: 325.27,
        m: -0.75,
        vo_ref: 400.0,
        q_ref: 1000.0,
        faults: (seq % 7) as u16,
        state: 3,
        pwm: seq.is_multiple_of(2),
        ..TickRecord::default()
    }
}

/// The `q`-quantile (0..=1) of `v` (sorted in place).
pub fn quantile(v: &mut [u64], q: f64) -> u64 {
    assert!(!v.is_empty());
    v.sort_unstable();
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}
