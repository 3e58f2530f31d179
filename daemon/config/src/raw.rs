//! The TOML file as written: one struct per table, unknown keys refused.
//!
//! Nothing here is checked beyond its TOML type; [`crate::validate`] does the
//! range checks. Defaults are the paper's Table 1 and section 7 values, so a
//! file only states what differs from the paper's rig.

use serde::Deserialize;

/// A whole configuration file: `[plant]`, `[control]` and optionally
/// `[scenario]` (for `vsc sim`) and the daemon's `[daemon]`, `[rt]`, `[bus]`
/// (for `vscd`; programs that do not use a table ignore it).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RawFile {
    /// Free-text name of the configuration (shown in reports).
    #[serde(default)]
    pub name: Option<String>,
    /// The power stage (Table 1).
    #[serde(default)]
    pub plant: RawPlant,
    /// The controllers.
    #[serde(default)]
    pub control: RawControl,
    /// The simulated sequence, for `vsc sim`.
    #[serde(default)]
    pub scenario: Option<RawScenario>,
    /// The daemon's run (`vscd`).
    #[serde(default)]
    pub daemon: Option<RawDaemon>,
    /// The daemon's real-time thread (`vscd`).
    #[serde(default)]
    pub rt: Option<RawRt>,
    /// The daemon's CAN bus (`vscd`).
    #[serde(default)]
    pub bus: Option<RawBus>,
    /// `[supervisor]` (daemon only).
    #[serde(default)]
    pub supervisor: Option<RawSupervisor>,
    /// `[protect]` (daemon only).
    #[serde(default)]
    pub protect: Option<RawProtect>,
    /// `[telemetry]` (daemon only): zenoh publishing.
    #[serde(default)]
    pub telemetry: Option<RawTelemetry>,
    /// `[remote]` (daemon only): what remote `params` set commands may do.
    #[serde(default)]
    pub remote: Option<RawRemote>,
    /// `[record]` (daemon only): MCAP recording.
    #[serde(default)]
    pub record: Option<RawRecord>,
}

/// `[telemetry]`: the daemon's zenoh session and what it publishes.
/// Absent keys take the loopback defaults (see `config/README.md`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTelemetry {
    /// Publish at all (default true).
    pub enabled: Option<bool>,
    /// A failure to open the zenoh session stops the daemon (default false:
    /// the daemon runs on without telemetry and says so).
    pub required: Option<bool>,
    /// zenoh mode: "peer" (default), "client" or "router".
    pub mode: Option<String>,
    /// Endpoints to listen on (default \["tcp/127.0.0.1:7447"\]; none when
    /// `zenoh_config` is given: the file's own then apply).
    pub listen: Option<Vec<String>>,
    /// Endpoints to connect to (default none).
    pub connect: Option<Vec<String>>,
    /// A zenoh JSON5 configuration file loaded first (access control, TLS).
    pub zenoh_config: Option<String>,
    /// Endpoints other than loopback are accepted (default false).
    pub allow_non_loopback: Option<bool>,
    /// Samples per `telemetry/samples` message (default 100).
    pub batch_samples: Option<u32>,
    /// Rate of `telemetry/state` \[Hz\] (default 10).
    pub state_hz: Option<f64>,
    /// Rate of `deadline` \[Hz\] (default 2).
    pub deadline_hz: Option<f64>,
}

/// `[remote]`: bounds of the remote `params` set commands.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRemote {
    /// Remote set commands are accepted (default false: get only).
    pub allow_set: Option<bool>,
    /// Lowest settable Vo_ref \[V\] (default 0.9 x control.vo_ref_v).
    pub vo_ref_min_v: Option<f64>,
    /// Highest settable Vo_ref \[V\] (default 1.1 x control.vo_ref_v).
    pub vo_ref_max_v: Option<f64>,
    /// Largest settable |Q_ref| \[var\] (default 2000).
    pub q_ref_max_var: Option<f64>,
    /// Lowest settable %I3 target (default 0.5).
    pub target_i3_min_percent: Option<f64>,
    /// Highest settable %I3 target (default 5).
    pub target_i3_max_percent: Option<f64>,
    /// Lowest settable phase margin \[deg\] (default 30).
    pub phase_margin_min_deg: Option<f64>,
    /// Highest settable phase margin \[deg\] (default 75).
    pub phase_margin_max_deg: Option<f64>,
    /// The scheme may be switched remotely (default true).
    pub allow_scheme_change: Option<bool>,
}

/// `[record]`: MCAP recording of a run.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRecord {
    /// Record (default false; `vscd --mcap DIR` turns it on).
    pub enabled: Option<bool>,
    /// Output folder (default "runs").
    pub dir: Option<String>,
    /// Start a new file at this size \[MB\] (default 256).
    pub max_file_mb: Option<f64>,
    /// Start a new file at this age \[s\] (default 600).
    pub max_file_s: Option<f64>,
    /// Chunk compression: "zstd" (default), "lz4" or "none".
    pub compression: Option<String>,
    /// Longest time between flushes \[s\] (default 1).
    pub flush_s: Option<f64>,
    /// A recording failure fails the run (exit 5; default true).
    pub required: Option<bool>,
}

/// `[daemon]`: identity, run length and the `--emulate` sequence of `vscd`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDaemon {
    /// Rig identifier shown in the status line and the summary.
    #[serde(default = "d_rig_id")]
    pub rig_id: String,
    /// Run length \[s\]; 0 = until SIGINT/SIGTERM on a rig, the end of the
    /// sequence under `--emulate`.
    #[serde(default)]
    pub duration_s: f64,
    /// Initial DC-bus voltage of the emulated stage \[V\]; default the grid peak.
    pub vo_init_v: Option<f64>,
    /// Load the `--emulate` sequence connects \[ohm\] (960 W at 400 V).
    #[serde(default = "d_load_ohm")]
    pub load_ohm: f64,
    /// When the `--emulate` sequence connects the load \[s\].
    #[serde(default = "d_connect_s")]
    pub connect_s: f64,
    /// When the `--emulate` sequence disconnects the load \[s\].
    #[serde(default = "d_disconnect_s")]
    pub disconnect_s: f64,
    /// Rate of the live status line on stderr \[Hz\] (0 = off).
    #[serde(default = "d_status_hz")]
    pub status_hz: f64,
}

impl Default for RawDaemon {
    fn default() -> Self {
        Self {
            rig_id: d_rig_id(),
            duration_s: 0.0,
            vo_init_v: None,
            load_ohm: d_load_ohm(),
            connect_s: d_connect_s(),
            disconnect_s: d_disconnect_s(),
            status_hz: d_status_hz(),
        }
    }
}

/// `[rt]`: the real-time thread of `vscd`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRt {
    /// SCHED_FIFO priority 1..=99; 0 = stay on the normal scheduler.
    #[serde(default = "d_priority")]
    pub priority: u32,
    /// CPU to pin the RT thread to; absent = no pinning.
    pub cpu: Option<u32>,
    /// Lock all current and future pages in memory (mlockall).
    #[serde(default = "d_true")]
    pub mlockall: bool,
    /// "timer" (the daemon ticks on its own clock) or "sample" (each Samples
    /// frame triggers a tick).
    #[serde(default = "d_timing")]
    pub timing: String,
    /// Consecutive overrunning ticks that make a deadline fault (0 = never).
    #[serde(default = "d_overrun_limit")]
    pub overrun_limit: u32,
    /// Hold 0 in /dev/cpu_dma_latency while running (as cyclictest does):
    /// idle CPUs stay out of deep idle states.
    #[serde(default = "d_true")]
    pub cpu_dma_latency_zero: bool,
}

impl Default for RawRt {
    fn default() -> Self {
        Self {
            priority: d_priority(),
            cpu: None,
            mlockall: true,
            timing: d_timing(),
            overrun_limit: d_overrun_limit(),
            cpu_dma_latency_zero: true,
        }
    }
}

/// `[bus]`: the CAN bus of `vscd`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBus {
    /// SocketCAN interface name.
    #[serde(default = "d_interface")]
    pub interface: String,
    /// CAN id base (message ids are base + offset).
    #[serde(default = "d_base_id")]
    pub base_id: u32,
    /// Nominal bit rate \[bit/s\]; 0 = virtual (vcan, unlimited).
    #[serde(default)]
    pub bitrate: u32,
    /// CAN FD data-phase bit rate \[bit/s\]; 0 = classic CAN.
    #[serde(default)]
    pub fd_data_bitrate: u32,
    /// Ceiling of the planned bus load (0, 1].
    #[serde(default = "d_max_bus_load")]
    pub max_bus_load: f64,
    /// Socket receive buffer \[bytes\].
    #[serde(default = "d_rx_buffer_bytes")]
    pub rx_buffer_bytes: u32,
    /// Sampling periods without a fresh Samples frame before a CAN timeout.
    #[serde(default = "d_can_timeout_periods")]
    pub can_timeout_periods: u32,
}

impl Default for RawBus {
    fn default() -> Self {
        Self {
            interface: d_interface(),
            base_id: d_base_id(),
            bitrate: 0,
            fd_data_bitrate: 0,
            max_bus_load: d_max_bus_load(),
            rx_buffer_bytes: d_rx_buffer_bytes(),
            can_timeout_periods: d_can_timeout_periods(),
        }
    }
}

/// `[supervisor]`: start-up, ramp, safe state and restart policy of `vscd`.
/// Absent keys take defaults derived from the rig (see `config/README.md`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSupervisor {
    /// Bus voltage above which WaitGrid may go on to Ramp \[V\]; default
    /// 0.9 x the grid peak.
    pub precharge_v: Option<f64>,
    /// Rate of the Vo_ref ramp from the rectified peak to its setpoint \[V/s\].
    pub ramp_v_per_s: Option<f64>,
    /// How long PWM-off Duty frames are sent every period after a trip and
    /// on shutdown \[s\].
    pub safe_hold_s: Option<f64>,
    /// Automatic restarts after a bus-off (0 = latch like every other fault).
    pub bus_off_restarts: Option<u32>,
    /// Healthy bus time before an automatic bus-off restart \[s\].
    pub restart_delay_s: Option<f64>,
}

/// `[protect]`: trip thresholds of `vscd`'s protections. Absent keys take
/// defaults derived from the rig (see `config/README.md`).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawProtect {
    /// DC overvoltage trip \[V\]; default 1.2 x Vo_ref.
    pub vo_max_v: Option<f64>,
    /// DC undervoltage trip in Ramp and Run \[V\]; default 0.8 x the grid peak.
    pub vo_min_v: Option<f64>,
    /// Overcurrent trip on |i_s| \[A\], acting on the same tick.
    pub i_max_a: Option<f64>,
    /// Lowest grid amplitude (PLL V1) \[per unit of the nominal peak\].
    pub grid_v_min_pu: Option<f64>,
    /// Highest grid amplitude \[per unit\].
    pub grid_v_max_pu: Option<f64>,
    /// Lowest grid frequency (PLL) \[Hz\].
    pub grid_f_min_hz: Option<f64>,
    /// Highest grid frequency \[Hz\].
    pub grid_f_max_hz: Option<f64>,
    /// Time the grid may stay out of range before a grid trip \[s\].
    pub ride_through_s: Option<f64>,
    /// Time the PLL may stay unlocked in Ramp or Run before a trip \[s\].
    pub pll_unlock_s: Option<f64>,
    /// E2E errors (CRC, repeated, sequence) allowed per window.
    pub e2e_max_errors: Option<u32>,
    /// Length of the E2E error window \[sampling periods\].
    pub e2e_window_periods: Option<u32>,
    /// A measurement frozen (bit-identical) this long while it must move
    /// is a sensor fault \[s\]; 0 = off.
    pub stuck_s: Option<f64>,
    /// The same for i_s, which moves faster \[s\]; 0 = off.
    pub stuck_current_s: Option<f64>,
}

/// `[plant]`: the converter and the grid.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    /// Nominal RMS grid voltage \[V\].
    #[serde(default = "d_grid_rms_v")]
    pub grid_rms_v: f64,
    /// Nominal grid frequency \[Hz\].
    #[serde(default = "d_grid_freq_hz")]
    pub grid_freq_hz: f64,
    /// Background harmonics of the grid voltage.
    #[serde(default)]
    pub grid_harmonics: Vec<RawHarmonic>,
    /// Use the paper's Table 7 background harmonics (0.3 % 3rd, 1.6 % 5th, 0.1 % 7th, 0.3 % 9th).
    #[serde(default)]
    pub grid_table7: bool,
    /// Line reactor Ls \[H\].
    #[serde(default = "d_ls_h")]
    pub ls_h: f64,
    /// Line reactor winding resistance Rs \[ohm\].
    #[serde(default = "d_rs_ohm")]
    pub rs_ohm: f64,
    /// DC-bus capacitance Co \[F\].
    #[serde(default = "d_co_f")]
    pub co_f: f64,
    /// PWM switching (carrier) frequency \[Hz\].
    #[serde(default = "d_f_sw_hz")]
    pub f_sw_hz: f64,
}

impl Default for RawPlant {
    fn default() -> Self {
        Self {
            grid_rms_v: d_grid_rms_v(),
            grid_freq_hz: d_grid_freq_hz(),
            grid_harmonics: Vec::new(),
            grid_table7: false,
            ls_h: d_ls_h(),
            rs_ohm: d_rs_ohm(),
            co_f: d_co_f(),
            f_sw_hz: d_f_sw_hz(),
        }
    }
}

/// One background harmonic of the grid voltage.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawHarmonic {
    /// Harmonic order (2..=50).
    pub order: u32,
    /// Amplitude in percent of the fundamental.
    pub percent: f64,
    /// Phase relative to the fundamental \[deg\].
    #[serde(default)]
    pub phase_deg: f64,
}

/// `[control]`: the DC-bus loop, the current loop and the rates.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawControl {
    /// "conventional", "improved" or "notch".
    #[serde(default = "d_scheme")]
    pub scheme: String,
    /// DC-bus reference Vo_ref \[V\].
    #[serde(default = "d_vo_ref_v")]
    pub vo_ref_v: f64,
    /// Phase margin \[deg\] (gives beta or xi). Exclusive with `beta` and `xi`.
    pub phase_margin_deg: Option<f64>,
    /// beta of the extended SO (improved scheme only).
    pub beta: Option<f64>,
    /// Damping ratio xi (conventional scheme only).
    pub xi: Option<f64>,
    /// Natural frequency omega_n / 2 pi \[Hz\]. Exclusive with the targets.
    pub natural_freq_hz: Option<f64>,
    /// Target third harmonic of the line current \[%\] (eq. 19).
    pub target_i3_percent: Option<f64>,
    /// Target |G_vl(j 2 omega_s)|.
    pub target_g2ws: Option<f64>,
    /// Quality factor of the notch at twice the grid frequency (notch
    /// scheme only; default `vsc_control::notch_design::Q_DEFAULT`).
    pub notch_q: Option<f64>,
    /// Reactive power setpoint \[var\] (i_q,ref = 2 Q_ref / V1).
    #[serde(default)]
    pub q_ref_var: f64,
    /// Limit of |i_p,ref| \[A\].
    #[serde(default = "d_ip_limit_a")]
    pub ip_limit_a: f64,
    /// Sampling and current-loop rate \[Hz\].
    #[serde(default = "d_f_sample_hz")]
    pub f_sample_hz: f64,
    /// DC-bus loop runs every Nth sample.
    #[serde(default = "d_voltage_divider")]
    pub voltage_divider: u32,
    /// Current-loop bandwidth \[Hz\].
    #[serde(default = "d_current_bandwidth_hz")]
    pub current_bandwidth_hz: f64,
    /// Extra resonators of the current loop: a subset of \[3, 5, 7\].
    #[serde(default)]
    pub harmonic_resonators: Vec<u32>,
    /// Grid-voltage feedforward in the current loop.
    #[serde(default = "d_true")]
    pub feedforward: bool,
    /// Where the loops run: "full" (every loop in the daemon, Samples/Duty
    /// every sampling period) or "split" (PLL and current loop on the
    /// stage, the DC-bus loop in the daemon at the voltage-loop rate).
    #[serde(default = "d_topology")]
    pub topology: String,
}

impl Default for RawControl {
    fn default() -> Self {
        Self {
            scheme: d_scheme(),
            vo_ref_v: d_vo_ref_v(),
            phase_margin_deg: None,
            beta: None,
            xi: None,
            natural_freq_hz: None,
            target_i3_percent: None,
            target_g2ws: None,
            notch_q: None,
            q_ref_var: 0.0,
            ip_limit_a: d_ip_limit_a(),
            f_sample_hz: d_f_sample_hz(),
            voltage_divider: d_voltage_divider(),
            current_bandwidth_hz: d_current_bandwidth_hz(),
            harmonic_resonators: Vec::new(),
            feedforward: true,
            topology: d_topology(),
        }
    }
}

/// `[scenario]`: the simulated sequence.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    /// "switched" or "averaged".
    #[serde(default = "d_model")]
    pub model: String,
    /// Simulated time \[s\].
    pub duration_s: f64,
    /// Initial DC-bus voltage \[V\]; default the grid peak.
    pub vo_init_v: Option<f64>,
    /// Steady-state window \[start, end\] \[s\] for harmonics, mean i_p,ref and ripple.
    pub analysis_window_s: [f64; 2],
    /// Maximum integration substep of the plant \[s\].
    pub max_substep_s: Option<f64>,
    /// "ideal" (the controller sees the plant's samples as computed) or
    /// "wire" (as the CAN frames carry them, quantised).
    #[serde(default = "d_sensing")]
    pub sensing: String,
    /// Timed events.
    #[serde(default)]
    pub events: Vec<RawEvent>,
}

/// One timed event of a scenario.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEvent {
    /// Time \[s\].
    pub t_s: f64,
    /// What happens: load_resistor (value = ohm), load_power (W), load_open,
    /// grid_scale (fraction of nominal amplitude), grid_freq_hz (Hz),
    /// q_ref_var (var), vo_ref_v (V).
    pub action: String,
    /// The action's value (unused by load_open).
    #[serde(default)]
    pub value: Option<f64>,
}

fn d_grid_rms_v() -> f64 {
    230.0
}
fn d_grid_freq_hz() -> f64 {
    50.0
}
fn d_ls_h() -> f64 {
    8.2e-3
}
fn d_rs_ohm() -> f64 {
    0.68
}
fn d_co_f() -> f64 {
    1.1e-3
}
fn d_f_sw_hz() -> f64 {
    10_000.0
}
fn d_topology() -> String {
    "full".into()
}

fn d_scheme() -> String {
    "improved".into()
}
fn d_vo_ref_v() -> f64 {
    400.0
}
fn d_ip_limit_a() -> f64 {
    12.0
}
fn d_f_sample_hz() -> f64 {
    20_000.0
}
fn d_voltage_divider() -> u32 {
    5
}
fn d_current_bandwidth_hz() -> f64 {
    1000.0
}
fn d_true() -> bool {
    true
}
fn d_sensing() -> String {
    "ideal".into()
}

fn d_model() -> String {
    "switched".into()
}
fn d_rig_id() -> String {
    "vsc-hil".into()
}
fn d_load_ohm() -> f64 {
    400.0 * 400.0 / 960.0
}
fn d_connect_s() -> f64 {
    0.8
}
fn d_disconnect_s() -> f64 {
    1.6
}
fn d_status_hz() -> f64 {
    4.0
}
fn d_priority() -> u32 {
    80
}
fn d_timing() -> String {
    "sample".into()
}
fn d_overrun_limit() -> u32 {
    100
}
fn d_interface() -> String {
    "vcan0".into()
}
fn d_base_id() -> u32 {
    0x100
}
fn d_max_bus_load() -> f64 {
    0.8
}
fn d_rx_buffer_bytes() -> u32 {
    1 << 20
}
fn d_can_timeout_periods() -> u32 {
    200
}
