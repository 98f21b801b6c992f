//! The fault schedule end to end in one process: each scenario of `scenarios/faults/` run with
//! `bench::sim::run` and checked against its `[expect]` table; the faults' effects on the plant
//! (valves, external force, sensors and their serial backups); and the faults in the MCAP log
//! and the report rebuilt from it.

use std::collections::BTreeSet;
use std::path::PathBuf;

use bench::judge::{Summary, check_expectations};
use bench::record::{FaultTransition, McapSink, topics};
use bench::report::{self, RunTrace};
use bench::sim::{RunOptions, run};
use bench::sink::{Discard, Sink};
use plant_sim::config::BreakoutMode;
use plant_sim::faults::FaultSpec;
use plant_sim::{FaultSchedule, Plant, PlantInputs, ScenarioFile, SensorDevice, Truth};
use protocols::sensor::{Measurement, SensorId};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;

fn faults_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios/faults")
}

fn load(stem: &str) -> ScenarioFile {
    let path = faults_dir().join(format!("{stem}.toml"));
    ScenarioFile::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs an in-process fault scenario and checks it against its `[expect]` table.
fn check_scenario(stem: &str) -> Summary {
    let file = load(stem);
    let expect = file
        .expect
        .clone()
        .expect("a fault scenario states its expected outcome");
    assert!(!expect.hil_only, "{stem} is HIL-only");
    let summary = run(&file, &RunOptions::default(), &mut Discard, |_| {});
    // Every fault is listed with what followed, and the run reached each.
    assert_eq!(summary.faults.len(), file.faults.len(), "{stem}");
    for f in &summary.faults {
        assert!(f.reached, "{stem}: {}", f.line());
        println!("{stem}: {}", f.line());
    }
    let missed = check_expectations(&summary, &expect);
    assert!(
        missed.is_empty(),
        "{stem}: expected: {}\n{}\nverdict: {} {:?}",
        expect.outcome,
        missed.join("\n"),
        summary.pass,
        summary.failures
    );
    summary
}

/// The in-process scenarios, each checked by a test below.
const IN_PROCESS: [&str; 7] = [
    "fill-valve-stuck-open",
    "fill-valve-stuck-open-to-end",
    "hull-pressure-stuck",
    "hull-pressure-drift",
    "hull-pressure-noise",
    "external-force-pulse",
    "external-force-breach",
];

#[test]
fn every_fault_scenario_states_its_outcome_and_is_checked_here_or_marked_hil_only() {
    let mut in_process = BTreeSet::new();
    let mut hil = BTreeSet::new();
    for e in std::fs::read_dir(faults_dir()).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let f = ScenarioFile::load(&p).unwrap_or_else(|e| panic!("{e}"));
        let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
        let expect = f
            .expect
            .unwrap_or_else(|| panic!("{stem}: no [expect] table"));
        assert!(
            !expect.outcome.is_empty(),
            "{stem}: [expect] outcome is empty"
        );
        assert!(!f.faults.is_empty(), "{stem}: no [[faults]]");
        assert_eq!(
            f.scenario.name, stem,
            "the scenario is named after its file"
        );
        if expect.hil_only {
            hil.insert(stem);
        } else {
            in_process.insert(stem);
        }
    }
    let listed: BTreeSet<String> = IN_PROCESS.iter().map(|s| s.to_string()).collect();
    assert_eq!(in_process, listed);
    // The cases that only the HIL bench can check (tests/tests/system/hil.rs runs them).
    for required in [
        "hil-can-depth-off",
        "hil-command-link-drop",
        "hil-nmea-corruption",
    ] {
        assert!(hil.contains(required), "HIL scenario {required} missing");
    }
}

#[test]
fn fill_valve_stuck_open_the_controller_dumps_and_still_holds() {
    let s = check_scenario("fill-valve-stuck-open");
    assert!(s.pass);
    // It dumped while the valve was stuck, and the stuck valve cost gas over case1-30's.
    let healthy = {
        let file = ScenarioFile::load(&faults_dir().join("../case1-30.toml")).unwrap();
        run(&file, &RunOptions::default(), &mut Discard, |_| {})
    };
    let f = &s.faults[0];
    assert!(
        f.depth_at_end < f.depth_at_start,
        "still rising: {}",
        f.line()
    );
    assert!(
        s.gas_filled > healthy.gas_filled + 20.0,
        "gas drawn {} (case1-30: {})",
        s.gas_filled,
        healthy.gas_filled
    );
}

#[test]
fn fill_valve_stuck_open_to_the_end_drains_the_supply_and_fails() {
    let s = check_scenario("fill-valve-stuck-open-to-end");
    assert!(!s.pass);
    assert!(s.landings >= 1);
}

#[test]
fn hull_pressure_stuck_mid_ascent_is_survived() {
    check_scenario("hull-pressure-stuck");
}

#[test]
fn hull_pressure_drift_leaves_the_vessel_off_target_and_fails() {
    let s = check_scenario("hull-pressure-drift");
    // The reading drifts deep, so the vessel is held shallower than the target.
    assert!(s.final_depth_error < -0.5, "{}", s.final_depth_error);
}

#[test]
fn hull_pressure_noise_is_survived() {
    check_scenario("hull-pressure-noise");
}

#[test]
fn an_external_force_pulse_is_answered_and_a_stronger_one_breaches() {
    let s = check_scenario("external-force-pulse");
    let f = &s.faults[0];
    // The pulse lifted the vessel over a metre before the controller brought it back.
    assert!(f.depth_range.0 < 5.0 - 1.0, "{}", f.line());
    let b = check_scenario("external-force-breach");
    assert!(
        b.breach_time
            .is_some_and(|t| (1000.0..1010.0 + 60.0).contains(&t))
    );
}

/// A free short salvage, as tests/closed_loop.rs has it: force-mode breakout from 10 m.
fn short(duration: f64, faults: Vec<FaultSpec>) -> ScenarioFile {
    let mut f = ScenarioFile::default();
    f.scenario.name = "short".into();
    f.scenario.seabed_depth = 10.0;
    f.scenario.initial_flow = 0.3;
    f.scenario.breakout_mode = BreakoutMode::Force;
    f.scenario.duration = duration;
    f.faults = faults;
    f.validate().expect("valid");
    f
}

#[derive(Default)]
struct Truths(Vec<Truth>);
impl Sink for Truths {
    fn truth(&mut self, t: &Truth) {
        self.0.push(*t);
    }
}

#[test]
fn a_fault_changes_nothing_before_its_window_opens() {
    let fault = FaultSpec {
        start: 30.0,
        end: Some(40.0),
        valve: Some(plant_sim::faults::Valve::Dump),
        mode: "stuck_open".into(),
        ..FaultSpec::default()
    };
    let mut plain = Truths::default();
    let mut faulty = Truths::default();
    run(
        &short(60.0, vec![]),
        &RunOptions::default(),
        &mut plain,
        |_| {},
    );
    run(
        &short(60.0, vec![fault]),
        &RunOptions::default(),
        &mut faulty,
        |_| {},
    );
    let before = |t: &Truths| {
        t.0.iter()
            .filter(|x| x.time.as_secs_f64() <= 30.0)
            .copied()
            .collect::<Vec<_>>()
    };
    assert_eq!(before(&plain), before(&faulty));
    let at = |t: &Truths, s: f64| {
        t.0.iter()
            .find(|x| x.time.as_secs_f64() >= s)
            .unwrap()
            .gas_free
    };
    // Then the dump valve, stuck open at its 3 Nm3/s, empties the bags (about 5 Nm3 in them).
    let (a, b) = (at(&faulty, 40.0), at(&plain, 40.0));
    assert!(a < 0.01 && b > 4.0, "gas {a} with the fault, {b} without");
}

fn valves(fill: f64, dump: f64) -> PlantInputs {
    PlantInputs {
        valve: ValveCommand { fill, dump },
        ..PlantInputs::default()
    }
}

#[test]
fn valve_faults_override_the_command() {
    let spec = |valve, mode: &str, flow: Option<f64>| FaultSpec {
        start: 1.0,
        end: Some(3.0),
        valve: Some(valve),
        mode: mode.into(),
        flow,
        ..FaultSpec::default()
    };
    use plant_sim::faults::Valve::{Dump, Fill};
    let file = short(
        10.0,
        vec![
            spec(Fill, "stuck_shut", None),
            spec(Dump, "stuck_open", Some(0.05)),
        ],
    );
    let mut plant = Plant::new(&file);
    let mut at = Vec::new();
    for k in 0..5000 {
        plant.step(&valves(0.3, 0.0));
        if k % 500 == 499 {
            let t = plant.truth();
            at.push((t.time.as_secs_f64(), t.fill_flow, t.dump_flow));
        }
    }
    // 0.2 s valve lag: by 0.5 s the fill is near 0.3; in the window it decays to 0, the dump
    // rises to 0.05; after it, back to the command.
    let near = |x: f64, y: f64| (x - y).abs() < 0.01;
    let (_, f05, d05) = at[0];
    assert!(
        near(f05, 0.3 * (1.0 - (-2.5f64).exp())) && d05 == 0.0,
        "{at:?}"
    );
    let (_, f25, d25) = at[4];
    assert!(near(f25, 0.0) && near(d25, 0.05), "{at:?}");
    let (_, f45, d45) = at[8];
    assert!(near(f45, 0.3) && near(d45, 0.0), "{at:?}");
}

#[test]
fn an_external_force_moves_the_free_vessel_and_adds_to_the_inputs_push() {
    // Free of the seabed, near neutral: from the state of a run just after breakout.
    let file = short(60.0, vec![]);
    let mut plant = Plant::new(&file);
    while plant.on_seabed() {
        plant.step(&valves(0.3, 0.0));
    }
    let x0 = *plant.state();
    let push = |faults: Vec<FaultSpec>, extra: f64| {
        let mut p = Plant::with_faults(
            &file,
            FaultSchedule::from_specs(&faults).expect("valid schedule"),
        );
        p.set_state(x0, false);
        let mut inputs = valves(0.0, 0.0);
        inputs.external_heave = extra;
        for _ in 0..2000 {
            p.step(&inputs);
        }
        p.truth().depth
    };
    let down = FaultSpec {
        start: 0.0,
        force: Some(plant_sim::faults::ForceTarget::Vessel),
        mode: "external".into(),
        heave: Some(5000.0),
        ..FaultSpec::default()
    };
    let none = push(vec![], 0.0);
    let by_fault = push(vec![down], 0.0);
    let by_input = push(vec![], 5000.0);
    assert!(by_fault > none + 0.1, "{by_fault} vs {none}");
    // The schedule's force enters the equations exactly as the input's does.
    assert_eq!(by_fault, by_input);
}

#[test]
fn the_can_depth_sensor_off_leaves_the_serial_backup_reporting() {
    let off = FaultSpec {
        start: 2.0,
        end: Some(4.0),
        sensor: Some(SensorDevice::HullPressure),
        mode: "off".into(),
        ..FaultSpec::default()
    };
    let mut plant = Plant::new(&short(10.0, vec![off]));
    let (mut can, mut serial) = (Vec::new(), Vec::new());
    for _ in 0..6000 {
        let out = plant.step(&valves(0.3, 0.0));
        let t = out.time.as_secs_f64();
        for r in out.readings {
            if r.value.sensor() == SensorId::HullPressure {
                can.push(r.sampled_at.as_secs_f64());
            }
        }
        for r in out.backup_readings {
            match r.value {
                Measurement::HullPressure { pressure } => {
                    // The backup reads the same water: 10 m of it, within its noise.
                    let depth = (pressure - 101_325.0) / (1025.0 * 9.81);
                    assert!((depth - 10.0).abs() < 0.1, "{depth} m at {t} s");
                    serial.push(r.sampled_at.as_secs_f64());
                }
                Measurement::Inclination { pitch, .. } => assert!(pitch.abs() < 0.01),
                other => panic!("the serial line carries no {other:?}"),
            }
        }
    }
    let count = |v: &[f64], a: f64, b: f64| v.iter().filter(|&&t| t >= a && t < b).count();
    assert_eq!(count(&can, 2.0, 4.0), 0);
    assert_eq!(count(&can, 0.0, 2.0), 40);
    assert_eq!(count(&can, 4.0, 5.9), 38);
    assert_eq!(count(&serial, 2.0, 4.0), 20, "10 Hz backup in the window");
}

#[test]
fn the_log_carries_the_faults_and_the_report_rebuilds_them() {
    let file = load("fill-valve-stuck-open");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut sink = McapSink::create(&path, &file).unwrap();
    let summary = run(&file, &RunOptions::default(), &mut sink, |_| {});
    sink.finish(&summary).unwrap();

    let log = logbook::LogFile::open(&path).unwrap();
    let transitions: Vec<FaultTransition> = log
        .decode::<FaultTransition>(topics::FAULTS)
        .unwrap()
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    let times: Vec<(f64, bool)> = transitions
        .iter()
        .map(|t| (t.time.as_secs_f64(), t.active))
        .collect();
    assert_eq!(times, vec![(300.0, true), (400.0, false)]);
    assert_eq!(transitions[0].target, "valve fill");
    assert_eq!(transitions[0].mode, "stuck_open");
    assert_eq!(transitions[0].time, SimTime::from_secs_f64(300.0));

    let meta = log.metadata().unwrap();
    let schedule: FaultSchedule = serde_json::from_str(&meta[topics::META_FAULTS]["json"]).unwrap();
    assert_eq!(schedule, file.fault_schedule().unwrap());

    let trace = RunTrace::from_log(&path).unwrap();
    let rebuilt = trace.summary.expect("the verdict is in the log");
    // The JSON round trip may move a figure by an ulp: compare what the report prints.
    let lines = |s: &Summary| s.faults.iter().map(|f| f.line()).collect::<Vec<_>>();
    assert_eq!(lines(&rebuilt), lines(&summary));
    assert_eq!(rebuilt.faults.len(), 1);
    let text = report::summary_text(std::slice::from_ref(&rebuilt));
    assert!(
        text.contains("FAULT faults[0] 300.0 s .. 400.0 s: valve fill stuck_open"),
        "{text}"
    );
    let tables = report::tables(std::slice::from_ref(&rebuilt));
    let faults = tables
        .iter()
        .find(|t| t.caption.contains("faults"))
        .expect("a faults table");
    assert_eq!(faults.rows.len(), 1);
    assert_eq!(faults.rows[0][8], "PASS");
    // A run without faults has no faults table.
    let plain = run(
        &short(30.0, vec![]),
        &RunOptions::default(),
        &mut Discard,
        |_| {},
    );
    assert!(report::fault_table(&[plain]).is_none());
}

#[test]
fn the_bench_run_only_expectations_fail_when_their_outcome_is_missing() {
    use bench::judge::{HilObservations, check_hil_expectations};
    use plant_sim::config::Expect;
    use plant_sim::device::{DeviceEvent, DeviceEventKind};
    use protocols::time::SimTime;
    let file = ScenarioFile::load(&faults_dir().join("hil-command-link-drop.toml")).unwrap();
    let mut plant = Plant::new(&file);
    let mut truth = vec![plant.truth()];
    let inputs = PlantInputs {
        valve: protocols::valve::ValveCommand {
            fill: 0.1,
            dump: 0.0,
        },
        ..PlantInputs::default()
    };
    for _ in 0..5000 {
        plant.step(&inputs);
        truth.push(plant.truth());
    }
    let expect = Expect {
        hil_only: true,
        device_events: vec!["fail_safe_engaged".into()],
        board_events: vec!["sensor_fallback".into()],
        failsafe_valves_shut: true,
        nmea_all_intact_arrive: true,
        ..Expect::default()
    };
    let engaged = [DeviceEvent {
        time: SimTime::from_secs_f64(1.0),
        kind: DeviceEventKind::FailSafeEngaged { last_command: None },
    }];
    let texts = ["hull_pressure stale: serial backup".to_string()];
    // Everything there: nothing missed, but the valve was open after the fail-safe engaged.
    let seen = HilObservations {
        device_events: &engaged,
        truth: &truth,
        valve_time_constant: file.vessel.gas.valve_time_constant,
        nmea_intact_sent: 10,
        nmea_arrived: 10,
        board_events: &["sensor_fallback"],
        board_texts: &texts,
    };
    let missed = check_hil_expectations(&expect, &seen);
    assert_eq!(missed.len(), 1, "{missed:?}");
    assert!(missed[0].starts_with("valves open at"), "{missed:?}");
    // Nothing there: each key says what it missed.
    let missed = check_hil_expectations(
        &expect,
        &HilObservations {
            device_events: &[],
            nmea_arrived: 9,
            board_events: &[],
            board_texts: &[],
            ..seen
        },
    );
    assert_eq!(missed.len(), 4, "{missed:?}");
    assert!(missed[0].contains("fail_safe_engaged"));
    assert!(missed[1].contains("sensor_fallback"));
    assert!(missed[2].contains("never engaged"));
    assert!(missed[3].contains("only 9 arrived"));
}
