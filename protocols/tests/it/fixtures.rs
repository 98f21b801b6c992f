//! Decoders against fixture files of hand-written lines in the documented formats
//! (`tests/fixtures/`). Each file mixes good messages with a few bad ones; the tests check both
//! what is decoded and what is counted as dropped.

use protocols::can::{AnyFrame, CanFrame, CanId};
use protocols::candump::{self, Direction, Precision};
use protocols::nmea::{self, Mtw, Transducer, Xdr};
use protocols::slcan::{self, Bitrate, Command, Response};
use protocols::socketcand::{self, ClientMessage, ServerMessage, Timestamp};

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn sid(id: u32) -> CanId {
    CanId::standard(id).unwrap()
}

fn eid(id: u32) -> CanId {
    CanId::extended(id).unwrap()
}

/// Feeds the file in small pieces, as a serial port would deliver it.
fn in_pieces(bytes: &[u8]) -> impl Iterator<Item = &[u8]> {
    bytes.chunks(7)
}

#[test]
fn slcan_host_session() {
    let mut d = slcan::CommandDecoder::new();
    let mut got = Vec::new();
    for piece in in_pieces(&fixture("slcan_host.txt")) {
        d.push(piece);
        while let Some(c) = d.next_command() {
            got.push(c);
        }
    }
    let data = |id, bytes: &[u8]| Command::Transmit(CanFrame::new_data(id, bytes).unwrap());
    let remote = |id, dlc| Command::Transmit(CanFrame::new_remote(id, dlc).unwrap());
    assert_eq!(
        got,
        [
            Command::Close,
            Command::SetBitrate(Bitrate::S6),
            Command::Empty,
            Command::Open,
            Command::Open,
            Command::Version,
            Command::SerialNumber,
            Command::StatusFlags,
            Command::Timestamps(true),
            data(sid(0x123), &[0xAA, 0xBB]),
            data(eid(0x1234567F), &[1, 2, 3, 4, 5, 6, 7, 8]),
            remote(sid(0x7FF), 0),
            remote(eid(0x123), 3),
            data(sid(0x7FF), &[0xAB]),
            Command::Close,
        ]
    );
    let s = d.stats();
    assert_eq!(
        (s.decoded, s.bad_length, s.dropped()),
        (15, 1, 1),
        "S9 is dropped"
    );
}

#[test]
fn slcan_adapter_session() {
    let mut d = slcan::ResponseDecoder::new();
    let mut got = Vec::new();
    for piece in in_pieces(&fixture("slcan_adapter.txt")) {
        d.push(piece);
        while let Some(r) = d.next_response() {
            got.push(r);
        }
    }
    let frame = |f: CanFrame, ts| Response::Frame {
        frame: f,
        timestamp: ts,
    };
    let mut expected = vec![Response::Ok; 5];
    expected.extend([
        Response::Version {
            hardware: 0x10,
            software: 0x13,
        },
        Response::Serial(*b"A123"),
        Response::Status(0),
        Response::Ok,
        Response::Sent { extended: false },
        Response::Sent { extended: true },
        frame(
            CanFrame::new_data(sid(0x123), &[0xAA, 0xBB]).unwrap(),
            Some(0x1A2B),
        ),
        frame(
            CanFrame::new_data(eid(0x1234567F), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            Some(59_999),
        ),
        frame(CanFrame::new_remote(sid(0x7FF), 0).unwrap(), Some(0)),
        Response::Error,
        frame(CanFrame::new_data(sid(0), &[]).unwrap(), None),
        Response::Ok,
    ]);
    assert_eq!(got, expected);
    let s = d.stats();
    assert_eq!(s.decoded, 17);
    assert_eq!(s.unknown, 1, "#noise");
    assert_eq!(s.bad_length, 1, "truncated t12");
    assert_eq!(d.pending(), 0);
}

#[test]
fn candump_log() {
    let mut d = candump::Decoder::new();
    let mut got = Vec::new();
    for piece in in_pieces(&fixture("candump.log")) {
        d.push(piece);
        while let Some(e) = d.next_entry() {
            got.push(e);
        }
    }
    assert_eq!(
        *d.stats(),
        candump::Stats {
            decoded: 11,
            malformed: 3,
            overlong: 0,
            blank: 1
        }
    );
    assert_eq!(got.len(), 11);

    let first = &got[0];
    assert_eq!(first.timestamp.secs, 1_436_509_052);
    assert_eq!(first.timestamp.nanos, 249_713_000);
    assert_eq!(first.interface.as_str(), "can0");
    assert_eq!(
        first.frame,
        AnyFrame::Classic(CanFrame::new_data(sid(0x044), &[0x2A, 0x36, 0x6C, 0x2B, 0xBA]).unwrap())
    );
    assert_eq!(got[1].direction, Some(Direction::Rx));
    assert!(got[1].frame.id().is_extended());
    assert_eq!(
        got[2].frame,
        AnyFrame::Classic(CanFrame::new_remote(sid(0x123), 0).unwrap())
    );
    assert_eq!(
        got[3].frame,
        AnyFrame::Classic(CanFrame::new_remote(sid(0x123), 4).unwrap())
    );
    assert_eq!(got[3].direction, Some(Direction::Tx));
    assert_eq!(got[4].interface.as_str(), "vcan0");
    assert!(got[4].frame.data().is_empty());
    assert_eq!(got[5].timestamp.precision, Precision::Nanos);
    assert_eq!(got[5].timestamp.nanos, 1);

    let AnyFrame::Fd(fd) = got[6].frame else {
        panic!("CAN FD expected")
    };
    assert!(fd.brs() && !fd.esi());
    assert_eq!(fd.data().len(), 12);
    let AnyFrame::Fd(fd) = got[7].frame else {
        panic!("CAN FD expected")
    };
    assert!(fd.brs() && fd.esi() && fd.id().is_extended());
    assert_eq!((fd.data().len(), fd.dlc()), (64, 15));

    for (entry, class) in [(&got[8], 0x80), (&got[9], 0x04)] {
        let AnyFrame::Classic(f) = entry.frame else {
            panic!("error frame expected")
        };
        assert!(f.is_error());
        assert_eq!(f.socketcan_id(), 0x2000_0000 | class);
    }
    assert_eq!(got[10].frame.data(), &[0x11, 0x22, 0x33], "dot separators");

    // Writing the entries back reproduces the good lines (the dotted one without dots).
    let text = String::from_utf8(fixture("candump.log")).unwrap();
    let mut expected: Vec<&str> = text.lines().filter(|l| !l.is_empty()).take(10).collect();
    expected.push("(1436509053.800000) can0 321#112233");
    let mut out = Vec::new();
    for e in &got {
        e.emit(&mut out);
    }
    assert_eq!(
        String::from_utf8(out).unwrap().lines().collect::<Vec<_>>(),
        expected
    );
}

#[test]
fn nmea_stream() {
    let mut d = nmea::Decoder::new();
    let mut xdr = Vec::new();
    let mut mtw = Vec::new();
    let mut other = Vec::new();
    for piece in in_pieces(&fixture("nmea.txt")) {
        d.push(piece);
        while let Some(s) = d.next_sentence() {
            match s.formatter() {
                "XDR" => xdr.push(Xdr::parse(&s).unwrap()),
                "MTW" => mtw.push(Mtw::parse(&s).unwrap()),
                _ => other.push(s.as_str().to_owned()),
            }
        }
    }
    assert_eq!(
        *d.stats(),
        nmea::Stats {
            decoded: 8,
            without_checksum: 0,
            bad_checksum: 1,
            overlong: 1,
            malformed: 1,
            noise_bytes: 10,
        }
    );

    assert_eq!(xdr.len(), 4);
    let baro = &xdr[0].measurements[0];
    assert_eq!(baro.transducer, Transducer::PressureBar);
    let pa = baro.pressure_pa().unwrap();
    assert!((pa - 102_130.0).abs() < 1e-6, "{pa}");
    assert_eq!(baro.name, "BARO");
    let amb = &xdr[1].measurements;
    assert_eq!(amb[0].transducer, Transducer::PressurePascal);
    assert_eq!(amb[0].pressure_pa(), Some(101_325.0));
    assert_eq!(amb[1].transducer, Transducer::TemperatureCelsius);
    assert_eq!(amb[1].value, Some(18.5));
    let attitude = &xdr[2].measurements;
    assert_eq!(attitude[0].transducer, Transducer::AngleDegrees);
    assert_eq!(
        (attitude[0].value, attitude[1].value),
        (Some(-2.5), Some(1.25))
    );
    assert_eq!(attitude[1].name, "ROLL");
    assert_eq!(xdr[3].measurements[0].name, "WATER");

    let temps: Vec<Option<f64>> = mtw.iter().map(|m| m.celsius).collect();
    assert_eq!(temps, [Some(12.3), Some(-0.5), None]);
    assert_eq!(other.len(), 1);
    assert!(other[0].starts_with("$GPGGA,123519"));
}

#[test]
fn socketcand_server_stream() {
    let mut d = socketcand::ServerDecoder::new();
    let mut got = Vec::new();
    for piece in in_pieces(&fixture("socketcand_server.txt")) {
        d.push(piece);
        while let Some(m) = d.next_message() {
            got.push(m);
        }
    }
    let frame = |id, data: &[u8], secs, usecs| ServerMessage::Frame {
        frame: CanFrame::new_data(id, data).unwrap(),
        timestamp: Timestamp { secs, usecs },
    };
    assert_eq!(
        got,
        [
            ServerMessage::Hi,
            ServerMessage::Ok,
            ServerMessage::Ok,
            frame(
                sid(0x123),
                &[0x2A, 0x36, 0x6C, 0x2B, 0xBA],
                1_436_509_052,
                249_713
            ),
            frame(
                eid(0x1F33_4455),
                &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88],
                1_436_509_052,
                449_847
            ),
            frame(sid(0x7FF), &[], 1_436_509_052, 500_000),
            ServerMessage::Error("could not open can9".into()),
            frame(sid(0x00A), &[0xFF], 1_436_509_053, 1),
        ]
    );
    let s = d.stats();
    assert_eq!((s.decoded, s.malformed, s.noise_bytes), (8, 1, 7));
}

#[test]
fn socketcand_client_stream() {
    let mut d = socketcand::ClientDecoder::new();
    let mut got = Vec::new();
    for piece in in_pieces(&fixture("socketcand_client.txt")) {
        d.push(piece);
        while let Some(m) = d.next_message() {
            got.push(m);
        }
    }
    let send = |id, data: &[u8]| ClientMessage::Send(CanFrame::new_data(id, data).unwrap());
    assert_eq!(
        got,
        [
            ClientMessage::Open(protocols::candump::IfName::new(b"can0").unwrap()),
            ClientMessage::RawMode,
            send(sid(0x123), &[0x2A, 0x36, 0x6C]),
            send(
                eid(0x1F33_4455),
                &[0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x77, 0x88]
            ),
            send(sid(0x7FF), &[]),
            ClientMessage::Echo,
        ]
    );
    let s = d.stats();
    assert_eq!((s.decoded, s.malformed, s.unknown), (6, 1, 1));
}
