//! The one conversion between the wire's messages (`vsc-proto`) and the
//! control code's types: the measurements a `Samples` frame carries
//! ([`Samples`]), and the modulation a `Duty` frame carries ([`Duty`]; a
//! frame with PWM disabled carries no modulation, whatever its field says).
//! The daemon's tick, the emulated stage and the test peers convert here,
//! nowhere else.

use vsc_proto::Counter;

use crate::{Duty, Samples};

impl From<&vsc_proto::Samples> for Samples {
    fn from(s: &vsc_proto::Samples) -> Self {
        Samples {
            v_s: s.v_s,
            i_s: s.i_s,
            v_o: s.v_o,
        }
    }
}

impl Samples {
    /// The `Samples` message of these measurements, with the stage's flags.
    pub fn to_wire(self, pwm_active: bool, stage_fault: bool) -> vsc_proto::Samples {
        vsc_proto::Samples {
            v_s: self.v_s,
            i_s: self.i_s,
            v_o: self.v_o,
            pwm_active,
            stage_fault,
        }
    }
}

impl From<&vsc_proto::Duty> for Duty {
    /// What the bridge applies: the modulation only with PWM enabled.
    fn from(d: &vsc_proto::Duty) -> Self {
        Duty {
            m: if d.pwm_enable { d.modulation } else { 0.0 },
            enable: d.pwm_enable,
        }
    }
}

impl Duty {
    /// The `Duty` message answering the `Samples` frame with alive counter
    /// `answering`.
    pub fn to_wire(self, answering: Counter) -> vsc_proto::Duty {
        vsc_proto::Duty {
            modulation: self.m,
            pwm_enable: self.enable,
            sample_counter: answering,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_disabled_duty_carries_no_modulation_and_round_trips_otherwise() {
        let c = Counter::new(7).expect("in range");
        let on = Duty {
            m: 0.42,
            enable: true,
        };
        let w = on.to_wire(c);
        assert_eq!(
            (w.modulation, w.pwm_enable, w.sample_counter),
            (0.42, true, c)
        );
        assert_eq!(Duty::from(&w), on);
        let off = vsc_proto::Duty {
            modulation: 0.3,
            pwm_enable: false,
            sample_counter: c,
        };
        assert_eq!(Duty::from(&off), Duty::OFF);
    }

    #[test]
    fn samples_keep_their_measurements_and_take_the_flags() {
        let s = Samples {
            v_s: 325.0,
            i_s: -4.5,
            v_o: 400.0,
        };
        let w = s.to_wire(true, false);
        assert!(w.pwm_active && !w.stage_fault);
        assert_eq!(Samples::from(&w), s);
    }
}
