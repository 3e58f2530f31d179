//! The remote parameters (the pure core behind the `vsc/<rig>/params`,
//! `params/set` and `cmd/<name>` queryables): what a `get` answers, and how a `set` request is parsed,
//! checked against `[remote]` and turned into one complete
//! [`ParamUpdate`] for the RT loop.
//!
//! Rules:
//! - a set is refused unless `remote.allow_set = true`;
//! - a request is all or nothing: one bad key (unknown, wrong type, out of
//!   its `[remote]` bound, or a design the procedure cannot make) refuses
//!   the whole request and changes nothing;
//! - the DC-bus controller is redesigned (section 4's procedure, from the
//!   phase margin and the %I3 target, for the new Vo_ref) whenever Vo_ref,
//!   the scheme or a target changes: the plant gain `V1 / (2 Vo_ref Co)`
//!   depends on Vo_ref, so the old gains would no longer give the target;
//! - the new design is checked as a whole, as the configured one was, and
//!   against the trips (`vsc_control::feasibility::check_against_trips` in
//!   the file's loop context: the
//!   voltage-loop period, the clamp, the full load `daemon.load_ohm` at the
//!   new Vo_ref and the trips `protect.vo_max_v` / `vo_min_v`): keys each
//!   inside their `[remote]` bounds can still make together a design that
//!   trips on a normal load step, and that request is refused;
//! - an accepted set is answered with the new values at once; the loop
//!   applies them at its next voltage-loop tick, and Vo_ref slews to the new
//!   setpoint at `supervisor.ramp_v_per_s`.

use vsc_config::daemon::DaemonFile;
use vsc_config::telemetry::RemoteParams;
use vsc_control::design::{DcBusDesign, Scheme};
use vsc_control::feasibility::LoopContext;
use vsc_control::report::{DesignReport, Retune, RetuneError};
use vsc_payload::{Params, ParamsRequest, RemoteCommand};

use crate::supervisor::{Command, ParamUpdate};

/// The parameters in force and the bounds of changes.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamsCore {
    remote: RemoteParams,
    vo_ref_v: f64,
    q_ref_var: f64,
    i3_percent: f64,
    report: DesignReport,
    loop_context: LoopContext,
}

impl ParamsCore {
    /// The parameters of a validated daemon configuration.
    pub fn new(file: &DaemonFile) -> Self {
        let report = file.report;
        Self {
            remote: file.remote,
            vo_ref_v: file.rig.controller.vo_ref_v,
            q_ref_var: file.rig.controller.q_ref_var,
            // The notch's %I3 is 0 by design: the target a switch to the
            // other schemes starts from is then the paper's 2 %.
            i3_percent: report
                .retune_at(file.rig.controller.vo_ref_v)
                .target_i3_percent,
            report,
            loop_context: file.loop_context,
        }
    }

    /// The parameters as the `params` queryable reports them.
    pub fn params(&self) -> Params {
        Params {
            vo_ref_v: self.vo_ref_v,
            q_ref_var: self.q_ref_var,
            scheme: self.report.label().to_string(),
            target_i3_percent: self.i3_percent,
            phase_margin_deg: self.report.design.phase_margin_deg,
            kp: self.report.design.kp,
            ti_s: self.report.design.ti,
            tf_s: self.report.design.tf,
            f_n_hz: self.report.natural_freq_hz(),
            set_allowed: self.remote.allow_set,
        }
    }

    /// Remote changes (sets, reset-fault) are allowed.
    pub fn set_allowed(&self) -> bool {
        self.remote.allow_set
    }

    /// The design in force.
    pub fn design(&self) -> &DcBusDesign {
        &self.report.design
    }

    /// The design in force with its figures.
    pub fn report(&self) -> &DesignReport {
        &self.report
    }

    /// Checks a set request (the raw JSON payload); on success returns the
    /// parameters after it and the update for the loop. `self` is not
    /// changed: commit with [`ParamsCore::commit`] once the update is queued.
    pub fn prepare(&self, json: &[u8]) -> Result<(ParamsCore, ParamUpdate), String> {
        if !self.remote.allow_set {
            return Err(
                "remote set commands are disabled on this rig (remote.allow_set = false)".into(),
            );
        }
        let req: ParamsRequest = serde_json::from_slice(json).map_err(|e| {
            format!(
                "bad request: {e}; accepted keys: vo_ref_v, q_ref_var (numbers), scheme (\"conventional\" | \"improved\" | \"notch\"), target_i3_percent, phase_margin_deg (numbers)"
            )
        })?;
        self.check(&req)
    }

    fn check(&self, req: &ParamsRequest) -> Result<(ParamsCore, ParamUpdate), String> {
        let r = &self.remote;
        let bound = |key: &str, v: f64, lo: f64, hi: f64| -> Result<f64, String> {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(v)
            } else {
                Err(format!(
                    "{key} = {v} refused: accepted {lo} ..= {hi} (the rig's [remote] bounds)"
                ))
            }
        };
        let mut next = self.clone();
        if let Some(v) = req.vo_ref_v {
            next.vo_ref_v = bound("vo_ref_v", v, r.vo_ref_min_v, r.vo_ref_max_v)?;
        }
        if let Some(q) = req.q_ref_var {
            next.q_ref_var = bound("q_ref_var", q, -r.q_ref_max_var, r.q_ref_max_var)?;
        }
        let mut scheme = self.report.design.scheme;
        if let Some(s) = &req.scheme {
            scheme = Scheme::from_name(s)
                .ok_or_else(|| format!("scheme = {s:?} refused: accepted {}", Scheme::NAMES))?;
            if scheme != self.report.design.scheme && !r.allow_scheme_change {
                return Err(format!(
                    "scheme = {s:?} refused: scheme changes are disabled (remote.allow_scheme_change = false)"
                ));
            }
        }
        if let Some(i3) = req.target_i3_percent {
            next.i3_percent = bound(
                "target_i3_percent",
                i3,
                r.target_i3_min_percent,
                r.target_i3_max_percent,
            )?;
        }
        let mut pm = self.report.design.phase_margin_deg;
        if let Some(p) = req.phase_margin_deg {
            pm = bound(
                "phase_margin_deg",
                p,
                r.phase_margin_min_deg,
                r.phase_margin_max_deg,
            )?;
        }
        let redesign = next.vo_ref_v != self.vo_ref_v
            || scheme != self.report.design.scheme
            || next.i3_percent != self.i3_percent
            || pm != self.report.design.phase_margin_deg;
        let mut new_design = None;
        if redesign {
            let to = Retune {
                vo_ref_v: next.vo_ref_v,
                scheme,
                target_i3_percent: next.i3_percent,
                phase_margin_deg: pm,
            };
            next.report = self.report.retuned(&to, &self.loop_context).map_err(|e| match e {
                RetuneError::Infeasible(e) => format!(
                    "design refused: scheme = {:?}, phase_margin_deg = {pm}, target_i3_percent = {}, vo_ref_v = {} (each inside its bound) make together a design that is not feasible: {e}",
                    scheme.name(),
                    next.i3_percent,
                    next.vo_ref_v
                ),
                e => format!("design refused: {e}"),
            })?;
            new_design = Some(next.report.design);
        }
        let update = ParamUpdate {
            vo_ref_v: next.vo_ref_v,
            q_ref_var: next.q_ref_var,
            design: new_design,
        };
        Ok((next, update))
    }

    /// Makes `next` (from [`ParamsCore::prepare`]) the parameters in force.
    pub fn commit(&mut self, next: ParamsCore) {
        *self = next;
    }
}

/// A remote command (`vsc/<rig>/cmd/<name>`): `stop` (PWM off for good: a
/// safe action, always accepted) or `reset-fault` (clears a latched fault:
/// only with `remote.allow_set = true`, like every other remote change;
/// SIGUSR1 at the rig always works). Unknown names are refused by the
/// queryable before they get here.
pub fn command(cmd: RemoteCommand, allow_set: bool) -> Result<Command, String> {
    match cmd {
        RemoteCommand::ResetFault if allow_set => Ok(Command::ResetFault),
        RemoteCommand::ResetFault => Err(
            "cmd = \"reset-fault\" refused: remote resets are disabled on this rig (remote.allow_set = false; SIGUSR1 at the rig resets)".into(),
        ),
        RemoteCommand::Stop => Ok(Command::Stop),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsc_control::analysis;

    fn core(allow: bool) -> ParamsCore {
        let text = format!(
            "[control]\nscheme = \"improved\"\nphase_margin_deg = 45\ntarget_i3_percent = 2\n[remote]\nallow_set = {allow}\n"
        );
        let f = vsc_config::daemon::parse_daemon_str(&text, "t").expect("valid");
        ParamsCore::new(&f)
    }

    #[test]
    fn get_reports_the_configured_design() {
        let p = core(false).params();
        assert_eq!((p.vo_ref_v, p.q_ref_var), (400.0, 0.0));
        assert_eq!(p.scheme, "improved");
        assert!((p.target_i3_percent - 2.0).abs() < 1e-6, "{p:?}");
        assert!((p.phase_margin_deg - 45.0).abs() < 1e-9);
        // Example 2 of the paper: f_n = 12.92 Hz for 2 % I3 at 45 deg.
        assert!((12.91..=12.94).contains(&p.f_n_hz), "{}", p.f_n_hz);
        assert!(!p.set_allowed);
    }

    #[test]
    fn a_scheme_change_to_the_notch_and_back_redesigns() {
        let c = core(true);
        let (next, up) = c.prepare(br#"{"scheme": "notch"}"#).unwrap();
        let d = up.design.expect("redesigned");
        assert_eq!(d.scheme, Scheme::Notch);
        assert_eq!(next.params().scheme, "notch");
        // The notch's crossover of least ITAE at 45 deg, Q = 1.
        assert!((39.0..40.5).contains(&d.natural_freq_hz()), "{d:?}");
        let m = analysis::margins(&d, 1.0).unwrap();
        assert!((m.phase_margin_deg - 45.0).abs() < 1e-6);
        let mut core_n = c.clone();
        core_n.commit(next);
        // Back to improved: the %I3 target kept (2 %), example 2's 12.92 Hz.
        let (back, up) = core_n.prepare(br#"{"scheme": "improved"}"#).unwrap();
        let d = up.design.unwrap();
        assert_eq!(d.scheme, Scheme::Improved);
        assert!((12.91..=12.94).contains(&d.natural_freq_hz()), "{d:?}");
        assert_eq!(back.params().scheme, "improved");
        let e = c.prepare(br#"{"scheme": "lead-lag"}"#).unwrap_err();
        assert!(e.contains("\"notch\""), "{e}");
    }

    #[test]
    fn a_set_is_refused_unless_allowed() {
        let c = core(false);
        let e = c.prepare(br#"{"vo_ref_v": 410}"#).unwrap_err();
        assert!(e.contains("remote.allow_set"), "{e}");
    }

    #[test]
    fn out_of_bounds_and_wrong_types_are_refused_whole() {
        let c = core(true);
        let e = c
            .prepare(br#"{"q_ref_var": 500, "vo_ref_v": 470}"#)
            .unwrap_err();
        assert!(
            e.contains("vo_ref_v = 470") && e.contains("360 ..= 440"),
            "{e}"
        );
        let e = c.prepare(br#"{"vo_ref_v": "high"}"#).unwrap_err();
        assert!(e.contains("bad request") && e.contains("vo_ref_v"), "{e}");
        let e = c.prepare(br#"{"kp": 1}"#).unwrap_err();
        assert!(e.contains("unknown field") && e.contains("kp"), "{e}");
        let e = c.prepare(br#"{"scheme": "fuzzy"}"#).unwrap_err();
        assert!(e.contains("\"fuzzy\""), "{e}");
        let e = c.prepare(br#"{"target_i3_percent": 9}"#).unwrap_err();
        assert!(
            e.contains("target_i3_percent = 9") && e.contains("0.5 ..= 5"),
            "{e}"
        );
        let e = c.prepare(br#"{"q_ref_var": 1e9}"#).unwrap_err();
        assert!(
            e.contains("q_ref_var") && e.contains("-2000 ..= 2000"),
            "{e}"
        );
    }

    #[test]
    fn a_new_setpoint_redesigns_for_the_same_target() {
        let c = core(true);
        let (next, u) = c.prepare(br#"{"vo_ref_v": 420}"#).expect("accepted");
        assert_eq!(u.vo_ref_v, 420.0);
        let d = u.design.expect("redesigned for the new Vo_ref");
        assert_eq!(d.plant.vo_ref, 420.0);
        // Same %I3 target, same bandwidth shape; the plant gain changed, so Kp did.
        let i3 = analysis::i3_percent(&d).unwrap();
        assert!((i3 - 2.0).abs() < 1e-6, "{i3}");
        assert!((d.kp / c.design().kp - 420.0 / 400.0).abs() < 1e-6);
        assert_eq!(next.params().vo_ref_v, 420.0);
        // Q alone does not redesign.
        let (_, u) = c.prepare(br#"{"q_ref_var": 1000}"#).unwrap();
        assert_eq!((u.q_ref_var, u.design), (1000.0, None));
    }

    #[test]
    fn switching_to_conventional_gives_the_papers_example_1() {
        let c = core(true);
        let (next, u) = c.prepare(br#"{"scheme": "conventional"}"#).unwrap();
        let d = u.design.unwrap();
        assert_eq!(d.scheme, Scheme::Conventional);
        // Conventional, 45 deg, 2 % I3: f_n 4.74-4.76 Hz (Table 2).
        assert!(
            (4.74..=4.76).contains(&d.natural_freq_hz()),
            "{}",
            d.natural_freq_hz()
        );
        assert_eq!(next.params().scheme, "conventional");
    }

    /// Issue 13 item 3: every key inside the default `[remote]` bounds, but
    /// together a conventional design whose overshoot at the full-load
    /// disconnection (166.67 ohm at 440 V: 1162 W) reaches the 480 V trip
    /// (the rig latched overvoltage with the plant at 481.1 V): refused,
    /// naming the peak and the trip; nothing changes.
    #[test]
    fn a_set_whose_design_trips_on_the_disconnect_is_refused() {
        let c = core(true);
        let req = br#"{"scheme": "conventional", "target_i3_percent": 0.5, "phase_margin_deg": 30, "vo_ref_v": 440}"#;
        let e = c.prepare(req).unwrap_err();
        assert!(
            e.contains("not feasible")
                && e.contains("full-load disconnection")
                && e.contains("protect.vo_max_v = 480.0"),
            "{e}"
        );
        // The simulated peak: far above the trip (the rig's 481.1 V is where
        // the trip stopped it).
        let peak: f64 = e
            .split("peaks at ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .and_then(|v| v.parse().ok())
            .expect("the peak in the message");
        assert!((540.0..=600.0).contains(&peak), "{peak} V: {e}");
        assert_eq!(c.params().scheme, "improved");
        // The same keys one at a time are feasible designs and accepted.
        for one in [
            &br#"{"scheme": "conventional"}"#[..],
            br#"{"target_i3_percent": 0.5}"#,
            br#"{"phase_margin_deg": 30}"#,
            br#"{"vo_ref_v": 440}"#,
        ] {
            let r = c.prepare(one);
            assert!(r.is_ok(), "{}: {r:?}", String::from_utf8_lossy(one));
        }
    }

    /// A design that settles too slowly is refused with that reason: the
    /// improved scheme at 5 deg (beta 1.19: closed-loop damping 0.046).
    #[test]
    fn a_set_whose_design_never_settles_is_refused() {
        let text = "[control]\nscheme = \"improved\"\nphase_margin_deg = 45\ntarget_i3_percent = 2\n[remote]\nallow_set = true\nphase_margin_min_deg = 1\n";
        let f = vsc_config::daemon::parse_daemon_str(text, "t").expect("valid");
        let c = ParamsCore::new(&f);
        let e = c.prepare(br#"{"phase_margin_deg": 5}"#).unwrap_err();
        assert!(e.contains("does not settle") && e.contains("0.8 s"), "{e}");
    }

    /// Setpoints across the default bounds are each a feasible redesign
    /// (its cost is measured in `cargo bench -p vsc-control --bench tick`,
    /// `retune_vo_ref_with_trip_check`).
    #[test]
    fn every_setpoint_in_the_default_bounds_redesigns() {
        let c = core(true);
        for v in (360..=440).step_by(5) {
            let req = format!(r#"{{"vo_ref_v": {v}}}"#);
            let (next, update) = c.prepare(req.as_bytes()).expect("accepted");
            if v == 400 {
                assert!(
                    update.design.is_none(),
                    "the setpoint in force: no redesign"
                );
                continue;
            }
            let d = update.design.expect("a new Vo_ref redesigns");
            assert_eq!(d.plant.vo_ref, f64::from(v));
            assert!((next.report().i3_percent() - 2.0).abs() < 1e-6, "{v} V");
        }
    }

    #[test]
    fn commands_by_name() {
        assert_eq!(
            command(RemoteCommand::ResetFault, true),
            Ok(Command::ResetFault)
        );
        let e = command(RemoteCommand::ResetFault, false).unwrap_err();
        assert!(e.contains("remote.allow_set = false"), "{e}");
        assert_eq!(command(RemoteCommand::Stop, false), Ok(Command::Stop));
    }
}
