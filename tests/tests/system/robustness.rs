//! Bad input and fast reactions: garbled readings are counted and dropped, a breakout gets a
//! command at once, breached bags vent even with the fill open, absurd durations are refused.

use crate::common;

use bench::controller::sliding_mode::{SlidingMode, SlidingModeConfig};
use bench::controller::{Controller, Phase};
use bench::sim::{self, RunOptions};
use bench::sink::Sink;
use common::*;
use plant_sim::config::BreakoutMode;
use plant_sim::model::ix;
use plant_sim::{EventKind, Plant, ScenarioFile};
use protocols::sensor::{Measurement, Reading};
use protocols::time::SimTime;

fn short_salvage() -> ScenarioFile {
    let mut f = defaults();
    f.scenario.seabed_depth = 10.0;
    f.scenario.initial_flow = 0.25;
    f.scenario.breakout_mode = BreakoutMode::Force;
    f.scenario.duration = 200.0;
    f
}

#[test]
fn garbled_readings_are_counted_and_dropped() {
    let file = short_salvage();
    let mut c = SlidingMode::new(SlidingModeConfig::from_scenario(&file));
    let at = |ms: u64| SimTime::from_nanos(ms * 1_000_000);
    let p = 101_325.0 + 1025.0 * 9.81 * 10.0;
    for k in 0..10 {
        c.on_reading(&Reading {
            sampled_at: at(50 * k),
            value: Measurement::HullPressure { pressure: p },
        });
    }
    let garbage = [
        Measurement::HullPressure { pressure: f64::NAN },
        Measurement::Attitude {
            pitch: 0.0,
            roll: 0.0,
            pitch_rate: f64::INFINITY,
            heave_accel: 0.0,
        },
        Measurement::BagStatus {
            pressure: p,
            fill_fraction: f64::NAN,
            relief_open: false,
        },
        Measurement::GasLine {
            fill_flow: f64::NEG_INFINITY,
            dump_flow: 0.0,
            supply_left: 60.0,
        },
        Measurement::WaterTemperature { celsius: f64::NAN },
    ];
    for (i, g) in garbage.iter().enumerate() {
        c.on_reading(&Reading {
            sampled_at: at(600 + i as u64),
            value: *g,
        });
    }
    assert_eq!(c.rejected_readings(), 5);
    let out = c.tick(at(700));
    assert!(
        out.estimate.depth.is_finite() && (out.estimate.depth - 10.0).abs() < 0.01,
        "{:?}",
        out.estimate
    );
    assert!(out.estimate.heave_velocity.is_finite());
    assert!(out.command.fill.is_finite() && out.command.dump.is_finite());
    assert_eq!(out.phase, Phase::Inflate, "garbage is not a breakout");
}

/// Records the control outputs.
#[derive(Default)]
struct Controls(Vec<bench::controller::ControlOutput>);
impl Sink for Controls {
    fn control(&mut self, o: &bench::controller::ControlOutput) {
        self.0.push(*o);
    }
}

#[test]
fn a_snap_breakout_gets_a_dump_command_within_a_few_milliseconds() {
    let file = short_salvage();
    let mut sink = Controls::default();
    let s = sim::run(&file, &RunOptions::default(), &mut sink, |_| {});
    let released = s.breakout_time.expect("breaks out");
    let first_dump = sink
        .0
        .iter()
        .find(|o| o.command.dump > 0.0)
        .expect("dumps")
        .time
        .as_secs_f64();
    // The IMU samples every 20 ms and delivers 2 ms later; the board acts on that reading,
    // not on its next 50 Hz tick.
    assert!(first_dump >= released, "{first_dump} {released}");
    assert!(
        first_dump - released <= 0.023,
        "dump {:.4} s after release",
        first_dump - released
    );
    let off_grid = sink
        .0
        .iter()
        .filter(|o| o.time.as_nanos() % 20_000_000 != 0)
        .count();
    assert_eq!(
        off_grid, 1,
        "exactly one tick off the 50 Hz grid: the breakout's"
    );
}

#[test]
fn breached_bags_vent_even_with_the_fill_open() {
    let file = defaults();
    let mut plant = Plant::new(&file);
    let m = plant.model().clone();
    let z0 = 3.0;
    let n0 = 2.0 * free_gas_for_volume(&m, z0, m.neutral_volume(z0));
    plant.set_state(state(0.0, 0.0, z0, 0.0, n0), false);
    let mut breached = false;
    for _ in 0..20_000 {
        let out = plant.step(&valves(0.3, 0.0));
        breached |= out.events.iter().any(|e| e.kind == EventKind::Breached);
    }
    assert!(breached);
    // Twenty seconds of purging with a 2 s time constant: nothing left, although the fill line
    // kept delivering 0.3 Nm3/s.
    assert!(
        plant.state()[ix::N] < 1e-3,
        "gas left {}",
        plant.state()[ix::N]
    );
    assert!(plant.truth().gas_filled > 4.0, "the supply still ran");
}

#[test]
fn an_absurd_duration_is_refused() {
    let err = ScenarioFile::parse(
        "[scenario]\nduration = 1e300\n",
        std::path::Path::new("long.toml"),
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("long.toml") && msg.contains("scenario.duration") && msg.contains("between"),
        "{msg}"
    );
}
