//! Shared pieces of the integration tests: free loopback ports, a fake
//! params handler with the daemon's refusal rules for `vo_ref_v`, synthetic
//! records.

#![allow(dead_code)]

use std::sync::Mutex;

use vsc_proto::telemetry::{Params, ParamsReply, ParamsRequest, TickRecord};
use vsc_telemetry::ParamsHandler;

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

/// A params handler that accepts `vo_ref_v` in 350..=450 V and refuses
/// anything else, all-or-nothing, like the daemon.
#[derive(Debug)]
pub struct FakeHandler {
    /// The parameters now.
    pub params: Mutex<Params>,
    /// Commands received.
    pub commands: Mutex<Vec<String>>,
}

impl FakeHandler {
    /// Starts from [`initial_params`].
    pub fn new() -> Self {
        FakeHandler {
            params: Mutex::new(initial_params()),
            commands: Mutex::new(Vec::new()),
        }
    }

    fn reply(&self, error: Option<String>) -> ParamsReply {
        ParamsReply {
            ok: error.is_none(),
            error,
            params: self.params.lock().unwrap().clone(),
        }
    }
}

impl ParamsHandler for FakeHandler {
    fn get(&self) -> ParamsReply {
        self.reply(None)
    }

    fn set(&self, json: &[u8]) -> ParamsReply {
        let req: ParamsRequest = match serde_json::from_slice(json) {
            Ok(r) => r,
            Err(e) => return self.reply(Some(format!("invalid set request: {e}"))),
        };
        if let Some(v) = req.vo_ref_v
            && !(350.0..=450.0).contains(&v)
        {
            return self.reply(Some(format!(
                "vo_ref_v = {v} V is outside the accepted range 350..=450 V"
            )));
        }
        {
            let mut p = self.params.lock().unwrap();
            if let Some(v) = req.vo_ref_v {
                p.vo_ref_v = v;
            }
            if let Some(q) = req.q_ref_var {
                p.q_ref_var = q;
            }
            if let Some(s) = req.scheme {
                p.scheme = s;
            }
        }
        self.reply(None)
    }

    fn command(&self, cmd: &str) -> ParamsReply {
        self.commands.lock().unwrap().push(cmd.to_string());
        match cmd {
            "reset-fault" | "stop" => self.reply(None),
            _ => self.reply(Some(format!(
                "unknown command {cmd:?} (reset-fault or stop)"
            ))),
        }
    }
}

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
    }
}

/// The `q`-quantile (0..=1) of `v` (sorted in place).
pub fn quantile(v: &mut [u64], q: f64) -> u64 {
    assert!(!v.is_empty());
    v.sort_unstable();
    let i = ((v.len() - 1) as f64 * q).round() as usize;
    v[i]
}
