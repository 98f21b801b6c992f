//! The sans-IO controller board (`bench::board::Board`): frames in, frames out, no I/O.
//!
//! The plant of `plant_sim` plays the vessel in process and its readings cross the board's
//! codecs exactly as they would the bus (CAN frames of the DBC, NMEA `XDR` sentences, MAVLink
//! bytes), so these tests check the board's half of the HIL contract without sockets.

use bench::board::{Board, BoardConfig, BoardEvent, Timing, telemetry};
use bench::controller::{ControllerEvent, Phase};
use bench::sim::make_controller;
use plant_sim::{Plant, PlantInputs, ScenarioFile};
use protocols::can::CanFrame;
use protocols::catalog::{self, Decoded, messages, messages::Message};
use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{
    Header, RawFrame, SALVAGE_TELEMETRY_ID, Scanner, Signer, SigningKey, Verdict, Verifier, Version,
};
use protocols::nmea::{Measurement as XdrMeasurement, Talker, Transducer, Xdr};
use protocols::sensor::{Measurement, SensorId};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use std::path::Path;

fn scenario(name: &str) -> ScenarioFile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    ScenarioFile::load(&path).expect("scenario loads")
}

fn board(file: &ScenarioFile, timing: Timing) -> Board {
    Board::new(
        BoardConfig::from_scenario(file, timing),
        make_controller(file),
    )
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

/// The sentence the plant's backup device sends for a reading (its own encoder).
fn backup_sentence(m: &Measurement) -> Vec<u8> {
    let mut out = Vec::new();
    assert!(plant_sim::device::backup_sentence(m, &mut out), "{m:?}");
    out
}

fn hull_sentence(pressure: f64) -> Vec<u8> {
    backup_sentence(&Measurement::HullPressure { pressure })
}

/// What the board sent on CAN, decoded.
#[derive(Debug, Default)]
struct CanOut {
    commands: Vec<(ValveCommand, u8)>,
    status: Vec<messages::ControllerStatus>,
    heartbeats: Vec<messages::ControllerHeartbeat>,
}

fn drain_can(board: &mut Board) -> CanOut {
    let mut out = CanOut::default();
    while let Some(f) = board.poll_can() {
        match catalog::from_frame(&f).expect("the board sends catalogue frames") {
            Decoded::ValveCommand { command, seq } => out.commands.push((command, seq)),
            Decoded::Other(Message::ControllerStatus(s)) => out.status.push(s),
            Decoded::Other(Message::ControllerHeartbeat(h)) => out.heartbeats.push(h),
            other => panic!("unexpected frame from the board: {other:?}"),
        }
    }
    out
}

fn drain_mavlink(board: &mut Board) -> Vec<salvage::MavMessage> {
    let mut bytes = Vec::new();
    while let Some(f) = board.poll_mavlink() {
        bytes.extend_from_slice(f.as_bytes());
    }
    let mut scanner = Scanner::new();
    scanner.push(&bytes);
    let mut msgs = Vec::new();
    while let Some(f) = scanner.next_frame() {
        msgs.push(dialect::decode_salvage(f).expect("the board's frames decode"));
    }
    assert!(!scanner.counts().dropped_any(), "{:?}", scanner.counts());
    msgs
}

/// Plant and board in lockstep over the codecs. `route` decides, per reading, whether it goes
/// on CAN (true) or is lost; `backup` gives NMEA bytes to send with the step.
struct Loop {
    plant: Plant,
    board: Board,
    inputs: PlantInputs,
    k: u32,
    seq: u8,
    sensor_seq: u8,
    /// Send the plant's serial backup devices' readings as NMEA sentences.
    backup_line: bool,
}

impl Loop {
    fn new(file: &ScenarioFile) -> Loop {
        let mut board = board(file, Timing::Lockstep);
        // The Sync before step 0 (time 0) fetches the command for step 0.
        board.handle_can(SimTime::ZERO, &sync_frame(0, SimTime::ZERO, 15));
        let out = drain_can(&mut board);
        assert_eq!(out.commands.len(), 1);
        let inputs = PlantInputs {
            valve: out.commands[0].0,
            ..PlantInputs::default()
        };
        Loop {
            plant: Plant::new(file),
            board,
            inputs,
            k: 0,
            seq: 0,
            sensor_seq: 0,
            backup_line: false,
        }
    }

    /// One plant step; returns the true depth after it and what the board sent.
    fn step(
        &mut self,
        mut route: impl FnMut(&Measurement) -> (bool, Option<Vec<u8>>),
    ) -> (f64, CanOut) {
        let out = self.plant.step(&self.inputs);
        let now = out.time;
        let board_clock = now; // the board's clock does not matter in lockstep
        let readings: Vec<_> = out.readings.to_vec();
        let backups: Vec<_> = out.backup_readings.to_vec();
        for r in backups.iter().filter(|_| self.backup_line) {
            let bytes = match r.value {
                Measurement::HullPressure { pressure } => hull_sentence(pressure),
                Measurement::Inclination { pitch, roll } => inclination_sentence(pitch, roll),
                other => panic!("not a backup device: {other:?}"),
            };
            self.board.handle_nmea(board_clock, &bytes);
        }
        for r in &readings {
            let (on_can, nmea) = route(&r.value);
            if on_can {
                let m = catalog::measurement_message(&r.value, self.sensor_seq).unwrap();
                self.sensor_seq = self.sensor_seq.wrapping_add(1);
                self.board.handle_can(board_clock, &m.encode().frame);
            }
            if let Some(bytes) = nmea {
                self.board.handle_nmea(board_clock, &bytes);
            }
        }
        self.board
            .handle_can(board_clock, &sync_frame(self.k, now, self.seq));
        let sent = drain_can(&mut self.board);
        assert_eq!(sent.commands.len(), 1, "exactly one ValveCommand per Sync");
        assert_eq!(sent.commands[0].1, self.seq, "its Seq echoes the Sync's");
        self.inputs.valve = sent.commands[0].0;
        self.k += 1;
        self.seq = (self.seq + 1) & 0x0F;
        (self.plant.truth().depth, sent)
    }
}

#[test]
fn lockstep_answers_every_sync_once_and_follows_bench_sim() {
    let mut file = scenario("case1-30.toml");
    file.scenario.duration = 160.0;
    // The reference: the in-process loop of `bench sim`.
    let mut reference = Vec::new();
    struct Depths<'a>(&'a mut Vec<f64>);
    impl bench::sink::Sink for Depths<'_> {
        fn truth(&mut self, t: &plant_sim::Truth) {
            self.0.push(t.depth);
        }
    }
    let opts = bench::sim::RunOptions { truth_rate: 1000.0 };
    let summary = bench::sim::run(&file, &opts, &mut Depths(&mut reference), |_| {});
    assert!(
        summary.detection_time.is_some(),
        "breakout in the reference run"
    );

    let mut lp = Loop::new(&file);
    let steps = (file.scenario.duration * 1000.0).round() as usize;
    let mut worst: f64 = 0.0;
    let mut status = 0;
    let mut heartbeats = 0;
    for k in 0..steps {
        let (depth, sent) = lp.step(|_| (true, None));
        status += sent.status.len();
        heartbeats += sent.heartbeats.len();
        // reference[0] is the state at t = 0; reference[k + 1] after step k.
        worst = worst.max((depth - reference[k + 1]).abs());
    }
    // The CAN frames quantise the readings (1 Pa, 0.01 deg, 1 mm/s2): the trajectories agree
    // to well within the 1 cm the issue asks of lockstep runs.
    eprintln!("lockstep over the codecs vs bench sim: worst depth difference {worst:.2e} m");
    assert!(worst < 0.01, "depth differs from bench sim by {worst} m");
    let stats = lp.board.stats().clone();
    assert_eq!(stats.syncs as usize, steps + 1);
    assert_eq!(stats.valve_commands as usize, steps + 1);
    assert_eq!(stats.can_undecodable, 0);
    // Status and heartbeat at 10 Hz of the Sync time.
    assert!((1590..=1610).contains(&status), "{status} status frames");
    assert!(
        (1590..=1610).contains(&heartbeats),
        "{heartbeats} heartbeats"
    );
    assert_ne!(
        lp.board.last_output().phase,
        Phase::Inflate,
        "breakout seen"
    );
}

#[test]
fn hull_pressure_falls_back_to_the_serial_backup_and_back() {
    let mut file = scenario("case1-30.toml");
    file.scenario.duration = 400.0;
    let mut lp = Loop::new(&file);
    let (off, on) = (150_000usize, 250_000usize);
    let mut events = Vec::new();
    let mut stale_status = 0;
    let mut worst_after: f64 = 0.0;
    let mut last_depth = 0.0;
    for k in 0..400_000usize {
        let can_hull = !(off..on).contains(&k);
        let (depth, sent) = lp.step(|m| match m {
            // The backup device reads the same transducer over the serial line, always.
            Measurement::HullPressure { pressure } => (can_hull, Some(hull_sentence(*pressure))),
            _ => (true, None),
        });
        stale_status += sent.status.iter().filter(|s| s.alarm_sensor_stale).count();
        while let Some(e) = lp.board.poll_event() {
            if let BoardEvent::Controller(t, ev @ ControllerEvent::SensorFallback { .. }) = e {
                events.push((t, ev));
            }
        }
        if k > off {
            let est = lp.board.last_output().estimate.depth;
            worst_after = worst_after.max((est - depth).abs());
        }
        last_depth = depth;
    }
    assert_eq!(
        events.len(),
        2,
        "one switch to the backup and one back: {events:?}"
    );
    let (t0, e0) = events[0];
    assert_eq!(
        e0,
        ControllerEvent::SensorFallback {
            sensor: SensorId::HullPressure,
            to_backup: true
        }
    );
    // Stale after 0.25 s without a primary reading: the first backup reading after that.
    let t0 = t0.as_secs_f64();
    assert!(t0 > 150.25 && t0 < 150.5, "switched at {t0}");
    assert_eq!(
        events[1].1,
        ControllerEvent::SensorFallback {
            sensor: SensorId::HullPressure,
            to_backup: false
        }
    );
    assert!((events[1].0.as_secs_f64() - 250.0).abs() < 0.1);
    // The alarm was on the status frames while the primary was quiet: about 10 Hz for 100 s.
    assert!(stale_status > 900 && stale_status < 1010, "{stale_status}");
    // The estimate kept tracking the true depth on the backup.
    assert!(worst_after < 0.2, "estimate off by {worst_after} m");
    assert!(
        last_depth < 20.0,
        "still ascending toward 10 m: {last_depth}"
    );
    assert!(lp.board.stats().backup_readings > 1000);
}

#[test]
fn backup_readings_change_nothing_while_the_primary_is_fresh() {
    let mut file = scenario("case1-30.toml");
    file.scenario.duration = 130.0;
    let mut plain = Loop::new(&file);
    let mut with_backup = Loop::new(&file);
    let mut pressures = 0;
    for k in 0..130_000u64 {
        let (a, sa) = plain.step(|_| (true, None));
        // A wildly wrong backup: were it used, the trajectories would part at once.
        let (b, sb) = with_backup.step(|m| match m {
            Measurement::HullPressure { .. } => (true, Some(hull_sentence(5.0e5))),
            _ => (true, None),
        });
        assert_eq!(a, b);
        assert_eq!(sa.commands, sb.commands);
        // Nor does the surface see the backup's value.
        with_backup
            .board
            .handle_timeout(SimTime::from_nanos(k * 1_000_000));
        for m in drain_mavlink(&mut with_backup.board) {
            if let salvage::MavMessage::SCALED_PRESSURE(p) = m {
                assert!(p.press_abs < 4500.0, "{} hPa", p.press_abs);
                pressures += 1;
            }
        }
    }
    assert!(pressures > 600, "{pressures}");
    assert!(with_backup.board.stats().backup_readings > 2000);
}

fn inclination_sentence(pitch: f64, roll: f64) -> Vec<u8> {
    backup_sentence(&Measurement::Inclination { pitch, roll })
}

#[test]
fn attitude_falls_back_to_the_inclinometer_and_back() {
    let mut file = scenario("case1-30.toml");
    file.scenario.duration = 260.0;
    let mut lp = Loop::new(&file);
    let (off, on) = (150_000usize, 200_000usize);
    let mut events = Vec::new();
    let mut worst: f64 = 0.0;
    let mut worst_pitch: f64 = 0.0;
    for k in 0..260_000usize {
        let can_attitude = !(off..on).contains(&k);
        let (depth, _) = lp.step(|m| match m {
            Measurement::Attitude { pitch, roll, .. } => {
                (can_attitude, Some(inclination_sentence(*pitch, *roll)))
            }
            _ => (true, None),
        });
        while let Some(e) = lp.board.poll_event() {
            if let BoardEvent::Controller(t, ev @ ControllerEvent::SensorFallback { .. }) = e {
                events.push((t.as_secs_f64(), ev));
            }
        }
        if k > off {
            let o = lp.board.last_output();
            worst = worst.max((o.estimate.depth - depth).abs());
            worst_pitch = worst_pitch.max((o.estimate.pitch - lp.plant.truth().pitch).abs());
        }
    }
    let sensor = SensorId::Attitude;
    assert_eq!(events.len(), 2, "{events:?}");
    assert_eq!(
        events[0].1,
        ControllerEvent::SensorFallback {
            sensor,
            to_backup: true
        }
    );
    assert!(events[0].0 > 150.2 && events[0].0 < 150.3, "{events:?}");
    assert_eq!(
        events[1].1,
        ControllerEvent::SensorFallback {
            sensor,
            to_backup: false
        }
    );
    // Without the heave acceleration the depth filter predicts at constant speed; the
    // inclinometer keeps the pitch.
    assert!(worst < 0.2, "depth estimate off by {worst} m");
    assert!(
        worst_pitch < 0.01,
        "pitch estimate off by {worst_pitch} rad"
    );
    assert_ne!(lp.board.last_output().phase, Phase::Inflate);
}

#[test]
fn can_depth_sensor_off_mid_ascent_the_board_holds_on_the_serial_backup() {
    let file = scenario("case1-30.toml");
    let mut lp = Loop::new(&file);
    lp.backup_line = true;
    let steps = (file.scenario.duration * 1000.0).round() as usize;
    let off = 200_000usize;
    let mut fallback = Vec::new();
    let mut hold = None;
    let mut depth = 0.0;
    for k in 0..steps {
        let can_hull = k < off;
        (depth, _) = lp.step(|m| match m {
            Measurement::HullPressure { .. } => (can_hull, None),
            _ => (true, None),
        });
        while let Some(e) = lp.board.poll_event() {
            match e {
                BoardEvent::Controller(t, ev @ ControllerEvent::SensorFallback { .. }) => {
                    fallback.push((t.as_secs_f64(), ev))
                }
                BoardEvent::Controller(t, ControllerEvent::HoldStarted { .. }) => {
                    hold = Some(t.as_secs_f64())
                }
                _ => {}
            }
        }
    }
    assert_eq!(fallback.len(), 1, "{fallback:?}");
    assert_eq!(
        fallback[0].1,
        ControllerEvent::SensorFallback {
            sensor: SensorId::HullPressure,
            to_backup: true
        }
    );
    assert!(
        fallback[0].0 > 200.2 && fallback[0].0 < 200.5,
        "{fallback:?}"
    );
    let hold = hold.expect("the target was reached on the backup");
    assert!(hold > 200.0);
    let target = file.scenario.target_depth;
    assert!(
        (depth - target).abs() < 0.5,
        "held {depth} m for a {target} m target"
    );
    assert!(lp.board.controller().alarms().sensor_stale);
    eprintln!(
        "hull pressure on the serial backup from 200 s: hold at {hold:.1} s, final depth {depth:.3} m"
    );
}

fn command_long(seq: u8, sysid: u8, command: salvage::MavCmd, p1: f32, p2: f32) -> RawFrame {
    dialect::encode(
        Version::V2,
        Header {
            seq,
            sysid: 255,
            compid: 190,
        },
        &salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            param3: 0.0,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command,
            target_system: sysid,
            target_component: 1,
            confirmation: 0,
        }),
    )
    .unwrap()
}

fn acks(msgs: &[salvage::MavMessage]) -> Vec<(salvage::MavCmd, salvage::MavResult, u8, u8)> {
    msgs.iter()
        .filter_map(|m| match m {
            salvage::MavMessage::COMMAND_ACK(a) => {
                Some((a.command, a.result, a.target_system, a.target_component))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn salvage_commands_are_answered_with_the_right_result() {
    use salvage::MavCmd::*;
    use salvage::MavResult::*;
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    let t = SimTime::from_nanos(1_000_000);
    let send = |b: &mut Board, f: RawFrame| {
        b.handle_mavlink(t, f.as_bytes());
        acks(&drain_mavlink(b))
    };
    // Before breakout: HOLD cannot hold yet; START re-targets the lift; bad depth is denied.
    assert_eq!(
        send(&mut b, command_long(0, 1, MAV_CMD_SALVAGE_HOLD, 0.0, 0.0)),
        vec![(
            MAV_CMD_SALVAGE_HOLD,
            MAV_RESULT_TEMPORARILY_REJECTED,
            255,
            190
        )]
    );
    assert_eq!(
        send(&mut b, command_long(1, 1, MAV_CMD_SALVAGE_START, 12.0, 0.0)),
        vec![(MAV_CMD_SALVAGE_START, MAV_RESULT_ACCEPTED, 255, 190)]
    );
    assert_eq!(b.controller().target_depth(), Some(12.0));
    assert_eq!(
        send(&mut b, command_long(2, 1, MAV_CMD_SALVAGE_START, -3.0, 0.0)),
        vec![(MAV_CMD_SALVAGE_START, MAV_RESULT_DENIED, 255, 190)]
    );
    // Another system's command is not ours: no answer.
    assert_eq!(
        send(&mut b, command_long(3, 7, MAV_CMD_SALVAGE_START, 12.0, 0.0)),
        vec![]
    );
    // A command the board does not do.
    assert_eq!(
        send(
            &mut b,
            command_long(4, 1, MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
        ),
        vec![(
            MAV_CMD_COMPONENT_ARM_DISARM,
            MAV_RESULT_UNSUPPORTED,
            255,
            190
        )]
    );
    // ABORT: the dump fraction must be within 0..1; then fill shut and dump at half.
    assert_eq!(
        send(&mut b, command_long(5, 0, MAV_CMD_SALVAGE_ABORT, 2.0, 0.0)),
        vec![(MAV_CMD_SALVAGE_ABORT, MAV_RESULT_DENIED, 255, 190)]
    );
    assert_eq!(
        send(&mut b, command_long(6, 0, MAV_CMD_SALVAGE_ABORT, 0.5, 0.0)),
        vec![(MAV_CMD_SALVAGE_ABORT, MAV_RESULT_ACCEPTED, 255, 190)]
    );
    let dump_max = b.config().dump_max;
    assert_eq!(
        b.command(),
        ValveCommand {
            fill: 0.0,
            dump: 0.5 * dump_max
        }
    );
    b.handle_can(t, &sync_frame(0, t, 3));
    let sent = drain_can(&mut b).commands;
    assert_eq!(sent.len(), 1);
    let (c, seq) = sent[0];
    assert_eq!(seq, 3);
    assert!(
        c.fill == 0.0 && (c.dump - 0.5 * dump_max).abs() < 1e-5,
        "{c:?}"
    );
    // After an abort the lift commands are denied.
    assert_eq!(
        send(&mut b, command_long(7, 1, MAV_CMD_SALVAGE_START, 12.0, 0.0)),
        vec![(MAV_CMD_SALVAGE_START, MAV_RESULT_DENIED, 255, 190)]
    );
    assert_eq!(b.stats().commands, 7);
    assert_eq!(b.stats().acks, 7);
}

#[test]
fn a_command_no_dialect_knows_gets_unsupported() {
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    // COMMAND_LONG with command 12345, built from raw bytes (the enum cannot hold it).
    let mut payload = [0u8; 33];
    payload[28..30].copy_from_slice(&12345u16.to_le_bytes());
    payload[30] = 1;
    payload[31] = 1;
    let crc_extra = protocols::mavlink::known::lookup(76).unwrap().crc_extra;
    let frame = RawFrame::build(
        Version::V2,
        Header {
            seq: 0,
            sysid: 255,
            compid: 190,
        },
        76,
        &payload[..32],
        crc_extra,
    )
    .unwrap();
    b.handle_mavlink(SimTime::ZERO, frame.as_bytes());
    let mut bytes = Vec::new();
    while let Some(f) = b.poll_mavlink() {
        bytes.extend_from_slice(f.as_bytes());
    }
    let mut scanner = Scanner::new();
    scanner.push(&bytes);
    let f = scanner.next_frame().expect("an answer");
    assert_eq!(f.msgid(), 77);
    let p = f.payload();
    assert_eq!(u16::from_le_bytes([p[0], p[1]]), 12345);
    assert_eq!(p[2], salvage::MavResult::MAV_RESULT_UNSUPPORTED as u8);
}

#[test]
fn mavlink_streams_at_their_rates_within_the_radio_budget() {
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Realtime);
    let mut count = std::collections::BTreeMap::<u32, usize>::new();
    let mut bytes = 0usize;
    let mut last_tel_ms = None;
    // Ten seconds of board time in 1 ms steps, with hull pressure and attitude readings.
    for ms in 0..10_000u64 {
        let now = SimTime::from_nanos(ms * 1_000_000);
        if ms % 50 == 0 {
            let m = Measurement::HullPressure {
                pressure: 405_000.0,
            };
            b.handle_can(
                now,
                &catalog::measurement_message(&m, 0).unwrap().encode().frame,
            );
        }
        if ms % 20 == 0 {
            let m = Measurement::Attitude {
                pitch: 0.05,
                roll: -0.02,
                pitch_rate: 0.0,
                heave_accel: 0.0,
            };
            b.handle_can(
                now,
                &catalog::measurement_message(&m, 0).unwrap().encode().frame,
            );
        }
        if b.poll_timeout() <= now {
            b.handle_timeout(now);
        }
        while let Some(f) = b.poll_mavlink() {
            bytes += f.as_bytes().len();
            let fr = f.as_frame();
            *count.entry(fr.msgid()).or_default() += 1;
            match dialect::decode_salvage(fr) {
                Ok(salvage::MavMessage::SALVAGE_TELEMETRY(t)) => {
                    // After the first ticks with readings: the depth from the hull pressure.
                    if t.time_boot_ms > 100 {
                        assert!((t.depth - 29.9).abs() < 0.5, "depth {}", t.depth);
                    }
                    assert_eq!(t.phase, salvage::SalvagePhase::SALVAGE_PHASE_INFLATE);
                    assert!(last_tel_ms.is_none_or(|l| t.time_boot_ms > l));
                    last_tel_ms = Some(t.time_boot_ms);
                }
                Ok(salvage::MavMessage::ATTITUDE(a)) if a.time_boot_ms > 100 => {
                    assert!((a.pitch - 0.05).abs() < 1e-3 && (a.roll + 0.02).abs() < 1e-3);
                }
                Ok(_) => {}
                Err(e) => panic!("{e}"),
            }
        }
        // Real time: a ValveCommand per control tick (50 Hz), with the board's own Seq.
    }
    let can = drain_can(&mut b);
    assert_eq!(can.commands.len(), 500);
    assert!(
        can.commands
            .windows(2)
            .all(|w| w[1].1 == (w[0].1 + 1) & 0x0F)
    );
    assert_eq!(count[&0], 10, "HEARTBEAT at 1 Hz");
    assert_eq!(count[&SALVAGE_TELEMETRY_ID], 100, "telemetry at 10 Hz");
    assert_eq!(count[&30], 100, "ATTITUDE at 10 Hz");
    assert_eq!(count[&29], 50, "SCALED_PRESSURE at 5 Hz");
    let line = telemetry::line_bytes_per_second(telemetry::BAUD);
    let (unsigned, signed) = telemetry::periodic_bytes_per_second(&b.config().mavlink);
    // The figures of the budget table in bench::board::telemetry.
    assert_eq!((line, unsigned, signed), (5760.0, 1111.0, 1449.0));
    assert!(signed < 0.3 * line, "{signed} of {line} bytes/s");
    let measured = bytes as f64 / 10.0;
    eprintln!("telemetry line: {measured:.0} bytes/s measured, budget {unsigned} of {line}");
    assert!(measured <= unsigned, "{measured} > budget {unsigned}");
    assert!(
        measured > 0.5 * unsigned,
        "{measured} far under the budget {unsigned}"
    );
}

#[test]
fn events_reach_the_surface_as_statustext() {
    let mut file = scenario("case1-30.toml");
    file.scenario.duration = 110.0;
    let mut lp = Loop::new(&file);
    let mut texts = Vec::new();
    for _ in 0..110_000 {
        lp.step(|_| (true, None));
        for m in drain_mavlink(&mut lp.board) {
            if let salvage::MavMessage::STATUSTEXT(s) = m {
                texts.push(s.text.to_str().unwrap().trim_end_matches('\0').to_string());
            }
        }
    }
    assert!(
        texts.iter().any(|t| t.starts_with("breakout at")),
        "{texts:?}"
    );
}

#[test]
fn outgoing_frames_are_signed_with_the_key() {
    let file = scenario("case1-30.toml");
    let key = SigningKey(*b"salvage-bench-shared-signing-key");
    let mut cfg = BoardConfig::from_scenario(&file, Timing::Realtime);
    cfg.mavlink.signing = Some((key.clone(), 3));
    cfg.mavlink.unix_boot_us = 1_765_000_000_000_000;
    let mut b = Board::new(cfg, make_controller(&file));
    let mut verifier = Verifier::new(key);
    let mut n = 0;
    for ms in (0..3000u64).step_by(10) {
        let now = SimTime::from_nanos(ms * 1_000_000);
        b.handle_timeout(now);
        while let Some(f) = b.poll_mavlink() {
            assert!(f.as_frame().is_signed());
            assert_eq!(verifier.verify(f.as_frame()), Verdict::Accepted);
            n += 1;
        }
    }
    assert!(n > 50);
    // And a signer with another key is refused by the same verifier.
    let mut other = Signer::new(SigningKey([7; 32]), 3);
    let unsigned = command_long(0, 1, salvage::MavCmd::MAV_CMD_SALVAGE_HOLD, 0.0, 0.0);
    let forged = other
        .sign(
            unsigned.as_frame(),
            protocols::mavlink::Timestamp::from_raw(1 << 40),
        )
        .unwrap();
    assert_ne!(verifier.verify(forged.as_frame()), Verdict::Accepted);
}

#[test]
fn on_a_signed_link_only_signed_commands_are_executed() {
    use salvage::MavCmd::MAV_CMD_SALVAGE_START;
    use salvage::MavResult::MAV_RESULT_ACCEPTED;
    let file = scenario("case1-30.toml");
    let key = SigningKey(*b"salvage-bench-shared-signing-key");
    let mut cfg = BoardConfig::from_scenario(&file, Timing::Lockstep);
    cfg.mavlink.signing = Some((key.clone(), 0));
    cfg.mavlink.unix_boot_us = 1_765_000_000_000_000;
    let mut b = Board::new(cfg, make_controller(&file));
    let t = SimTime::from_nanos(1_000_000);
    let now = protocols::mavlink::Timestamp::from_unix_micros(1_765_000_000_001_000);
    let before = b.controller().target_depth();
    // Unsigned, and signed with another key: dropped, counted, not executed, not answered.
    let unsigned = command_long(0, 1, MAV_CMD_SALVAGE_START, 12.0, 0.0);
    b.handle_mavlink(t, unsigned.as_bytes());
    let forged = Signer::new(SigningKey([7; 32]), 0)
        .sign(
            command_long(1, 1, MAV_CMD_SALVAGE_START, 12.0, 0.0).as_frame(),
            now,
        )
        .unwrap();
    b.handle_mavlink(t, forged.as_bytes());
    assert!(acks(&drain_mavlink_signed(&mut b)).is_empty());
    assert_eq!(b.controller().target_depth(), before);
    let st = b.stats().clone();
    assert_eq!(st.commands, 0, "{st:?}");
    assert_eq!(st.mavlink_verify.unsigned, 1, "{st:?}");
    assert_eq!(st.mavlink_verify.bad_signature, 1, "{st:?}");
    // Signed with the key: executed and answered; the same signed frame again is a replay.
    let good = Signer::new(key, 0)
        .sign(
            command_long(2, 1, MAV_CMD_SALVAGE_START, 12.0, 0.0).as_frame(),
            now,
        )
        .unwrap();
    b.handle_mavlink(t, good.as_bytes());
    assert_eq!(
        acks(&drain_mavlink_signed(&mut b)),
        vec![(MAV_CMD_SALVAGE_START, MAV_RESULT_ACCEPTED, 255, 190)]
    );
    assert_eq!(b.controller().target_depth(), Some(12.0));
    b.handle_mavlink(t, good.as_bytes());
    assert!(acks(&drain_mavlink_signed(&mut b)).is_empty());
    let st = b.stats().clone();
    assert_eq!(st.commands, 1, "{st:?}");
    assert_eq!(st.mavlink_verify.accepted, 1, "{st:?}");
    assert_eq!(st.mavlink_verify.replayed, 1, "{st:?}");
}

/// The board's MAVLink frames decoded, signed or not.
fn drain_mavlink_signed(board: &mut Board) -> Vec<salvage::MavMessage> {
    let mut msgs = Vec::new();
    while let Some(f) = board.poll_mavlink() {
        let mut scanner = Scanner::new();
        scanner.push(f.as_bytes());
        let f = scanner.next_frame().expect("one frame");
        msgs.push(dialect::decode_salvage(f).expect("the board's frames decode"));
    }
    msgs
}

#[test]
fn a_retransmitted_command_is_answered_again_but_not_executed_again() {
    use salvage::MavCmd::MAV_CMD_SALVAGE_ABORT;
    use salvage::MavResult::MAV_RESULT_ACCEPTED;
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    let t = SimTime::from_nanos(1_000_000);
    let with_confirmation = |seq: u8, confirmation: u8, p1: f32| {
        let mut f = command_long(seq, 0, MAV_CMD_SALVAGE_ABORT, p1, 0.0);
        if let Ok(salvage::MavMessage::COMMAND_LONG(mut c)) = dialect::decode_salvage(f.as_frame())
        {
            c.confirmation = confirmation;
            f = dialect::encode(
                Version::V2,
                Header {
                    seq,
                    sysid: 255,
                    compid: 190,
                },
                &salvage::MavMessage::COMMAND_LONG(c),
            )
            .unwrap();
        }
        f
    };
    // ABORT at half dump; its answer is lost, the surface sends it again (confirmation 1).
    b.handle_mavlink(t, with_confirmation(0, 0, 0.5).as_bytes());
    let first = drain_mavlink(&mut b);
    assert_eq!(
        acks(&first),
        vec![(MAV_CMD_SALVAGE_ABORT, MAV_RESULT_ACCEPTED, 255, 190)]
    );
    let texts = |m: &[salvage::MavMessage]| {
        m.iter()
            .filter(|m| matches!(m, salvage::MavMessage::STATUSTEXT(_)))
            .count()
    };
    assert_eq!(texts(&first), 1, "the abort is announced once");
    b.handle_mavlink(t, with_confirmation(1, 1, 0.5).as_bytes());
    let again = drain_mavlink(&mut b);
    assert_eq!(
        acks(&again),
        vec![(MAV_CMD_SALVAGE_ABORT, MAV_RESULT_ACCEPTED, 255, 190)]
    );
    assert_eq!(texts(&again), 0, "a retransmission is not executed again");
    assert_eq!(b.stats().commands, 2);
    assert_eq!(b.stats().command_retransmissions, 1);
    let events: Vec<BoardEvent> = std::iter::from_fn(|| b.poll_event())
        .filter(|e| matches!(e, BoardEvent::Command { .. }))
        .collect();
    assert_eq!(events.len(), 1, "{events:?}");
    // Another parameter with a confirmation is a new command: executed (and denied, after
    // an abort, as any lift command is; an abort again is accepted).
    b.handle_mavlink(t, with_confirmation(2, 1, 1.0).as_bytes());
    let third = drain_mavlink(&mut b);
    assert_eq!(texts(&third), 1);
    assert_eq!(b.stats().command_retransmissions, 1);
    assert_eq!(b.command().dump, b.config().dump_max);
}

#[test]
fn garbled_input_is_counted_and_skipped() {
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    let t = SimTime::from_nanos(5_000_000);
    // CAN: an id the catalogue does not have, and a HullPressure frame cut short.
    b.handle_can(
        t,
        &CanFrame::new_data(protocols::can::CanId::standard(0x555).unwrap(), &[1, 2]).unwrap(),
    );
    b.handle_can(
        t,
        &CanFrame::new_data(protocols::can::CanId::standard(272).unwrap(), &[1]).unwrap(),
    );
    // NMEA: noise, a bad checksum, an XDR of something else, then a good sentence.
    let mut nmea =
        b"\x00\xffgarbage\r\n$YXXDR,P,101325,P,HULL*00\r\n$YXXDR,C,12.5,C,WATER*".to_vec();
    let mut s = Vec::new();
    Xdr {
        talker: Talker::YX,
        measurements: vec![XdrMeasurement {
            transducer: Transducer::TemperatureCelsius,
            value: Some(12.5),
            name: "WATER".into(),
        }],
    }
    .emit(&mut s)
    .unwrap();
    nmea.clear();
    nmea.extend_from_slice(b"\x00\xffgarbage\r\n$YXXDR,P,101325,P,HULL*00\r\n");
    nmea.extend_from_slice(&s);
    nmea.extend_from_slice(&hull_sentence(401_000.0));
    b.handle_nmea(t, &nmea);
    // MAVLink: noise, then a valid HOLD command split across two calls.
    let cmd = command_long(0, 1, salvage::MavCmd::MAV_CMD_SALVAGE_HOLD, 0.0, 0.0);
    let (head, tail) = cmd.as_bytes().split_at(7);
    let mut bytes = vec![0xfd, 0x03, 0x00, 0x42, 0x42];
    bytes.extend_from_slice(head);
    b.handle_mavlink(t, &bytes);
    b.handle_mavlink(t, tail);
    let st = b.stats().clone();
    assert_eq!(st.can_undecodable, 2);
    assert_eq!(st.nmea.bad_checksum, 1);
    assert_eq!(st.nmea_unrecognised, 1);
    assert_eq!(st.backup_readings, 1);
    assert!(st.nmea.noise_bytes > 0);
    assert_eq!(st.commands, 1, "{st:?}");
    assert_eq!(acks(&drain_mavlink(&mut b)).len(), 1);
    // The board still answers its Sync.
    b.handle_can(t, &sync_frame(4, t, 9));
    assert_eq!(drain_can(&mut b).commands.len(), 1);
}

#[test]
fn telemetry_line_corruption_loses_only_the_frames_it_touches() {
    use bench::board::link_faults::SerialFaults;
    use plant_sim::faults::{FaultSchedule, FaultSpec, Link};
    let spec = |mode: &str, start: f64, end: f64| FaultSpec {
        start,
        end: Some(end),
        link: Some(Link::Mavlink),
        mode: mode.into(),
        probability: Some(0.01),
        ..FaultSpec::default()
    };
    let schedule = FaultSchedule::from_specs(&[spec("corruption", 1.0, 9.0)]).unwrap();
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Realtime);
    let mut faults = SerialFaults::new(&schedule, Link::Mavlink, 7);
    let mut line = Vec::new();
    let (mut intact, mut touched) = (0usize, 0usize);
    // Ten seconds of the board's streams; each frame crosses the faulty line on its own so the
    // test knows which ones were hit.
    for ms in 0..10_000u64 {
        let now = SimTime::from_nanos(ms * 1_000_000);
        if b.poll_timeout() <= now {
            b.handle_timeout(now);
        }
        while let Some(f) = b.poll_mavlink() {
            let mut bytes = f.as_bytes().to_vec();
            faults.apply(b.control_time(), &mut bytes);
            if bytes == f.as_bytes() {
                intact += 1;
            } else {
                touched += 1;
            }
            line.extend_from_slice(&bytes);
        }
    }
    let counts = faults.counts();
    assert!(counts.corrupted > 50, "{counts:?}");
    assert_eq!(counts.lost, 0);
    assert!(touched > 20, "{touched} frames hit");
    let mut scanner = Scanner::new();
    scanner.push(&line);
    // A damaged id or flags byte can make a frame the scanner cannot check (an unknown
    // message), which it keeps unchecked for a router; every checked frame must be intact.
    while scanner.next_frame().is_some() {}
    let c = scanner.counts();
    assert_eq!(
        c.known as usize, intact,
        "every intact frame arrives, no damaged one: {c:?}"
    );
    assert!(c.bad_crc > 0);
    // The same seed corrupts the same bytes.
    let mut again = SerialFaults::new(&schedule, Link::Mavlink, 7);
    let mut x = vec![0u8; 10_000];
    let mut y = vec![0u8; 10_000];
    faults = SerialFaults::new(&schedule, Link::Mavlink, 7);
    faults.apply(SimTime::from_nanos(2_000_000_000), &mut x);
    again.apply(SimTime::from_nanos(2_000_000_000), &mut y);
    assert_eq!(x, y);
    // Outside the window nothing happens.
    let mut z = vec![0u8; 10_000];
    again.apply(SimTime::from_nanos(9_500_000_000), &mut z);
    assert!(z.iter().all(|&v| v == 0));
    // Byte loss drops about its probability of bytes.
    let lossy = FaultSchedule::from_specs(&[spec("byte_loss", 0.0, 1.0)]).unwrap();
    let mut l = SerialFaults::new(&lossy, Link::Mavlink, 3);
    let mut w = vec![1u8; 100_000];
    l.apply(SimTime::ZERO, &mut w);
    let lost = 100_000 - w.len();
    assert!((700..1300).contains(&lost), "{lost}");
}

#[test]
fn hold_and_a_new_target_from_the_surface_during_the_ascent() {
    use salvage::MavCmd::*;
    use salvage::MavResult::*;
    let mut file = scenario("case1-30.toml");
    file.scenario.duration = 1000.0;
    let mut lp = Loop::new(&file);
    let mut depth = 0.0;
    let mut run = |lp: &mut Loop, steps: usize| {
        for _ in 0..steps {
            (depth, _) = lp.step(|_| (true, None));
        }
        depth
    };
    // Ascending at 0.05 m/s from breakout at 100 s: at 150 s about 2.5 m up.
    run(&mut lp, 150_000);
    assert_eq!(lp.board.last_output().phase, Phase::Ascend);
    let now = lp.plant.truth().time;
    lp.board.handle_mavlink(
        now,
        command_long(0, 1, MAV_CMD_SALVAGE_HOLD, 0.0, 0.0).as_bytes(),
    );
    assert_eq!(
        acks(&drain_mavlink(&mut lp.board)),
        vec![(MAV_CMD_SALVAGE_HOLD, MAV_RESULT_ACCEPTED, 255, 190)]
    );
    let held = lp.board.controller().target_depth().unwrap();
    assert!((held - lp.plant.truth().depth).abs() < 0.2, "{held}");
    let d = run(&mut lp, 100_000);
    assert_eq!(lp.board.last_output().phase, Phase::Hold);
    assert!((d - held).abs() < 0.3, "holding {held} m, at {d} m");
    // A new target 2 m up: ascend to it and hold there.
    let now = lp.plant.truth().time;
    let target = (held - 2.0) as f32;
    lp.board.handle_mavlink(
        now,
        command_long(1, 1, MAV_CMD_SALVAGE_SET_TARGET_DEPTH, target, 0.0).as_bytes(),
    );
    assert_eq!(
        acks(&drain_mavlink(&mut lp.board)),
        vec![(
            MAV_CMD_SALVAGE_SET_TARGET_DEPTH,
            MAV_RESULT_ACCEPTED,
            255,
            190
        )]
    );
    run(&mut lp, 20);
    assert_eq!(lp.board.last_output().phase, Phase::Ascend);
    let d = run(&mut lp, 150_000);
    assert_eq!(lp.board.last_output().phase, Phase::Hold);
    assert!(
        (d - f64::from(target)).abs() < 0.3,
        "target {target} m, at {d} m"
    );
}

fn hull_frame(pressure: f64, seq: u8) -> CanFrame {
    let r = protocols::sensor::Reading {
        sampled_at: SimTime::ZERO,
        value: Measurement::HullPressure { pressure },
    };
    catalog::reading_to_frame(&r, seq).unwrap().frame
}

#[test]
fn lockstep_feeds_the_can_readings_before_the_backups_of_the_same_sync() {
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    let t0 = SimTime::from_nanos(10_000_000);
    b.handle_can(t0, &hull_frame(401_000.0, 0));
    b.handle_can(t0, &sync_frame(10, t0, 0));
    // 0.3 s later (past the 0.25 s staleness): the backup's sentence happens to arrive before
    // the CAN frame of the same step. The CAN reading is fed first, so the primary is fresh
    // and the backup is not taken.
    let t1 = SimTime::from_nanos(310_000_000);
    b.handle_nmea(t1, &hull_sentence(401_000.0));
    b.handle_can(t1, &hull_frame(401_000.0, 1));
    b.handle_can(t1, &sync_frame(310, t1, 1));
    let fallbacks: Vec<BoardEvent> = std::iter::from_fn(|| b.poll_event())
        .filter(|e| {
            matches!(
                e,
                BoardEvent::Controller(_, ControllerEvent::SensorFallback { .. })
            )
        })
        .collect();
    assert!(fallbacks.is_empty(), "{fallbacks:?}");
    assert!(!b.controller().using_backup(SensorId::HullPressure));
    assert_eq!(b.stats().backup_readings, 1);
}

#[test]
fn lockstep_readings_without_a_sync_are_capped_oldest_dropped_and_counted() {
    use bench::board::core::MAX_PENDING;
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    let t = SimTime::from_nanos(1_000_000);
    let n = MAX_PENDING + 100;
    for i in 0..n {
        b.handle_can(t, &hull_frame(401_000.0, (i & 0x0F) as u8));
    }
    assert_eq!(b.stats().sensor_frames, n as u64);
    assert_eq!(b.stats().pending_dropped, 100);
    // The Sync still gets its one answer.
    b.handle_can(t, &sync_frame(1, t, 5));
    let out = drain_can(&mut b);
    assert_eq!(out.commands.len(), 1);
    assert_eq!(out.commands[0].1, 5);
}

fn serial_mark(nmea_bytes: u32) -> CanFrame {
    messages::SerialMark { nmea_bytes, seq: 0 }.encode().frame
}

/// The answers and controller events a lockstep board gives for one scenario of arrivals:
/// the CAN hull pressure fresh at 10 ms, then silent; at 310 ms (past the 0.25 s staleness)
/// the plant's step wrote the backup's sentence and announced it in a `SerialMark` before the
/// Sync. `sentence_first` says whether the line delivered it before the Sync or after.
fn backup_step(sentence_first: bool) -> (CanOut, Vec<BoardEvent>, u64) {
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    let t0 = SimTime::from_nanos(10_000_000);
    b.handle_can(t0, &hull_frame(401_000.0, 0));
    b.handle_can(t0, &sync_frame(10, t0, 0));
    drain_can(&mut b);
    let t1 = SimTime::from_nanos(310_000_000);
    let sentence = hull_sentence(401_000.0);
    if sentence_first {
        b.handle_nmea(t1, &sentence);
    }
    b.handle_can(t1, &serial_mark(sentence.len() as u32));
    b.handle_can(t1, &sync_frame(310, t1, 1));
    if !sentence_first {
        assert!(
            drain_can(&mut b).commands.is_empty(),
            "no answer while the announced bytes are on their way"
        );
        // The line delivers 40 ms later on the board's clock.
        b.handle_nmea(SimTime::from_nanos(350_000_000), &sentence);
    }
    let out = drain_can(&mut b);
    let events = std::iter::from_fn(|| b.poll_event())
        .filter(|e| matches!(e, BoardEvent::Controller(..)))
        .collect();
    (out, events, b.stats().nmea_waits)
}

/// Lockstep: a Sync announced with the backup line's bytes is answered once they arrived, and
/// the backup reading counts at that Sync's time: the board does the same whether the line
/// delivered before the Sync or after it (its latency never reaches the trajectory).
#[test]
fn lockstep_a_sync_waits_for_the_backup_bytes_the_plant_wrote_before_it() {
    let (early, early_events, early_waits) = backup_step(true);
    let (late, late_events, late_waits) = backup_step(false);
    assert_eq!((early_waits, late_waits), (0, 1));
    assert_eq!(early.commands.len(), 1);
    assert_eq!(early.commands, late.commands);
    assert!(
        early_events.iter().any(|e| matches!(
            e,
            BoardEvent::Controller(t, ControllerEvent::SensorFallback { .. })
                if *t == SimTime::from_nanos(310_000_000)
        )),
        "{early_events:?}"
    );
    assert_eq!(format!("{early_events:?}"), format!("{late_events:?}"));
}

/// Lockstep: bytes announced that never come (a line that lost them) hold the Sync for
/// `NMEA_WAIT_NS` of the board's clock and no longer; it is then answered and counted.
#[test]
fn lockstep_a_sync_waits_for_lost_backup_bytes_no_longer_than_its_bound() {
    use bench::board::core::NMEA_WAIT_NS;
    let file = scenario("case1-30.toml");
    let mut b = board(&file, Timing::Lockstep);
    let t = SimTime::from_nanos(1_000_000);
    b.handle_can(t, &serial_mark(64));
    b.handle_can(t, &sync_frame(1, t, 3));
    assert!(drain_can(&mut b).commands.is_empty());
    let until = t.plus_nanos(NMEA_WAIT_NS);
    assert!(b.poll_timeout() <= until);
    b.handle_timeout(SimTime::from_nanos(until.as_nanos() - 1));
    assert!(drain_can(&mut b).commands.is_empty());
    b.handle_timeout(until);
    let out = drain_can(&mut b);
    assert_eq!(out.commands.len(), 1);
    assert_eq!(out.commands[0].1, 3);
    assert_eq!((b.stats().nmea_waits, b.stats().nmea_waits_expired), (1, 1));
}
