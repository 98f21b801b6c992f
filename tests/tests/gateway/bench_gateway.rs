//! `bench run --gateway`: the bench starts the telemetry gateway (the `gateway` binary) as on
//! the boat, on the board's radio and CAN bus, with the bench as the ground station behind the
//! gateway's UDP forward endpoint. Checked here, with the virtual board in lockstep:
//!
//! * a Zenoh peer of the test on the gateway's endpoint receives the board's
//!   `SALVAGE_TELEMETRY` while the run goes on;
//! * the run is judged as without the gateway: the same verdict and figures as a run of the
//!   same scenario without it, run beside it;
//! * the gateway's MCAP reads back with the bus's CAN frames and the board's MAVLink frames;
//! * the board's `STATUSTEXT`s came to the bench through the gateway (every frame the board
//!   sent was forwarded) and the scenario's `board_events` are met;
//! * the gateway's recording replays (`gateway replay --max`) to Zenoh whole and in order;
//! * a gateway killed during the run is reported and the run is still judged, alike.
//!
//! The binaries are taken from the target folder this test runs from
//! ([`test_support::bin_dir`]).

use crate::support;

use std::path::Path;
use std::process::Output;

use logbook::LogFile;
use support::{Collected, bin_dir, collect, free_port, mcap_files, workspace};

const FIXTURE: &str = "tests/fixtures/hil/gateway-70.toml";
const NAME: &str = "hil-gateway-70";

/// `bench run FIXTURE --out OUT EXTRA...`, started now.
fn bench_run(out: &Path, extra: &[String]) -> tokio::process::Child {
    bench_run_of(FIXTURE, out, extra)
}

/// `bench run SCENARIO --out OUT EXTRA...`, started now.
fn bench_run_of(scenario: &str, out: &Path, extra: &[String]) -> tokio::process::Child {
    tokio::process::Command::new(bin_dir().join("bench"))
        .current_dir(workspace())
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(out)
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "status {}\n--- stdout\n{}\n--- stderr\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The run's verdict and figures as the bench logged them.
fn summary(out: &Path) -> serde_json::Value {
    summary_of(out, NAME)
}

/// The verdict and figures of run `name` as the bench logged them.
fn summary_of(out: &Path, name: &str) -> serde_json::Value {
    let log = LogFile::open(&out.join(format!("{name}.mcap"))).unwrap();
    let meta = log.metadata().unwrap();
    serde_json::from_str(&meta["summary"]["json"]).unwrap()
}

/// The `/hil/timing` record of the run's log.
fn timing_record(out: &Path) -> serde_json::Value {
    timing_record_of(out, NAME)
}

fn timing_record_of(out: &Path, name: &str) -> serde_json::Value {
    let log = LogFile::open(&out.join(format!("{name}.mcap"))).unwrap();
    let msgs = log.messages().unwrap();
    let m = msgs.iter().find(|m| m.topic == "/hil/timing").unwrap();
    serde_json::from_slice(&m.data).unwrap()
}

/// A Zenoh peer of the test's own that connects to the gateway's endpoint, retrying every
/// 20-100 ms until it listens (no listener of its own, no scouting).
async fn connect(port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{mode: "peer",
            connect: {{endpoints: ["tcp/127.0.0.1:{port}"],
                       retry: {{period_init_ms: 20, period_max_ms: 100, period_increase_factor: 2}}}},
            listen: {{endpoints: []}},
            scouting: {{multicast: {{enabled: false}}, gossip: {{enabled: false}}}}}}"#
    );
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

/// Waits for `child`'s output, failing after `secs`.
async fn finish(child: tokio::process::Child, secs: u64) -> Output {
    tokio::time::timeout(
        std::time::Duration::from_secs(secs),
        child.wait_with_output(),
    )
    .await
    .expect("bench run ends in time")
    .unwrap()
}

/// Connects to the gateway of a run that is starting, failing if the run ends first.
async fn connect_while(port: u16, run: &mut tokio::process::Child) -> zenoh::Session {
    tokio::select! {
        s = connect(port) => s,
        st = run.wait() => panic!("bench run ended ({st:?}) before its gateway listened on Zenoh"),
        () = tokio::time::sleep(std::time::Duration::from_secs(60)) => panic!("no gateway on Zenoh port {port} within 60 s"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_through_the_gateway_is_seen_on_zenoh_and_judged_as_without_it() {
    tokio::task::spawn_blocking(bin_dir).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (with, without) = (dir.path().join("with"), dir.path().join("without"));
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");

    let reference = bench_run(&without, &[]);
    let mut run = bench_run(
        &with,
        &[
            "--gateway".into(),
            "--zenoh-listen".into(),
            endpoint.clone(),
        ],
    );
    let session = connect_while(port, &mut run).await;
    let (telemetry, _sub) = collect(&session, "mavlink/1/1/SALVAGE_TELEMETRY");
    let res = finish(run, 120).await;
    // What came while the run went on (the gateway is stopped before the bench exits).
    let seen = telemetry.len();
    let reference = finish(reference, 120).await;
    let out = String::from_utf8_lossy(&res.stdout);

    // Judged as without the gateway: the same exit, the same verdict and figures.
    assert_eq!(res.status.code(), Some(0), "{}", text(&res));
    assert_eq!(reference.status.code(), Some(0), "{}", text(&reference));
    let (a, b) = (summary(&with), summary(&without));
    let differ: Vec<String> = a
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, v)| b.get(k.as_str()) != Some(v))
        .map(|(k, v)| format!("{k}: {v} with the gateway, {} without", b[k.as_str()]))
        .collect();
    assert!(differ.is_empty(), "{differ:#?}");
    assert_eq!(a, b);
    // The board's breakout and hold STATUSTEXTs reached the bench through the gateway.
    assert!(out.contains("expected outcome met"), "{}", text(&res));
    assert!(
        out.contains("gateway stopped on SIGTERM: exit status: 0"),
        "{}",
        text(&res)
    );
    let rec = timing_record(&with);
    let radio = &rec["radio"];
    let board_frames = radio["board_frames"].as_u64().unwrap();
    assert!(board_frames > 20, "{rec}");
    assert_eq!(
        radio["forwarded_frames"].as_u64(),
        Some(board_frames),
        "{rec}"
    );
    // The bench's one heartbeat as the ground station went through the gateway to the board.
    assert_eq!(radio["heartbeats_sent"].as_u64(), Some(1), "{rec}");
    assert!(radio["to_board_frames"].as_u64().unwrap() >= 1, "{rec}");
    assert!(timing_record(&without).get("radio").is_none());

    // Zenoh: the board's telemetry under BlueOS's keys, as mavlink2rest JSON.
    assert!(seen > 0, "no SALVAGE_TELEMETRY on Zenoh during the run");
    let first: serde_json::Value = serde_json::from_slice(&samples(&telemetry)[0]).unwrap();
    assert_eq!(first["header"]["system_id"], 1, "{first}");
    assert_eq!(first["header"]["component_id"], 1, "{first}");
    assert_eq!(first["message"]["type"], "SALVAGE_TELEMETRY", "{first}");

    // The configuration the bench wrote, as the gateway reads it.
    let cfg = gateway::config::Config::load(&with.join("gateway.toml")).unwrap();
    assert!(
        cfg.input.can[0]
            .address
            .starts_with("socketcand:127.0.0.1:"),
        "{:?}",
        cfg.input.can
    );
    assert_eq!(
        cfg.output.mavlink_forward[0]
            .udp
            .map(|a| a.ip().is_loopback()),
        Some(true)
    );

    // The gateway's MCAP: every frame of the bus the bench saw, every frame of the board.
    let files = mcap_files(&with.join("gateway"));
    assert_eq!(files.len(), 1, "{files:?}");
    let log = LogFile::open(&files[0]).unwrap();
    let msgs = log.messages().unwrap();
    let count = |topic: &str| msgs.iter().filter(|m| m.topic == topic).count() as u64;
    let bus = &rec["bus"];
    let frames = bus["frames"].as_u64().unwrap();
    let kinds: u64 = [
        "syncs",
        "commands",
        "sensor_frames",
        "statuses",
        "heartbeats",
    ]
    .iter()
    .map(|k| bus[k].as_u64().unwrap())
    .sum();
    assert!(bus["syncs"].as_u64() > Some(0) && frames >= kinds, "{rec}");
    if bus["dropped_total"].as_u64() == Some(0) {
        assert_eq!(count("/can_raw/can0"), frames, "{rec}");
    } else {
        assert!(count("/can_raw/can0") >= frames - bus["dropped_total"].as_u64().unwrap());
    }
    assert_eq!(
        count("/can/can0/Sync"),
        bus["syncs"].as_u64().unwrap(),
        "{rec}"
    );
    assert_eq!(count("/mavlink_raw/radio"), board_frames, "{rec}");
    let logged_telemetry = count("/mavlink/SALVAGE_TELEMETRY");
    assert!(logged_telemetry >= seen as u64 && seen > 0);
    assert!(count("/mavlink/STATUSTEXT") >= 2);

    // The recording replays whole: at --max, its raw bus and radio channels reach a Zenoh
    // subscriber under replay/, every frame once, in recorded order.
    let rport = free_port();
    let peer = support::listening_session(rport).await;
    let (can, _can_sub) = collect(&peer, "replay/can_raw/can0");
    let (radio, _radio_sub) = collect(&peer, "replay/mavlink_raw/out");
    let replay = tokio::process::Command::new(bin_dir().join("gateway"))
        .arg("replay")
        .arg(&files[0])
        .args([
            "--to",
            "zenoh",
            "--max",
            "--topics",
            "^/(can_raw|mavlink_raw)/",
        ])
        .args(["--connect", &format!("tcp/127.0.0.1:{rport}")])
        .stdin(std::process::Stdio::null())
        .output()
        .await
        .unwrap();
    assert!(replay.status.success(), "{}", text(&replay));
    let recorded = |topic: &str| -> Vec<Vec<u8>> {
        msgs.iter()
            .filter(|m| m.topic == topic)
            .map(|m| m.data.clone())
            .collect()
    };
    let (want_can, want_radio) = (recorded("/can_raw/can0"), recorded("/mavlink_raw/radio"));
    support::wait_until(60, "every replayed frame on Zenoh", || {
        can.len() >= want_can.len() && radio.len() >= want_radio.len()
    })
    .await;
    assert!(
        samples(&can) == want_can,
        "the replayed CAN frames differ from the recording's ({} of {})",
        can.len(),
        want_can.len()
    );
    assert_eq!(samples(&radio), want_radio);
    peer.close().await.unwrap();
}

fn samples(c: &Collected) -> Vec<Vec<u8>> {
    c.samples()
        .iter()
        .map(|s| s.payload().to_bytes().into_owned())
        .collect()
}

/// The process ids of `pid`'s children named `name`.
fn children_named(pid: u32, name: &str) -> Vec<i32> {
    let list = std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children")).unwrap();
    list.split_whitespace()
        .filter_map(|c| c.parse::<i32>().ok())
        .filter(|c| {
            std::fs::read_to_string(format!("/proc/{c}/comm")).is_ok_and(|n| n.trim() == name)
        })
        .collect()
}

/// `bench run --gateway` into `out`, once the plant is stepping (CAN traffic seen on the
/// gateway's Zenoh), with the session that saw it.
async fn under_way(out: &Path) -> (tokio::process::Child, zenoh::Session) {
    tokio::task::spawn_blocking(bin_dir).await.unwrap();
    let port = free_port();
    let mut run = bench_run(
        out,
        &[
            "--gateway".into(),
            "--zenoh-listen".into(),
            format!("tcp/127.0.0.1:{port}"),
        ],
    );
    let session = connect_while(port, &mut run).await;
    let (syncs, _sub) = collect(&session, "can/can0/Sync");
    support::wait_until(60, "a Sync frame on Zenoh", || syncs.len() > 0).await;
    (run, session)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gateway_killed_during_the_run_is_reported_and_the_run_still_judged() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed");
    let (run, _session) = under_way(&out).await;
    let bench = run.id().unwrap();
    let gateways = children_named(bench, "gateway");
    assert_eq!(gateways.len(), 1, "{gateways:?}");
    // SIGKILL: no chance to finish its file or say goodbye.
    let st = std::process::Command::new("kill")
        .args(["-KILL", &gateways[0].to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let res = finish(run, 120).await;
    let stdout = String::from_utf8_lossy(&res.stdout);
    let stderr = String::from_utf8_lossy(&res.stderr);
    assert!(
        stderr.contains("warning: the gateway exited during the run"),
        "{}",
        text(&res)
    );
    assert!(
        stdout.contains("gateway DIED during the run"),
        "{}",
        text(&res)
    );
    // Judged all the same: the plant and the board went on to the end.
    let s = summary(&out);
    assert_eq!(s["duration"], 70.0, "{s}");
    assert_eq!(
        res.status.code(),
        Some(if s["pass"] == true { 0 } else { 1 })
    );
    assert_eq!(timing_record(&out)["device"]["steps"], 70_000);
}

/// Whether process `pid` has ended (gone, or a zombie nobody has reaped yet).
fn ended(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).map_or(true, |s| {
        s.rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z'))
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bench_killed_during_the_run_takes_its_plant_board_and_gateway_with_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed");
    let (run, session) = under_way(&out).await;
    let bench = run.id().unwrap();
    let children: Vec<i32> = ["plant-sim", "bench", "gateway"]
        .iter()
        .flat_map(|name| {
            let found = children_named(bench, name);
            assert_eq!(found.len(), 1, "{name}: {found:?}");
            found
        })
        .collect();
    // SIGKILL: the bench runs no destructor, so no `kill_on_drop` ends its children.
    let st = std::process::Command::new("kill")
        .args(["-KILL", &bench.to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let res = finish(run, 30).await;
    assert!(res.status.code().is_none(), "{}", text(&res));
    support::wait_until(10, "the run's children to end", || {
        children.iter().all(|c| ended(*c))
    })
    .await;
    // SIGTERM let the gateway finish its recording: complete, with its summary.
    let files = mcap_files(&out.join("gateway"));
    assert_eq!(files.len(), 1, "{files:?}");
    let f = logbook::McapFile::open(&files[0]).unwrap();
    assert_eq!(f.layout(), logbook::Layout::Indexed, "{:?}", f.damage());
    assert!(f.message_count() > 0);
    session.close().await.unwrap();
}

/// A field log made the honest way (`tests/fixtures/hil/field-30.toml`: a vessel that is not
/// the defaults, a stuck depth sensor), then the post-mortem of the gateway's recording alone,
/// and of its `.tlog` + candump form (`gateway convert`), from the default vessel: the breakout
/// and the fault found, drag and displacement identified, and the controller replay: the
/// board's own scenario answers every recorded Sync with the recorded frame; the default
/// vessel's design commands otherwise from the breakout on. The bench's own log (its truth)
/// only judges the results.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gateway_recording_alone_identifies_the_vessel_and_replays_its_controller() {
    const FIELD: &str = "tests/fixtures/hil/field-30.toml";
    tokio::task::spawn_blocking(bin_dir).await.unwrap();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let res = finish(bench_run_of(FIELD, &out, &["--gateway".into()]), 300).await;
    assert!(res.status.code().is_some_and(|c| c <= 1), "{}", text(&res));
    let truth = Truth {
        released: summary_of(&out, "field-30")["breakout_time"]
            .as_f64()
            .unwrap(),
        answers: timing_record_of(&out, "field-30")["bus"]["commands"]
            .as_u64()
            .unwrap(),
        board: bench::scenario::load(&workspace().join(FIELD)).unwrap(),
    };

    let recording = out.join("gateway");
    let (tlog, dump) = (dir.path().join("field.tlog"), dir.path().join("field.log"));
    for form in [&tlog, &dump] {
        let res = std::process::Command::new(bin_dir().join("gateway"))
            .arg("convert")
            .arg(&recording)
            .arg(form)
            .output()
            .unwrap();
        assert!(res.status.success(), "{}", text(&res));
    }
    for logs in [vec![recording], vec![tlog, dump]] {
        let truth = truth.clone();
        tokio::task::spawn_blocking(move || post_mortem_finds_the_truth(&logs, &truth))
            .await
            .unwrap();
    }
}

/// What the bench knows of the field log's run.
#[derive(Clone)]
struct Truth {
    /// When the seabed let the vessel go, s.
    released: f64,
    /// The board's answers (its `ValveCommand` frames) the bench saw on the bus.
    answers: u64,
    /// The scenario the board ran.
    board: plant_sim::ScenarioFile,
}

fn post_mortem_finds_the_truth(logs: &[std::path::PathBuf], truth: &Truth) {
    use bench::postmortem::identify::Param;
    let released = truth.released;
    let mut prior = truth.board.clone();
    let defaults = plant_sim::config::Vessel::default();
    prior.vessel.drag_coefficient = defaults.drag_coefficient;
    prior.vessel.displacement = defaults.displacement;
    prior.faults.clear();
    let mut pm = bench::postmortem::analyse(logs, Some(&prior)).unwrap();
    pm.identify();
    let form = pm.obs.inputs.join(", ");

    let by_accel = pm.analysis.breakout.by_accel.unwrap();
    assert!(
        (by_accel - released).abs() < 0.1,
        "{form}: {by_accel} vs {released}"
    );
    let stuck = pm
        .analysis
        .anomalies
        .iter()
        .find(|a| a.kind == "stuck depth sensor")
        .unwrap_or_else(|| panic!("{form}: {:?}", pm.analysis.anomalies));
    assert!((stuck.t0 - 250.0).abs() < 0.2, "{form}: {stuck:?}");
    let id = pm.identification.as_ref().unwrap();
    let fitted = |p: Param, truth: f64| {
        let f = id.params.iter().find(|f| f.param == p).unwrap();
        assert!(f.observable, "{form}: {f:?}");
        assert!(
            ((f.value - truth) / truth).abs() < 0.05,
            "{form}: {f:?} against {truth}"
        );
        // The uncertainty covers the truth: within three sigmas. (With every anchor's motion
        // fitted over 3 s, the drag came out 1.4898 ± 0.0030 on this log, 3.4 sigmas low: the
        // motion after the stuck sensor is far from a quadratic over that long.)
        assert!(f.sigma.is_finite() && f.sigma > 0.0, "{form}: {f:?}");
        assert!(
            (f.value - truth).abs() <= 3.0 * f.sigma,
            "{form}: {f:?} against {truth}: {:.1} sigmas",
            (f.value - truth) / f.sigma
        );
    };
    // The controller's answer to the sensor back from its fault is no quadratic over 3 s: the
    // anchors there are fitted over less (on this log, 2 of 66).
    assert!(
        (1..=id.anchors / 10).contains(&id.narrowed),
        "{form}: {} of {}",
        id.narrowed,
        id.anchors
    );
    fitted(Param::DragCoefficient, 1.5);
    fitted(Param::Displacement, 6.10);
    let r = id
        .params
        .iter()
        .find(|f| f.param == Param::ReleaseTime)
        .unwrap();
    assert!(
        (r.value - released).abs() < 0.05,
        "{form}: {r:?} against {released}"
    );

    let same = bench::postmortem::replay::replay(&pm.obs, &truth.board).unwrap();
    assert!(same.identical, "{form}: {}", same.verdict());
    assert_eq!(same.replayed_frames as u64, truth.answers, "{form}");
    assert_eq!(same.first_divergence, None, "{form}");
    assert_eq!((same.fill.rms, same.dump.rms), (0.0, 0.0), "{form}");
    let detected = same
        .events
        .iter()
        .find(|(e, _)| e.kind == "breakout_detected")
        .unwrap_or_else(|| panic!("{form}: {:?}", same.events));
    // The replayed controller sees the breakout at the first readings after the release, and
    // the recording holds the board's own announcement of it. Its date is not compared: a radio
    // frame is dated by the last Sync the gateway had read from the bus when the frame came,
    // and how far the gateway's bus reading lags its radio in a fast lockstep run depends on
    // the machine (in one full run of the suite it was dated 1.6 s before the detection).
    assert!(
        (0.0..0.1).contains(&(detected.0.t - released)),
        "{form}: {detected:?} against the release at {released}"
    );
    assert!(
        detected.1.is_some(),
        "{form}: no recorded announcement: {detected:?}"
    );
    let other = pm.controller.as_ref().unwrap();
    assert!(!other.identical, "{form}: {}", other.verdict());
    let d = other.first_divergence.unwrap();
    assert!(
        d.t > released - 0.01 && d.t < released + 1.0,
        "{form}: {d:?} against the release at {released}"
    );
}
