//! The split topology's share of the emulated stage: the stage firmware
//! ([`vsc_stage::Stage`]) runs the inner loops every period, and the
//! emulator moves its `StageReport`s and the daemon's `Reference`s.

use super::*;

impl Emulator {
    /// Split topology, one period k: the stage's tick on sample k (its duty
    /// is for period k + 1), the StageReport when it produces one (as the
    /// injected faults allow) and `StageStatus` when due, the plant step
    /// with the duty of tick k - 1, then the frames: lockstep waits for the
    /// Reference answering the report, realtime receives until the boundary.
    pub(crate) fn split_period<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
        next_boundary: &mut u64,
    ) -> Result<(), EmuError> {
        let s = self.plant.sample();
        if s.v_o > self.stats.max_vo_v {
            self.stats.max_vo_v = s.v_o;
        }
        let [st_vs, st_is, st_vo] = self.inj.stuck_sensor;
        let meas = CtlSamples {
            v_s: st_vs.unwrap_or(s.v_s),
            i_s: st_is.unwrap_or(s.i_s),
            v_o: st_vo.unwrap_or(s.v_o),
        };
        let Some(stage) = self.stage.as_mut() else {
            return Ok(());
        };
        let out = stage.tick(&meas);
        let next = if self.tripped { PWM_OFF } else { out.duty };
        let reported = out.report.is_some();
        let answerable = self.send_stage_frames(bus, stop, out.report, next)?;
        self.plant.step(self.applied(), self.ts_s);
        self.stats.periods += 1;
        self.tick();
        // A command handled while a delayed report was held may have tripped.
        self.pending = if self.tripped { PWM_OFF } else { out.duty };
        match self.clock {
            EmuClock::Lockstep if answerable => self.wait_reference(bus, stop)?,
            EmuClock::Lockstep => {
                while let Some(rx) = self.rx(bus.try_recv())? {
                    self.handle(&rx);
                    if self.stop_requested {
                        break;
                    }
                }
                if reported {
                    // Withheld: no answer can come; plant time runs on the
                    // stage's watchdog by itself.
                    self.stats.unanswered_periods += 1;
                }
            }
            EmuClock::Realtime => self.realtime_boundary(bus, next_boundary)?,
        }
        Ok(())
    }

    /// Split: sends the stage's report (faults applied) and `StageStatus`
    /// when due; true when a Reference can answer the report.
    pub(crate) fn send_stage_frames<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
        report: Option<Frame>,
        next: PlantDuty,
    ) -> Result<bool, EmuError> {
        let status_due =
            self.status_every > 0 && self.stats.periods.is_multiple_of(self.status_every);
        if report.is_some() {
            self.answered = false;
            self.expect_answer = false;
        }
        if self.inj.bus_off_periods > 0 {
            self.stats.bus_off_frames += u64::from(report.is_some()) + u64::from(status_due);
            return Ok(false);
        }
        let mut answerable = false;
        if let Some(mut frame) = report {
            let stuck = self.inj.pwm_stuck_periods > 0;
            if self.tripped || stuck {
                // What the emulated hardware overrides: the bridge's real
                // state and the emulator's own trip.
                if let Ok(Message::StageReport(mut r)) = decode(&frame, self.base) {
                    r.stage_fault |= self.tripped;
                    r.pwm_active = if stuck {
                        self.stuck_duty.enable
                    } else {
                        next.enable
                    };
                    let c = Counter::new(frame.counter()).unwrap_or(Counter::ZERO);
                    frame = encode(&r, c, self.base).frame;
                }
            }
            if self.inj.drop_samples > 0 {
                self.inj.drop_samples -= 1;
                self.stats.samples_dropped += 1;
            } else {
                answerable = true;
                if self.inj.freeze_counter > 0
                    && let Some(prev) = self.last_report_sent
                    && let Ok(Message::StageReport(r)) = decode(&frame, self.base)
                {
                    self.inj.freeze_counter -= 1;
                    self.stats.samples_repeated += 1;
                    frame = encode(&r, prev, self.base).frame;
                    answerable = false;
                } else {
                    self.last_report_sent = Counter::new(frame.counter());
                }
                if self.inj.corrupt_crc > 0 {
                    self.inj.corrupt_crc -= 1;
                    frame.data[0] ^= 0x01;
                    self.stats.samples_corrupted += 1;
                }
                self.send_delayable(bus, stop, frame)?;
                self.stats.reports_sent += 1;
            }
        }
        if status_due && let Some(st) = &self.stage {
            let ss = st.status();
            let state = if self.tripped || ss.state == StageState::Fault {
                StageState::Fault
            } else if self.applied().enable {
                StageState::Running
            } else {
                StageState::Standby
            };
            let msg = StageStatus {
                state,
                faults: ss.faults | self.faults,
                ..ss
            };
            let enc = encode(&msg, self.status_counter, self.base);
            self.status_counter = self.status_counter.next();
            self.send(bus, &enc.frame)?;
            self.stats.status_sent += 1;
        }
        self.expect_answer = answerable;
        Ok(answerable)
    }

    /// Sends `frame` now, or after the `delay_samples` delay (lockstep:
    /// held, receiving meanwhile; realtime: queued).
    pub(crate) fn send_delayable<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
        frame: Frame,
    ) -> Result<(), EmuError> {
        if self.inj.delay_ns == 0 {
            return self.send(bus, &frame);
        }
        self.stats.samples_delayed += 1;
        let due = monotonic_ns().saturating_add(self.inj.delay_ns);
        match self.clock {
            EmuClock::Lockstep => {
                self.hold(bus, stop, due)?;
                self.send(bus, &frame)
            }
            EmuClock::Realtime => {
                if self.delayed.len() < DELAY_QUEUE {
                    self.delayed.push_back((frame, due));
                } else {
                    self.stats.delay_overflow += 1;
                }
                Ok(())
            }
        }
    }

    /// Split, lockstep: receives until the Reference answering the last
    /// report or the answer wait ends. Unanswered, the wait counts on the
    /// stage's watchdog as the full topology's does: the report period
    /// counts `max(report_divider Ts, answer_wait)`.
    pub(crate) fn wait_reference<B: Bus>(
        &mut self,
        bus: &mut B,
        stop: &AtomicBool,
    ) -> Result<(), EmuError> {
        if self.await_answer(bus, stop)? {
            return Ok(());
        }
        self.stats.unanswered_periods += 1;
        let wait_ticks = self.answer_wait_ns.div_ceil(self.ts_ns);
        if let Some(st) = self.stage.as_mut() {
            let divider = u64::from(st.report_divider());
            let extra = wait_ticks.saturating_sub(divider);
            st.elapse_watchdog(u32::try_from(extra).unwrap_or(u32::MAX));
        }
        Ok(())
    }

    /// Split: a Reference goes to the stage; it answers the last report
    /// when the stage accepted it and it echoes that report's counter.
    pub(crate) fn handle_reference(&mut self, rx: &RxFrame) {
        let Some(st) = self.stage.as_mut() else {
            self.stats.other_frames += 1;
            return;
        };
        let before = st.counters();
        st.on_frame(&rx.frame);
        let after = st.counters();
        let fresh = after.refs_ok > before.refs_ok && after.refs_stale == before.refs_stale;
        if fresh && self.expect_answer {
            self.answered = true;
        }
    }

    pub(crate) fn stage_state(&self) -> StageState {
        if self.tripped {
            StageState::Fault
        } else if self.applied().enable {
            StageState::Running
        } else {
            StageState::Standby
        }
    }
}
