//! `bench controller` as a process on real transports: a `transport::VirtualBus` hub for CAN
//! and pty pairs for the NMEA and MAVLink serial lines. The test plays the plant (sensor
//! frames and Sync from the in-process plant, valve commands read back) and the surface
//! (MAVLink read with the protocols scanner, a COMMAND_LONG sent).

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use bench::board::{Board, BoardConfig, Timing};
use bench::sim::make_controller;
use plant_sim::{Plant, PlantInputs, ScenarioFile};
use protocols::can::CanFrame;
use protocols::catalog::{self, Decoded, messages};
use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{Header, SALVAGE_TELEMETRY_ID, Scanner, Version};
use protocols::sensor::Measurement;
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::process::{Child, Command};
use tokio::time::timeout;
use transport::{CanInterface, LocalMember, Pty, VirtualBus};

const SCENARIO: &str = "../scenarios/case1-30.toml";

fn scenario_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(SCENARIO)
}

fn spawn_board(can: &str, nmea: &Path, mavlink: &Path, mode: &str) -> Child {
    spawn_board_with(&scenario_path(), can, nmea, mavlink, mode)
}

fn spawn_board_with(scenario: &Path, can: &str, nmea: &Path, mavlink: &Path, mode: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_bench"))
        .arg("controller")
        .arg("--scenario")
        .arg(scenario)
        .args(["--can", can])
        .arg("--nmea")
        .arg(nmea)
        .arg("--mavlink")
        .arg(mavlink)
        .arg(mode)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .spawn()
        .expect("start bench controller")
}

fn sync_frame(step: u32, t: SimTime, seq: u8) -> CanFrame {
    messages::Sync {
        step,
        sim_time: (t.as_nanos() / 1_000_000) as f64 / 1000.0,
        seq: seq & 0x0F,
    }
    .encode()
    .frame
}

fn plant_heartbeat(state: messages::State) -> CanFrame {
    messages::PlantHeartbeat {
        node_id: messages::NodeId::Plant,
        state,
        seq: 0,
        uptime: 1.0,
    }
    .encode()
    .frame
}

/// The sentence the plant's backup hull-pressure device sends (its own encoder).
fn hull_sentence(pressure: f64) -> Vec<u8> {
    let mut out = Vec::new();
    let m = Measurement::HullPressure { pressure };
    assert!(plant_sim::device::backup_sentence(&m, &mut out), "{m:?}");
    out
}

/// The next ValveCommand on the bus (other frames skipped), within `limit`.
async fn next_command(bus: &LocalMember, limit: Duration) -> Option<(ValveCommand, u8)> {
    timeout(limit, async {
        loop {
            let f = bus.recv().await.expect("bus");
            if let Ok(Decoded::ValveCommand { command, seq }) = catalog::from_frame(&f) {
                return (command, seq);
            }
        }
    })
    .await
    .ok()
}

type Received = Arc<Mutex<Vec<salvage::MavMessage>>>;

/// Reads MAVLink from the pty's master into `out` until the pty ends or `out` is the only
/// reference left.
fn read_mavlink<R: tokio::io::AsyncRead + Unpin + Send + 'static>(
    mut pty: R,
    out: Received,
) -> tokio::task::JoinHandle<R> {
    tokio::spawn(async move {
        let mut scanner = Scanner::new();
        let mut buf = [0u8; 1024];
        loop {
            if Arc::strong_count(&out) == 1 {
                return pty;
            }
            match timeout(Duration::from_millis(100), pty.read(&mut buf)).await {
                Ok(Ok(n)) if n > 0 => {
                    scanner.push(&buf[..n]);
                    while let Some(f) = scanner.next_frame() {
                        // A frame the line corrupted into an unknown id is kept by the
                        // scanner unchecked; it does not decode and is left out.
                        if let Ok(m) = dialect::decode_salvage(f) {
                            out.lock().unwrap().push(m);
                        }
                    }
                }
                Ok(_) => return pty,
                Err(_) => {}
            }
        }
    })
}

fn count(rx: &Received, id: u32) -> usize {
    use mavlink_id::Id;
    rx.lock().unwrap().iter().filter(|m| m.id() == id).count()
}

mod mavlink_id {
    use protocols::mavlink::dialect::salvage::MavMessage;
    pub trait Id {
        fn id(&self) -> u32;
    }
    impl Id for MavMessage {
        fn id(&self) -> u32 {
            match self {
                MavMessage::HEARTBEAT(_) => 0,
                MavMessage::ATTITUDE(_) => 30,
                MavMessage::SCALED_PRESSURE(_) => 29,
                MavMessage::STATUSTEXT(_) => 253,
                MavMessage::COMMAND_ACK(_) => 77,
                MavMessage::SALVAGE_TELEMETRY(_) => super::SALVAGE_TELEMETRY_ID,
                _ => u32::MAX,
            }
        }
    }
}

async fn wait_for(limit: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let start = tokio::time::Instant::now();
    while start.elapsed() < limit {
        if cond() {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    cond()
}

fn command_long(command: salvage::MavCmd, p1: f32) -> Vec<u8> {
    dialect::encode(
        Version::V2,
        Header {
            seq: 0,
            sysid: 255,
            compid: 190,
        },
        &salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
            param1: p1,
            param2: 0.0,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        }),
    )
    .unwrap()
    .as_bytes()
    .to_vec()
}

async fn finish(child: Child) -> (std::process::ExitStatus, String) {
    let out = timeout(Duration::from_secs(10), child.wait_with_output())
        .await
        .expect("the board exits")
        .expect("wait");
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lockstep_board_answers_every_sync_and_talks_mavlink() {
    let file = ScenarioFile::load(&scenario_path()).unwrap();
    let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
    let bus = hub.join("can0", false).unwrap();
    let mut nmea = Pty::open().unwrap();
    let mav = Pty::open().unwrap();
    let mav_path = mav.path().to_path_buf();
    let (mav_r, mut mav_w) = tokio::io::split(mav);
    let child = spawn_board(&hub.address("can0"), nmea.path(), &mav_path, "--lockstep");
    let received: Received = Arc::default();
    let reader = read_mavlink(mav_r, received.clone());

    // Until the board has joined: Syncs at time 0 (the one before step 0) until one answer.
    let first = loop {
        bus.send(&sync_frame(0, SimTime::ZERO, 15)).await.unwrap();
        if let Some(c) = next_command(&bus, Duration::from_millis(200)).await {
            break c;
        }
    };
    // Late answers to the probes, if any.
    while next_command(&bus, Duration::from_millis(300))
        .await
        .is_some()
    {}
    assert_eq!(first.1, 15);

    // The same board in process, fed the same frames: the process must answer alike.
    let mut twin = Board::new(
        BoardConfig::from_scenario(&file, Timing::Lockstep),
        make_controller(&file),
    );
    let mut plant = Plant::new(&file);
    let mut inputs = PlantInputs {
        valve: first.0,
        ..PlantInputs::default()
    };
    let mut sensor_seq = 0u8;
    let steps = 2000u32;
    let mut sentences = 0;
    let started = std::time::Instant::now();
    for k in 0..steps {
        let out = plant.step(&inputs);
        let now = out.time;
        let readings = out.readings.to_vec();
        for r in &readings {
            if let Some(m) = catalog::measurement_message(&r.value, sensor_seq) {
                sensor_seq = sensor_seq.wrapping_add(1);
                let f = m.encode().frame;
                bus.send(&f).await.unwrap();
                twin.handle_can(now, &f);
            }
            if let Measurement::HullPressure { pressure } = r.value {
                // The backup line, with a garbled byte now and then.
                let mut s = hull_sentence(pressure);
                if sentences % 10 == 9 {
                    s[5] ^= 0x20;
                }
                sentences += 1;
                nmea.write_all(&s).await.unwrap();
            }
        }
        let seq = (k & 0x0F) as u8;
        let sync = sync_frame(k, now, seq);
        bus.send(&sync).await.unwrap();
        twin.handle_can(now, &sync);
        let expected = loop {
            match twin.poll_can().map(|f| catalog::from_frame(&f)) {
                Some(Ok(Decoded::ValveCommand { command, seq })) => break (command, seq),
                Some(_) => continue,
                None => panic!("the twin answers every Sync"),
            }
        };
        let got = next_command(&bus, Duration::from_secs(5))
            .await
            .unwrap_or_else(|| panic!("no answer to Sync {k}"));
        assert_eq!(got.1, seq, "step {k}: Seq echoes the Sync's");
        // The frame's quantisation is the same on both sides: bit-identical commands.
        let twin_frame = catalog::command_to_frame(&expected.0, expected.1).frame;
        let got_frame = catalog::command_to_frame(&got.0, got.1).frame;
        assert_eq!(got_frame, twin_frame, "step {k}");
        inputs.valve = got.0;
    }
    let wall = started.elapsed().as_secs_f64();
    // A figure, not a check: the test's own plant side sends one frame at a time.
    eprintln!(
        "lockstep: {steps} steps in {:.0} ms over the virtual bus ({:.0} x real time)",
        wall * 1e3,
        f64::from(steps) * 1e-3 / wall
    );
    // Exactly one command per Sync is checked without timing in tests/tests/system/board_core.rs
    // (lockstep_answers_every_sync_once_and_follows_bench_sim).

    // The surface: periodic streams, and a command answered.
    assert!(
        wait_for(Duration::from_secs(5), || count(&received, 0) >= 2).await,
        "HEARTBEATs"
    );
    assert!(count(&received, SALVAGE_TELEMETRY_ID) >= 5);
    assert!(count(&received, 30) >= 5);
    assert!(count(&received, 29) >= 2);
    // START re-targets the lift before breakout; HOLD cannot hold yet.
    mav_w
        .write_all(&command_long(salvage::MavCmd::MAV_CMD_SALVAGE_START, 12.0))
        .await
        .unwrap();
    mav_w
        .write_all(&command_long(salvage::MavCmd::MAV_CMD_SALVAGE_HOLD, 0.0))
        .await
        .unwrap();
    assert!(
        wait_for(Duration::from_secs(5), || count(&received, 77) >= 2).await,
        "COMMAND_ACKs"
    );
    let acks: Vec<_> = received
        .lock()
        .unwrap()
        .iter()
        .filter_map(|m| match m {
            salvage::MavMessage::COMMAND_ACK(a) => Some((a.command, a.result, a.target_system)),
            _ => None,
        })
        .collect();
    use salvage::MavCmd::*;
    use salvage::MavResult::*;
    assert_eq!(
        acks,
        vec![
            (MAV_CMD_SALVAGE_START, MAV_RESULT_ACCEPTED, 255),
            (MAV_CMD_SALVAGE_HOLD, MAV_RESULT_TEMPORARILY_REJECTED, 255),
        ]
    );
    // Telemetry reports the new target.
    assert!(
        wait_for(Duration::from_secs(2), || received
            .lock()
            .unwrap()
            .iter()
            .any(|m| {
                matches!(m, salvage::MavMessage::SALVAGE_TELEMETRY(t) if t.target_depth == 12.0)
            }))
        .await
    );

    // The plant stops: the board shuts down cleanly and prints its counters.
    bus.send(&plant_heartbeat(messages::State::Stopping))
        .await
        .unwrap();
    let (status, stderr) = finish(child).await;
    eprintln!("{stderr}");
    assert!(status.success(), "{status}: {stderr}");
    assert!(stderr.contains("plant stopping"), "{stderr}");
    let expect = format!("{} valve commands", u64::from(steps) + 1);
    assert!(stderr.contains(&expect), "{expect:?} in {stderr}");
    // Every tenth backup sentence was garbled: counted and skipped, the rest read.
    let garbled = sentences / 10;
    let read = sentences - garbled;
    assert!(
        stderr.contains(&format!("{read} backup readings"))
            && stderr.contains(&format!("{garbled} bad checksum")),
        "{read} read, {garbled} garbled: {stderr}"
    );
    drop(received);
    let _ = reader.await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn realtime_board_reopens_lost_links_and_stops_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let mav_link = dir.path().join("radio");
    let nmea_link = dir.path().join("backup");
    let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
    let addr = hub.addr();
    let bus = hub.join("can0", false).unwrap();
    let nmea = Pty::open_linked(&nmea_link).unwrap();
    let mav = Pty::open_linked(&mav_link).unwrap();
    // The scenario with a telemetry line that corrupts 1 % of its bytes from the start.
    let scenario = dir.path().join("noisy-radio.toml");
    let mut text = std::fs::read_to_string(scenario_path()).unwrap();
    text.push_str(
        "\n[[faults]]\nstart = 0.0\nlink = \"mavlink\"\nmode = \"corruption\"\nprobability = 0.01\n",
    );
    std::fs::write(&scenario, text).unwrap();
    let child = spawn_board_with(
        &scenario,
        &hub.address("can0"),
        &nmea_link,
        &mav_link,
        "--realtime",
    );

    // Real time: valve commands at the control rate without any Sync, Seq counting up.
    let a = next_command(&bus, Duration::from_secs(10))
        .await
        .expect("a command");
    let b = next_command(&bus, Duration::from_secs(1))
        .await
        .expect("another");
    assert_eq!(b.1, (a.1 + 1) & 0x0F);
    let received: Received = Arc::default();
    let reader = read_mavlink(mav, received.clone());
    assert!(wait_for(Duration::from_secs(5), || count(&received, 0) >= 1).await);

    // The radio's port goes away (the pty's master closes) and comes back under its name.
    drop(received);
    let old = reader.await.unwrap();
    drop(old);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mav = Pty::open_linked(&mav_link).unwrap();
    let received: Received = Arc::default();
    let reader = read_mavlink(mav, received.clone());
    assert!(
        wait_for(Duration::from_secs(10), || count(&received, 0) >= 1).await,
        "HEARTBEAT on the reopened port"
    );

    // The CAN hub goes away and comes back on the same port.
    drop(bus);
    drop(hub);
    tokio::time::sleep(Duration::from_millis(300)).await;
    let hub = VirtualBus::start(&addr.to_string()).await.unwrap();
    let bus = hub.join("can0", false).unwrap();
    assert!(
        next_command(&bus, Duration::from_secs(10)).await.is_some(),
        "commands on the new hub"
    );

    let pid = child.id().expect("running");
    let kill = std::process::Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let (status, stderr) = finish(child).await;
    eprintln!("{stderr}");
    assert!(status.success(), "{status}: {stderr}");
    assert!(stderr.contains("can opened 2 times"), "{stderr}");
    assert!(stderr.contains("mavlink opened 2"), "{stderr}");
    assert!(stderr.contains("nmea opened 1"), "{stderr}");
    assert!(
        stderr.contains("mavlink link faults: 0 bytes lost"),
        "{stderr}"
    );
    drop(nmea);
    drop(received);
    let _ = reader.await;
}

fn python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("SALVAGE_PYTHON") {
        return Some(PathBuf::from(p));
    }
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    venv.is_file().then_some(venv)
}

/// Copies bytes both ways between two pty masters: the board's port and the one pymavlink
/// opens, so each side has a serial port of its own.
fn relay(a: Pty, b: Pty) {
    let (mut ar, mut aw) = tokio::io::split(a);
    let (mut br, mut bw) = tokio::io::split(b);
    tokio::spawn(async move { tokio::io::copy(&mut ar, &mut bw).await });
    tokio::spawn(async move { tokio::io::copy(&mut br, &mut aw).await });
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pymavlink_reads_the_signed_radio_link_and_gets_its_ack() {
    let python = python().expect(
        "set SALVAGE_PYTHON or run ./scripts/setup-python (pymavlink and pyserial are needed)",
    );
    let dir = tempfile::tempdir().unwrap();
    let key_hex = "73616c766167652d62656e63682d7368617265642d7369676e696e672d6b6579";
    let key_file = dir.path().join("key.hex");
    std::fs::write(&key_file, format!("{key_hex}\n")).unwrap();
    let hub = VirtualBus::start("127.0.0.1:0").await.unwrap();
    let bus = hub.join("can0", false).unwrap();
    let nmea = Pty::open().unwrap();
    let board_side = Pty::open().unwrap();
    let surface_side = Pty::open().unwrap();
    let board_port = board_side.path().to_path_buf();
    let surface_port = surface_side.path().to_path_buf();
    relay(board_side, surface_side);
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bench"));
    cmd.arg("controller")
        .arg("--scenario")
        .arg(scenario_path())
        .args(["--can", &hub.address("can0")])
        .arg("--nmea")
        .arg(nmea.path())
        .arg("--mavlink")
        .arg(&board_port)
        .arg("--realtime")
        .arg("--signing-key")
        .arg(&key_file)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    let child = cmd.spawn().expect("start bench controller");
    // A little plant: hull pressure and attitude frames, so the board has readings.
    let feeder = tokio::spawn(async move {
        for k in 0u32.. {
            let m = if k % 2 == 0 {
                Measurement::HullPressure {
                    pressure: 405_000.0,
                }
            } else {
                Measurement::Attitude {
                    pitch: 0.05,
                    roll: 0.01,
                    pitch_rate: 0.0,
                    heave_accel: 0.0,
                }
            };
            let f = catalog::measurement_message(&m, k as u8)
                .unwrap()
                .encode()
                .frame;
            if bus.send(&f).await.is_err() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/board_surface.py");
    let xml = Path::new(env!("CARGO_MANIFEST_DIR")).join("../protocols/mavlink/salvage.xml");
    let out = timeout(
        Duration::from_secs(60),
        Command::new(&python)
            .arg(&script)
            .arg(dir.path().join("gen"))
            .arg(&xml)
            .arg(&surface_port)
            .arg(key_hex)
            .output(),
    )
    .await
    .expect("pymavlink finishes")
    .expect("run python");
    assert!(
        out.status.success(),
        "board_surface.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    eprintln!("{text}");
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("JSON");
    for name in [
        "HEARTBEAT",
        "SALVAGE_TELEMETRY",
        "ATTITUDE",
        "SCALED_PRESSURE",
        "COMMAND_ACK",
    ] {
        assert!(v["counts"][name].as_u64().unwrap_or(0) >= 1, "{name}: {v}");
    }
    assert_eq!(v["bad"], 0, "{v}");
    assert_eq!(v["ack"]["command"], 47100, "{v}");
    assert_eq!(v["ack"]["result"], v["result_accepted"], "{v}");
    assert_eq!(v["ack"]["target_system"], 255, "{v}");
    let tel = &v["telemetry"];
    assert!((tel["depth"].as_f64().unwrap() - 29.9).abs() < 0.5, "{v}");
    assert_eq!(v["badsig"], 0, "{v}");
    assert!(v["goodsig"].as_u64().unwrap() >= 5, "{v}");

    let pid = child.id().expect("running");
    std::process::Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .unwrap();
    let (status, stderr) = finish(child).await;
    assert!(status.success(), "{status}: {stderr}");
    assert!(
        stderr.contains("1 commands (0 retransmissions), 1 acks"),
        "{stderr}"
    );
    // The surface signs its command; the board verified it (and dropped nothing).
    assert!(
        stderr.contains("signatures: 1 accepted, 0 unsigned"),
        "{stderr}"
    );
    feeder.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_arguments_are_refused_with_exit_code_2() {
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_bench"))
            .arg("controller")
            .args(args)
            .output()
            .unwrap()
    };
    let scenario = scenario_path();
    let scenario = scenario.to_str().unwrap();
    let out = run(&["--scenario", "/nonexistent.toml", "--can", "socketcan:can0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nonexistent.toml"));
    let out = run(&["--scenario", scenario, "--can", "carrier-pigeon:1"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--can"));
    let out = run(&[
        "--scenario",
        scenario,
        "--can",
        "socketcan:can0",
        "--lockstep",
        "--realtime",
    ]);
    assert_eq!(out.status.code(), Some(2), "clap refuses both timing modes");
    let dir = tempfile::tempdir().unwrap();
    let key = dir.path().join("short.key");
    std::fs::write(&key, b"too short").unwrap();
    let out = run(&[
        "--scenario",
        scenario,
        "--can",
        "socketcan:can0",
        "--signing-key",
        key.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--signing-key"));
}
