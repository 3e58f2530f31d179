//! Fixed parameters and a params handler that answers with them: for the
//! tests, benches and examples that need a rig's `params` queryable without
//! a daemon (the fake rig of `examples/fake_rig.rs`, `vsc mon`'s tests).

use vsc_proto::telemetry::{Params, ParamsReply};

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
