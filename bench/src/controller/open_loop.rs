//! A flow schedule played open loop: piecewise-constant fill and dump set-points against time.

use plant_sim::config::ScheduleStep;
use protocols::sensor::{Measurement, Reading};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;

use super::{ControlOutput, Controller, ControllerEvent, Estimate, Phase};

/// Plays a schedule; before its first step both valves stay shut.
#[derive(Debug, Clone)]
pub struct OpenLoop {
    schedule: Vec<ScheduleStep>,
    next: usize,
    current: ValveCommand,
    p_atm: f64,
    rho_g: f64,
    estimate: Estimate,
}

impl OpenLoop {
    /// A controller for `schedule` (times increasing). `p_atm` and `rho_g` turn the hull
    /// pressure into the depth it logs.
    pub fn new(schedule: &[ScheduleStep], p_atm: f64, rho_g: f64) -> Self {
        OpenLoop {
            schedule: schedule.to_vec(),
            next: 0,
            current: ValveCommand::CLOSED,
            p_atm,
            rho_g,
            estimate: Estimate::default(),
        }
    }
}

impl Controller for OpenLoop {
    fn on_reading(&mut self, reading: &Reading) {
        match reading.value {
            Measurement::HullPressure { pressure } => {
                self.estimate.depth = (pressure - self.p_atm) / self.rho_g;
            }
            Measurement::Attitude {
                pitch, pitch_rate, ..
            } => {
                self.estimate.pitch = pitch;
                self.estimate.pitch_rate = pitch_rate;
            }
            _ => {}
        }
    }

    fn tick(&mut self, now: SimTime) -> ControlOutput {
        let t = now.as_secs_f64();
        while self.next < self.schedule.len() && self.schedule[self.next].t <= t + 1e-12 {
            let st = self.schedule[self.next];
            self.current = ValveCommand {
                fill: st.fill,
                dump: st.dump,
            };
            self.next += 1;
        }
        ControlOutput {
            time: now,
            command: self.current,
            phase: Phase::Schedule,
            law_flow: self.current.net(),
            estimate: self.estimate,
            depth_ref: self.estimate.depth,
            velocity_ref: 0.0,
            sigma: 0.0,
        }
    }

    fn drain_events(&mut self, _out: &mut Vec<(SimTime, ControllerEvent)>) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plays_steps_at_their_times() {
        let s = [
            ScheduleStep {
                t: 1.0,
                fill: 0.2,
                dump: 0.0,
            },
            ScheduleStep {
                t: 3.0,
                fill: 0.0,
                dump: 0.5,
            },
        ];
        let mut c = OpenLoop::new(&s, 101_325.0, 10_000.0);
        let at = |c: &mut OpenLoop, t: f64| c.tick(SimTime::from_secs_f64(t)).command;
        assert_eq!(at(&mut c, 0.5), ValveCommand::CLOSED);
        assert_eq!(
            at(&mut c, 1.0),
            ValveCommand {
                fill: 0.2,
                dump: 0.0
            }
        );
        assert_eq!(
            at(&mut c, 2.99),
            ValveCommand {
                fill: 0.2,
                dump: 0.0
            }
        );
        assert_eq!(
            at(&mut c, 10.0),
            ValveCommand {
                fill: 0.0,
                dump: 0.5
            }
        );
    }
}
