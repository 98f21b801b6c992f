//! The closed loop in one process (`bench::sim::run`): reproducibility by seed, a short
//! salvage that the judge passes, and an over-inflation that it fails.

use bench::controller::{ControlOutput, ControllerEvent, Phase};
use bench::judge::Summary;
use bench::sim::{RunOptions, run};
use bench::sink::Sink;
use plant_sim::config::{BreakoutMode, ControllerKind, ScheduleStep};
use plant_sim::{Event, EventKind, ScenarioFile, Truth};
use protocols::sensor::Reading;
use protocols::time::SimTime;

/// Keeps everything a run produces.
#[derive(Debug, Default, PartialEq)]
struct Recorder {
    truths: Vec<Truth>,
    readings: Vec<(SimTime, Reading)>,
    controls: Vec<ControlOutput>,
    plant_events: Vec<Event>,
    controller_events: Vec<(SimTime, ControllerEvent)>,
}

impl Sink for Recorder {
    fn truth(&mut self, truth: &Truth) {
        self.truths.push(*truth);
    }
    fn reading(&mut self, delivered: SimTime, reading: &Reading) {
        self.readings.push((delivered, *reading));
    }
    fn control(&mut self, output: &ControlOutput) {
        self.controls.push(*output);
    }
    fn plant_event(&mut self, event: &Event) {
        self.plant_events.push(*event);
    }
    fn controller_event(&mut self, time: SimTime, event: &ControllerEvent) {
        self.controller_events.push((time, *event));
    }
}

/// A short salvage from a shallow seabed: force-mode breakout after about 25 s of filling at
/// the valve's maximum, then the ascent toward 5 m.
fn short_salvage(seed: u64, duration: f64) -> ScenarioFile {
    let mut f = ScenarioFile::default();
    f.scenario.name = "short".into();
    f.scenario.seabed_depth = 10.0;
    f.scenario.initial_flow = 0.3;
    f.scenario.breakout_mode = BreakoutMode::Force;
    f.scenario.duration = duration;
    f.scenario.seed = seed;
    f
}

fn record(file: &ScenarioFile) -> (Recorder, Summary) {
    let mut rec = Recorder::default();
    let mut last_progress = -1.0;
    let summary = run(file, &RunOptions::default(), &mut rec, |t| {
        assert!(t >= last_progress, "progress goes forward");
        last_progress = t;
    });
    (rec, summary)
}

fn breakout_time(rec: &Recorder) -> f64 {
    rec.plant_events
        .iter()
        .find_map(|e| matches!(e.kind, EventKind::Breakout { .. }).then(|| e.time.as_secs_f64()))
        .expect("broke out")
}

#[test]
fn same_seed_gives_identical_output_other_seed_other_readings_close_trajectory() {
    let duration = 45.0;
    let (a, sa) = record(&short_salvage(7, duration));
    let (b, sb) = record(&short_salvage(7, duration));
    let (c, sc) = record(&short_salvage(8, duration));

    // The run is eventful: breakout, detection and the ascent are inside it.
    let tb = breakout_time(&a);
    assert!((15.0..35.0).contains(&tb), "breakout at {tb} s");
    assert!(a.controls.iter().any(|c| c.phase == Phase::Ascend));
    // 20 Hz truth, 50 Hz control plus the one tick the breakout demands, every sensor.
    assert_eq!(a.truths.len(), (duration * 20.0) as usize + 1);
    assert_eq!(a.controls.len(), (duration * 50.0) as usize + 2);
    assert!(a.readings.len() > (duration * 90.0) as usize);

    // Same seed: bit for bit.
    assert_eq!(a.truths.len(), b.truths.len());
    assert_eq!(a.readings.len(), b.readings.len());
    assert!(a.truths == b.truths, "truth differs with the same seed");
    assert!(
        a.readings == b.readings,
        "readings differ with the same seed"
    );
    assert!(
        a.controls == b.controls,
        "control outputs differ with the same seed"
    );
    assert_eq!(a.plant_events, b.plant_events);
    assert_eq!(a.controller_events, b.controller_events);
    assert_eq!(sa, sb);
    // Even the formatting of every float is the same (no NaN hiding a difference).
    assert_eq!(format!("{:?}", a), format!("{:?}", b));

    // Another seed: other noise...
    let differing = a
        .readings
        .iter()
        .zip(&c.readings)
        .filter(|(x, y)| x != y)
        .count();
    assert!(
        differing > a.readings.len() / 2,
        "only {differing} of {} readings differ with another seed",
        a.readings.len()
    );
    // ...but the same physics: the sensor noise does not touch the plant before breakout, and
    // after it the closed loop stays close.
    let before: Vec<_> = a
        .truths
        .iter()
        .zip(&c.truths)
        .take_while(|(x, _)| x.time.as_secs_f64() < tb - 1.0)
        .collect();
    assert!(!before.is_empty());
    for (x, y) in before {
        assert_eq!(x.depth, y.depth);
        assert_eq!(x.gas_free, y.gas_free);
    }
    assert!((breakout_time(&c) - tb).abs() < 0.5);
    let max_dz = a
        .truths
        .iter()
        .zip(&c.truths)
        .map(|(x, y)| (x.depth - y.depth).abs())
        .fold(0.0, f64::max);
    assert!(max_dz < 0.1, "trajectories {max_dz} m apart");
    assert!((sa.max_ascent_speed - sc.max_ascent_speed).abs() < 0.05);
    assert_ne!(a.controls, c.controls);
}

#[test]
fn short_salvage_breaks_out_ascends_holds_and_passes() {
    let f = short_salvage(1, 260.0);
    let (rec, s) = record(&f);
    assert!(s.pass, "failures: {:?}\n{s:#?}", s.failures);
    assert!(s.breach_time.is_none());
    assert_eq!(s.landings, 0);
    // Force mode: 1.3 G at the plant's breakout.
    let ratio = s.breakout_lift_ratio.expect("broke out");
    assert!((ratio - 1.3).abs() < 1e-6, "{ratio}");
    // The controller sees the breakout within a few sensor samples (MODEL.md section 5).
    let (tb, td) = (
        s.breakout_time.unwrap(),
        s.detection_time.expect("detected"),
    );
    assert!(
        td >= tb && td - tb < 0.2,
        "breakout {tb} s, detected {td} s"
    );
    // It ascends along the reference and holds.
    assert!(s.hold_phase_time.is_some());
    assert!(s.max_ascent_speed < 0.6, "{}", s.max_ascent_speed);
    assert!(s.max_pitch_deg < 15.0);
    assert!(s.final_depth_error.abs() < 0.5, "{}", s.final_depth_error);
    let last = rec.truths.last().unwrap();
    assert!((last.depth - 5.0).abs() < 0.5);
    assert!(last.heave_velocity.abs() < 0.05);
    // The controller only ever commands what the valves can do.
    for c in &rec.controls {
        assert!(c.command.fill >= 0.0 && c.command.fill <= f.vessel.gas.fill_max);
        assert!(c.command.dump >= 0.0 && c.command.dump <= f.vessel.gas.dump_max);
        assert!(c.command.fill == 0.0 || c.command.dump == 0.0);
    }
    // Phases go forward: inflate, ascend, hold.
    let phases: Vec<Phase> = rec
        .controls
        .iter()
        .map(|c| c.phase)
        .fold(Vec::new(), |mut v, p| {
            if v.last() != Some(&p) {
                v.push(p);
            }
            v
        });
    assert_eq!(phases, [Phase::Inflate, Phase::Ascend, Phase::Hold]);
}

#[test]
fn open_loop_over_inflation_breaches_and_the_judge_fails_it() {
    let mut f = short_salvage(1, 60.0);
    f.controller.kind = ControllerKind::OpenLoop;
    f.controller.schedule = vec![ScheduleStep {
        t: 0.0,
        fill: 0.3,
        dump: 0.0,
    }];
    let (rec, s) = record(&f);
    assert!(!s.pass);
    let tb = s.breach_time.expect("breached");
    assert!(
        s.failures.iter().any(|m| m.contains("breached")),
        "{:?}",
        s.failures
    );
    let breach = rec
        .plant_events
        .iter()
        .find(|e| e.kind == EventKind::Breached)
        .expect("Breached event");
    assert_eq!(breach.time.as_secs_f64(), tb);
    // After the breach the bags purge: the gas falls although the fill valve stays open.
    let after: Vec<&Truth> = rec
        .truths
        .iter()
        .filter(|t| t.time.as_secs_f64() > tb)
        .collect();
    assert!(after.iter().all(|t| t.breached));
    let first = after.first().unwrap().gas_free;
    let later = after
        .iter()
        .find(|t| t.time.as_secs_f64() > tb + 6.0)
        .unwrap();
    assert!(
        later.gas_free < 0.3 * first,
        "gas {first} -> {}",
        later.gas_free
    );
}
