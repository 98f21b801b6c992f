//! The closed loop in one process: plant, sensors and controller stepped together, every step
//! observed by the judge and, optionally, recorded.

use plant_sim::config::ControllerKind;
use plant_sim::{Plant, PlantInputs, ScenarioFile};
use protocols::time::SimTime;

use crate::controller::Controller;
use crate::controller::open_loop::OpenLoop;
use crate::controller::sliding_mode::{SlidingMode, SlidingModeConfig};
use crate::judge::{Judge, Summary};
use crate::sink::Sink;

/// How a run is recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Rate of the ground-truth records, Hz (the judge sees every plant step regardless).
    pub truth_rate: f64,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { truth_rate: 20.0 }
    }
}

/// The controller a scenario asks for, configured from the scenario alone.
pub fn make_controller(file: &ScenarioFile) -> Box<dyn Controller + Send> {
    let model = plant_sim::Model::new(file);
    match file.controller.kind {
        ControllerKind::SlidingMode => {
            Box::new(SlidingMode::new(SlidingModeConfig::from_scenario(file)))
        }
        ControllerKind::OpenLoop => Box::new(OpenLoop::new(
            &file.controller.schedule,
            model.p_atm,
            model.rho * model.g,
        )),
    }
}

/// Runs a scenario to its end. `progress` is called with the simulated time about once per
/// simulated second.
pub fn run<S: Sink + ?Sized>(
    file: &ScenarioFile,
    opts: &RunOptions,
    sink: &mut S,
    mut progress: impl FnMut(f64),
) -> Summary {
    let mut plant = Plant::new(file);
    let mut ctrl = make_controller(file);
    let mut judge = Judge::new(file);
    let step_ns = plant.step_nanos();
    let end = SimTime::from_secs_f64(file.scenario.duration);
    let ctrl_ns = ((1e9 / file.controller.rate).round() as u64).max(step_ns);
    let truth_ns = ((1e9 / opts.truth_rate).round() as u64).max(step_ns);
    let mut next_ctrl = SimTime::ZERO;
    let mut next_truth = SimTime::ZERO;
    let mut next_progress = 0u64;
    let mut inputs = PlantInputs::default();
    let mut cev = Vec::new();

    // The state at t = 0, and the first command before the first step.
    sink.truth(&plant.truth());
    next_truth = next_truth.plus_nanos(truth_ns);
    let first = ctrl.tick(SimTime::ZERO);
    inputs.valve = first.command;
    judge.command(first.time, first.phase, &first.command);
    sink.control(&first);
    next_ctrl = next_ctrl.plus_nanos(ctrl_ns);

    while plant.time() < end {
        // Steps up to the next instant with something to do here: a reading or a plant event
        // (the plant stops at those itself), the control tick, a truth record, the progress,
        // the end. The controller's urgent tick follows only a reading, so it needs no instant
        // of its own. The judge sees every step.
        let until = next_ctrl
            .min(next_truth)
            .min(SimTime::from_nanos(next_progress))
            .min(end);
        let out = plant.advance(&inputs, until, |t, x| judge.step(t, x));
        let now = out.time;
        for r in out.readings {
            ctrl.on_reading(r);
            sink.reading(now, r);
        }
        // The serial backups after the CAN sensors, as the board feeds them.
        for r in out.backup_readings {
            ctrl.on_backup_reading(r);
        }
        for e in out.events {
            judge.plant_event(e);
            sink.plant_event(e);
        }
        let periodic = now >= next_ctrl;
        if periodic || ctrl.wants_tick() {
            let co = ctrl.tick(now);
            inputs.valve = co.command;
            judge.command(co.time, co.phase, &co.command);
            sink.control(&co);
            ctrl.drain_events(&mut cev);
            for (t, e) in cev.drain(..) {
                judge.controller_event(t, &e);
                sink.controller_event(t, &e);
            }
            if periodic {
                next_ctrl = next_ctrl.plus_nanos(ctrl_ns);
            }
        }
        if now >= next_truth {
            sink.truth(&plant.truth());
            next_truth = next_truth.plus_nanos(truth_ns);
        }
        // Whole seconds, compared without a 64-bit division per step.
        if now.as_nanos() >= next_progress {
            next_progress += 1_000_000_000;
            progress(now.as_secs_f64());
        }
    }
    judge.finish(&plant.truth())
}
