//! `bench postmortem`: a bench recording against the bench's own verdict and truth, a
//! gateway-shaped MCAP recording, the real ArduSub field log, and bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

use bench::board::telemetry;
use bench::judge::Summary;
use bench::postmortem::{self, identify::Param, obs::Clock};
use bench::record::McapSink;
use bench::sim::{self, RunOptions};
use logbook::JsonLog;
use protocols::catalog::{self, messages};
use protocols::mavlink::Header;
use protocols::mavlink::dialect::salvage;
use protocols::sensor::Measurement;
use protocols::valve::ValveCommand;
use test_support::{field_log, workspace};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bench-pm-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A short nominal lift (12 m to 8 m, breakout near 52 s, holding from about 130 s), recorded
/// by `bench sim`'s loop in process.
const NOMINAL: &str = "[scenario]\nname = \"pm-nominal\"\nseabed_depth = 12.0\ninitial_flow = 0.15\ntarget_depth = 8.0\nduration = 200.0\nseed = 3\n";

fn record(dir: &Path, text: &str) -> (PathBuf, Summary) {
    let file = bench::scenario::parse(text, Path::new("pm.toml")).unwrap();
    let path = dir.join("run.mcap");
    let mut sink = McapSink::create(&path, &file).unwrap();
    let summary = sim::run(&file, &RunOptions::default(), &mut sink, |_| {});
    sink.finish(&summary).unwrap();
    (path, summary)
}

#[test]
fn a_bench_recording_resimulates_closely_and_agrees_with_the_bench() {
    let dir = temp("nominal");
    let (log, summary) = record(&dir, NOMINAL);
    assert!(summary.pass, "{:?}", summary.failures);
    let pm = postmortem::analyse(&[log], None).unwrap();
    assert_eq!(pm.obs.clock, Some(Clock::BenchTime));

    // The verdict from the measured signals is the bench's.
    assert_eq!(pm.analysis.pass, Some(true), "{:?}", pm.analysis.criteria);
    let peak = pm.analysis.ascent.peak(false).unwrap().0;
    assert!(
        (peak - summary.max_ascent_speed).abs() < 0.05,
        "measured peak ascent {peak} against the truth's {}",
        summary.max_ascent_speed
    );

    // Breakout: the board's report is the controller's detection; the independent detections
    // are close to the plant's release.
    let truth = summary.breakout_time.unwrap();
    let b = &pm.analysis.breakout;
    let (reported, _) = b.reported.clone().unwrap();
    assert!((reported - summary.detection_time.unwrap()).abs() < 1e-6);
    let by_depth = b.by_depth.unwrap();
    let by_accel = b.by_accel.unwrap();
    assert!((by_depth - truth).abs() < 0.25, "{by_depth} vs {truth}");
    assert!((by_accel - truth).abs() < 0.1, "{by_accel} vs {truth}");
    let hold = pm
        .obs
        .events
        .iter()
        .find(|e| e.kind == "hold_started")
        .unwrap();
    assert!((hold.t - summary.hold_phase_time.unwrap()).abs() < 1e-6);

    // The re-simulation from the recorded commands is the run again, up to the sensors' noise.
    let r = pm.resim.as_ref().unwrap();
    assert!(
        (r.breakout.unwrap() - truth).abs() < 0.01,
        "{:?}",
        r.breakout
    );
    let err = |name: &str| r.errors.iter().find(|e| e.name.starts_with(name)).unwrap();
    assert!(err("depth").rms < 0.01, "{:?}", err("depth"));
    assert!(err("ascent").rms < 0.02, "{:?}", err("ascent"));
    assert!(err("pitch").rms < 0.1, "{:?}", err("pitch"));
    assert!(err("depth").samples > 3000);

    let page = postmortem::page::write(&pm, &dir.join("pm")).unwrap();
    let html = std::fs::read_to_string(page).unwrap();
    for needle in [
        "Figure 4: depth",
        "Timeline",
        "Re-simulation",
        "breakout (board)",
    ] {
        assert!(html.contains(needle), "{needle}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_faulted_recording_is_flagged_and_judged_as_the_bench_judged_it() {
    // The hull pressure transducer stuck from 120 s: the log shows a stuck sensor, the fault.
    let dir = temp("stuck");
    let text = format!(
        "{NOMINAL}[[faults]]\nstart = 120.0\nsensor = \"hull_pressure\"\nmode = \"stuck\"\n"
    );
    let (log, summary) = record(&dir, &text);
    let pm = postmortem::analyse(&[log], None).unwrap();
    let stuck = pm
        .analysis
        .anomalies
        .iter()
        .find(|a| a.kind == "stuck depth sensor")
        .unwrap_or_else(|| panic!("{:?}", pm.analysis.anomalies));
    assert!((stuck.t0 - 120.0).abs() < 0.2, "{stuck:?}");
    assert!(
        pm.obs
            .events
            .iter()
            .any(|e| e.kind == "fault_begins" && (e.t - 120.0).abs() < 1e-6)
    );
    // The bench judged the truth; the post-mortem the (stuck) readings: both hold the target.
    assert_eq!(pm.analysis.pass, Some(summary.pass));
    std::fs::remove_dir_all(&dir).ok();
}

/// A recording of the live gateway's shape: raw MAVLink of the board's radio and the raw bus.
#[test]
fn a_gateway_recording_gives_plant_time_events_alarms_and_link_losses() {
    let dir = temp("gateway");
    let path = dir.join("gw.mcap");
    let mut log = JsonLog::create(&path).unwrap();
    let none = Default::default();
    let radio = log
        .raw_channel(&logbook::topics::mavlink_raw("radio"), "mavlink", none)
        .unwrap();
    let bus = log
        .raw_channel(
            &logbook::topics::can_raw("can0"),
            "candump",
            Default::default(),
        )
        .unwrap();
    let wall0 = 1_700_000_000_000_000_000u64;
    let mut seq = 0u8;
    // The same traffic as a .tlog and a candump log, as `gateway convert` would write them.
    let (mut tlog, mut dump) = (Vec::new(), Vec::new());
    let mut mav = |log: &mut JsonLog, wall: u64, m: &salvage::MavMessage, skip: u8| {
        seq = seq.wrapping_add(skip);
        let f = telemetry::encode(
            Header {
                seq,
                sysid: 1,
                compid: 1,
            },
            m,
        )
        .unwrap();
        seq = seq.wrapping_add(1);
        log.write_bytes(radio, wall, wall, f.as_bytes()).unwrap();
        protocols::mavlink::tlog::append_record(&mut tlog, wall / 1000, f.as_frame());
    };
    let mut can = |log: &mut JsonLog, wall: u64, e: protocols::dbc::Encoded| {
        let text = logbook_can_text(&e);
        log.write_bytes(bus, wall, wall, &text).unwrap();
        use protocols::candump::{IfName, LogEntry, Precision, Timestamp};
        LogEntry {
            timestamp: Timestamp {
                secs: wall / 1_000_000_000,
                nanos: (wall % 1_000_000_000) as u32,
                precision: Precision::Nanos,
            },
            interface: IfName::new(b"can0").unwrap(),
            frame: protocols::can::AnyFrame::Classic(e.frame),
            direction: None,
        }
        .emit(&mut dump);
    };
    // 30 s of plant time at 10 Hz of Syncs, the wall clock running at half the plant's pace.
    for k in 0..300u64 {
        let sim = k as f64 * 0.1;
        let wall = wall0 + k * 200_000_000;
        can(
            &mut log,
            wall,
            messages::Sync {
                step: k as u32,
                sim_time: sim,
                seq: (k % 16) as u8,
            }
            .encode(),
        );
        let p = 101_325.0 + 1025.0 * 9.81 * 20.0;
        can(
            &mut log,
            wall + 10,
            catalog::measurement_to_frame(&Measurement::HullPressure { pressure: p }, k as u8)
                .unwrap(),
        );
        can(
            &mut log,
            wall + 20,
            catalog::command_to_frame(
                &ValveCommand {
                    fill: 0.15,
                    dump: 0.0,
                },
                k as u8,
            ),
        );
        let t = |phase, alarms| {
            salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
                depth: 20.0,
                target_depth: 5.0,
                phase,
                alarms,
                ..Default::default()
            })
        };
        let (phase, alarms) = if k < 150 {
            (
                salvage::SalvagePhase::SALVAGE_PHASE_INFLATE,
                salvage::SalvageAlarm::empty(),
            )
        } else {
            (
                salvage::SalvagePhase::SALVAGE_PHASE_ASCEND,
                salvage::SalvageAlarm::SALVAGE_ALARM_ASCENT_FAST,
            )
        };
        // The radio is out from 20 s to 26 s of plant time: nothing, then 3 frames lost.
        if !(200..260).contains(&k) {
            mav(
                &mut log,
                wall + 30,
                &t(phase, alarms),
                if k == 260 { 3 } else { 0 },
            );
        }
        if k % 10 == 0 && !(200..260).contains(&k) {
            let hb = salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA::default());
            mav(&mut log, wall + 40, &hb, 0);
        }
        if k == 150 {
            let text = salvage::MavMessage::STATUSTEXT(salvage::STATUSTEXT_DATA {
                severity: salvage::MavSeverity::MAV_SEVERITY_NOTICE,
                text: telemetry::status_text("breakout at 19.80 m (HeaveAcceleration)").into(),
                id: 0,
                chunk_seq: 0,
            });
            mav(&mut log, wall + 50, &text, 0);
        }
    }
    log.finish().unwrap();

    let pm = postmortem::analyse(std::slice::from_ref(&dir), None).unwrap();
    assert_eq!(pm.obs.clock, Some(Clock::PlantSync));
    assert!(pm.obs.utc_zero_ns.is_some());
    let ev = |kind: &str| {
        pm.obs
            .events
            .iter()
            .filter(|e| e.kind == kind)
            .collect::<Vec<_>>()
    };
    let phase = ev("phase");
    let ascend = phase
        .iter()
        .find(|e| e.text == "phase inflate -> ascend")
        .unwrap();
    assert!((ascend.t - 15.0).abs() < 1e-9, "{ascend:?}");
    let b = ev("breakout_detected");
    assert_eq!(b.len(), 1);
    assert!((b[0].t - 15.0).abs() < 1e-9 && b[0].source.contains("STATUSTEXT"));
    let alarm = ev("alarm_on");
    assert!(
        alarm
            .iter()
            .any(|e| e.text.contains("ascent fast") && (e.t - 15.0).abs() < 1e-9)
    );
    let loss = ev("link_loss");
    assert_eq!(loss.len(), 1, "{loss:?}");
    assert!((loss[0].t - 19.0).abs() < 1e-9, "{:?}", loss[0]);
    let radio = &pm.obs.links["radio"];
    assert_eq!(radio.seq_lost, 3);
    assert_eq!(radio.heartbeat_gaps.len(), 1);
    let hp = &pm.obs.can[&("can0".to_string(), 0x110u32)];
    assert_eq!((hp.name.as_str(), hp.frames), ("HullPressure", 300));
    assert_eq!(pm.obs.command_source, "CAN ValveCommand");
    assert!((pm.obs.depth.y[0] - 20.0).abs() < 1e-3);
    assert_eq!(pm.analysis.target.as_ref().unwrap().0, 5.0);
    // No gas line or heave acceleration in this log: said, not failed.
    assert!(
        pm.analysis
            .cannot
            .iter()
            .any(|c| c.contains("heave acceleration"))
    );

    // The .tlog + candump form of the same log says the same.
    let (t, c) = (dir.join("radio.tlog"), dir.join("bus.log"));
    std::fs::write(&t, &tlog).unwrap();
    std::fs::write(&c, &dump).unwrap();
    let text = postmortem::analyse(&[t, c], None).unwrap();
    assert_eq!(text.obs.clock, Some(Clock::PlantSync));
    let times = |pm: &postmortem::PostMortem| {
        pm.obs
            .events
            .iter()
            .filter(|e| e.kind != "file" && !e.source.starts_with("gateway"))
            .map(|e| (e.kind.clone(), (e.t * 1e6).round() as i64))
            .collect::<Vec<_>>()
    };
    assert_eq!(times(&text), times(&pm));
    assert_eq!(text.obs.links["tlog"].seq_lost, 3);
    assert_eq!(text.obs.depth, pm.obs.depth);
    assert_eq!(text.obs.commands, pm.obs.commands);
    std::fs::remove_dir_all(&dir).ok();
}

/// The compact candump text of an encoded frame (the gateway's raw CAN payload).
fn logbook_can_text(e: &protocols::dbc::Encoded) -> Vec<u8> {
    let mut out = Vec::new();
    protocols::candump::emit_frame(&protocols::can::AnyFrame::Classic(e.frame), &mut out);
    out
}

#[test]
fn the_ardusub_field_log_gives_its_timeline_and_plots_and_says_what_it_cannot() {
    let Some(path) = field_log("the_ardusub_field_log_gives_its_timeline_and_plots") else {
        return;
    };
    let pm = postmortem::analyse(&[path], None).unwrap();
    assert_eq!(pm.obs.clock, Some(Clock::LogTime));
    let (start, end) = pm.obs.span.unwrap();
    assert!(end - start > 250.0 && end - start < 280.0, "{start} {end}");
    let kinds: Vec<&str> = pm.obs.events.iter().map(|e| e.kind.as_str()).collect();
    for k in ["mode", "statustext"] {
        assert!(kinds.contains(&k), "no {k} in {kinds:?}");
    }
    assert!(
        pm.obs.events.iter().any(|e| e.kind == "mode"
            && ["MANUAL", "STABILIZE", "ALT_HOLD", "DEPTH_HOLD", "POSHOLD"]
                .iter()
                .any(|m| e.text.contains(m))),
        "ArduSub modes by name"
    );
    assert!(kinds.contains(&"armed") || kinds.contains(&"disarmed"));
    assert!(pm.obs.depth.len() > 100 && pm.obs.depth.source.contains("VFR_HUD"));
    assert!(pm.obs.pitch_deg.len() > 1000 && pm.obs.pitch_deg.source.contains("ATTITUDE"));
    assert!(pm.resim.is_none());
    assert_eq!(pm.analysis.pass, None);
    assert!(
        pm.analysis
            .cannot
            .iter()
            .any(|c| c.contains("no valve commands"))
    );
    assert!(
        pm.analysis
            .cannot
            .iter()
            .any(|c| c.contains("no commanded depth"))
    );
    let dir = temp("ardusub");
    let page = postmortem::page::write(&pm, &dir).unwrap();
    let html = std::fs::read_to_string(page).unwrap();
    assert!(html.contains("What this log cannot support") && html.matches("<svg").count() >= 6);
    std::fs::remove_dir_all(&dir).ok();
}

fn bench() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_bench"));
    c.current_dir(workspace());
    c
}

#[test]
fn bad_input_exits_2_and_a_truncated_log_is_read_up_to_the_damage() {
    let dir = temp("bad");
    let st = bench()
        .args(["postmortem", "/nonexistent/field.mcap"])
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("/nonexistent/field.mcap"));
    let junk = dir.join("junk.bin");
    std::fs::write(&junk, b"not a log at all").unwrap();
    let st = bench().arg("postmortem").arg(&junk).output().unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&st.stderr).contains("not a log"),
        "{st:?}"
    );

    let (log, _) = record(&dir, NOMINAL);
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let out = dir.join("out");
    let st = bench()
        .arg("postmortem")
        .arg(&cut)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert_eq!(
        st.status.code(),
        Some(0),
        "{stdout} {}",
        String::from_utf8_lossy(&st.stderr)
    );
    assert!(stdout.contains("DAMAGE"), "{stdout}");
    let html = std::fs::read_to_string(out.join("postmortem.html")).unwrap();
    assert!(html.contains("DAMAGE") && html.contains("Everything before it is analysed"));
    std::fs::remove_dir_all(&dir).ok();
}

/// A 30 m lift whose vessel is not the defaults' (drag coefficient 1.5, displacement 6.10 m3),
/// breakout by force, recorded with `seed`, and its post-mortem identified from the defaults.
fn identified_field_case(dir: &Path, seed: u64) -> (postmortem::PostMortem, Summary) {
    let prior = format!(
        "[scenario]\nname = \"field-30\"\nseabed_depth = 30.0\ninitial_flow = 0.15\ntarget_depth = 5.0\nduration = 400.0\nseed = {seed}\n"
    );
    let truth = format!("{prior}[vessel]\ndrag_coefficient = 1.5\ndisplacement = 6.10\n");
    let (log, summary) = record(dir, &truth);
    let prior = bench::scenario::parse(&prior, Path::new("prior.toml")).unwrap();
    let mut pm = postmortem::analyse(&[log], Some(&prior)).unwrap();
    pm.identify();
    (pm, summary)
}

/// The field case above: identification from the defaults finds its vessel.
#[test]
fn identification_recovers_drag_displacement_and_suction_from_the_log() {
    let dir = temp("ident");
    let (pm, summary) = identified_field_case(&dir, 7);
    let id = pm.identification.as_ref().unwrap();
    let got = |p: Param| {
        let f = id.params.iter().find(|f| f.param == p).unwrap();
        assert!(f.observable && f.sigma.is_finite(), "{f:?}");
        f.value
    };
    // The stated uncertainties hold the truth (three sigmas; how well they cover it over seeds
    // is the next test's).
    for (p, truth) in [(Param::DragCoefficient, 1.5), (Param::Displacement, 6.10)] {
        let f = id.params.iter().find(|f| f.param == p).unwrap();
        assert!((f.value - truth).abs() < 3.0 * f.sigma, "{f:?}");
    }
    let rel = |v: f64, t: f64| ((v - t) / t).abs();
    let cd = got(Param::DragCoefficient);
    assert!(rel(cd, 1.5) < 0.02, "drag coefficient {cd}");
    let disp = got(Param::Displacement);
    assert!(rel(disp, 6.10) < 1e-3, "displacement {disp}");
    let kp = got(Param::SuctionFactor);
    assert!((kp - 0.3).abs() < 3e-3, "suction factor {kp}");
    let release = got(Param::ReleaseTime);
    let released = summary.breakout_time.unwrap();
    assert!((release - released).abs() < 0.01, "{release} vs {released}");
    // A gentle lift: every anchor's motion is a quadratic over the widest window. A test at
    // three sigmas on each anchor's two fits lets the noise alone narrow about one in 200
    // (on 20 seeds of this case, 4 of some 1 400), so a few at most.
    assert!(
        id.narrowed <= 2,
        "{} of {} anchors",
        id.narrowed,
        id.anchors
    );
    let depth = &id.signals[0];
    assert!(
        depth.rms_after < 1.5 * depth.noise && depth.rms_after < depth.rms_before / 10.0,
        "{depth:?}"
    );

    // The field case it writes runs in `bench sim` with the fitted vessel.
    let out = dir.join("pm");
    postmortem::page::write(&pm, &out).unwrap();
    let path = postmortem::page::write_fitted(&pm, &out).unwrap().unwrap();
    let fitted = bench::scenario::load(&path).unwrap();
    assert!(rel(fitted.vessel.drag_coefficient, 1.5) < 0.02);
    assert!((fitted.scenario.k_p - kp).abs() < 1e-12);
    assert!((fitted.scenario.seabed_depth - 30.0).abs() < 0.01);
    let rerun = sim::run(
        &fitted,
        &RunOptions::default(),
        &mut bench::sink::Discard,
        |_| {},
    );
    let again = rerun.breakout_time.unwrap();
    assert!((again - released).abs() < 0.5, "{again} vs {released}");
    let html = std::fs::read_to_string(out.join("postmortem.html")).unwrap();
    assert!(html.contains("Identification") && html.contains("vessel.drag_coefficient"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The stated uncertainties are the spread of the estimates: over ten seeds of the field case
/// (ten noises, ten closed-loop trajectories), each parameter's error over its sigma has an RMS
/// near one, none beyond three and a half. Before the Jacobian's differences were taken on a
/// step small enough to give the slope, the same seeds gave 1.71 for the drag coefficient and
/// 1.42 for the displacement (sigmas too small by nearly half); a bound from below keeps them
/// from being inflated instead (counting every anchor's bias, before the windows narrowed
/// where the motion needs it, gave 0.45 and 0.44 for the displacement and suction factor).
#[test]
fn the_stated_uncertainties_cover_the_spread_over_seeds() {
    let dir = temp("coverage");
    let truth = [
        (Param::DragCoefficient, 1.5),
        (Param::Displacement, 6.10),
        (Param::PitchDamping, -3000.0),
        (Param::SuctionFactor, 0.3),
    ];
    let mut z: Vec<Vec<f64>> = vec![Vec::new(); truth.len()];
    for seed in 1..=10 {
        let (pm, _) = identified_field_case(&dir, seed);
        let id = pm.identification.as_ref().unwrap();
        for ((p, value), z) in truth.iter().zip(&mut z) {
            let f = id.params.iter().find(|f| f.param == *p).unwrap();
            assert!(f.observable && f.sigma > 0.0, "seed {seed}: {f:?}");
            z.push((f.value - value) / f.sigma);
        }
    }
    for ((p, _), z) in truth.iter().zip(&z) {
        let rms = (z.iter().map(|x| x * x).sum::<f64>() / z.len() as f64).sqrt();
        assert!((0.5..1.3).contains(&rms), "{p:?}: RMS z {rms:.2}: {z:.2?}");
        assert!(z.iter().all(|x| x.abs() < 3.5), "{p:?}: {z:.2?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The page opens in headless Chromium with no console errors and its figures drawn; a
/// screenshot is kept under `target/tmp/postmortem/` for review.
#[test]
fn the_page_opens_in_a_browser_with_its_figures_and_no_errors() {
    let Some(mut browser) = test_support::browser("postmortem page") else {
        return;
    };
    let dir = temp("browser");
    let (log, _) = record(&dir, NOMINAL);
    let mut pm = postmortem::analyse(&[log], None).unwrap();
    pm.identify();
    let page = postmortem::page::write(&pm, &dir.join("pm")).unwrap();
    let url = format!("file://{}", page.display());
    let shots = workspace().join("target/tmp/postmortem");
    std::fs::create_dir_all(&shots).unwrap();
    for (w, h) in [(1280, 800), (390, 844)] {
        browser.call(serde_json::json!({"op": "open", "url": url, "width": w, "height": h}));
        browser.call(serde_json::json!({"op": "wait_text", "selector": "h1", "text": "Salvage post-mortem", "timeout_ms": 5000}));
        // The first figure's SVG carries its axis labels: drawn, not an empty frame.
        let svg = browser.call(serde_json::json!({"op": "text", "selector": "svg"}));
        let text = svg["text"].as_str().unwrap_or_default();
        assert!(text.contains("depth"), "first figure's text: {text:?}");
        browser.call(serde_json::json!({"op": "wait_text", "selector": "body", "text": "Identification", "timeout_ms": 5000}));
        let path = shots.join(format!("page-{w}x{h}.png"));
        browser.call(serde_json::json!({"op": "screenshot", "path": path, "full_page": false}));
        assert!(std::fs::metadata(&path).unwrap().len() > 10_000);
    }
    assert_eq!(browser.errors(), Vec::<String>::new());
    std::fs::remove_dir_all(&dir).ok();
}
