//! Scenario files: defaults (MODEL.md section 4), the shipped scenarios (section 7), and the
//! refusal of bad files as data: each fixture in `tests/fixtures/bad-scenarios/` has its
//! expected key, reason and kind in `expected.toml` beside it.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use plant_sim::config::{BreakoutMode, ControllerKind};
use plant_sim::{ConfigError, ScenarioFile};

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bad_dir() -> PathBuf {
    crate_dir().join("fixtures/bad-scenarios")
}

fn fixture_stems(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .expect("fixture directory")
        .map(|e| e.expect("dir entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .filter(|p| p.file_name().is_some_and(|n| n != "expected.toml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect()
}

fn expectations() -> toml::Table {
    let path = bad_dir().join("expected.toml");
    let text = std::fs::read_to_string(&path).expect("expected.toml");
    text.parse::<toml::Table>().expect("expected.toml parses")
}

#[test]
fn every_bad_fixture_has_an_expectation_and_every_expectation_a_fixture() {
    let files = fixture_stems(&bad_dir());
    let expected: BTreeSet<String> = expectations().keys().cloned().collect();
    assert_eq!(files, expected);
    // The list is covered.
    for required in [
        "unknown-top-level-key",
        "unknown-nested-key",
        "wrong-type-mass",
        "negative-mass",
        "capacity-below-neutral",
        "syntax-error",
        "schedule-not-increasing",
    ] {
        assert!(files.contains(required), "missing fixture {required}");
    }
}

#[test]
fn bad_scenario_files_are_refused_naming_the_file_the_key_and_the_reason() {
    let mut failures = Vec::new();
    for (stem, exp) in &expectations() {
        let file_name = format!("{stem}.toml");
        let path = bad_dir().join(&file_name);
        let exp = exp.as_table().expect("a table per fixture");
        let key = exp["key"].as_str().expect("key");
        let reason = exp["reason"].as_str().expect("reason");
        let kind = exp["kind"].as_str().expect("kind");
        let err = match ScenarioFile::load(&path) {
            Ok(_) => {
                failures.push(format!("{file_name}: accepted"));
                continue;
            }
            Err(e) => e,
        };
        let msg = err.to_string();
        let mut check = |ok: bool, what: &str| {
            if !ok {
                failures.push(format!("{file_name}: {what}: got {msg:?}"));
            }
        };
        check(msg.contains(&file_name), "names the file");
        check(
            err.key() == key,
            &format!("key {key:?} (got {:?})", err.key()),
        );
        check(msg.contains(key), &format!("message names the key {key:?}"));
        check(msg.contains(reason), &format!("reason {reason:?}"));
        let got_kind = match err {
            ConfigError::Io { .. } => "io",
            ConfigError::Parse { .. } => "parse",
            ConfigError::Invalid { .. } => "invalid",
        };
        check(got_kind == kind, &format!("kind {kind} (got {got_kind})"));
        if let Some(line) = exp.get("line") {
            let line = line.as_integer().expect("line is an integer");
            check(
                msg.contains(&format!("line {line}:")),
                &format!("points at line {line}"),
            );
        }
        // The same text through `parse` gives the same error.
        let text = std::fs::read_to_string(&path).unwrap();
        let again = ScenarioFile::parse(&text, &path).unwrap_err();
        check(again.to_string() == msg, "parse and load agree");
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn a_missing_file_is_an_io_error_naming_it() {
    let path = bad_dir().join("no-such-scenario.toml");
    let err = ScenarioFile::load(&path).unwrap_err();
    assert!(matches!(err, ConfigError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("no-such-scenario.toml"), "{err}");
}

#[test]
fn an_empty_file_gives_every_model_md_default() {
    let path = crate_dir().join("fixtures/empty.toml");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "");
    let f = ScenarioFile::load(&path).expect("an empty file is a valid scenario");
    assert_eq!(f, ScenarioFile::default());

    // MODEL.md section 4, value by value.
    let v = &f.vessel;
    assert_eq!(v.mass, 9320.0);
    assert_eq!((v.length, v.beam), (6.0, 3.0));
    assert_eq!(v.inertia_yy, 1481.31);
    assert_eq!(
        (v.z_wdot, v.z_qdot, v.m_wdot, v.m_qdot),
        (-15.7e-3, -0.41e-3, -0.53e-3, -0.79e-3)
    );
    assert_eq!(v.displacement, 6.194);
    assert_eq!(v.drag_coefficient, 1.2);
    assert_eq!(v.drag_area(), 18.0);
    assert_eq!((v.x_g, v.z_g, v.x_b, v.z_b), (0.0, 0.0, 0.0, -0.1));
    assert_eq!((v.bags.x_lift, v.bags.z_lift), (0.1, -1.5));
    assert!((v.bags.capacity - 14.4).abs() < 1e-12);
    assert_eq!(
        (v.pitch_damping, v.heave_damping, v.buoyancy_depth_gradient),
        (-3000.0, 0.0, 0.0)
    );
    let gas = &v.gas;
    assert_eq!(
        (gas.fill_max, gas.dump_max, gas.valve_time_constant),
        (0.3, 3.0, 0.2)
    );
    assert_eq!(gas.supply, 60.0);
    let e = &f.environment;
    assert_eq!((e.water_density, e.gas_density), (1025.0, 1.017));
    assert_eq!((e.gravity, e.atmospheric_pressure), (9.81, 101_325.0));
    assert_eq!(e.breach_depth, 0.0);
    assert_eq!(e.purge_time_constant, 2.0);
    let s = &f.scenario;
    assert_eq!(s.k_p, 0.3);
    assert_eq!(s.breakout_mode, BreakoutMode::Force);
    assert_eq!(s.target_depth, 5.0);
    // Section 5.
    let c = &f.controller;
    assert_eq!(c.kind, ControllerKind::SlidingMode);
    assert_eq!((c.p_heave, c.p_depth), (-0.1, -0.2));
    assert_eq!((c.eta, c.phi_b), (0.5, 0.2));
    assert_eq!(c.v_ascent, 0.05);
    assert_eq!(c.rate, 50.0);
    // Section 6.
    let sn = &f.sensors;
    assert_eq!(sn.hull_pressure.rate, 20.0);
    assert_eq!(sn.hull_pressure.pressure.noise, 50.0);
    assert_eq!(sn.attitude.rate, 50.0);
    assert_eq!(sn.attitude.pitch.noise, 0.05);
    assert_eq!(sn.attitude.pitch_rate.noise, 0.1);
    assert_eq!(sn.bag_status.rate, 10.0);
    assert_eq!(sn.bag_status.pressure.noise, 100.0);
    assert_eq!(sn.gas_line.rate, 10.0);
    assert_eq!(sn.gas_line.flow.noise, 0.01);
    assert_eq!(sn.water_temperature.rate, 1.0);
    assert!(f.reference.is_none());
}

#[test]
fn whole_numbers_are_accepted_for_real_valued_keys() {
    let path = crate_dir().join("fixtures/integers.toml");
    let f = ScenarioFile::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(f.scenario.seabed_depth, 40.0);
    assert_eq!(f.vessel.mass, 9320.0);
    assert_eq!(f.scenario.duration, 100.0);
}

#[test]
fn the_shipped_scenarios_are_the_papers_cases() {
    // MODEL.md section 7: seabed depth, initial flow, breakout (= inflation) time, duration.
    let cases = [
        ("case1-30", 30.0, 0.15, 100.0, 1500.0),
        ("case1-40", 40.0, 0.1875, 80.0, 1500.0),
        ("case1-50", 50.0, 0.25, 60.0, 1500.0),
        ("case2-30", 30.0, 0.25, 60.0, 700.0),
        ("case2-40", 40.0, 0.25, 60.0, 800.0),
        ("case2-50", 50.0, 0.25, 60.0, 1000.0),
    ];
    let dir = crate_dir().join("../scenarios");
    for (name, depth, flow, t_b, duration) in cases {
        let path = dir.join(format!("{name}.toml"));
        let f = ScenarioFile::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let s = &f.scenario;
        assert_eq!(s.name, name);
        assert_eq!(s.seabed_depth, depth, "{name}");
        assert_eq!(s.initial_flow, flow, "{name}");
        assert_eq!(s.breakout_mode, BreakoutMode::Time, "{name}");
        assert_eq!(s.breakout_time, t_b, "{name}");
        assert_eq!(s.duration, duration, "{name}");
        assert_eq!(s.target_depth, 5.0, "{name}");
        // Everything else is the section 4 default.
        assert_eq!(f.vessel, plant_sim::config::Vessel::default(), "{name}");
        assert_eq!(
            f.environment,
            plant_sim::config::Environment::default(),
            "{name}"
        );
        assert_eq!(
            f.controller,
            plant_sim::config::ControllerConfig::default(),
            "{name}"
        );
        // Inflating at the scenario's flow, the plant releases at t_b if the lift exceeds G
        // then, else as soon as it does (MODEL.md section 3, mode `time`).
        let mut plant = plant_sim::Plant::new(&f);
        let inputs = plant_sim::PlantInputs {
            valve: protocols::valve::ValveCommand {
                fill: flow,
                dump: 0.0,
            },
            ..Default::default()
        };
        let mut at_t_b = None;
        let mut breakout = None;
        while breakout.is_none() && plant.time().as_secs_f64() < 2.0 * t_b {
            let out = plant.step(&inputs);
            breakout = out.events.iter().find_map(|e| match e.kind {
                plant_sim::EventKind::Breakout { lift_ratio, .. } => {
                    Some((e.time.as_secs_f64(), lift_ratio))
                }
                _ => None,
            });
            if at_t_b.is_none() && plant.time().as_secs_f64() >= t_b - 1e-9 {
                let fo = plant.forces();
                at_t_b = Some(fo.lift / fo.submerged_weight);
            }
        }
        let (t, ratio) = breakout.unwrap_or_else(|| panic!("{name}: no breakout"));
        let at_t_b = at_t_b.unwrap_or(ratio);
        if at_t_b > 1.0 {
            assert!(
                (t - t_b).abs() < 1e-9,
                "{name}: released at {t} s, not {t_b} s"
            );
        } else {
            assert!(
                t > t_b && (ratio - 1.0).abs() < 1e-6,
                "{name}: {t} s, {ratio} G"
            );
        }
        if depth == 30.0 {
            assert!(at_t_b > 1.3, "{name}: {at_t_b} G, the paper's 1.3 G snap");
        }
        if depth == 40.0 {
            assert!(
                at_t_b > 1.0 && at_t_b < 1.1,
                "{name}: barely above G: {at_t_b}"
            );
        }
        assert!(f.reference.is_some(), "{name}: the paper's figures");
    }
}

#[test]
fn a_scenario_round_trips_through_toml() {
    let mut f = ScenarioFile::default();
    f.scenario.seabed_depth = 42.0;
    f.vessel.bags.capacity = 20.0;
    f.controller.kind = ControllerKind::OpenLoop;
    f.controller.schedule = vec![plant_sim::config::ScheduleStep {
        t: 0.0,
        fill: 0.1,
        dump: 0.0,
    }];
    let text = toml::to_string(&f).expect("serialises");
    let back = ScenarioFile::parse(&text, Path::new("round-trip.toml")).unwrap_or_else(|e| {
        panic!("{e}\n{text}");
    });
    assert_eq!(back, f);
}

#[test]
fn every_shipped_scenario_file_loads() {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).expect("scenarios directory") {
            let p = e.expect("dir entry").path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e == "toml") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(&crate_dir().join("../scenarios"), &mut files);
    assert!(files.len() >= 6, "{files:?}");
    for p in files {
        // As the bench reads them: its controller's event names in `[expect]` are checked too.
        let f = bench::scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
        assert!(f.scenario.seabed_depth > f.scenario.target_depth);
    }
}
