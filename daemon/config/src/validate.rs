//! Range checks and conversion of a [`RawFile`] into typed parameters.
//!
//! Invariant: a [`SimConfig`] that exists is fully valid: the DC-bus design
//! succeeded, the controller and the plant accepted their parameters, and the
//! scenario's events are in time order inside its duration.

use std::path::Path;

use thiserror::Error;
use vsc_control::controller::{ControlError, CurrentLoopParams, PllParams};
use vsc_control::design::{self, Bandwidth, DcBusDesign, DcBusPlant, DesignSpec, Margin, Scheme};
use vsc_control::feasibility::{Infeasible, LoopContext};
use vsc_control::report::DesignReport;

use vsc_tick::params::{ProtectParams, SupervisorParams};
use vsc_tick::supervisor::Limits;
use vsc_tick::tick::Tick;

use crate::plant::{Fidelity, GridParams, Harmonic, MAX_HARMONICS, PlantError, PlantParams};
use vsc_control::{ControllerParams, DesignError};

use crate::raw::{RawControl, RawEvent, RawFile, RawPlant, RawScenario};

/// A configuration problem. Every variant says which key, which value, and
/// what would have been accepted.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The path given.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML, a wrong type, or an unknown key (the message names it).
    #[error("{0}")]
    Parse(String),
    /// A value outside its accepted range.
    #[error("{key} = {value} is out of range: accepted {range}")]
    OutOfRange {
        /// The key, with its table (e.g. `plant.co_f`).
        key: String,
        /// The value as written.
        value: String,
        /// What is accepted.
        range: String,
    },
    /// A required key is absent.
    #[error("{key} is missing: {hint}")]
    Missing {
        /// The key.
        key: &'static str,
        /// What to write instead.
        hint: &'static str,
    },
    /// Keys that exclude each other were both given.
    #[error("{keys}: give only one of them")]
    Exclusive {
        /// The conflicting keys.
        keys: &'static str,
    },
    /// The DC-bus design rejected the values.
    #[error(transparent)]
    Design(#[from] DesignError),
    /// The controller rejected its parameters (a name of the controller's
    /// that no file key maps to; [`validate_rig`] renames the others).
    #[error(transparent)]
    Control(#[from] ControlError),
    /// The design procedure gave gains the controller cannot run.
    #[error("{design} gives the controller {name} = {value}: accepted {range}")]
    DesignGains {
        /// The design: the keys it was made from, with their values.
        design: String,
        /// The controller's parameter (`dc_bus.kp`, `dc_bus.ti`, `dc_bus.tf`).
        name: &'static str,
        /// Its value.
        value: String,
        /// What the controller accepts.
        range: &'static str,
    },
    /// The plant rejected its parameters.
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The design was made but is outside its feasible region where it runs
    /// (sampled, delayed, clamped, between the protections).
    #[error("{design} is not feasible: {reason}{context}")]
    Infeasible {
        /// The design judged: the keys it was made from, with their values.
        design: String,
        /// Why (in the message, so not also a `source`: printed once).
        reason: Infeasible,
        /// The other keys the reason depends on (empty, or `; judged with ...`).
        context: String,
    },
}

/// A value as an error message shows it: numbers readably (`1e300`, not
/// 301 digits), text as given.
pub(crate) trait Shown {
    /// The text of the value.
    fn shown(&self) -> String;
}

impl Shown for f64 {
    fn shown(&self) -> String {
        let a = self.abs();
        if *self == 0.0 || !self.is_finite() || (1e-4..1e15).contains(&a) {
            self.to_string()
        } else {
            format!("{self:e}")
        }
    }
}

/// A derived number in a message: at most three decimals, trailing zeros
/// dropped (`260.215`, `166.667`, `480`).
pub(crate) fn brief(v: f64) -> String {
    if !v.is_finite() || v == 0.0 || !(1e-3..1e15).contains(&v.abs()) {
        return v.shown();
    }
    let t = format!("{v:.3}");
    t.trim_end_matches('0').trim_end_matches('.').to_string()
}

macro_rules! shown_as_display {
    ($($t:ty),*) => {$(
        impl Shown for $t {
            fn shown(&self) -> String {
                self.to_string()
            }
        }
    )*};
}
shown_as_display!(u8, u16, u32, u64, usize, i32, i64, String, &str);

/// The error for `key = value` outside `range` (shared by every table's
/// validation).
pub(crate) fn out_of_range(
    key: impl Into<String>,
    value: impl Shown,
    range: impl Into<String>,
) -> ConfigError {
    ConfigError::OutOfRange {
        key: key.into(),
        value: value.shown(),
        range: range.into(),
    }
}

/// Plant model fidelity of a simulation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelKind {
    /// Carrier-compared 10 kHz PWM, integrated between switching events.
    Switched,
    /// Averaged bridge (duty as a continuous variable).
    Averaged,
}

/// What a scenario event does.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    /// Connect a resistive load \[ohm\].
    LoadResistor(f64),
    /// Connect a constant-power load \[W\].
    LoadPower(f64),
    /// Disconnect the load.
    LoadOpen,
    /// Scale the grid amplitude (1 = nominal; 0.7 = a 30 % sag).
    GridScale(f64),
    /// Step the grid frequency \[Hz\].
    GridFreqHz(f64),
    /// New reactive power setpoint \[var\].
    QRefVar(f64),
    /// New DC-bus reference \[V\], with the design made for it as a remote
    /// set of `vo_ref_v` makes it ([`DesignReport::retuned`], checked
    /// against the trips by the validation).
    VoRefV(f64, DcBusDesign),
}

impl Action {
    /// True for the events that change the DC-bus load (the ones whose
    /// deviation and settling a simulation report measures).
    pub fn is_load_change(&self) -> bool {
        matches!(
            self,
            Action::LoadResistor(_) | Action::LoadPower(_) | Action::LoadOpen
        )
    }
}

/// A timed scenario event.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Event {
    /// Time \[s\].
    pub t_s: f64,
    /// What happens.
    pub action: Action,
}

/// A validated simulation scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Scenario {
    /// Plant fidelity.
    pub model: ModelKind,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// Initial DC-bus voltage \[V\].
    pub vo_init_v: f64,
    /// Steady-state analysis window \[s\], a whole number of nominal grid cycles.
    pub analysis_window_s: [f64; 2],
    /// Events in time order.
    pub events: Vec<Event>,
    /// What the controller sees of the plant's samples.
    pub sensing: Sensing,
}

/// What the simulated controller sees of the plant (`scenario.sensing`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Sensing {
    /// The samples as the plant model computes them (the paper's
    /// simulation).
    #[default]
    Ideal,
    /// The samples, the duty and the split topology's references as the
    /// CAN frames carry them (v_o and v_s to 0.02 V, i_s to 2 mA, m to
    /// 1/32767): the run the daemon and the emulated stage make.
    Wire,
}

impl Sensing {
    /// Every kind, in the order the error message names them.
    pub const ALL: [Sensing; 2] = [Sensing::Ideal, Sensing::Wire];

    /// The `scenario.sensing` value ("ideal", "wire").
    pub const fn label(self) -> &'static str {
        match self {
            Sensing::Ideal => "ideal",
            Sensing::Wire => "wire",
        }
    }
}

/// A whole validated configuration.
#[derive(Clone, Debug)]
pub struct SimConfig {
    /// Name (from the file, or the file stem).
    pub name: String,
    /// What the design started from.
    pub design_spec: DesignSpec,
    /// The designed DC-bus controller.
    pub design: DcBusDesign,
    /// Controller parameters (include `design`).
    pub controller: ControllerParams,
    /// Plant parameters (fidelity from the scenario, switched if none).
    pub plant: PlantParams,
    /// The scenario, if the file has one.
    pub scenario: Option<Scenario>,
    /// Where the loops run (`control.topology`).
    pub topology: Topology,
    /// The design's figures and what it was judged feasible by, made once
    /// by the validation (with the daemon's tables of the same file: one
    /// validation path for every program). A variant that changes `design`
    /// in code (`vsc design --min-co`'s candidates) keeps the file's.
    pub report: DesignReport,
    /// Accepted but worth saying (printed on stderr by the programs), as
    /// `DaemonFile::warnings`.
    pub warnings: Vec<String>,
    /// The file's protections (`[protect]`): the simulation runs the
    /// daemon's supervisor with them.
    pub protect: ProtectParams,
    /// The file's start-up and restart policy (`[supervisor]`).
    pub supervisor: SupervisorParams,
    /// Where the designed loop runs (the daemon's tables of the same
    /// file): what a redesign is judged in.
    pub loop_context: LoopContext,
}

impl SimConfig {
    /// The rig part (design, controller, plant, topology).
    pub fn rig(&self) -> Rig {
        Rig {
            design_spec: self.design_spec,
            design: self.design,
            controller: self.controller,
            plant: self.plant,
            topology: self.topology,
        }
    }

    /// The supervisor's limits the simulation runs with: the daemon's
    /// ([`Rig::limits`]) without deadline overruns (a simulation has no
    /// clock to miss).
    pub fn limits(&self) -> Limits {
        self.rig().limits(self.protect, self.supervisor, 0)
    }

    /// The daemon's tick of this configuration (its controller, topology,
    /// rates and [`Self::limits`]): what the simulation and the test peers
    /// run.
    pub fn tick(&self) -> Result<Tick, ControlError> {
        let rig = self.rig();
        Ok(Tick::new(
            vsc_control::Controller::new(&self.controller)?,
            rig.limits(self.protect, self.supervisor, 0),
            self.topology,
            rig.tick_voltage_divider(),
            rig.loop_period_ns(),
        ))
    }
}

/// The text of a configuration file and its stem (the default name).
pub fn read_file(path: &Path) -> Result<(String, String), ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    Ok((text, stem))
}

/// Read and validate a configuration file.
pub fn load_file(path: &Path) -> Result<SimConfig, ConfigError> {
    let (text, stem) = read_file(path)?;
    parse_str(&text, &stem)
}

/// Parse and validate configuration text; `default_name` is used when the
/// file has no `name` key.
pub fn parse_str(text: &str, default_name: &str) -> Result<SimConfig, ConfigError> {
    let raw: RawFile = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
    validate(raw, default_name)
}

fn finite(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(out_of_range(key, v, "a finite number"))
    }
}

fn positive(key: &str, v: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(out_of_range(key, v, "> 0"))
    }
}

/// `v` if finite and in `lo ..= hi`, else the error naming `key`.
pub(crate) fn within(key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(out_of_range(
            key,
            v,
            format!("{} ..= {}", lo.shown(), hi.shown()),
        ))
    }
}

/// The validated core of every configuration: the DC-bus design, the
/// controller and the plant (`[plant]` and `[control]`). The daemon's
/// configuration embeds the same two tables.
#[derive(Clone, Debug)]
pub struct Rig {
    /// What the design started from.
    pub design_spec: DesignSpec,
    /// The designed DC-bus controller.
    pub design: DcBusDesign,
    /// Controller parameters (include `design`).
    pub controller: ControllerParams,
    /// Plant parameters (switched fidelity, default substep).
    pub plant: PlantParams,
    /// Where the loops run (`control.topology`).
    pub topology: Topology,
}

pub use vsc_tick::params::Topology;

impl Rig {
    /// The sampling period \[ns\] (`control.f_sample_hz`, rounded to the
    /// nanosecond: the period every loop of the daemon and the simulation
    /// runs on).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.controller.f_sample_hz).round() as u64
    }

    /// The period of the daemon's tick \[ns\]: the sampling period in the
    /// full topology, the DC-bus loop's (`voltage_divider` sampling
    /// periods) in the split one.
    pub fn loop_period_ns(&self) -> u64 {
        match self.topology {
            Topology::Full => self.period_ns(),
            Topology::Split => self.period_ns() * u64::from(self.controller.voltage_divider),
        }
    }

    /// Which of the tick's inputs are DC-bus loop ticks: every
    /// `voltage_divider`-th sample in the full topology, every report in
    /// the split one.
    pub fn tick_voltage_divider(&self) -> u32 {
        match self.topology {
            Topology::Full => self.controller.voltage_divider,
            Topology::Split => 1,
        }
    }

    /// The supervisor's limits of this rig with `protect`, `supervisor`
    /// and `overrun_limit` (0: overruns never trip): the one constructor the
    /// daemon's loop and the simulation both use, so both run on the same
    /// figures to the last bit (the tick period as the loop counts it).
    pub fn limits(
        &self,
        protect: ProtectParams,
        supervisor: SupervisorParams,
        overrun_limit: u32,
    ) -> Limits {
        Limits {
            protect,
            supervisor,
            vo_ref_v: self.controller.vo_ref_v,
            v1_nominal: self.design.plant.v1_peak,
            dt: self.loop_period_ns() as f64 * 1e-9,
            overrun_limit,
        }
    }
}

/// Highest DC-bus reference \[V\].
pub const MAX_VO_REF_V: f64 = 1000.0;

/// Validate `[plant]` and `[control]`.
pub fn validate_rig(plant: &RawPlant, control: &RawControl) -> Result<Rig, ConfigError> {
    let grid = grid_params(plant)?;
    let v1_peak = grid.v_rms * core::f64::consts::SQRT_2;
    // The plant model's own ranges (vsc-plant `PlantParams::validate`),
    // checked here under the file's key names.
    let dc_plant = DcBusPlant {
        v1_peak,
        vo_ref: positive("control.vo_ref_v", control.vo_ref_v)?,
        co: within("plant.co_f", plant.co_f, CO_RANGE_F.0, CO_RANGE_F.1)?,
        grid_freq_hz: grid.f_hz,
    };
    within("plant.ls_h", plant.ls_h, LS_RANGE_H.0, LS_RANGE_H.1)?;
    within("plant.rs_ohm", plant.rs_ohm, 0.0, RS_MAX_OHM)?;
    // Upper bound: the wire format carries v_o up to 1310.7 V, and the
    // overvoltage trip (default 1.2 x Vo_ref) must fit below that.
    if dc_plant.vo_ref <= v1_peak || dc_plant.vo_ref > MAX_VO_REF_V {
        return Err(out_of_range(
            "control.vo_ref_v",
            dc_plant.vo_ref,
            format!(
                "> the grid peak sqrt(2) * plant.grid_rms_v = {v1_peak:.2} V and <= {MAX_VO_REF_V} V"
            ),
        ));
    }
    let design_spec = design_spec(control, dc_plant)?;
    let design = match design_spec.scheme {
        Scheme::Notch => design::design_notch(&design_spec, notch_q(control)?)?,
        Scheme::Conventional | Scheme::Improved => design::design(&design_spec)?,
    };
    let controller = controller_params(control, plant, design, v1_peak)?;
    // Construct once so every controller-side check runs at load time; its
    // errors are reported under the file's keys.
    vsc_control::Controller::new(&controller)
        .map_err(|e| file_key_error(e, &design_spec, &controller))?;
    let rs_ohm = finite("plant.rs_ohm", plant.rs_ohm)?;
    if rs_ohm < 0.0 {
        return Err(out_of_range("plant.rs_ohm", rs_ohm, ">= 0"));
    }
    let plant_params = PlantParams {
        ls_h: positive("plant.ls_h", plant.ls_h)?,
        rs_ohm,
        co_f: dc_plant.co,
        f_sw_hz: within("plant.f_sw_hz", plant.f_sw_hz, 1e3, 1e5)?,
        grid,
        fidelity: Fidelity::Switched,
        max_substep_s: PlantParams::table1().max_substep_s,
    };
    plant_params.validate()?;
    let topology = Topology::parse(&control.topology).ok_or_else(|| {
        out_of_range(
            "control.topology",
            format!("{:?}", control.topology),
            "\"full\" or \"split\"",
        )
    })?;
    // The sampling happens at the carrier's peak and valley.
    let f_sample = controller.f_sample_hz;
    if (f_sample - 2.0 * plant_params.f_sw_hz).abs() > 1e-6 * f_sample {
        return Err(out_of_range(
            "control.f_sample_hz",
            f_sample,
            format!(
                "2 * plant.f_sw_hz = {} Hz (sampling at the carrier's peak and valley)",
                2.0 * plant_params.f_sw_hz
            ),
        ));
    }
    Ok(Rig {
        design_spec,
        design,
        controller,
        plant: plant_params,
        topology,
    })
}

/// Accepted `plant.co_f` \[F\] (the plant model's range).
pub const CO_RANGE_F: (f64, f64) = (1e-6, 10.0);
/// Accepted `plant.ls_h` \[H\] (the plant model's range).
pub const LS_RANGE_H: (f64, f64) = (1e-5, 1.0);
/// Highest `plant.rs_ohm` \[ohm\] (the plant model's range).
pub const RS_MAX_OHM: f64 = 10.0;
/// Accepted `plant.grid_rms_v` \[V\].
pub const GRID_RMS_RANGE_V: (f64, f64) = (1.0, 1000.0);

/// A controller's refusal under the key of the file it comes from (the
/// controller names its own parameters: `current.ls_h` is `plant.ls_h`).
fn file_key_error(e: ControlError, spec: &DesignSpec, c: &ControllerParams) -> ConfigError {
    let ControlError::OutOfRange { name, value, range } = e;
    let key = match name {
        "dc_bus.kp" | "dc_bus.ti" | "dc_bus.tf" => {
            return ConfigError::DesignGains {
                design: design_inputs(spec),
                name,
                value: value.shown(),
                range,
            };
        }
        "current.ls_h" => "plant.ls_h",
        "current.rs_ohm" => "plant.rs_ohm",
        "current.bandwidth_hz" => "control.current_bandwidth_hz",
        "current.grid_freq_hz" | "pll.grid_freq_hz" | "grid_freq_hz" => "plant.grid_freq_hz",
        "pll.v1_nominal" => "plant.grid_rms_v",
        "f_sample_hz" => "control.f_sample_hz",
        "voltage_divider" | "retune_divider" => "control.voltage_divider",
        "ip_limit_a" => "control.ip_limit_a",
        "q_ref_var" => "control.q_ref_var",
        "vo_ref_v" => "control.vo_ref_v",
        _ => return ConfigError::Control(e),
    };
    let value = if key == "plant.grid_rms_v" {
        value / core::f64::consts::SQRT_2
    } else {
        value
    };
    out_of_range(
        key,
        value,
        format!(
            "{range} (control.f_sample_hz = {}, control.harmonic_resonators of {:?})",
            c.f_sample_hz.shown(),
            c.current.harmonics
        ),
    )
}

/// Validate a parsed file: every table, the daemon's too (`vsc design`,
/// `vsc sim` and `vscd --check-config` refuse the same files), then the
/// scenario.
pub fn validate(raw: RawFile, default_name: &str) -> Result<SimConfig, ConfigError> {
    let file = crate::daemon::validate_daemon(&raw, default_name)?;
    let (protect, supervisor) = (file.protect, file.supervisor);
    let name = file.name;
    let report = file.report;
    let warnings = file.warnings;
    let Rig {
        design_spec,
        design,
        controller,
        mut plant,
        topology,
    } = file.rig;
    let scenario = raw
        .scenario
        .as_ref()
        .map(|s| scenario(s, plant.grid.f_hz, &report, &file.loop_context))
        .transpose()?;
    if let Some(sc) = &scenario {
        plant.fidelity = match sc.model {
            ModelKind::Switched => Fidelity::Switched,
            ModelKind::Averaged => Fidelity::Averaged,
        };
    }
    if let Some(h) = raw.scenario.as_ref().and_then(|s| s.max_substep_s) {
        plant.max_substep_s = within(
            "scenario.max_substep_s",
            h,
            1e-8,
            1.0 / controller.f_sample_hz,
        )?;
        plant.validate()?;
    }
    Ok(SimConfig {
        name,
        design_spec,
        design,
        controller,
        plant,
        scenario,
        topology,
        report,
        warnings,
        protect,
        supervisor,
        loop_context: file.loop_context,
    })
}

fn grid_params(p: &RawPlant) -> Result<GridParams, ConfigError> {
    let mut g = if p.grid_table7 {
        if !p.grid_harmonics.is_empty() {
            return Err(ConfigError::Exclusive {
                keys: "plant.grid_table7, plant.grid_harmonics",
            });
        }
        GridParams::table7()
    } else {
        GridParams::table1()
    };
    // The nominal values of the file win over Table 7's 229.1 V only when the
    // user wrote them; raw defaults are the paper's 230 V / 50 Hz.
    if !p.grid_table7 {
        g.v_rms = within(
            "plant.grid_rms_v",
            p.grid_rms_v,
            GRID_RMS_RANGE_V.0,
            GRID_RMS_RANGE_V.1,
        )?;
    }
    g.f_hz = within("plant.grid_freq_hz", p.grid_freq_hz, 40.0, 70.0)?;
    for (i, h) in p.grid_harmonics.iter().enumerate() {
        if !(2..=50).contains(&h.order) {
            return Err(out_of_range(
                format!("plant.grid_harmonics[{i}].order"),
                h.order,
                "2 ..= 50",
            ));
        }
        let pct = within(
            &format!("plant.grid_harmonics[{i}].percent"),
            h.percent,
            0.0,
            20.0,
        )?;
        let ph = finite(&format!("plant.grid_harmonics[{i}].phase_deg"), h.phase_deg)?;
        g.harmonics
            .push(Harmonic {
                order: h.order,
                percent: pct,
                phase_rad: ph.to_radians(),
            })
            .map_err(|_| {
                out_of_range(
                    "plant.grid_harmonics",
                    p.grid_harmonics.len(),
                    format!("at most {MAX_HARMONICS} entries"),
                )
            })?;
    }
    Ok(g)
}

/// The keys a DC-bus design was made from, with their values, in words:
/// `the improved DC-bus design from control.phase_margin_deg = 89, ...`.
pub(crate) fn design_inputs(spec: &DesignSpec) -> String {
    let scheme = spec.scheme.name();
    let margin = match spec.margin {
        Margin::PhaseMarginDeg(v) => format!("control.phase_margin_deg = {}", v.shown()),
        Margin::Beta(v) => format!("control.beta = {}", v.shown()),
        Margin::Xi(v) => format!("control.xi = {}", v.shown()),
    };
    let bandwidth = match spec.bandwidth {
        Bandwidth::NaturalFreqHz(v) => format!("control.natural_freq_hz = {}", v.shown()),
        Bandwidth::TargetI3Percent(v) => format!("control.target_i3_percent = {}", v.shown()),
        Bandwidth::TargetG2ws(v) => format!("control.target_g2ws = {}", v.shown()),
    };
    let p = &spec.plant;
    format!(
        "the {scheme} DC-bus design from control.scheme = {scheme:?}, {margin}, {bandwidth}, control.vo_ref_v = {}, plant.co_f = {}, plant.grid_rms_v = {}, plant.grid_freq_hz = {}",
        p.vo_ref.shown(),
        p.co.shown(),
        (p.v1_peak / core::f64::consts::SQRT_2).shown(),
        p.grid_freq_hz.shown()
    )
}

/// `control.notch_q`: only with the notch scheme, in the notch's range.
fn notch_q(c: &RawControl) -> Result<f64, ConfigError> {
    match (c.notch_q, c.scheme.as_str()) {
        (None, _) => Ok(vsc_control::notch_design::Q_DEFAULT),
        (Some(q), "notch") => within(
            "control.notch_q",
            q,
            vsc_control::notch::Q_MIN,
            vsc_control::notch::Q_MAX,
        ),
        (Some(q), other) => Err(out_of_range(
            "control.notch_q",
            q,
            format!(
                "no value: the notch's Q applies to control.scheme = \"notch\", not \"{other}\""
            ),
        )),
    }
}

fn design_spec(c: &RawControl, plant: DcBusPlant) -> Result<DesignSpec, ConfigError> {
    let scheme = Scheme::from_name(&c.scheme).ok_or_else(|| {
        out_of_range("control.scheme", format!("\"{}\"", c.scheme), Scheme::NAMES)
    })?;
    let margin = match (c.phase_margin_deg, c.beta, c.xi) {
        (Some(pm), None, None) => Margin::PhaseMarginDeg(pm),
        (None, Some(b), None) => Margin::Beta(b),
        (None, None, Some(x)) => Margin::Xi(x),
        (None, None, None) => Margin::PhaseMarginDeg(45.0),
        _ => {
            return Err(ConfigError::Exclusive {
                keys: "control.phase_margin_deg, control.beta, control.xi",
            });
        }
    };
    let bandwidth = match (c.natural_freq_hz, c.target_i3_percent, c.target_g2ws) {
        (Some(f), None, None) => Bandwidth::NaturalFreqHz(f),
        (None, Some(i3), None) => Bandwidth::TargetI3Percent(i3),
        (None, None, Some(g)) => Bandwidth::TargetG2ws(g),
        // The notch scheme's default: the crossover of least ITAE.
        (None, None, None) if scheme == Scheme::Notch => {
            let pm = match margin {
                Margin::PhaseMarginDeg(pm) => pm,
                Margin::Beta(_) | Margin::Xi(_) => 45.0,
            };
            Bandwidth::NaturalFreqHz(vsc_control::notch_design::best_crossover_hz(
                &plant,
                pm,
                notch_q(c)?,
            )?)
        }
        (None, None, None) => {
            return Err(ConfigError::Missing {
                key: "control.natural_freq_hz",
                hint: "give one of control.natural_freq_hz, control.target_i3_percent, control.target_g2ws",
            });
        }
        _ => {
            return Err(ConfigError::Exclusive {
                keys: "control.natural_freq_hz, control.target_i3_percent, control.target_g2ws",
            });
        }
    };
    Ok(DesignSpec {
        scheme,
        margin,
        bandwidth,
        plant,
    })
}

fn controller_params(
    c: &RawControl,
    p: &RawPlant,
    design: DcBusDesign,
    v1_peak: f64,
) -> Result<ControllerParams, ConfigError> {
    let mut harmonics = [false; 3];
    for (i, &h) in c.harmonic_resonators.iter().enumerate() {
        match h {
            3 => harmonics[0] = true,
            5 => harmonics[1] = true,
            7 => harmonics[2] = true,
            _ => {
                return Err(out_of_range(
                    format!("control.harmonic_resonators[{i}]"),
                    h,
                    "3, 5 or 7",
                ));
            }
        }
    }
    let f_sample = within("control.f_sample_hz", c.f_sample_hz, 1e3, 2e5)?;
    if c.voltage_divider == 0 || c.voltage_divider > 1000 {
        return Err(out_of_range(
            "control.voltage_divider",
            c.voltage_divider,
            "1 ..= 1000",
        ));
    }
    Ok(ControllerParams {
        f_sample_hz: f_sample,
        voltage_divider: c.voltage_divider,
        dc_bus: design,
        vo_ref_v: design.plant.vo_ref,
        q_ref_var: within("control.q_ref_var", c.q_ref_var, -1e5, 1e5)?,
        ip_limit_a: within("control.ip_limit_a", c.ip_limit_a, 0.1, 1e3)?,
        current: CurrentLoopParams {
            ls_h: positive("plant.ls_h", p.ls_h)?,
            rs_ohm: finite("plant.rs_ohm", p.rs_ohm)?,
            bandwidth_hz: current_bandwidth(c, &harmonics, f_sample, design.plant.grid_freq_hz)?,
            grid_freq_hz: design.plant.grid_freq_hz,
            harmonics,
            feedforward: c.feedforward,
        },
        pll: PllParams {
            grid_freq_hz: design.plant.grid_freq_hz,
            v1_nominal: v1_peak,
        },
    })
}

/// `control.current_bandwidth_hz`: at least 10 Hz and twice the highest
/// resonant frequency (the fundamental, or the highest resonator), at most
/// a tenth of the sampling rate (the current controller's own bounds, named
/// with the keys they come from).
fn current_bandwidth(
    c: &RawControl,
    harmonics: &[bool; 3],
    f_sample: f64,
    f_grid: f64,
) -> Result<f64, ConfigError> {
    let order = [7.0, 5.0, 3.0]
        .into_iter()
        .zip([harmonics[2], harmonics[1], harmonics[0]])
        .find(|&(_, on)| on)
        .map_or(1.0, |(h, _)| h);
    let lo = (2.0 * order * f_grid).max(10.0);
    let hi = f_sample / 10.0;
    let v = c.current_bandwidth_hz;
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(out_of_range(
            "control.current_bandwidth_hz",
            v,
            format!(
                "max(10, 2 x {order} x plant.grid_freq_hz) = {} ..= control.f_sample_hz / 10 = {} Hz",
                lo.shown(),
                hi.shown()
            ),
        ))
    }
}

/// The scenario of a file whose design is `report`, run in `ctx`.
fn scenario(
    s: &RawScenario,
    grid_freq: f64,
    report: &DesignReport,
    ctx: &LoopContext,
) -> Result<Scenario, ConfigError> {
    let v1_peak = report.design.plant.v1_peak;
    let model = match s.model.as_str() {
        "switched" => ModelKind::Switched,
        "averaged" => ModelKind::Averaged,
        other => {
            return Err(out_of_range(
                "scenario.model",
                format!("\"{other}\""),
                "\"switched\" or \"averaged\"",
            ));
        }
    };
    let sensing = Sensing::ALL
        .into_iter()
        .find(|k| k.label() == s.sensing)
        .ok_or_else(|| {
            out_of_range(
                "scenario.sensing",
                format!("\"{}\"", s.sensing),
                "\"ideal\" or \"wire\"",
            )
        })?;
    let duration = within("scenario.duration_s", s.duration_s, 1e-3, 3600.0)?;
    let vo_init = match s.vo_init_v {
        Some(v) => within("scenario.vo_init_v", v, 0.0, 1000.0)?,
        None => v1_peak,
    };
    let [a, b] = s.analysis_window_s;
    let cycle = 1.0 / grid_freq;
    if !(a.is_finite() && b.is_finite() && a >= 0.0 && b <= duration && b - a >= cycle - 1e-9) {
        return Err(out_of_range(
            "scenario.analysis_window_s",
            format!("[{a}, {b}]"),
            format!(
                "0 <= start, end <= scenario.duration_s = {duration}, at least one grid cycle ({cycle} s) long"
            ),
        ));
    }
    // Whole cycles: shorten from the start.
    let cycles = ((b - a) / cycle + 1e-9).floor();
    let window = [b - cycles * cycle, b];
    let mut events = Vec::with_capacity(s.events.len());
    let mut last = 0.0;
    for (i, e) in s.events.iter().enumerate() {
        let t = within(&format!("scenario.events[{i}].t_s"), e.t_s, 0.0, duration)?;
        if t < last {
            return Err(out_of_range(
                format!("scenario.events[{i}].t_s"),
                t,
                format!(">= the previous event's time {last} (events in time order)"),
            ));
        }
        last = t;
        events.push(Event {
            t_s: t,
            action: action(i, e, report, ctx)?,
        });
    }
    Ok(Scenario {
        model,
        duration_s: duration,
        vo_init_v: vo_init,
        analysis_window_s: window,
        events,
        sensing,
    })
}

fn action(
    i: usize,
    e: &RawEvent,
    report: &DesignReport,
    ctx: &LoopContext,
) -> Result<Action, ConfigError> {
    let key = format!("scenario.events[{i}].value");
    let need = |lo: f64, hi: f64| -> Result<f64, ConfigError> {
        match e.value {
            Some(v) => within(&key, v, lo, hi),
            None => Err(out_of_range(&key, "(missing)", format!("{lo} ..= {hi}"))),
        }
    };
    Ok(match e.action.as_str() {
        "load_resistor" => Action::LoadResistor(need(1.0, 1e7)?),
        "load_power" => Action::LoadPower(need(-1e5, 1e5)?),
        "load_open" => Action::LoadOpen,
        "grid_scale" => Action::GridScale(need(0.0, 2.0)?),
        "grid_freq_hz" => Action::GridFreqHz(need(40.0, 70.0)?),
        "q_ref_var" => Action::QRefVar(need(-1e5, 1e5)?),
        "vo_ref_v" => {
            let v = need(0.0, 1000.0)?;
            let redesign = report.retuned(&report.retune_at(v), ctx).map_err(|reason| {
                out_of_range(
                    &key,
                    v,
                    format!(
                        "a Vo_ref whose redesign (as a remote set of vo_ref_v makes it) is feasible and rides a full-load step: {reason}"
                    ),
                )
            })?;
            Action::VoRefV(v, redesign.design)
        }
        other => {
            return Err(out_of_range(
                format!("scenario.events[{i}].action"),
                format!("\"{other}\""),
                "load_resistor, load_power, load_open, grid_scale, grid_freq_hz, q_ref_var, vo_ref_v",
            ));
        }
    })
}
