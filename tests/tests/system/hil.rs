//! Hardware in the loop with the virtual board: `bench run` starts `plant-sim` and
//! `bench controller` as processes on a virtual CAN bus and ptys, in lockstep. Checked here:
//! the same scenario and seed give the trajectory of `bench sim` (depth within 1 cm
//! throughout), and the run's log carries the bus, the truth and the timing.
//!
//! The binaries are taken from the target folder this test runs from, built first if missing
//! (`cargo build -p bench -p plant-sim` in the same profile).

use std::path::{Path, PathBuf};
use std::process::Command;

use bench::sim::{RunOptions, run};
use bench::sink::Sink;
use logbook::LogFile;
use plant_sim::{ScenarioFile, Truth};

use test_support::{bin_dir, workspace};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[derive(Default)]
struct Truths(Vec<Truth>);
impl Sink for Truths {
    fn truth(&mut self, t: &Truth) {
        self.0.push(*t);
    }
}

/// `bench sim`'s loop (bench::sim::run) with the two things the bus changes made optional:
/// readings stamped with their delivery time instead of their sampling time (the board stamps
/// them with the Sync's time), and values passed through their CAN frame (the DBC's
/// resolution), for the readings and for the valve commands. Truth at 20 Hz on the grid `bench sim` uses.
fn in_process(
    file: &ScenarioFile,
    stamp_delivered: bool,
    readings_via_can: bool,
    commands_via_can: bool,
) -> Vec<Truth> {
    use plant_sim::{Plant, PlantInputs};
    use protocols::catalog;
    use protocols::time::SimTime;
    let mut plant = Plant::new(file);
    let mut ctrl = bench::sim::make_controller(file);
    let step_ns = plant.step_nanos();
    let end = SimTime::from_secs_f64(file.scenario.duration);
    let ctrl_ns = ((1e9 / file.controller.rate).round() as u64).max(step_ns);
    let truth_ns = 50_000_000u64;
    let mut next_ctrl = SimTime::ZERO.plus_nanos(ctrl_ns);
    let mut next_truth = SimTime::ZERO.plus_nanos(truth_ns);
    let mut inputs = PlantInputs::default();
    let mut out = vec![plant.truth()];
    inputs.valve = ctrl.tick(SimTime::ZERO).command;
    if commands_via_can {
        let f = catalog::command_to_frame(&inputs.valve, 0).frame;
        if let Ok(catalog::Decoded::ValveCommand { command, .. }) = catalog::from_frame(&f) {
            inputs.valve = command;
        }
    }
    while plant.time() < end {
        let o = plant.step(&inputs);
        let now = o.time;
        for r in o.readings {
            let mut r = *r;
            if readings_via_can {
                let f = catalog::reading_to_frame(&r, 0).unwrap().frame;
                r = catalog::from_frame(&f)
                    .unwrap()
                    .into_reading(r.sampled_at)
                    .unwrap();
            }
            if stamp_delivered {
                r.sampled_at = now;
            }
            ctrl.on_reading(&r);
        }
        let periodic = now >= next_ctrl;
        if periodic || ctrl.wants_tick() {
            inputs.valve = ctrl.tick(now).command;
            if commands_via_can {
                let f = catalog::command_to_frame(&inputs.valve, 0).frame;
                if let Ok(catalog::Decoded::ValveCommand { command, .. }) = catalog::from_frame(&f)
                {
                    inputs.valve = command;
                }
            }
            if periodic {
                next_ctrl = next_ctrl.plus_nanos(ctrl_ns);
            }
        }
        if now >= next_truth {
            out.push(plant.truth());
            next_truth = next_truth.plus_nanos(truth_ns);
        }
    }
    out
}

/// Largest depth difference and when.
fn worst_depth(a: &[Truth], b: &[Truth]) -> (f64, f64) {
    let mut worst = (0.0f64, 0.0f64);
    for (a, b) in a.iter().zip(b) {
        assert_eq!(a.time, b.time);
        let d = (a.depth - b.depth).abs();
        if d > worst.0 {
            worst = (d, a.time.as_secs_f64());
        }
    }
    worst
}

const SHORT: &str = "tests/fixtures/hil/short-30.toml";

fn bench_run(scenario: &str, out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(bin_dir().join("bench"))
        .current_dir(workspace())
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn lockstep_run_follows_the_in_process_trajectory() {
    let path = workspace().join(SHORT);
    let file = ScenarioFile::load(&path).unwrap();
    let mut reference = Truths::default();
    let sim_summary = run(&file, &RunOptions::default(), &mut reference, |_| {});

    let out = temp("lockstep");
    let res = bench_run(SHORT, &out, &["--lockstep"]);
    let stdout = String::from_utf8_lossy(&res.stdout);
    let stderr = String::from_utf8_lossy(&res.stderr);
    // The short scenario ends mid-ascent: both judges fail it on the hold, the same way.
    assert!(!sim_summary.pass);
    assert_eq!(res.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(stdout.contains("x real time"), "{stdout}");

    let log = LogFile::open(&out.join("hil-short-30.mcap")).unwrap();
    let hil: Vec<Truth> = log
        .decode::<Truth>("/plant/truth")
        .unwrap()
        .into_iter()
        .map(|(_, t)| t)
        .collect();
    // The same 20 Hz grid, plus the final state the run appends.
    assert!(
        hil.len() >= reference.0.len(),
        "{} < {}",
        hil.len(),
        reference.0.len()
    );
    let worst = worst_depth(&reference.0, &hil);
    // Where the difference comes from: the in-process loop with the bus's changes. The DBC's
    // resolution explains all of it: with readings and commands passed through their frames
    // the in-process loop is the HIL run to round-off (1e-15 m). Either alone leaves a
    // difference of the same 0.4 mm (any perturbation of that size grows to it over the
    // ascent), and the readings' time stamp (sampling or delivery) changes nothing measurable.
    for (delivered, readings, commands) in [
        (false, false, false),
        (true, false, false),
        (false, true, false),
        (false, false, true),
        (true, true, true),
    ] {
        let w = worst_depth(&in_process(&file, delivered, readings, commands), &hil);
        eprintln!(
            "in process, stamped at {}, readings {}, commands {}: largest depth difference to HIL {:.3e} m at {:.2} s",
            if delivered { "delivery" } else { "sampling" },
            if readings { "through CAN" } else { "exact" },
            if commands { "through CAN" } else { "exact" },
            w.0,
            w.1
        );
    }
    let through_can = worst_depth(&in_process(&file, true, true, true), &hil);
    assert!(through_can.0 < 1e-9, "{through_can:?}");
    eprintln!(
        "largest depth difference: {:.3e} m at {:.2} s",
        worst.0, worst.1
    );
    assert!(
        worst.0 < 0.01,
        "depth differs by {:.4} m at {:.2} s",
        worst.0,
        worst.1
    );
    // Breakout at the same instant in both (the plant's own event).
    let meta = log.metadata().unwrap();
    let summary: bench::judge::Summary = serde_json::from_str(&meta["summary"]["json"]).unwrap();
    assert_eq!(summary.breakout_time, sim_summary.breakout_time);
    assert!(
        (summary.max_ascent_speed - sim_summary.max_ascent_speed).abs() < 0.01,
        "{} vs {}",
        summary.max_ascent_speed,
        sim_summary.max_ascent_speed
    );

    // The bus is in the log: the Syncs and commands of every instant the plant and the board
    // met (event-driven: 130 a simulated second), the sensor frames.
    let msgs = log.messages().unwrap();
    let count = |topic: &str| msgs.iter().filter(|m| m.topic == topic).count();
    assert!(count("/can/frames") > 100_000, "{}", count("/can/frames"));
    assert!(count("/sensors/hull_pressure") > 3_000);
    assert_eq!(count("/hil/timing"), 1);
}

/// The `/hil/timing` record of a run's log (the plant's counts, the bus, the NMEA line).
fn timing_record(log: &LogFile) -> serde_json::Value {
    let msgs = log.messages().unwrap();
    let m = msgs.iter().find(|m| m.topic == "/hil/timing").unwrap();
    serde_json::from_slice(&m.data).unwrap()
}

/// Runs a HIL fault scenario of `scenarios/faults/` and checks that `bench run` found its
/// `[expect]` outcome met (the bench-run-only keys included).
fn run_fault(name: &str) -> (std::process::Output, LogFile) {
    let out = temp(name);
    let res = bench_run(&format!("scenarios/faults/{name}.toml"), &out, &[]);
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert!(
        stdout.contains("expected outcome met"),
        "{name}: {stdout}\n{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let log = LogFile::open(&out.join(format!("{name}.mcap"))).unwrap_or_else(|e| {
        panic!(
            "{e}\n{}\n{}",
            String::from_utf8_lossy(&res.stdout),
            String::from_utf8_lossy(&res.stderr)
        )
    });
    (res, log)
}

#[test]
fn can_depth_off_mid_ascent_the_board_holds_on_the_serial_backup() {
    let (res, log) = run_fault("hil-can-depth-off");
    let stdout = String::from_utf8_lossy(&res.stdout);
    assert_eq!(res.status.code(), Some(0), "{stdout}");
    // The CAN transducer really went quiet at 80 s ...
    let hull: Vec<(u64, serde_json::Value)> = log.decode("/sensors/hull_pressure").unwrap();
    assert!(hull.iter().all(|(t, _)| *t <= 80_000_000_000));
    assert!(hull.len() > 1000);
    // ... while the backup line carried its sentences to the board, and the judge passed the
    // hold (arrival near 120 s, long after the fault).
    let rec = timing_record(&log);
    let sent = rec["device"]["nmea_sentences"].as_u64().unwrap();
    assert!(sent > 5000, "{rec}");
    assert_eq!(rec["nmea"]["sentences"].as_u64(), Some(sent), "{rec}");
    let meta = log.metadata().unwrap();
    let summary: bench::judge::Summary = serde_json::from_str(&meta["summary"]["json"]).unwrap();
    assert!(summary.pass, "{:?}", summary.failures);
    assert!(summary.hold_from.unwrap() > 80.0);
}

#[test]
fn command_link_drop_the_plant_fail_safe_shuts_the_valves() {
    let (res, log) = run_fault("hil-command-link-drop");
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(stderr.contains("FAIL-SAFE"), "{stderr}");
    // The event, 500 ms after the last command (79.999 s, the answer to the Sync at that time).
    let events: Vec<(u64, serde_json::Value)> = log.decode("/plant/device").unwrap();
    assert_eq!(events.len(), 1, "{events:?}");
    assert_eq!(events[0].1["event"], "fail_safe_engaged");
    assert_eq!(events[0].0, 80_499_000_000);
    let rec = timing_record(&log);
    assert_eq!(rec["device"]["failsafe_engaged"].as_u64(), Some(1));
    // Every command after the fault was lost at the plant, none was waited for in vain.
    assert!(
        rec["device"]["can_lost_in"].as_u64().unwrap() >= 119_000,
        "{rec}"
    );
    assert_eq!(rec["timing"]["answer_timeouts"].as_u64(), Some(0), "{rec}");
    // And the valves closed from then on, whatever the board asked for (each a first-order lag
    // of 0.2 s: after 3 s, 15 time constants, nothing flows), until the vessel, its gas
    // expanding, breached the surface (where the bags purge).
    let truth: Vec<(u64, Truth)> = log.decode("/plant/truth").unwrap();
    let after: Vec<&Truth> = truth
        .iter()
        .filter(|(t, s)| *t >= 83_500_000_000 && !s.breached)
        .map(|(_, t)| t)
        .collect();
    assert!(after.len() > 100, "{}", after.len());
    for t in &after {
        assert!(
            t.fill_flow < 1e-6 && t.dump_flow < 1e-6,
            "valves open at {}: {} {}",
            t.time,
            t.fill_flow,
            t.dump_flow
        );
    }
    let before = truth
        .iter()
        .filter(|(t, _)| *t > 60_000_000_000 && *t < 80_000_000_000)
        .any(|(_, t)| t.fill_flow > 0.0 || t.dump_flow > 0.0);
    assert!(before, "the board was using the valves before the fault");
}

#[test]
fn serial_corruption_at_one_percent_every_intact_sentence_arrives() {
    let (res, log) = run_fault("hil-nmea-corruption");
    assert_eq!(
        res.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&res.stdout)
    );
    let rec = timing_record(&log);
    let d = &rec["device"];
    let sent = d["nmea_sentences"].as_u64().unwrap();
    let intact = d["nmea_intact"].as_u64().unwrap();
    let corrupted = d["nmea_bytes_corrupted"].as_u64().unwrap();
    let bytes = d["nmea_bytes"].as_u64().unwrap();
    let n = &rec["nmea"];
    let arrived = n["sentences"].as_u64().unwrap();
    eprintln!(
        "sent {sent}, intact {intact}, arrived {arrived}, bad checksum {}, malformed {}",
        n["bad_checksum"], n["malformed"]
    );
    // About 1 % of the bytes, so about a third of the 35-byte sentences, were hit.
    let rate = corrupted as f64 / bytes as f64;
    assert!((0.008..0.012).contains(&rate), "{rate}");
    assert!(intact < sent * 9 / 10);
    // Every intact sentence arrived; the few more that did had only their line ending hit (a
    // CR turned into other whitespace, which the decoder trims), never their checksummed text.
    assert!(arrived >= intact, "{arrived} < {intact}");
    assert!(
        arrived - intact <= (sent - intact) / 20,
        "{arrived} vs {intact}"
    );
    assert!(n["bad_checksum"].as_u64().unwrap() > 0);
}

#[test]
fn realtime_run_reports_its_timing_and_the_board_commands_at_its_rate() {
    let out = temp("realtime");
    let res = bench_run("tests/fixtures/hil/realtime-3s.toml", &out, &["--realtime"]);
    let stdout = String::from_utf8_lossy(&res.stdout);
    // Three seconds end on the seabed: the judge fails the run, as bench sim would.
    assert_eq!(res.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("send jitter p50/p99/max"), "{stdout}");
    let log = LogFile::open(&out.join("hil-realtime-3s.mcap")).unwrap();
    let rec = timing_record(&log);
    let t = &rec["timing"];
    assert_eq!(t["realtime"], true);
    // One figure per step (no figures asserted: they depend on the machine).
    assert_eq!(t["step_exec"]["count"].as_u64(), Some(3000), "{rec}");
    assert_eq!(t["send_jitter"]["count"].as_u64(), Some(3000), "{rec}");
    assert_eq!(t["round_trip"]["count"].as_u64(), Some(0), "{rec}");
    let d = &rec["device"];
    assert_eq!(d["steps"].as_u64(), Some(3000));
    // The board ticks on its own clock at 50 Hz; the plant takes every command it sends.
    let commands = d["commands"].as_u64().unwrap();
    assert!(commands > 50, "{rec}");
    assert_eq!(d["failsafe_engaged"].as_u64(), Some(0), "{rec}");
    assert_eq!(rec["bus"]["syncs"].as_u64(), Some(3001), "{rec}");
}

/// `scenario` (a path from the workspace) cut to `duration` seconds, with `faults` (TOML
/// `[[faults]]` tables) added, written to `dir`.
fn shortened(scenario: &str, duration: f64, faults: &str, dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(workspace().join(scenario)).unwrap();
    let mut cut = String::new();
    let mut replaced = false;
    for line in text.lines() {
        if line.starts_with("duration = ") && !replaced {
            cut += &format!("duration = {duration:.1}\n");
            replaced = true;
        } else {
            cut += line;
            cut += "\n";
        }
    }
    assert!(replaced, "{scenario} has no duration line");
    // `[[faults]]` before `[expect]`, so they are not read as keys of that table.
    let cut = match cut.find("\n[expect]") {
        Some(at) => format!("{}\n{faults}{}", &cut[..at], &cut[at..]),
        None => format!("{cut}\n{faults}"),
    };
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join(Path::new(scenario).file_name().unwrap());
    std::fs::write(&path, cut).unwrap();
    path
}

/// Every message of a log by topic, (log time, bytes) in the log's order.
fn by_topic(log: &LogFile) -> std::collections::BTreeMap<String, Vec<(u64, Vec<u8>)>> {
    let mut topics = std::collections::BTreeMap::<String, Vec<(u64, Vec<u8>)>>::new();
    for m in log.messages().unwrap() {
        topics
            .entry(m.topic)
            .or_default()
            .push((m.log_time, m.data));
    }
    topics
}

/// Event-driven lockstep (the default: a round trip only at the instants something crosses the
/// bus) writes what per-step lockstep writes, to the bit: the truth records, the plant's events,
/// every sensor reading, the board's commands and phase, the fail-safe's events, the verdict.
/// Only the bus log (fewer Syncs and answers) and the wall-clock figures differ. A paper case
/// through breakout, the command-link drop (the fail-safe 500 ms after the last command), and
/// a case with random CAN frame loss and error frames around breakout and NMEA corruption
/// throughout (the faults' random draws must fall on the same frames and steps).
#[test]
fn event_driven_lockstep_writes_what_per_step_lockstep_writes() {
    let dir = temp("event-driven");
    let random_faults = "[[faults]]\nstart = 100.5\nend = 102.5\nlink = \"can\"\n\
                         mode = \"frame_loss\"\nprobability = 0.3\n\n\
                         [[faults]]\nstart = 101.0\nend = 103.0\nlink = \"can\"\n\
                         mode = \"error_frames\"\nrate = 50.0\n\n\
                         [[faults]]\nstart = 0.0\nlink = \"nmea\"\n\
                         mode = \"corruption\"\nprobability = 0.01\n\n";
    let cases = [
        ("paper", shortened(SHORT, 115.0, "", &dir.join("paper"))),
        (
            "command link drop",
            shortened(
                "scenarios/faults/hil-command-link-drop.toml",
                90.0,
                "",
                &dir.join("drop"),
            ),
        ),
        (
            "random link faults",
            shortened(SHORT, 110.0, random_faults, &dir.join("random")),
        ),
    ];
    for (what, scenario) in &cases {
        let file = ScenarioFile::load(scenario).unwrap();
        let stem = file.scenario.name.clone();
        let run_mode = |mode: &str, extra: &[&str]| {
            let out = scenario.parent().unwrap().join(mode);
            let res = bench_run(scenario.to_str().unwrap(), &out, extra);
            assert!(
                matches!(res.status.code(), Some(0 | 1)),
                "{what} {mode}: {}\n{}",
                String::from_utf8_lossy(&res.stdout),
                String::from_utf8_lossy(&res.stderr)
            );
            (
                res,
                LogFile::open(&out.join(format!("{stem}.mcap"))).unwrap(),
            )
        };
        let (ev_res, ev) = run_mode("event", &["--lockstep"]);
        let (ps_res, ps) = run_mode("per-step", &["--lockstep", "--per-step"]);
        assert_eq!(ev_res.status.code(), ps_res.status.code(), "{what}");
        let (a, b) = (by_topic(&ev), by_topic(&ps));
        assert_eq!(
            a.keys().collect::<Vec<_>>(),
            b.keys().collect::<Vec<_>>(),
            "{what}: the same channels"
        );
        for (topic, msgs) in &a {
            let theirs = &b[topic];
            match topic.as_str() {
                // Fewer Syncs and answers on the bus, other wall-clock figures.
                "/can/frames" | "/hil/timing" => {}
                // Lines from the truth link and the bus, in the order the bench read them.
                "/log" => {
                    let (mut x, mut y) = (msgs.clone(), theirs.clone());
                    x.sort();
                    y.sort();
                    assert_eq!(x, y, "{what}: {topic}");
                }
                _ => {
                    assert_eq!(msgs.len(), theirs.len(), "{what}: {topic}");
                    if let Some(i) = msgs.iter().zip(theirs).position(|(x, y)| x != y) {
                        panic!(
                            "{what}: {topic} differs at message {i}: event-driven {} {}, per step {} {}",
                            msgs[i].0,
                            String::from_utf8_lossy(&msgs[i].1),
                            theirs[i].0,
                            String::from_utf8_lossy(&theirs[i].1)
                        );
                    }
                }
            }
        }
        let meta = |log: &LogFile| log.metadata().unwrap()["summary"]["json"].clone();
        assert_eq!(meta(&ev), meta(&ps), "{what}: the verdict");
        // What the run's own figures say: one round trip a step against one an instant.
        let (te, tp) = (timing_record(&ev), timing_record(&ps));
        let trips = |t: &serde_json::Value| t["timing"]["round_trip"]["count"].as_u64().unwrap();
        let steps = tp["device"]["steps"].as_u64().unwrap();
        assert_eq!(te["device"]["steps"].as_u64(), Some(steps), "{what}");
        // Per step: one a step and the one before the first, but for the Syncs a CAN fault
        // took (nothing answers those).
        let lost_syncs = steps + 1 - trips(&tp);
        if *what == "random link faults" {
            assert!(lost_syncs > 0, "{what}: no Sync lost");
        } else {
            assert_eq!(lost_syncs, 0, "{what}: per step");
        }
        assert_eq!(tp["timing"]["per_step"], true);
        assert_eq!(te["timing"]["per_step"], false);
        let per_second = trips(&te) as f64 / file.scenario.duration;
        eprintln!(
            "{what}: {} round trips event-driven ({per_second:.1} a simulated second), {} per step",
            trips(&te),
            trips(&tp)
        );
        assert!(
            trips(&te) * 4 < trips(&tp),
            "{what}: {} round trips event-driven",
            trips(&te)
        );
        let stdout = String::from_utf8_lossy(&ev_res.stdout);
        assert!(stdout.contains("per simulated second"), "{stdout}");
        for line in [
            "lockstep (event-driven) round trip",
            "lockstep (per step) round trip",
        ] {
            let text = if line.contains("event") {
                stdout.to_string()
            } else {
                String::from_utf8_lossy(&ps_res.stdout).to_string()
            };
            assert!(text.contains(line), "{text}");
        }
        // The faults drew the same: the same frames lost both ways, the same error frames and
        // corrupted bytes; and they did draw.
        if *what == "random link faults" {
            for key in [
                "can_lost_out",
                "can_lost_in",
                "error_frames",
                "nmea_bytes_corrupted",
            ] {
                let n = tp["device"][key].as_u64().unwrap();
                assert!(n > 0, "{what}: no {key}");
                assert_eq!(te["device"][key].as_u64(), Some(n), "{what}: {key}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
