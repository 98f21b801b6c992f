//! The CAN catalogue (`can/salvage.dbc`), its generated typed messages and the run-time DBC
//! decoder: catalogue rules, round trips within half a resolution step, saturation, totality on
//! arbitrary frames, and agreement between the generated and the run-time decoders.

use std::sync::LazyLock;

use proptest::prelude::*;
use protocols::can::{CanFrame, CanId};
use protocols::catalog::messages::{self, MESSAGES, Message};
use protocols::catalog::{self, Decoded, SeqTracker};
use protocols::dbc::{Database, DecodeError, Presence, SALVAGE_DBC, ValueKind};
use protocols::sensor::Measurement;
use protocols::valve::ValveCommand;

static SALVAGE: LazyLock<Database> =
    LazyLock::new(|| Database::parse(SALVAGE_DBC).expect("salvage.dbc parses"));

static LAYOUTS: LazyLock<Database> = LazyLock::new(|| {
    Database::from_bytes(include_bytes!("../fixtures/dbc/layouts.dbc")).expect("layouts.dbc parses")
});

fn frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new_data(CanId::standard(id).unwrap(), data).unwrap()
}

/// The DBC's resolution (factor) of a signal.
fn step(message: &str, signal: &str) -> f64 {
    let m = SALVAGE.message_by_name(message).unwrap();
    m.signals
        .iter()
        .find(|s| s.name == signal)
        .unwrap()
        .scaling
        .factor
}

fn assert_close(what: &str, got: f64, want: f64, tol: f64) {
    assert!(
        (got - want).abs() <= tol * (1.0 + 1e-9) + 1e-12,
        "{what}: got {got}, want {want} (tolerance {tol})"
    );
}

#[test]
fn catalogue_loads_whole_at_500_kbit() {
    assert!(SALVAGE.skipped().is_empty(), "{:?}", SALVAGE.skipped());
    assert_eq!(SALVAGE.baudrate(), Some(500_000));
    assert_eq!(SALVAGE.messages().len(), MESSAGES.len());
}

#[test]
fn every_signal_has_a_unit_and_a_range() {
    for m in SALVAGE.messages() {
        for s in &m.signals {
            assert!(!s.unit.is_empty(), "{}.{} has no unit", m.name, s.name);
            assert!(
                s.scaling.min < s.scaling.max,
                "{}.{} has no range",
                m.name,
                s.name
            );
            let (lo, hi) = s.scaling.bounds();
            assert!(
                lo <= s.scaling.min + s.scaling.factor.abs() * 1e-6
                    && hi >= s.scaling.max - s.scaling.factor.abs() * 1e-6,
                "{}.{}: range [{}, {}] is wider than its bits hold [{lo}, {hi}]",
                m.name,
                s.name,
                s.scaling.min,
                s.scaling.max
            );
            assert!(s.comment.is_some(), "{}.{} has no comment", m.name, s.name);
        }
        assert!(m.comment.is_some(), "{} has no comment", m.name);
    }
}

#[test]
fn periodic_frames_have_a_sequence_counter_and_ids_follow_priority() {
    for m in SALVAGE.messages() {
        assert!(!m.id.is_extended(), "{} is not an 11-bit id", m.name);
        assert!(m.cycle_time_ms.is_some(), "{} has no period", m.name);
        let seq = m.signals.iter().find(|s| s.name == "Seq");
        let seq = seq.unwrap_or_else(|| panic!("{} has no Seq", m.name));
        assert!(
            matches!(seq.scaling.layout.size, 4 | 8),
            "{}.Seq width",
            m.name
        );
    }
    let mut ids: Vec<(u32, &str)> = SALVAGE
        .messages()
        .iter()
        .map(|m| (m.id.raw(), m.name.as_str()))
        .collect();
    ids.sort();
    // The lockstep's frames first (the SerialMark ahead of the Sync it announces, the board's
    // NextSync ahead of the command it goes with), then the controller's command.
    assert_eq!(ids[0].1, "SerialMark");
    assert_eq!(ids[1].1, "Sync");
    assert_eq!(ids[2].1, "NextSync");
    assert_eq!(ids[3].1, "ValveCommand");
}

#[test]
fn generated_code_matches_the_parsed_dbc() {
    for info in MESSAGES {
        let m = SALVAGE.message(info.id).expect("same ids");
        assert_eq!(m.name, info.name);
        assert_eq!(m.len, info.len);
        assert_eq!(m.cycle_time_ms, info.cycle_time_ms.map(u64::from));
        let names: Vec<&str> = m.signals.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, info.signals);
    }
}

#[test]
fn encoding_saturates_out_of_range_values_and_says_so() {
    let e =
        catalog::measurement_to_frame(&Measurement::HullPressure { pressure: 1e12 }, 0).unwrap();
    assert_eq!(e.saturated, 1);
    let Ok(Decoded::Measurement {
        measurement: Measurement::HullPressure { pressure },
        ..
    }) = catalog::from_frame(&e.frame)
    else {
        panic!("not a hull pressure frame")
    };
    assert_eq!(pressure, 16_777_215.0);

    let e = catalog::command_to_frame(
        &ValveCommand {
            fill: -1.0,
            dump: f64::NAN,
        },
        3,
    );
    assert_eq!(e.saturated, 0b11);
    assert_eq!(
        catalog::from_frame(&e.frame),
        Ok(Decoded::ValveCommand {
            command: ValveCommand::CLOSED,
            seq: 3
        })
    );

    let e = catalog::measurement_to_frame(
        &Measurement::Attitude {
            pitch: 4.0, // rad: far beyond the 163.83 deg the frame holds
            roll: 0.0,
            pitch_rate: f64::NEG_INFINITY,
            heave_accel: 0.0,
        },
        17, // sent modulo 16
    )
    .unwrap();
    assert_eq!(e.saturated, 0b101);
    let Ok(Message::Attitude(a)) = Message::decode(&e.frame) else {
        panic!()
    };
    assert_eq!((a.pitch, a.pitch_rate, a.seq), (163.83, -81.92, 1));
}

#[test]
fn enums_keep_unlabelled_values() {
    let s = messages::ControllerStatus {
        phase: messages::Phase::Other(9),
        alarm_sensor_stale: true,
        alarm_design_failed: false,
        alarm_supply_low: true,
        alarm_command_limited: false,
        sigma: -1.25,
        seq: 2,
    };
    let e = s.encode();
    assert_eq!(e.saturated, 0);
    assert_eq!(Message::decode(&e.frame), Ok(Message::ControllerStatus(s)));
    assert_eq!(messages::Phase::from_raw(2), messages::Phase::Hold);
    assert_eq!(messages::Phase::Hold.label(), Some("Hold"));
    let d = SALVAGE.decode(&e.frame).unwrap();
    assert_eq!(d.get("Phase").unwrap().label(), None);
    assert_eq!(d.get("AlarmSensorStale").unwrap().label(), Some("Active"));
}

#[test]
fn an_aborted_board_s_phase_is_named() {
    // A ControllerStatus with Phase 4 (bits 0-3), the value a board that aborted sends.
    let f = frame(0x200, &[4, 0, 0, 0, 0, 0]);
    let Ok(Message::ControllerStatus(s)) = Message::decode(&f) else {
        panic!("{:?}", Message::decode(&f))
    };
    assert_eq!(s.phase, messages::Phase::Aborted);
    assert_eq!(s.phase.label(), Some("Aborted"));
    assert_eq!(messages::Phase::Aborted.raw(), 4);
    let d = SALVAGE.decode(&f).unwrap();
    assert_eq!(d.get("Phase").unwrap().label(), Some("Aborted"));
}

#[test]
fn decode_errors() {
    let id = CanId::standard(0x110).unwrap();
    assert_eq!(
        Message::decode(&CanFrame::new_data(id, &[1, 2, 3]).unwrap()),
        Err(DecodeError::TooShort {
            id,
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        Message::decode(&CanFrame::new_remote(id, 4).unwrap()),
        Err(DecodeError::Remote(id))
    );
    assert_eq!(
        Message::decode(&CanFrame::new_error(4, [0; 8]).unwrap()),
        Err(DecodeError::ErrorFrame)
    );
    let other = CanId::standard(0x111).unwrap();
    assert_eq!(
        SALVAGE
            .decode(&CanFrame::new_data(other, &[0; 8]).unwrap())
            .unwrap_err(),
        DecodeError::UnknownId(other)
    );
    // Longer frames are fine: the extra bytes are ignored.
    assert!(Message::decode(&frame(0x110, &[1, 2, 3, 4, 5])).is_ok());
}

#[test]
fn sequence_tracker_counts_gaps_modulo_16() {
    let mut t = SeqTracker::new();
    assert_eq!(t.observe(14), 0);
    assert_eq!(t.observe(15), 0);
    assert_eq!(t.observe(2), 2); // 0 and 1 missing
    assert_eq!(t.observe(2), 0);
    assert_eq!((t.lost, t.repeated), (2, 1));
}

#[test]
fn runtime_decoder_layouts() {
    let names: Vec<&str> = LAYOUTS
        .skipped()
        .iter()
        .map(|s| s.message.as_str())
        .collect();
    assert_eq!(names, ["FdOnly"]);
    let mixed = LAYOUTS.message_by_name("Mixed").unwrap();
    assert_eq!(mixed.cycle_time_ms, Some(10));
    // MotoU12 = 0xABC: byte 0 = 0xAB, high nibble of byte 1 = 0xC.
    // MotoS10 raw -1 (all ones): low nibble of byte 1 and the top 6 bits of byte 2.
    let f = frame(0x123, &[0xAB, 0xCF, 0xFC, 0x00, 0x00, 0x00, 0x00, 0x05]);
    let d = LAYOUTS.decode(&f).unwrap();
    assert_eq!(d.get("MotoU12").unwrap().raw, 0xABC);
    assert_eq!(d.get("MotoS10").unwrap().raw, -1);
    assert_eq!(d.get("MotoS10").unwrap().value, -3.25);
    assert_eq!(d.get("IntelS9").unwrap().value, -40.0);
    assert_eq!(d.get("IntelU22").unwrap().value, 100.0);
    assert_eq!(d.get("MotoU8").unwrap().value, 10.0);
    assert_eq!(d.get("Flag").unwrap().label(), Some("Off"));

    let muxed = |mode: u8| {
        let f = frame(0x200, &[mode, 1, 0, 0xFF, 0xFF, 0, 0, 9]);
        let d = LAYOUTS.decode(&f).unwrap();
        d.signals
            .iter()
            .map(|s| (s.signal.name.clone(), s.value))
            .collect::<Vec<_>>()
    };
    let n = |s: &str| s.to_string();
    assert_eq!(
        muxed(0),
        [
            (n("Mode"), 0.0),
            (n("A0"), 0.1),
            (n("B0"), -1.0),
            (n("Common"), 9.0)
        ]
    );
    assert_eq!(
        muxed(1),
        [
            (n("Mode"), 1.0),
            (n("A1"), 4_294_901_761.0),
            (n("Common"), 9.0)
        ]
    );
    assert_eq!(muxed(7), [(n("Mode"), 7.0), (n("Common"), 9.0)]);

    let ext = LAYOUTS.message_by_name("Extended").unwrap();
    assert!(ext.id.is_extended());
    assert_eq!(ext.id.raw(), 0x18FF_1234);
    assert_eq!(ext.signals[0].kind, ValueKind::Float32);
    let f = CanFrame::new_data(ext.id, &[0x3F, 0xC0, 0, 0, 0x10, 0x27, 0x80, 0x00]).unwrap();
    let d = LAYOUTS.decode(&f).unwrap();
    assert_eq!(d.get("MotoFloat").unwrap().value, 1.5);
    assert_eq!(d.get("IntelS16").unwrap().value, 100.0);
    assert_eq!(d.get("MotoS16").unwrap().raw, -32768);
    let wide = LAYOUTS.decode(&frame(0x301, &[0xFF; 8])).unwrap();
    assert_eq!(wide.signals[0].raw, i128::from(u64::MAX));
    assert_eq!(
        LAYOUTS.message_by_name("Muxed").unwrap().signals[0].presence,
        Presence::Multiplexor
    );
}

#[test]
fn unparseable_text_is_an_error() {
    assert!(Database::parse("BO_ this is not a DBC").is_err());
    assert!(Database::from_bytes(&[0x81, 0x8D, 0x8F]).is_err());
}

fn measurement() -> impl Strategy<Value = Measurement> {
    let deg = |d: f64| d.to_radians();
    prop_oneof![
        (0.0..16_777_215.0f64).prop_map(|pressure| Measurement::HullPressure { pressure }),
        (
            -163.84..163.83f64,
            -163.84..163.83f64,
            -81.92..81.91f64,
            -32.768..32.767f64
        )
            .prop_map(move |(p, r, q, a)| Measurement::Attitude {
                pitch: deg(p),
                roll: deg(r),
                pitch_rate: deg(q),
                heave_accel: a,
            }),
        (0.0..16_777_215.0f64, 0.0..6.5535f64, any::<bool>()).prop_map(|(p, f, r)| {
            Measurement::BagStatus {
                pressure: p,
                fill_fraction: f,
                relief_open: r,
            }
        }),
        (0.0..10.48575f64, 0.0..10.48575f64, 0.0..10_485.75f64).prop_map(|(f, d, s)| {
            Measurement::GasLine {
                fill_flow: f,
                dump_flow: d,
                supply_left: s,
            }
        }),
        (-327.68..327.67f64).prop_map(|celsius| Measurement::WaterTemperature { celsius }),
    ]
}

/// Any classic frame: standard or extended id (mostly the catalogue's), any length, any kind.
fn any_frame() -> impl Strategy<Value = CanFrame> {
    let ids: Vec<u32> = MESSAGES.iter().map(|m| m.id.raw()).collect();
    let id = prop_oneof![
        4 => proptest::sample::select(ids).prop_map(|i| CanId::standard(i).unwrap()),
        1 => (0u32..=0x7FF).prop_map(|i| CanId::standard(i).unwrap()),
        1 => (0u32..=0x1FFF_FFFF).prop_map(|i| CanId::extended(i).unwrap()),
        1 => Just(CanId::extended(0x18FF_1234).unwrap()),
        1 => proptest::sample::select(vec![0x123u32, 0x200, 0x300, 0x301, 0x302, 0x400])
            .prop_map(|i| CanId::standard(i).unwrap()),
    ];
    (id, proptest::collection::vec(any::<u8>(), 0..=8), 0u8..10).prop_map(|(id, data, kind)| {
        match kind {
            0 => CanFrame::new_remote(id, data.len() as u8).unwrap(),
            1 => CanFrame::new_error(id.raw() & 0x1FFF_FFFF, [0xA5; 8]).unwrap(),
            _ => CanFrame::new_data(id, &data).unwrap(),
        }
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn measurements_round_trip_within_half_a_step(m in measurement(), seq in any::<u8>()) {
        let e = catalog::measurement_to_frame(&m, seq).unwrap();
        prop_assert_eq!(e.saturated, 0);
        let Ok(Decoded::Measurement { measurement: back, seq: s }) = catalog::from_frame(&e.frame)
        else {
            panic!("not a measurement: {:?}", e.frame);
        };
        prop_assert_eq!(s, seq & 0x0F);
        let half = |msg, sig| step(msg, sig) / 2.0;
        match (m, back) {
            (Measurement::HullPressure { pressure: a }, Measurement::HullPressure { pressure: b }) => {
                assert_close("pressure", b, a, half("HullPressure", "Pressure"));
            }
            (
                Measurement::Attitude { pitch, roll, pitch_rate, heave_accel },
                Measurement::Attitude { pitch: p, roll: r, pitch_rate: q, heave_accel: h },
            ) => {
                assert_close("pitch", p, pitch, half("Attitude", "Pitch").to_radians());
                assert_close("roll", r, roll, half("Attitude", "Roll").to_radians());
                assert_close("pitch rate", q, pitch_rate, half("Attitude", "PitchRate").to_radians());
                assert_close("heave", h, heave_accel, half("Attitude", "HeaveAccel"));
            }
            (
                Measurement::BagStatus { pressure, fill_fraction, relief_open },
                Measurement::BagStatus { pressure: p, fill_fraction: f, relief_open: r },
            ) => {
                assert_close("bag pressure", p, pressure, half("BagStatus", "Pressure"));
                assert_close("fill fraction", f, fill_fraction, half("BagStatus", "FillFraction"));
                prop_assert_eq!(r, relief_open);
            }
            (
                Measurement::GasLine { fill_flow, dump_flow, supply_left },
                Measurement::GasLine { fill_flow: f, dump_flow: d, supply_left: s },
            ) => {
                assert_close("fill flow", f, fill_flow, half("GasLine", "FillFlow"));
                assert_close("dump flow", d, dump_flow, half("GasLine", "DumpFlow"));
                assert_close("supply", s, supply_left, half("GasLine", "SupplyLeft"));
            }
            (
                Measurement::WaterTemperature { celsius: a },
                Measurement::WaterTemperature { celsius: b },
            ) => {
                assert_close("temperature", b, a, half("WaterTemperature", "Temperature"));
            }
            (a, b) => panic!("{a:?} came back as {b:?}"),
        }
    }

    #[test]
    fn valve_commands_round_trip_within_half_a_step(
        fill in 0.0..10.48575f64,
        dump in 0.0..10.48575f64,
        seq in any::<u8>(),
    ) {
        let e = catalog::command_to_frame(&ValveCommand { fill, dump }, seq);
        prop_assert_eq!(e.saturated, 0);
        let Ok(Decoded::ValveCommand { command, seq: s }) = catalog::from_frame(&e.frame) else {
            panic!("not a valve command");
        };
        let half = step("ValveCommand", "FillSetpoint") / 2.0;
        assert_close("fill", command.fill, fill, half);
        assert_close("dump", command.dump, dump, half);
        prop_assert_eq!(s, seq & 0x0F);
    }

    /// Any payload decodes, re-encodes to the same bits (every raw value is in range) and
    /// decodes to the same message; the run-time decoder gives the same physical values.
    #[test]
    fn payloads_round_trip_bit_exact_and_decoders_agree(
        index in 0..MESSAGES.len(),
        payload in any::<[u8; 8]>(),
    ) {
        let info = &MESSAGES[index];
        let f = CanFrame::new_data(info.id, &payload[..info.len]).unwrap();
        let m = Message::decode(&f).unwrap();
        let e = m.encode();
        prop_assert_eq!(e.saturated, 0);
        let def = SALVAGE.message(info.id).unwrap();
        let used = def.signals.iter().fold(0u64, |a, s| a | s.layout().occupied());
        let mut p = [0u8; 8];
        p[..info.len].copy_from_slice(&payload[..info.len]);
        prop_assert_eq!(
            u64::from_le_bytes(p) & used,
            u64::from_le_bytes({
                let mut q = [0u8; 8];
                q[..info.len].copy_from_slice(e.frame.data());
                q
            })
        );
        prop_assert_eq!(Message::decode(&e.frame).unwrap(), m);

        let d = SALVAGE.decode(&f).unwrap();
        prop_assert_eq!(d.signals.len(), m.signal_count());
        // The generated and run-time decoders share the bit code; check the values through the
        // boundary mapping for the sensor frames.
        if let Decoded::Measurement { measurement, .. } = catalog::classify(m) {
            let v = |name: &str| d.get(name).unwrap().value;
            match measurement {
                Measurement::HullPressure { pressure } => prop_assert_eq!(pressure, v("Pressure")),
                Measurement::Attitude { pitch, heave_accel, .. } => {
                    prop_assert_eq!(pitch, v("Pitch").to_radians());
                    prop_assert_eq!(heave_accel, v("HeaveAccel"));
                }
                Measurement::BagStatus { fill_fraction, relief_open, .. } => {
                    prop_assert_eq!(fill_fraction, v("FillFraction"));
                    prop_assert_eq!(relief_open, v("ReliefOpen") == 1.0);
                }
                Measurement::GasLine { supply_left, .. } => prop_assert_eq!(supply_left, v("SupplyLeft")),
                Measurement::WaterTemperature { celsius } => prop_assert_eq!(celsius, v("Temperature")),
                Measurement::Inclination { .. } => panic!("no CAN frame carries an inclination"),
            }
        }
    }

    #[test]
    fn out_of_range_always_saturates(v in prop_oneof![
        any::<f64>(),
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
    ]) {
        let e = catalog::measurement_to_frame(&Measurement::WaterTemperature { celsius: v }, 0).unwrap();
        let Ok(Message::WaterTemperature(t)) = Message::decode(&e.frame) else { panic!() };
        if v.is_nan() {
            prop_assert_eq!(e.saturated, 1);
            prop_assert_eq!(t.temperature, 0.0);
        } else if !(-327.68..=327.67).contains(&v) {
            prop_assert_eq!(e.saturated, 1);
            prop_assert_eq!(t.temperature, v.clamp(-327.68, 327.67));
        } else {
            prop_assert_eq!(e.saturated, 0);
            assert_close("temperature", t.temperature, v, 0.005);
        }
    }

    #[test]
    fn decoding_any_frame_never_panics(f in any_frame()) {
        let _ = Message::decode(&f);
        let _ = catalog::from_frame(&f);
        for db in [&*SALVAGE, &*LAYOUTS] {
            if let Ok(d) = db.decode(&f) {
                for s in &d.signals {
                    let _ = s.label();
                    if s.signal.kind == ValueKind::Integer {
                        prop_assert!(s.value.is_finite());
                    }
                }
            }
        }
    }
}
