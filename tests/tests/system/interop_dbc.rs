//! The CAN catalogue and the DBC decoders against cantools, an independent implementation.
//!
//! `tests/python/dbc_interop.py` runs under the interpreter in `SALVAGE_PYTHON` (the venv that
//! `scripts/setup-python` makes; `scripts/test` and CI export it) and answers JSON-line requests
//! on stdin. The tests check that cantools reads our DBC files as we do, decodes the frames we
//! encode to the same values, and that we decode the frames it encodes.
//!
//! Without `SALVAGE_PYTHON` these tests fail, saying how to set it up, so that a missing oracle
//! is never mistaken for a pass. `SALVAGE_SKIP_INTEROP=1` skips them explicitly (they print that
//! they were skipped).

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use protocols::can::{CanFrame, CanId};
use protocols::catalog::{self, messages::MESSAGES, messages::Message};
use protocols::dbc::{ByteOrder, Database, Presence, SALVAGE_DBC, ValueKind};
use protocols::sensor::Measurement;
use protocols::valve::ValveCommand;
use serde_json::{Value, json};

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// The interpreter, or `None` when the user asked to skip.
fn python() -> Option<PathBuf> {
    match std::env::var_os("SALVAGE_PYTHON") {
        Some(p) if !p.is_empty() => Some(PathBuf::from(p)),
        _ if std::env::var("SALVAGE_SKIP_INTEROP").as_deref() == Ok("1") => {
            eprintln!("SKIPPED: cantools interop (SALVAGE_SKIP_INTEROP=1)");
            None
        }
        _ => panic!(
            "SALVAGE_PYTHON is not set: run ./scripts/setup-python and export \
             SALVAGE_PYTHON=$PWD/.venv/bin/python (scripts/test does both), or set \
             SALVAGE_SKIP_INTEROP=1 to skip the cantools interop tests"
        ),
    }
}

/// Sends `requests` to the cantools script for `dbc` and returns one response per request.
fn oracle(python: &Path, dbc: &Path, requests: &[Value]) -> Vec<Value> {
    let script = repo("tests/python/dbc_interop.py");
    let mut child = Command::new(python)
        .arg(&script)
        .arg(dbc)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot run {} {}: {e}", python.display(), script.display()));
    let mut stdin = child.stdin.take().unwrap();
    let input: String = requests.iter().map(|r| format!("{r}\n")).collect();
    // Write from another thread so a full stdout pipe cannot deadlock us.
    let writer = std::thread::spawn(move || {
        stdin.write_all(input.as_bytes()).unwrap();
    });
    let responses: Vec<Value> = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map(|l| serde_json::from_str(&l.unwrap()).unwrap())
        .collect();
    writer.join().unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "cantools script failed: {status}");
    assert_eq!(responses.len(), requests.len(), "one response per request");
    responses
}

/// Deterministic xorshift, so failures reproduce.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    fn bytes(&mut self) -> [u8; 8] {
        self.next().to_le_bytes()
    }
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02x}")).collect()
}

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn decode_request(f: &CanFrame) -> Value {
    json!({
        "op": "decode",
        "id": f.id().raw(),
        "extended": f.id().is_extended(),
        "data": hex(f.data()),
    })
}

fn num(v: &Value) -> f64 {
    let s = v.as_str().expect("numbers come as strings");
    match s {
        "nan" => f64::NAN,
        "inf" => f64::INFINITY,
        "-inf" => f64::NEG_INFINITY,
        _ => s.parse().unwrap(),
    }
}

fn same(a: f64, b: f64) -> bool {
    (a.is_nan() && b.is_nan()) || a == b || (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}

#[test]
fn cantools_reads_our_dbc_files_as_we_do() {
    let Some(py) = python() else { return };
    for (file, expected_bitrate) in [
        ("protocols/can/salvage.dbc", Some(500_000)),
        ("protocols/tests/fixtures/dbc/layouts.dbc", None),
    ] {
        let path = repo(file);
        let db = Database::from_bytes(&std::fs::read(&path).unwrap()).unwrap();
        let d = &oracle(&py, &path, &[json!({"op": "describe"})])[0];
        assert_eq!(d["bitrate"].as_u64(), expected_bitrate, "{file}");
        assert_eq!(db.baudrate(), expected_bitrate, "{file}");
        let theirs = d["messages"].as_array().unwrap();
        assert_eq!(
            theirs.len(),
            db.messages().len() + db.skipped().len(),
            "{file}"
        );
        for t in theirs {
            let name = t["name"].as_str().unwrap();
            let Some(m) = db.message_by_name(name) else {
                assert!(db.skipped().iter().any(|s| s.message == name), "{name}");
                continue;
            };
            assert_eq!(u64::from(m.id.raw()), t["id"].as_u64().unwrap(), "{name}");
            assert_eq!(
                m.id.is_extended(),
                t["extended"].as_bool().unwrap(),
                "{name}"
            );
            assert_eq!(m.len as u64, t["length"].as_u64().unwrap(), "{name}");
            assert_eq!(m.cycle_time_ms, t["cycle_time"].as_u64(), "{name}");
            let ts = t["signals"].as_array().unwrap();
            assert_eq!(ts.len(), m.signals.len(), "{name}");
            for s in &m.signals {
                let what = format!("{name}.{}", s.name);
                // cantools keeps its own signal order: match by name.
                let t = ts
                    .iter()
                    .find(|t| t["name"] == s.name.as_str())
                    .unwrap_or_else(|| panic!("cantools has no {what}"));
                let l = s.layout();
                assert_eq!(u64::from(l.start), t["start"].as_u64().unwrap(), "{what}");
                assert_eq!(u64::from(l.size), t["length"].as_u64().unwrap(), "{what}");
                let order = match l.order {
                    ByteOrder::LittleEndian => "little_endian",
                    ByteOrder::BigEndian => "big_endian",
                };
                assert_eq!(order, t["byte_order"], "{what}");
                assert_eq!(l.signed, t["signed"].as_bool().unwrap(), "{what}");
                assert_eq!(s.kind != ValueKind::Integer, t["float"], "{what}");
                assert_eq!(s.scaling.factor, t["scale"].as_f64().unwrap(), "{what}");
                assert_eq!(s.scaling.offset, t["offset"].as_f64().unwrap(), "{what}");
                assert!(
                    same(s.scaling.min, t["minimum"].as_f64().unwrap()),
                    "{what}"
                );
                assert!(
                    same(s.scaling.max, t["maximum"].as_f64().unwrap()),
                    "{what}"
                );
                assert_eq!(s.unit, t["unit"].as_str().unwrap(), "{what}");
                assert_eq!(
                    s.presence == Presence::Multiplexor,
                    t["multiplexer"],
                    "{what}"
                );
                let ids = match s.presence {
                    Presence::When(v) => json!([v]),
                    _ => Value::Null,
                };
                assert_eq!(ids, t["multiplexer_ids"], "{what}");
                let choices: serde_json::Map<String, Value> = s
                    .choices
                    .iter()
                    .map(|(k, v)| (k.to_string(), json!(v)))
                    .collect();
                assert_eq!(Value::Object(choices), t["choices"], "{what}");
            }
        }
    }
}

/// Frames from our encoders: every catalogue message from random payloads, and sensor and
/// valve frames from random boundary values (some out of range, so saturated).
fn our_frames(rng: &mut Rng) -> Vec<CanFrame> {
    let mut frames = Vec::new();
    for _ in 0..100 {
        for info in &MESSAGES {
            let b = rng.bytes();
            let f = CanFrame::new_data(info.id, &b[..info.len]).unwrap();
            frames.push(Message::decode(&f).unwrap().encode().frame);
        }
        let seq = rng.next() as u8;
        let ms = [
            Measurement::HullPressure {
                pressure: rng.range(-1e3, 2e7),
            },
            Measurement::Attitude {
                pitch: rng.range(-3.0, 3.0),
                roll: rng.range(-0.5, 0.5),
                pitch_rate: rng.range(-1.5, 1.5),
                heave_accel: rng.range(-40.0, 40.0),
            },
            Measurement::BagStatus {
                pressure: rng.range(1e5, 5e5),
                fill_fraction: rng.range(0.0, 1.1),
                relief_open: rng.next().is_multiple_of(2),
            },
            Measurement::GasLine {
                fill_flow: rng.range(0.0, 0.3),
                dump_flow: rng.range(0.0, 3.0),
                supply_left: rng.range(0.0, 60.0),
            },
            Measurement::WaterTemperature {
                celsius: rng.range(-2.0, 35.0),
            },
        ];
        for m in ms {
            frames.push(catalog::measurement_to_frame(&m, seq).unwrap().frame);
        }
        let c = ValveCommand::from_net_flow(rng.range(-3.0, 0.3));
        frames.push(catalog::command_to_frame(&c, seq).frame);
    }
    frames
}

#[test]
fn cantools_decodes_the_frames_we_encode_to_our_values() {
    let Some(py) = python() else { return };
    let mut rng = Rng(0xDBC0_0001);
    let frames = our_frames(&mut rng);
    let requests: Vec<Value> = frames.iter().map(decode_request).collect();
    let responses = oracle(&py, &repo("protocols/can/salvage.dbc"), &requests);
    let db = Database::parse(SALVAGE_DBC).unwrap();
    for (f, r) in frames.iter().zip(&responses) {
        assert!(r.get("error").is_none(), "{f:?}: cantools says {r}");
        let ours = Message::decode(f).unwrap();
        assert_eq!(r["name"], ours.name());
        let values = ours.values();
        let phys = r["phys"].as_object().unwrap();
        assert_eq!(phys.len(), values.len(), "{}", ours.name());
        for (name, v) in values {
            let theirs = num(&phys[name]);
            assert!(
                same(v, theirs),
                "{}.{name}: ours {v}, cantools {theirs}",
                ours.name()
            );
        }
        // The run-time decoder agrees on the raw values too.
        let d = db.decode(f).unwrap();
        for s in &d.signals {
            let theirs = r["raw"][&s.signal.name].as_str().unwrap();
            assert_eq!(
                s.raw.to_string(),
                theirs,
                "{}.{}",
                ours.name(),
                s.signal.name
            );
        }
    }
}

#[test]
fn we_decode_the_frames_cantools_encodes() {
    let Some(py) = python() else { return };
    let db = Database::parse(SALVAGE_DBC).unwrap();
    let mut rng = Rng(0xDBC0_0002);
    let mut requests = Vec::new();
    let mut inputs = Vec::new();
    for _ in 0..100 {
        for m in db.messages() {
            let mut signals = serde_json::Map::new();
            let mut values = Vec::new();
            for s in &m.signals {
                let (lo, hi) = s.scaling.bounds();
                let v = if s.scaling.factor == 1.0 && s.scaling.offset == 0.0 {
                    // Integers: cantools wants whole numbers for them.
                    let span = (hi - lo) as u64 + 1;
                    (lo as i64 + (rng.next() % span) as i64) as f64
                } else {
                    rng.range(lo, hi)
                };
                signals.insert(s.name.clone(), json!(v));
                values.push((s.name.clone(), v, s.scaling.factor));
            }
            requests.push(json!({"op": "encode", "message": m.name, "signals": signals}));
            inputs.push((m.name.clone(), values));
        }
    }
    let responses = oracle(&py, &repo("protocols/can/salvage.dbc"), &requests);
    for ((name, values), r) in inputs.iter().zip(&responses) {
        assert!(r.get("error").is_none(), "{name}: cantools says {r}");
        let id = CanId::standard(r["id"].as_u64().unwrap() as u32).unwrap();
        let data = unhex(r["data"].as_str().unwrap());
        let f = CanFrame::new_data(id, &data).unwrap();
        let m = Message::decode(&f).unwrap();
        assert_eq!(m.name(), name);
        for ((signal, want, factor), (n, got)) in values.iter().zip(m.values()) {
            assert_eq!(signal, n);
            assert!(
                (got - want).abs() <= factor / 2.0 * (1.0 + 1e-9),
                "{name}.{signal}: sent {want}, decoded {got}"
            );
        }
        // Our encoder writes the very same bytes.
        let e = m.encode();
        assert_eq!(e.saturated, 0);
        assert_eq!(e.frame, f, "{name}: re-encoded bytes differ from cantools'");
        // And the run-time decoder sees the same values as the typed one.
        let d = db.decode(&f).unwrap();
        for (s, (_, v)) in d.signals.iter().zip(m.values()) {
            assert_eq!(s.value, v, "{name}.{}", s.signal.name);
        }
    }
}

#[test]
fn runtime_decoder_agrees_with_cantools_on_any_layout() {
    let Some(py) = python() else { return };
    let path = repo("protocols/tests/fixtures/dbc/layouts.dbc");
    let db = Database::from_bytes(&std::fs::read(&path).unwrap()).unwrap();
    let mut rng = Rng(0xDBC0_0003);
    let mut frames = Vec::new();
    for i in 0..400u32 {
        for m in db.messages() {
            let mut b = rng.bytes();
            if m.name == "Muxed" {
                b[0] = (i % 3) as u8; // 0 and 1 are defined, 2 is not
            }
            let len = if i.is_multiple_of(50) {
                m.len.saturating_sub(1)
            } else {
                m.len
            };
            frames.push(CanFrame::new_data(m.id, &b[..len]).unwrap());
        }
    }
    let requests: Vec<Value> = frames.iter().map(decode_request).collect();
    let responses = oracle(&py, &path, &requests);
    let mut compared = 0;
    for (f, r) in frames.iter().zip(&responses) {
        let ours = db.decode(f);
        if let Some(e) = r.get("error") {
            // cantools refuses short frames and undefined multiplexer values; we refuse the
            // former and decode only the unmultiplexed signals of the latter.
            match ours {
                Err(_) => {}
                Ok(d) => {
                    assert!(e.as_str().unwrap().contains("multiplexer"), "{f:?}: {e}");
                    assert!(
                        d.signals
                            .iter()
                            .all(|s| !matches!(s.signal.presence, Presence::When(_))),
                        "{f:?}"
                    );
                }
            }
            continue;
        }
        let d = ours.unwrap_or_else(|e| panic!("{f:?}: we fail ({e}) where cantools decodes"));
        let phys = r["phys"].as_object().unwrap();
        assert_eq!(phys.len(), d.signals.len(), "{f:?}");
        for s in &d.signals {
            let theirs = num(&phys[&s.signal.name]);
            assert!(
                same(s.value, theirs),
                "{}.{}: ours {}, cantools {theirs} ({f:?})",
                d.message.name,
                s.signal.name,
                s.value
            );
            if s.signal.kind == ValueKind::Integer {
                assert_eq!(
                    s.raw.to_string(),
                    r["raw"][&s.signal.name].as_str().unwrap(),
                    "{}.{}",
                    d.message.name,
                    s.signal.name
                );
            }
            compared += 1;
        }
    }
    assert!(compared > 5000, "only {compared} signals compared");
}

#[test]
fn catalogue_keeps_the_sensors_resolution() {
    let db = Database::parse(SALVAGE_DBC).unwrap();
    let factor = |message: &str, signal: &str| {
        db.message_by_name(message)
            .unwrap()
            .signals
            .iter()
            .find(|s| s.name == signal)
            .unwrap()
            .scaling
            .factor
    };
    let s = plant_sim::config::Sensors::default();
    let checks = [
        (
            "HullPressure",
            "Pressure",
            s.hull_pressure.pressure.resolution,
        ),
        ("Attitude", "Pitch", s.attitude.pitch.resolution),
        ("Attitude", "Roll", s.attitude.roll.resolution),
        ("Attitude", "PitchRate", s.attitude.pitch_rate.resolution),
        ("Attitude", "HeaveAccel", s.attitude.heave_accel.resolution),
        ("BagStatus", "Pressure", s.bag_status.pressure.resolution),
        (
            "BagStatus",
            "FillFraction",
            s.bag_status.fill_fraction.resolution,
        ),
        ("GasLine", "SupplyLeft", s.gas_line.supply.resolution),
        (
            "WaterTemperature",
            "Temperature",
            s.water_temperature.temperature.resolution,
        ),
    ];
    for (message, signal, resolution) in checks {
        assert!(resolution > 0.0, "{message}.{signal}");
        let f = factor(message, signal);
        assert!(
            f <= resolution * (1.0 + 1e-9),
            "{message}.{signal}: step {f} is coarser than the sensor's {resolution}"
        );
    }
    // Flow meters have no quantisation; their 1 % noise is far above the step.
    assert!(factor("GasLine", "FillFlow") <= 1e-5);
}
