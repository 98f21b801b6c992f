//! The judge: watches every plant step and every control tick and decides whether a run passes
//! MODEL.md section 7 (ascent speed below 0.6 m/s, pitch below 15 deg, holding within 0.5 m of
//! the commanded depth at the end, never breaching).

use plant_sim::config::Reference;
use plant_sim::model::{StateVector, ix};
use plant_sim::{Event, EventKind, ScenarioFile, Truth};
use protocols::time::SimTime;
use serde::{Deserialize, Serialize};

use crate::controller::{ControlOutput, ControllerEvent, Detector, Phase};

/// Pass limits of MODEL.md section 7.
pub const MAX_ASCENT_SPEED: f64 = 0.6;
/// Largest allowed pitch, deg.
pub const MAX_PITCH_DEG: f64 = 15.0;
/// Hold tolerance around the commanded depth, m.
pub const HOLD_TOLERANCE: f64 = 0.5;
/// The hold is judged over the last this many seconds of the run: MODEL.md asks that the
/// vessel "holds within 0.5 m of the commanded depth at the end"; a depth passing through the
/// band at the last instant is not a hold, so it must stay in the band this long.
pub const HOLD_WINDOW: f64 = 10.0;
/// Post-breakout flow: averaged over this many seconds after breakout detection.
pub const POST_BREAKOUT_WINDOW: f64 = 10.0;

/// The judged figures of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenario name.
    pub name: String,
    /// Seabed depth, m.
    pub seabed_depth: f64,
    /// Commanded depth, m.
    pub target_depth: f64,
    /// Simulated time, s.
    pub duration: f64,
    /// Largest ascent speed, m/s, and when.
    pub max_ascent_speed: f64,
    /// Time of the largest ascent speed, s.
    pub max_ascent_time: f64,
    /// Controller phase then.
    pub max_ascent_phase: Option<Phase>,
    /// Largest |pitch|, deg.
    pub max_pitch_deg: f64,
    /// Time of the largest |pitch|, s.
    pub max_pitch_time: f64,
    /// Largest |pitch rate|, deg/s.
    pub max_pitch_rate_deg: f64,
    /// Breakout time (plant), s.
    pub breakout_time: Option<f64>,
    /// B_a / G at breakout.
    pub breakout_lift_ratio: Option<f64>,
    /// When the controller saw it, s.
    pub detection_time: Option<f64>,
    /// Which detector saw it.
    pub detected_by: Option<Detector>,
    /// First time within the hold tolerance of the commanded depth, s.
    pub arrival_time: Option<f64>,
    /// Time from which the depth stayed within the tolerance to the end, s.
    pub hold_from: Option<f64>,
    /// When the controller started holding (its reference reached the target), s.
    pub hold_phase_time: Option<f64>,
    /// Final depth, m.
    pub final_depth: f64,
    /// Final depth minus the commanded depth, m.
    pub final_depth_error: f64,
    /// Largest |depth error| in the hold window, m.
    pub hold_window_error: f64,
    /// Gas drawn from the supply, Nm3.
    pub gas_filled: f64,
    /// Gas spilled by the relief valves, Nm3.
    pub gas_spilled: f64,
    /// Gas in the bags at the end, Nm3.
    pub gas_final: f64,
    /// Mean net commanded flow over the window after breakout detection, Nm3/s (negative dumps).
    pub post_breakout_flow: Option<f64>,
    /// Largest commanded dump flow, Nm3/s.
    pub peak_dump_command: f64,
    /// When the vessel breached, s.
    pub breach_time: Option<f64>,
    /// Times it landed back on the seabed.
    pub landings: u32,
    /// Whether the run passes MODEL.md section 7.
    pub pass: bool,
    /// Why it fails (empty when it passes).
    pub failures: Vec<String>,
    /// The published figures for this scenario, if the file gives them.
    pub reference: Option<Reference>,
}

/// Watches a run.
pub struct Judge {
    summary: Summary,
    target: f64,
    last_outside: Option<SimTime>,
    phase: Phase,
    window_start: f64,
    flow_sum: f64,
    flow_n: u32,
    max_window_err: f64,
}

impl Judge {
    /// A judge for a scenario.
    pub fn new(file: &ScenarioFile) -> Judge {
        let s = &file.scenario;
        Judge {
            summary: Summary {
                name: s.name.clone(),
                seabed_depth: s.seabed_depth,
                target_depth: s.target_depth,
                duration: s.duration,
                max_ascent_speed: 0.0,
                max_ascent_time: 0.0,
                max_ascent_phase: None,
                max_pitch_deg: s.initial_pitch_deg.abs(),
                max_pitch_time: 0.0,
                max_pitch_rate_deg: 0.0,
                breakout_time: None,
                breakout_lift_ratio: None,
                detection_time: None,
                detected_by: None,
                arrival_time: None,
                hold_from: None,
                hold_phase_time: None,
                final_depth: s.seabed_depth,
                final_depth_error: s.seabed_depth - s.target_depth,
                hold_window_error: 0.0,
                gas_filled: 0.0,
                gas_spilled: 0.0,
                gas_final: 0.0,
                post_breakout_flow: None,
                peak_dump_command: 0.0,
                breach_time: None,
                landings: 0,
                pass: false,
                failures: Vec::new(),
                reference: file.reference.clone(),
            },
            target: s.target_depth,
            last_outside: Some(SimTime::ZERO),
            phase: Phase::Inflate,
            window_start: (s.duration - HOLD_WINDOW).max(0.0),
            flow_sum: 0.0,
            flow_n: 0,
            max_window_err: 0.0,
        }
    }

    /// Every plant step.
    #[inline]
    pub fn step(&mut self, now: SimTime, x: &StateVector) {
        let s = &mut self.summary;
        let ascent = -x[ix::W];
        if ascent > s.max_ascent_speed {
            s.max_ascent_speed = ascent;
            s.max_ascent_time = now.as_secs_f64();
            s.max_ascent_phase = Some(self.phase);
        }
        let pitch = x[ix::THETA].abs().to_degrees();
        if pitch > s.max_pitch_deg {
            s.max_pitch_deg = pitch;
            s.max_pitch_time = now.as_secs_f64();
        }
        s.max_pitch_rate_deg = s.max_pitch_rate_deg.max(x[ix::Q].abs().to_degrees());
        let err = (x[ix::Z] - self.target).abs();
        if err > HOLD_TOLERANCE {
            self.last_outside = Some(now);
        } else if s.arrival_time.is_none() {
            s.arrival_time = Some(now.as_secs_f64());
        }
        // Only a larger error can change the maximum, so the time is converted only then (the
        // same result as max(), which also ignores a NaN error).
        if err > self.max_window_err && now.as_secs_f64() >= self.window_start {
            self.max_window_err = err;
        }
    }

    /// Every control tick.
    pub fn control(&mut self, c: &ControlOutput) {
        self.phase = c.phase;
        let s = &mut self.summary;
        s.peak_dump_command = s.peak_dump_command.max(c.command.dump);
        if let Some(t0) = s.detection_time {
            let t = c.time.as_secs_f64();
            if t >= t0 && t < t0 + POST_BREAKOUT_WINDOW {
                self.flow_sum += c.command.net();
                self.flow_n += 1;
            }
        }
    }

    /// Every plant event.
    pub fn plant_event(&mut self, e: &Event) {
        let s = &mut self.summary;
        match e.kind {
            EventKind::Breakout { lift_ratio, .. } if s.breakout_time.is_none() => {
                s.breakout_time = Some(e.time.as_secs_f64());
                s.breakout_lift_ratio = Some(lift_ratio);
            }
            EventKind::Landed { .. } => s.landings += 1,
            EventKind::Breached if s.breach_time.is_none() => {
                s.breach_time = Some(e.time.as_secs_f64())
            }
            _ => {}
        }
    }

    /// Every controller event.
    pub fn controller_event(&mut self, t: SimTime, e: &ControllerEvent) {
        let s = &mut self.summary;
        match *e {
            ControllerEvent::BreakoutDetected { by, .. } if s.detection_time.is_none() => {
                s.detection_time = Some(t.as_secs_f64());
                s.detected_by = Some(by);
            }
            ControllerEvent::HoldStarted { .. } if s.hold_phase_time.is_none() => {
                s.hold_phase_time = Some(t.as_secs_f64());
            }
            _ => {}
        }
    }

    /// The verdict, given the final state.
    pub fn finish(mut self, last: &Truth) -> Summary {
        let s = &mut self.summary;
        s.final_depth = last.depth;
        s.final_depth_error = last.depth - self.target;
        s.hold_window_error = self.max_window_err;
        s.gas_filled = last.gas_filled;
        s.gas_spilled = last.gas_spilled;
        s.gas_final = last.gas_free;
        s.hold_from = match self.last_outside {
            None => Some(0.0),
            Some(t) if t < last.time => Some(t.as_secs_f64() + 1e-3),
            Some(_) => None,
        };
        if self.flow_n > 0 {
            s.post_breakout_flow = Some(self.flow_sum / self.flow_n as f64);
        }
        if s.max_ascent_speed >= MAX_ASCENT_SPEED {
            s.failures.push(format!(
                "ascent speed reached {:.3} m/s at {:.1} s (limit {MAX_ASCENT_SPEED} m/s)",
                s.max_ascent_speed, s.max_ascent_time
            ));
        }
        if s.max_pitch_deg >= MAX_PITCH_DEG {
            s.failures.push(format!(
                "pitch reached {:.2} deg at {:.1} s (limit {MAX_PITCH_DEG} deg)",
                s.max_pitch_deg, s.max_pitch_time
            ));
        }
        if s.hold_window_error > HOLD_TOLERANCE {
            s.failures.push(format!(
                "depth strayed {:.2} m from the commanded {:.1} m in the last {HOLD_WINDOW} s (tolerance {HOLD_TOLERANCE} m)",
                s.hold_window_error, self.target
            ));
        }
        if let Some(t) = s.breach_time {
            s.failures.push(format!("breached the surface at {t:.1} s"));
        }
        if s.breakout_time.is_none() {
            s.failures.push("never broke out of the seabed".into());
        }
        s.pass = s.failures.is_empty();
        self.summary
    }
}
