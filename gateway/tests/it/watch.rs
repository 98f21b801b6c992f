//! The `gateway watch` model and table on fixture payloads (`tests/fixtures/watch/*.json`):
//! the fixtures are checked to be exactly what the gateway publishes today (the MAVLink ones
//! through `mavjson`, the status through `health`), then fed to a `Watch` at fixed times and
//! the rendered table compared with the checked-in snapshot `table.txt`.
//!
//! After a deliberate change of the format or the table, regenerate with
//! `WATCH_FIXTURES=update cargo test -p gateway --test it watch::` and review the diff.

use gateway::health::Health;
use gateway::mavjson;
use gateway::signing::SigningCounts;
use gateway::watch::{STALE_AFTER_NS, Watch};
use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{Header, Version};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// 2025-12-06 05:46:40 UTC.
const T0: u64 = 1_765_000_000_000_000_000;
const MS: u64 = 1_000_000;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/watch")
}

fn updating() -> bool {
    std::env::var("WATCH_FIXTURES").is_ok_and(|v| v == "update")
}

fn fixture(name: &str) -> Vec<u8> {
    let p = dir().join(name);
    std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Compares `got` with the fixture `name` (or writes it when updating).
fn check_fixture(name: &str, got: &Value) {
    let p = dir().join(name);
    if updating() {
        std::fs::create_dir_all(dir()).unwrap();
        std::fs::write(&p, serde_json::to_string_pretty(got).unwrap() + "\n").unwrap();
        return;
    }
    let want: Value = serde_json::from_slice(&fixture(name)).unwrap();
    assert_eq!(
        &want,
        got,
        "{} is no longer what the gateway publishes",
        p.display()
    );
}

/// mavlink2rest JSON of `m` from component `sysid/compid`, as the gateway publishes it.
fn mav_json(sysid: u8, compid: u8, seq: u8, m: &salvage::MavMessage) -> Value {
    let raw = dialect::encode(Version::V2, Header { seq, sysid, compid }, m).unwrap();
    let decoded = mavjson::decode(raw.as_frame()).unwrap();
    let mut out = Vec::new();
    mavjson::write_json(raw.as_frame(), &decoded, &mut out);
    serde_json::from_slice(&out).unwrap()
}

fn text(t: &str) -> [u8; 50] {
    let mut b = [0u8; 50];
    b[..t.len()].copy_from_slice(t.as_bytes());
    b
}

#[test]
fn the_fixtures_are_what_the_gateway_publishes() {
    check_fixture(
        "heartbeat_1_1.json",
        &mav_json(
            1,
            1,
            10,
            &salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
                custom_mode: 2,
                mavtype: salvage::MavType::MAV_TYPE_SUBMARINE,
                autopilot: salvage::MavAutopilot::MAV_AUTOPILOT_GENERIC,
                base_mode: salvage::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                system_status: salvage::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            }),
        ),
    );
    check_fixture(
        "heartbeat_2_1_critical.json",
        &mav_json(
            2,
            1,
            200,
            &salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
                mavtype: salvage::MavType::MAV_TYPE_SUBMARINE,
                autopilot: salvage::MavAutopilot::MAV_AUTOPILOT_GENERIC,
                system_status: salvage::MavState::MAV_STATE_CRITICAL,
                mavlink_version: 3,
                ..Default::default()
            }),
        ),
    );
    check_fixture(
        "salvage_telemetry_1_1.json",
        &mav_json(
            1,
            1,
            11,
            &salvage::MavMessage::SALVAGE_TELEMETRY(salvage::SALVAGE_TELEMETRY_DATA {
                time_boot_ms: 612_000,
                depth: 18.375,
                depth_rate: -0.3125,
                target_depth: 5.0,
                pitch: -0.0625,
                pitch_rate: 0.015625,
                gas_volume: 2.5,
                fill_valve: 0.25,
                dump_valve: 0.0,
                sliding: 0.03125,
                alarms: salvage::SalvageAlarm::SALVAGE_ALARM_ASCENT_FAST
                    | salvage::SalvageAlarm::SALVAGE_ALARM_RELIEF_OPEN,
                phase: salvage::SalvagePhase::SALVAGE_PHASE_ASCEND,
            }),
        ),
    );
    check_fixture(
        "statustext_1_1.json",
        &mav_json(
            1,
            1,
            12,
            &salvage::MavMessage::STATUSTEXT(salvage::STATUSTEXT_DATA {
                severity: salvage::MavSeverity::MAV_SEVERITY_WARNING,
                text: text("ascent fast: 0.31 m/s").into(),
                id: 0,
                chunk_seq: 0,
            }),
        ),
    );

    // A gateway with its radio up (sequence losses, refused frames), a CAN bus down, a UDP
    // forwarding endpoint and a recorder stopped by a full disk.
    let h = Health::new("surface");
    let now = T0 + 1100 * MS;
    h.link("radio", "mavlink_serial", |l| {
        l.open = true;
        l.opens = 1;
        l.baud = Some(57600);
        l.bytes = 61_234;
        l.frames = 1450;
        l.bad_crc = 3;
        l.malformed = 1;
        l.garbage_bytes = 17;
        l.sources.insert(
            "1/1".into(),
            gateway::link::SourceCounts {
                frames: 1450,
                seq_lost: 4,
            },
        );
        l.signing = Some(SigningCounts {
            authenticated: 1440,
            refused_unsigned: 2,
            ..Default::default()
        });
        l.last_frame_ns = now - 20 * MS;
    });
    h.link("can0", "can", |l| {
        l.open = true;
        l.opens = 3;
        l.frames = 0;
        l.last_error = Some("socketcand 127.0.0.1:29536: connection refused".into());
    });
    h.link("qgc", "mavlink_forward_udp", |l| {
        l.open = true;
        l.opens = 1;
        l.forwarded = 1450;
        l.forward_dropped = 5;
    });
    h.recorder(|r| {
        r.writing = false;
        r.file = Some("logs/surface-20251206T054600Z.mcap".into());
        r.file_bytes = 3_500_000;
        r.files = 1;
        r.free_bytes = Some(150 * 1024 * 1024);
        r.records = 4321;
        r.unwritten = 12;
        r.error = Some("free disk space below output.mcap.min_free_mb (200 MiB)".into());
    });
    h.publisher(|p| p.samples = 4350);
    let status = h.snapshot(now, 61.5, 1.0, 3000 * MS);
    check_fixture(
        "status_surface.json",
        &serde_json::to_value(&status).unwrap(),
    );
}

/// The watch fed the fixtures at fixed times, rendered 2.5 s after T0.
fn fed() -> (Watch, u64) {
    let mut w = Watch::new("");
    w.liveliness("gateway/surface/alive", true, T0).unwrap();
    w.liveliness("gateway/old/alive", true, T0).unwrap();
    w.liveliness("gateway/old/alive", false, T0 + 500 * MS)
        .unwrap();
    w.sample("mavlink/out", &fixture("heartbeat_2_1_critical.json"), T0)
        .unwrap();
    w.sample(
        "gateway/surface/status",
        &fixture("status_surface.json"),
        T0 + 100 * MS,
    )
    .unwrap();
    w.sample("mavlink/out", &fixture("heartbeat_1_1.json"), T0 + 200 * MS)
        .unwrap();
    w.sample(
        "gateway/surface/status",
        &fixture("status_surface.json"),
        T0 + 1100 * MS,
    )
    .unwrap();
    w.sample(
        "can/can0/BagStatus",
        &fixture("can_bagstatus.json"),
        T0 + 1200 * MS,
    )
    .unwrap();
    for t in [1300, 1400] {
        w.sample("mavlink/out", &fixture("statustext_1_1.json"), T0 + t * MS)
            .unwrap();
    }
    w.sample(
        "mavlink/out",
        &fixture("salvage_telemetry_1_1.json"),
        T0 + 1500 * MS,
    )
    .unwrap();
    // A truncated sample: counted, the rest kept.
    let telemetry = fixture("salvage_telemetry_1_1.json");
    assert!(
        w.sample(
            "mavlink/out",
            &telemetry[..telemetry.len() / 2],
            T0 + 1600 * MS
        )
        .is_err()
    );
    (w, T0 + 2500 * MS)
}

#[test]
fn the_table_of_the_fixtures_matches_the_snapshot() {
    let (w, now) = fed();
    let table = w.render(now);
    let p = dir().join("table.txt");
    if updating() {
        std::fs::write(&p, &table).unwrap();
    }
    let want = String::from_utf8(fixture("table.txt")).unwrap();
    assert_eq!(
        table,
        want,
        "the table differs from {} (regenerate with WATCH_FIXTURES=update after a deliberate \
         change):\n{table}",
        p.display()
    );
}

#[test]
fn the_fixtures_give_the_values_and_alarms_they_hold() {
    let (w, now) = fed();
    let t = w.telemetry(1, 1).unwrap();
    assert_eq!(t.depth, 18.375);
    assert_eq!(t.ascent_speed(), 0.3125, "up positive");
    assert_eq!(t.pitch, -0.0625);
    assert_eq!(t.phase, "SALVAGE_PHASE_ASCEND");
    let alarms: Vec<String> = w
        .alarms(now)
        .into_iter()
        .map(|a| format!("{}: {}", a.source, a.what))
        .collect();
    assert_eq!(
        alarms,
        [
            "board 1/1: SALVAGE_ALARM_RELIEF_OPEN",
            "board 1/1: SALVAGE_ALARM_ASCENT_FAST",
            "board 2/1: stale: no sample for 2.5 s",
            "board 2/1: system status CRITICAL",
            "gateway old: gone (liveliness token lost)",
            "gateway surface: link can0 down",
            "gateway surface: recorder: free disk space below output.mcap.min_free_mb (200 MiB)",
        ]
    );
    let seen = w.seen();
    assert_eq!((seen.boards, seen.gateway_statuses), (2, 1));
    assert_eq!(w.counts(), (8, 1));
    // Board 1/1 goes stale only after 2 s without a sample.
    let last_1_1 = T0 + 1500 * MS;
    let stale = |at: u64| {
        w.alarms(at)
            .iter()
            .any(|a| a.source == "board 1/1" && a.what.starts_with("stale"))
    };
    assert!(!stale(last_1_1 + STALE_AFTER_NS));
    assert!(stale(last_1_1 + STALE_AFTER_NS + 1));
}
