//! Fixed parameters and a params handler that answers with them: for the
//! tests, benches and examples that need a rig's `params` queryable without
//! a daemon (the fake rig of `examples/fake_rig.rs`, `vsc mon`'s tests).

use std::sync::Mutex;

use vsc_payload::{Params, ParamsRequest, RemoteCommand, RunClock, RunInfo};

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

/// The run information of a fake rig `rig` at 20 kHz, batches of 100.
pub fn run_info(rig: &str) -> RunInfo {
    RunInfo {
        rig_id: rig.to_string(),
        vscd_version: "fixture".into(),
        clock: RunClock::Realtime,
        mono_to_unix_ns: 1_765_000_000_000_000_000,
        started_unix_ns: 1_765_000_001_000_000_000,
        record_rate_hz: 20_000.0,
        batch_samples: 100,
        line_current: true,
    }
}

/// Answers every get with [`params`]`(false)`; sets and commands are
/// refused.
#[derive(Clone, Copy, Debug, Default)]
pub struct FixedParams;

impl ParamsHandler for FixedParams {
    fn get(&self) -> Params {
        params(false)
    }

    fn set(&self, _json: &[u8]) -> Result<Params, String> {
        Err("fixed parameters: set refused".into())
    }

    fn command(&self, cmd: RemoteCommand) -> Result<Params, String> {
        Err(format!("fixed parameters: cmd {:?} refused", cmd.name()))
    }
}

/// A fake rig's params handler: accepts `vo_ref_v` in 350..=450 V (and
/// `q_ref_var`, `scheme`), refuses anything else, all-or-nothing, like the
/// daemon; records the commands it gets and accepts them.
#[derive(Debug)]
pub struct FakeRig {
    /// The parameters now.
    pub params: Mutex<Params>,
    /// Commands received.
    pub commands: Mutex<Vec<RemoteCommand>>,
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

    fn now(&self) -> Params {
        self.params.lock().unwrap().clone()
    }
}

impl ParamsHandler for FakeRig {
    fn get(&self) -> Params {
        self.now()
    }

    fn set(&self, json: &[u8]) -> Result<Params, String> {
        let req: ParamsRequest =
            serde_json::from_slice(json).map_err(|e| format!("invalid set request: {e}"))?;
        if let Some(v) = req.vo_ref_v
            && !(350.0..=450.0).contains(&v)
        {
            return Err(format!(
                "vo_ref_v = {v} V is outside the accepted range 350..=450 V"
            ));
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
        Ok(self.now())
    }

    fn command(&self, cmd: RemoteCommand) -> Result<Params, String> {
        self.commands.lock().unwrap().push(cmd);
        Ok(self.now())
    }
}

/// One zenoh test at a time in a test binary, each with its runtime to
/// itself: [`serial`] and [`serial_lock`] (two at once in one process
/// aborted a merged test binary once).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Holds the test lock (a failed test's poison is not a reason to fail the
/// next one).
pub fn serial_lock() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// Runs `test` on a runtime of its own (multi-threaded, two workers, as
/// `#[tokio::test(flavor = "multi_thread", worker_threads = 2)]` made it)
/// while holding the test lock, the runtime's shutdown included: the
/// tests' zenoh sessions and runtimes never overlap in one process, as when
/// they were binaries of their own.
pub fn serial<F: std::future::Future>(test: F) -> F::Output {
    let _one = serial_lock();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime");
    let out = rt.block_on(test);
    drop(rt);
    out
}
