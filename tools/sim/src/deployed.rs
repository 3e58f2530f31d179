//! The control side of one simulated sampling period as a rig runs it: the
//! daemon's [`Tick`] (controller, supervisor with its WaitGrid / Ramp / Run
//! start-up and the protections, parameter sets at voltage-loop
//! boundaries), and in the split topology the stage firmware
//! ([`vsc_stage::Stage`]) for the current loop and the PLL.
//!
//! What crosses the bus crosses it here too, in the same order as in
//! `vscd --emulate --lockstep`:
//! - full topology: the stage's `Samples` (with the PWM state of the
//!   period being applied) in, the `Duty` out. With
//!   [`Sensing::Wire`] both go through the CAN codec (`vsc_proto::encode`
//!   then `decode`, the wire's quantisation); with [`Sensing::Ideal`] the
//!   tick sees the plant's samples as computed and the bridge gets the
//!   modulation as computed (the paper's simulation).
//! - split topology: the stage's `StageReport` frame every
//!   `voltage_divider` periods in, the `Reference` frame out (the stage
//!   speaks frames, so this path is the wire's whatever `sensing` says).
//!
//! No plant here: [`crate::runner`] samples and steps it.

use vsc_config::{Sensing, SimConfig, Topology};
use vsc_control::{DcBusDesign, Duty, Samples};
use vsc_proto::{
    CanBase, Counter, DaemonState, Encode, Faults, Message, Reference, StageReport, TickRecord,
    decode, encode,
};
use vsc_stage::{Stage, StageParams};
use vsc_tick::supervisor::{Command, ParamUpdate, Transition};
use vsc_tick::tick::{Answer, Input, Tick};

use crate::runner::SimError;

/// The stage's reference watchdog in the simulation \[s\] (every report is
/// answered; as `vscd --emulate --lockstep` stretches it).
const REF_TIMEOUT_S: f64 = 2.0;

/// What one period of the control side produced.
#[derive(Clone, Copy, Debug)]
pub struct PeriodOut {
    /// The duty for the next period (as the bridge gets it).
    pub duty: Duty,
    /// The samples the control saw (full topology with wire sensing: as
    /// decoded from the frame; else the plant's).
    pub seen: Samples,
    /// i_p,ref and i_q,ref in force \[A\].
    pub refs: [f64; 2],
    /// The tick's record when the daemon's tick ran this period (every
    /// period in full, on report periods in split).
    pub record: Option<TickRecord>,
    /// The supervisor's transition in this period, if any.
    pub transition: Option<Transition>,
}

/// The stage-side state of the topology.
enum Side {
    /// Every loop in the tick; the frames' alive counters.
    Full { samples: Counter, duty: Counter },
    /// The stage firmware; the Reference stream's alive counter.
    Split {
        stage: Box<Stage>,
        reference: Counter,
    },
}

/// The daemon's tick and the stage, without a bus.
pub struct Deployed {
    tick: Tick,
    side: Side,
    sensing: Sensing,
    base: CanBase,
    /// The set values a scenario's `vo_ref_v` / `q_ref_var` events change
    /// (a parameter set carries both, as a remote set does).
    set: ParamUpdate,
    /// A set waiting for the next voltage-loop boundary.
    pending: Option<ParamUpdate>,
}

impl Deployed {
    /// The tick of `cfg` (its controller, topology and the daemon's limits
    /// from `[protect]` and `[supervisor]`).
    pub fn new(cfg: &SimConfig) -> Result<Deployed, SimError> {
        let tick = cfg.tick()?;
        let base = CanBase::DEFAULT;
        let side = match cfg.topology {
            Topology::Full => Side::Full {
                samples: Counter::ZERO,
                duty: Counter::ZERO,
            },
            Topology::Split => {
                let mut p =
                    StageParams::new(cfg.controller.inner(), cfg.controller.voltage_divider)
                        .with_ref_timeout_s(REF_TIMEOUT_S)
                        .map_err(SimError::Stage)?;
                p.i_trip_a = cfg.protect.i_max_a;
                p.base = base;
                Side::Split {
                    stage: Box::new(Stage::new(&p).map_err(SimError::Stage)?),
                    reference: Counter::ZERO,
                }
            }
        };
        Ok(Deployed {
            tick,
            side,
            sensing: cfg.scenario.as_ref().map_or(Sensing::Ideal, |s| s.sensing),
            base,
            set: ParamUpdate {
                vo_ref_v: cfg.controller.vo_ref_v,
                q_ref_var: cfg.controller.q_ref_var,
                design: None,
            },
            pending: None,
        })
    }

    /// A scenario's `vo_ref_v` event: a parameter set with Q_ref
    /// unchanged and the design made for `v` (the validation made it as a
    /// remote set does, [`vsc_control::report::DesignReport::retuned`]),
    /// acting at the next voltage-loop boundary (through the supervisor:
    /// Vo_ref slews at `supervisor.ramp_v_per_s`).
    pub fn set_vo_ref_v(&mut self, v: f64, design: DcBusDesign) {
        self.set.vo_ref_v = v;
        self.pending = Some(ParamUpdate {
            design: Some(design),
            ..self.set
        });
    }

    /// A scenario's `q_ref_var` event, as [`Self::set_vo_ref_v`] (a
    /// design still pending from one stays pending).
    pub fn set_q_ref_var(&mut self, q: f64) {
        self.set.q_ref_var = q;
        self.pending = Some(ParamUpdate {
            design: self.pending.and_then(|p| p.design),
            ..self.set
        });
    }

    /// The current loop's line-current reference after the last period
    /// \[A\] (the controller's, or in split the stage's).
    pub fn is_ref(&self) -> f64 {
        match &self.side {
            Side::Full { .. } => self.tick.controller().internals().is_ref,
            Side::Split { stage, .. } => stage.inner().is_ref(),
        }
    }

    /// The DC-bus reference in use \[V\].
    pub fn vo_ref(&self) -> f64 {
        self.tick.vo_ref()
    }

    /// The supervisor's state.
    pub fn state(&self) -> DaemonState {
        self.tick.state()
    }

    /// The latched faults.
    pub fn latched(&self) -> Faults {
        self.tick.latched()
    }

    /// One period on the plant's samples `s`, with `pwm_active` the PWM
    /// state of the duty the bridge applies over it.
    #[inline]
    pub fn period(&mut self, s: &Samples, pwm_active: bool) -> PeriodOut {
        let (sensing, base) = (self.sensing, self.base);
        // A pending set acts at the voltage-loop boundary, as the RT loop's
        // commands do.
        let command = |tick: &mut Tick, pending: &mut Option<ParamUpdate>| {
            if tick.at_voltage_boundary() {
                pending.take().and_then(|u| tick.command(Command::Apply(u)))
            } else {
                None
            }
        };
        match &mut self.side {
            Side::Full { samples, duty } => {
                let msg = s.to_wire(pwm_active, false);
                let seen = match sensing {
                    Sensing::Ideal => msg,
                    Sensing::Wire => match over_the_wire(&msg, *samples, base) {
                        Message::Samples(m) => m,
                        _ => unreachable!("a Samples frame decodes as Samples"),
                    },
                };
                let answering = *samples;
                *samples = samples.next();
                let t0 = command(&mut self.tick, &mut self.pending);
                let step = self.tick.step(&Input::Samples(seen), 0);
                let Answer::Duty(d) = step.answer else {
                    unreachable!("the full topology answers a Duty")
                };
                let d = match sensing {
                    Sensing::Ideal => d,
                    Sensing::Wire => match over_the_wire(&d.to_wire(answering), *duty, base) {
                        Message::Duty(w) => Duty::from(&w),
                        _ => unreachable!("a Duty frame decodes as Duty"),
                    },
                };
                *duty = duty.next();
                PeriodOut {
                    duty: d,
                    seen: Samples::from(&seen),
                    refs: [step.record.ip_ref, step.record.iq_ref],
                    record: Some(step.record),
                    transition: step.transition.or(t0),
                }
            }
            Side::Split { stage, reference } => {
                let out = stage.tick(s);
                let mut record = None;
                let mut transition = None;
                if let Some(frame) = out.report {
                    let r: StageReport = match decode(&frame, base) {
                        Ok(Message::StageReport(r)) => r,
                        _ => unreachable!("the stage's own report decodes"),
                    };
                    let t0 = command(&mut self.tick, &mut self.pending);
                    let step = self.tick.step(&Input::Report(r), 0);
                    let Answer::Reference {
                        ip_ref,
                        iq_ref,
                        enable,
                    } = step.answer
                    else {
                        unreachable!("the split topology answers a Reference")
                    };
                    let msg = Reference {
                        report_counter: Counter::new(frame.counter()).unwrap_or(Counter::ZERO),
                        ip_ref,
                        iq_ref,
                        enable,
                    };
                    stage.on_frame(&encode(&msg, *reference, base).frame);
                    *reference = reference.next();
                    record = Some(step.record);
                    transition = step.transition.or(t0);
                }
                let refs = stage.refs();
                PeriodOut {
                    duty: out.duty,
                    seen: *s,
                    refs: [refs.ip_ref, refs.iq_ref],
                    record,
                    transition,
                }
            }
        }
    }
}

/// `msg` as the other end of the bus decodes it (the codec's quantisation).
fn over_the_wire(msg: &impl Encode, counter: Counter, base: CanBase) -> Message {
    decode(&encode(msg, counter, base).frame, base)
        .unwrap_or_else(|e| unreachable!("the codec's own frame decodes: {e:?}"))
}
