//! MAVLink ingest throughput, in bytes/s and frames/s: the scanner framing a stream and checking
//! every checksum (with CRC_EXTRA), with and without verifying MAVLink 2 signatures.
//!
//! The streams are fed in 4 KiB pieces, the way a serial port or socket read loop delivers them:
//! * `synthetic`: 20 000 frames with the message mix of an ArduSub link plus salvage telemetry;
//! * `synthetic_signed`: the same frames signed (every frame verified, replay window included);
//! * `field_log`: the frames of `shared/data/ardusub-small.tlog` (when it is there).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{
    Header, RawFrame, Scanner, Signer, SigningKey, Timestamp, Verdict, Verifier, Version,
};
use std::hint::black_box;
use std::path::Path;

const FRAMES: usize = 20_000;
const READ_SIZE: usize = 4096;
const KEY: [u8; 32] = [0x5A; 32];

fn message(i: usize) -> salvage::MavMessage {
    let x = i as f32 * 0.001;
    match i % 8 {
        0 | 1 => salvage::MavMessage::ATTITUDE(salvage::ATTITUDE_DATA {
            time_boot_ms: i as u32,
            roll: x,
            pitch: -x,
            yaw: 1.0 + x,
            rollspeed: 0.01,
            pitchspeed: 0.02,
            yawspeed: 0.03,
        }),
        2 => salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
            time_boot_ms: i as u32,
            depth: 30.0 - x,
            depth_rate: -0.2,
            target_depth: 5.0,
            pitch: 0.05,
            pitch_rate: 0.001,
            gas_volume: 2.0 + x,
            fill_valve: 0.5,
            dump_valve: 0.0,
            sliding: 0.1,
            alarms: salvage::SalvageAlarm::empty(),
            phase: salvage::SalvagePhase::SALVAGE_PHASE_ASCEND,
        }),
        3 => salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
            custom_mode: 19,
            mavtype: salvage::MavType::MAV_TYPE_SUBMARINE,
            autopilot: salvage::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: salvage::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: salvage::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
        4 => salvage::MavMessage::VFR_HUD(salvage::VFR_HUD_DATA {
            airspeed: 0.0,
            groundspeed: 0.3,
            heading: 270,
            throttle: 50,
            alt: -12.0 - x,
            climb: 0.2,
        }),
        5 => salvage::MavMessage::NAMED_VALUE_FLOAT(salvage::NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: i as u32,
            name: "PilotGain".into(),
            value: 0.5,
        }),
        6 => salvage::MavMessage::SCALED_PRESSURE2(salvage::SCALED_PRESSURE2_DATA {
            time_boot_ms: i as u32,
            press_abs: 2100.0 + x,
            press_diff: 0.0,
            temperature: 1250,
            ..Default::default()
        }),
        _ => salvage::MavMessage::GLOBAL_POSITION_INT(salvage::GLOBAL_POSITION_INT_DATA {
            time_boot_ms: i as u32,
            lat: 473_977_420,
            lon: 85_455_940,
            alt: -12_000,
            relative_alt: -12_000,
            vx: 10,
            vy: -5,
            vz: 2,
            hdg: 27_000,
        }),
    }
}

fn frames() -> Vec<RawFrame> {
    (0..FRAMES)
        .map(|i| {
            let header = Header {
                seq: i as u8,
                sysid: 1,
                compid: 1,
            };
            dialect::encode(Version::V2, header, &message(i)).unwrap()
        })
        .collect()
}

fn concat(frames: &[RawFrame]) -> Vec<u8> {
    frames.iter().flat_map(|f| f.as_bytes().to_vec()).collect()
}

fn signed_stream(frames: &[RawFrame]) -> Vec<u8> {
    let mut signer = Signer::new(SigningKey(KEY), 1);
    let t0 = Timestamp::from_unix_micros(1_796_083_200_000_000);
    let signed: Vec<RawFrame> = frames
        .iter()
        .map(|f| signer.sign(f.as_frame(), t0).unwrap())
        .collect();
    concat(&signed)
}

/// The frames of the field log, concatenated (the tlog timestamps removed).
fn field_log_stream() -> Option<(Vec<u8>, usize)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/ardusub-small.tlog");
    let bytes = std::fs::read(path).ok()?;
    let (records, _) = protocols::mavlink::tlog::read_all(&bytes);
    let n = records.len();
    Some((
        records
            .iter()
            .flat_map(|(_, f)| f.as_bytes().to_vec())
            .collect(),
        n,
    ))
}

/// Frames and checksums only.
fn scan(stream: &[u8]) -> usize {
    let mut scanner = Scanner::new();
    let mut n = 0;
    for piece in stream.chunks(READ_SIZE) {
        scanner.push(piece);
        while let Some(f) = scanner.next_frame() {
            black_box(f.len());
            n += 1;
        }
    }
    n
}

/// Frames, checksums and signatures (a fresh verifier: the replay window starts empty).
fn scan_verify(stream: &[u8]) -> usize {
    let mut scanner = Scanner::new();
    let mut verifier = Verifier::new(SigningKey(KEY));
    let mut n = 0;
    for piece in stream.chunks(READ_SIZE) {
        scanner.push(piece);
        while let Some(f) = scanner.next_frame() {
            n += usize::from(verifier.verify(f) == Verdict::Accepted);
        }
    }
    n
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    let plain = concat(&frames);
    let signed = signed_stream(&frames);
    assert_eq!(scan(&plain), FRAMES);
    assert_eq!(scan_verify(&signed), FRAMES);
    let field = field_log_stream();

    let mut bytes = c.benchmark_group("mavlink_bytes");
    bytes.throughput(Throughput::Bytes(plain.len() as u64));
    bytes.bench_function("scan_crc/synthetic", |b| b.iter(|| scan(black_box(&plain))));
    bytes.throughput(Throughput::Bytes(signed.len() as u64));
    bytes.bench_function("scan_crc_verify/synthetic_signed", |b| {
        b.iter(|| scan_verify(black_box(&signed)))
    });
    if let Some((stream, _)) = &field {
        bytes.throughput(Throughput::Bytes(stream.len() as u64));
        bytes.bench_function("scan_crc/field_log", |b| b.iter(|| scan(black_box(stream))));
    }
    bytes.finish();

    let mut elems = c.benchmark_group("mavlink_frames");
    elems.throughput(Throughput::Elements(FRAMES as u64));
    elems.bench_function("scan_crc/synthetic", |b| b.iter(|| scan(black_box(&plain))));
    elems.bench_function("scan_crc_verify/synthetic_signed", |b| {
        b.iter(|| scan_verify(black_box(&signed)))
    });
    if let Some((stream, n)) = &field {
        elems.throughput(Throughput::Elements(*n as u64));
        elems.bench_function("scan_crc/field_log", |b| b.iter(|| scan(black_box(stream))));
    }
    elems.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
