//! Waiting for the controller's answer and the PWM watchdog (lockstep: a
//! clock of its own that only runs while answers are missing; realtime:
//! the `Duty` receiver's timeout), see the crate documentation.

use super::*;

impl Emulator {
    /// A receive result: a bus-off report is counted, not fatal (the
    /// controller restarts by itself, `restart-ms`; a real stage would gate
    /// its PWM through its watchdog meanwhile, which this one does as soon as
    /// Duty frames stop).
    pub(crate) fn rx(
        &mut self,
        r: Result<Option<RxFrame>, BusError>,
    ) -> Result<Option<RxFrame>, EmuError> {
        match r {
            Err(BusError::BusOff) => {
                self.stats.bus_off_seen += 1;
                Ok(None)
            }
            r => Ok(r?),
        }
    }

    /// Receives (handling every frame) until the period is answered, a stop
    /// is asked for, or the answer wait ends: false only in the last case.
    pub(crate) fn await_answer<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
    ) -> Result<bool, EmuError> {
        let deadline = monotonic_ns().saturating_add(self.answer_wait_ns);
        loop {
            let now = monotonic_ns();
            if now >= deadline {
                break;
            }
            let slice_end = deadline.min(now.saturating_add(STOP_POLL_NS));
            match self.rx(bus.recv_until(slice_end))? {
                Some(rx) => {
                    self.handle(&rx);
                    if self.answered || self.stop_requested {
                        return Ok(true);
                    }
                }
                None if stop.load(Ordering::Relaxed) => return Ok(true),
                None => {}
            }
        }
        Ok(false)
    }

    pub(crate) fn wait_answer<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
    ) -> Result<(), EmuError> {
        if self.await_answer(bus, stop)? {
            return Ok(());
        }
        self.unanswered(self.ts_ns.max(self.answer_wait_ns));
        Ok(())
    }

    /// Lockstep, `Samples` withheld: no answer can come; poll once for
    /// commands and end the period.
    pub(crate) fn skip_answer<B: Bus>(&mut self, bus: &mut B) -> Result<(), EmuError> {
        while let Some(rx) = self.rx(bus.try_recv())? {
            self.handle(&rx);
            if self.stop_requested {
                break;
            }
        }
        self.unanswered(self.ts_ns);
        Ok(())
    }

    /// Lockstep: a period ended without a valid answer; `ns` on the
    /// watchdog's clock (see the crate documentation).
    pub(crate) fn unanswered(&mut self, ns: u64) {
        self.stats.unanswered_periods += 1;
        self.unanswered_ns = self.unanswered_ns.saturating_add(ns);
        if self.unanswered_ns >= self.pwm_timeout_ns {
            // The E2E receiver's timer on the same clock: expired now.
            let t = monotonic_ns().max(
                self.duty_rx
                    .last_fresh_ns()
                    .saturating_add(self.pwm_timeout_ns)
                    .saturating_add(1),
            );
            self.duty_rx.check_timeout(t);
            self.watchdog_fired();
        }
    }

    /// Realtime: the duty for the period starting now.
    pub(crate) fn choose_realtime_duty(&mut self, now: u64) {
        let before = self.duty_rx.counters().timeouts;
        self.duty_rx.check_timeout(now);
        if self.duty_rx.counters().timeouts != before {
            self.watchdog_fired();
        }
        self.pending = match self.newest {
            Some(d) if !self.latched_off && !self.tripped => PlantDuty::from(&d),
            _ => PWM_OFF,
        };
    }

    pub(crate) fn watchdog_fired(&mut self) {
        if self.pending.enable && !self.latched_off {
            self.stats.pwm_timeouts += 1;
        }
        if self.pending.enable || self.newest.is_some_and(|d| d.pwm_enable) {
            self.faults.insert(Faults::PWM_WATCHDOG);
        }
        self.latched_off = true;
        self.newest = None;
        self.pending = PWM_OFF;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A lockstep emulator at 20 kHz (Ts = 50 us) with a 1 ms watchdog,
    /// its PWM switching at m = 0.5.
    fn switching() -> Emulator {
        let mut e = Emulator::new(&EmuConfig::new(PlantParams::default())).unwrap();
        e.pending = PlantDuty {
            m: 0.5,
            enable: true,
        };
        e
    }

    #[test]
    fn withheld_periods_fire_the_watchdog_after_exactly_its_timeout() {
        let mut e = switching();
        assert_eq!(e.ts_ns, 50_000);
        // 1 ms = 20 periods: the 19th leaves PWM on, the 20th gates it.
        for _ in 0..19 {
            e.unanswered(e.ts_ns);
        }
        assert!(e.pending.enable && !e.latched_off);
        assert!(!e.faults.contains(Faults::PWM_WATCHDOG));
        e.unanswered(e.ts_ns);
        assert_eq!(e.pending, PWM_OFF);
        assert!(e.latched_off && e.faults.contains(Faults::PWM_WATCHDOG));
        assert_eq!(e.stats.pwm_timeouts, 1);
        assert_eq!(e.stats.unanswered_periods, 20);
        // Further silence changes nothing: one expiry counted once.
        e.unanswered(e.ts_ns);
        assert_eq!(e.stats.pwm_timeouts, 1);
    }

    #[test]
    fn one_unanswered_sample_at_the_default_wait_fires_it() {
        // The default answer wait is the watchdog timeout: a Samples the
        // controller never answers counts max(Ts, wait) = 1 ms at once.
        let mut e = switching();
        assert_eq!(e.answer_wait_ns(), 1_000_000);
        e.unanswered(e.ts_ns.max(e.answer_wait_ns()));
        assert!(e.latched_off && e.stats.pwm_timeouts == 1);
    }

    #[test]
    fn a_valid_answer_restarts_the_watchdog_clock() {
        let mut e = switching();
        for _ in 0..15 {
            e.unanswered(e.ts_ns);
        }
        // The answer to the latest Samples, as the controller sends it.
        e.expect_answer = true;
        e.answered = false;
        let duty = Duty {
            modulation: 0.25,
            pwm_enable: true,
            sample_counter: e.last_sample,
        };
        let frame = encode(&duty, Counter::ZERO, e.base).frame;
        e.handle_duty(&RxFrame {
            frame,
            t_rx_ns: monotonic_ns(),
        });
        assert_eq!(e.stats.duty_ok, 1, "{:?}", e.stats);
        assert_eq!(e.unanswered_ns, 0);
        // The answer's duty, to the wire's step (int16 / 32767).
        assert!(
            (e.pending.m - 0.25).abs() <= 0.5 / 32767.0,
            "{}",
            e.pending.m
        );
        // 19 more silent periods stay under the 1 ms.
        for _ in 0..19 {
            e.unanswered(e.ts_ns);
        }
        assert!(!e.latched_off);
    }
}
