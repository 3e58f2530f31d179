//! Fixed parameters and a params handler that answers with them: for the
//! tests, benches and examples that need a rig's `params` queryable without
//! a daemon (the fake rig of `examples/fake_rig.rs`, `vsc mon`'s tests).

use std::sync::Mutex;

use vsc_proto::telemetry::{Params, ParamsReply, ParamsRequest};

use crate::ParamsHandler;

/// A plausible parameter set (improved scheme, 400 V, 45 deg).
pub fn params(set_allowed: bool) -> Params {
    Params {
        vo_ref_v: 400.0,
        q_ref_var: 0.0,
        scheme: "improved".into(),
        target_i3_percent: 1.0,
        phase_margin_deg: 45.0,
        kp: 0.0865,
        ti_s: 0.0406,
        tf_s: 0.0035,
        f_n_hz: 6.4,
        set_allowed,
    }
}

/// Answers every query with [`params`]`(false)`; sets and commands are
/// refused.
#[derive(Clone, Copy, Debug, Default)]
pub struct FixedParams;

impl FixedParams {
    fn reply(ok: bool, error: Option<String>) -> ParamsReply {
        ParamsReply {
            ok,
            error,
            params: params(false),
        }
    }
}

impl ParamsHandler for FixedParams {
    fn get(&self) -> ParamsReply {
        Self::reply(true, None)
    }

    fn set(&self, _json: &[u8]) -> ParamsReply {
        Self::reply(false, Some("fixed parameters: set refused".into()))
    }

    fn command(&self, cmd: &str) -> ParamsReply {
        Self::reply(
            false,
            Some(format!("fixed parameters: cmd {cmd:?} refused")),
        )
    }
}

/// A fake rig's params handler: accepts `vo_ref_v` in 350..=450 V (and
/// `q_ref_var`, `scheme`), refuses anything else, all-or-nothing, like the
/// daemon; records the commands it gets.
#[derive(Debug)]
pub struct FakeRig {
    /// The parameters now.
    pub params: Mutex<Params>,
    /// Commands received.
    pub commands: Mutex<Vec<String>>,
}

impl Default for FakeRig {
    fn default() -> Self {
        Self::new()
    }
}

impl FakeRig {
    /// Starts from [`params`]`(true)`.
    pub fn new() -> Self {
        FakeRig {
            params: Mutex::new(params(true)),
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

impl ParamsHandler for FakeRig {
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
