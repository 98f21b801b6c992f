//! Property tests: every decoder is total on arbitrary bytes, gives the same result however the
//! input is split into chunks, resynchronises after garbage, and `parse(emit(x)) == x`.

use proptest::prelude::*;
use protocols::can::{AnyFrame, CanFdFrame, CanFrame, CanId, EFF_MAX, SFF_MAX};
use protocols::candump::{self, Direction, IfName, LogEntry, Precision, Timestamp};
use protocols::nmea::{self, Measurement, Mtw, Sentence, Talker, Transducer, Xdr};
use protocols::slcan::{self, Bitrate, Command, Response};
use protocols::socketcand::{self, ClientMessage, Message, ServerMessage};

// ---- generators ---------------------------------------------------------------------------

fn can_id() -> impl Strategy<Value = CanId> {
    prop_oneof![
        (0..=SFF_MAX).prop_map(|id| CanId::standard(id).unwrap()),
        (0..=EFF_MAX).prop_map(|id| CanId::extended(id).unwrap()),
    ]
}

fn data_frame() -> impl Strategy<Value = CanFrame> {
    (can_id(), prop::collection::vec(any::<u8>(), 0..=8))
        .prop_map(|(id, d)| CanFrame::new_data(id, &d).unwrap())
}

/// Data and remote frames (what slcan can carry).
fn slcan_frame() -> impl Strategy<Value = CanFrame> {
    prop_oneof![
        data_frame(),
        (can_id(), 0u8..=8).prop_map(|(id, dlc)| CanFrame::new_remote(id, dlc).unwrap()),
    ]
}

fn classic_frame() -> impl Strategy<Value = CanFrame> {
    prop_oneof![
        slcan_frame(),
        (0..=EFF_MAX, any::<[u8; 8]>()).prop_map(|(c, d)| CanFrame::new_error(c, d).unwrap()),
    ]
}

fn fd_frame() -> impl Strategy<Value = CanFdFrame> {
    let lens = prop::sample::select(vec![0usize, 1, 5, 8, 12, 16, 20, 24, 32, 48, 64]);
    (
        can_id(),
        lens,
        any::<[u8; 64]>(),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(id, len, d, brs, esi)| CanFdFrame::new(id, &d[..len], brs, esi).unwrap())
}

fn any_frame() -> impl Strategy<Value = AnyFrame> {
    prop_oneof![
        classic_frame().prop_map(AnyFrame::from),
        fd_frame().prop_map(AnyFrame::from)
    ]
}

fn response() -> impl Strategy<Value = Response> {
    prop_oneof![
        Just(Response::Ok),
        Just(Response::Error),
        (slcan_frame(), prop::option::of(any::<u16>()))
            .prop_map(|(frame, timestamp)| Response::Frame { frame, timestamp }),
        (any::<u8>(), any::<u8>())
            .prop_map(|(hardware, software)| Response::Version { hardware, software }),
        "[A-Za-z0-9]{4}".prop_map(|s| Response::Serial(s.as_bytes().try_into().unwrap())),
        any::<u8>().prop_map(Response::Status),
        any::<bool>().prop_map(|extended| Response::Sent { extended }),
    ]
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        Just(Command::Open),
        Just(Command::ListenOnly),
        Just(Command::Close),
        (0u8..=8).prop_map(|n| Command::SetBitrate(Bitrate::from_code(n).unwrap())),
        Just(Command::Version),
        Just(Command::SerialNumber),
        Just(Command::StatusFlags),
        any::<bool>().prop_map(Command::Timestamps),
        slcan_frame().prop_map(Command::Transmit),
        Just(Command::Empty),
    ]
}

fn log_entry() -> impl Strategy<Value = LogEntry> {
    let ts = prop_oneof![
        (0u64..=9_999_999_999, 0u32..1_000_000).prop_map(|(secs, us)| Timestamp {
            secs,
            nanos: us * 1000,
            precision: Precision::Micros
        }),
        (any::<u64>(), 0u32..1_000_000_000).prop_map(|(secs, nanos)| Timestamp {
            secs,
            nanos,
            precision: Precision::Nanos
        }),
    ];
    let dir = prop::option::of(prop_oneof![Just(Direction::Rx), Just(Direction::Tx)]);
    (ts, "[a-z][a-z0-9_.-]{0,14}", any_frame(), dir).prop_map(
        |(timestamp, name, frame, direction)| LogEntry {
            timestamp,
            interface: IfName::new(name.as_bytes()).unwrap(),
            frame,
            direction,
        },
    )
}

fn value() -> impl Strategy<Value = Option<f64>> {
    prop::option::of((-10_000_000i64..10_000_000).prop_map(|v| v as f64 / 1000.0))
}

fn transducer() -> impl Strategy<Value = Transducer> {
    prop_oneof![
        Just(Transducer::PressureBar),
        Just(Transducer::PressurePascal),
        Just(Transducer::AngleDegrees),
        Just(Transducer::TemperatureCelsius),
        ("[A-Z0-9]", "[A-Z0-9]").prop_map(|(k, u)| {
            Transducer::from_codes(k.as_bytes()[0], u.as_bytes()[0]).unwrap()
        }),
    ]
}

fn talker() -> impl Strategy<Value = Talker> {
    "[A-OQ-Z0-9][A-Z0-9]".prop_map(|t| Talker::new(t.as_bytes().try_into().unwrap()).unwrap())
}

fn xdr() -> impl Strategy<Value = Xdr> {
    let m = (transducer(), value(), "[A-Za-z0-9_ #]{0,8}").prop_map(|(transducer, value, name)| {
        Measurement {
            transducer,
            value,
            name,
        }
    });
    (talker(), prop::collection::vec(m, 1..=4)).prop_map(|(talker, measurements)| Xdr {
        talker,
        measurements,
    })
}

fn server_message() -> impl Strategy<Value = ServerMessage> {
    prop_oneof![
        Just(ServerMessage::Hi),
        Just(ServerMessage::Ok),
        Just(ServerMessage::Echo),
        "[a-z0-9]{1,8}( [a-z0-9]{1,8}){0,4}".prop_map(ServerMessage::Error),
        (data_frame(), any::<u64>(), 0u32..1_000_000).prop_map(|(frame, secs, usecs)| {
            ServerMessage::Frame {
                frame,
                timestamp: socketcand::Timestamp { secs, usecs },
            }
        }),
    ]
}

fn client_message() -> impl Strategy<Value = ClientMessage> {
    prop_oneof![
        "[a-z][a-z0-9]{0,14}".prop_map(|n| ClientMessage::Open(IfName::new(n.as_bytes()).unwrap())),
        Just(ClientMessage::RawMode),
        Just(ClientMessage::Echo),
        data_frame().prop_map(ClientMessage::Send),
    ]
}

/// Bytes biased towards each format's special characters, so garbage hits the edge cases.
fn noisy_bytes(specials: &'static [u8]) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        prop_oneof![
            3 => any::<u8>(),
            2 => prop::sample::select(specials),
            2 => prop::sample::select(b"0123456789abcdefABCDEF".as_slice()),
        ],
        0..400,
    )
}

/// Splits `data` at the given cut points (taken modulo the length).
fn chunked<'a>(data: &'a [u8], cuts: &[usize]) -> Vec<&'a [u8]> {
    let mut points: Vec<usize> = cuts.iter().map(|c| c % (data.len() + 1)).collect();
    points.push(0);
    points.push(data.len());
    points.sort_unstable();
    points.windows(2).map(|w| &data[w[0]..w[1]]).collect()
}

// ---- drivers: feed chunks, collect everything ----------------------------------------------

fn slcan_responses(chunks: &[&[u8]]) -> (Vec<Response>, slcan::Stats) {
    let mut d = slcan::ResponseDecoder::new();
    let mut out = Vec::new();
    for c in chunks {
        d.push(c);
        while let Some(r) = d.next_response() {
            out.push(r);
        }
        assert!(d.pending() <= slcan::MAX_LINE + c.len());
    }
    (out, *d.stats())
}

fn slcan_commands(chunks: &[&[u8]]) -> (Vec<Command>, slcan::Stats) {
    let mut d = slcan::CommandDecoder::new();
    let mut out = Vec::new();
    for c in chunks {
        d.push(c);
        while let Some(r) = d.next_command() {
            out.push(r);
        }
    }
    (out, *d.stats())
}

fn candump_entries(chunks: &[&[u8]]) -> (Vec<LogEntry>, candump::Stats) {
    let mut d = candump::Decoder::new();
    let mut out = Vec::new();
    for c in chunks {
        d.push(c);
        while let Some(e) = d.next_entry() {
            out.push(e);
        }
    }
    (out, *d.stats())
}

fn nmea_sentences(chunks: &[&[u8]]) -> (Vec<String>, nmea::Stats) {
    let mut d = nmea::Decoder::new();
    let mut out = Vec::new();
    for c in chunks {
        d.push(c);
        while let Some(s) = d.next_sentence() {
            // Typed parsers must be total on anything the framer lets through.
            let _ = Xdr::parse(&s);
            let _ = Mtw::parse(&s);
            let _ = s.fields().count();
            out.push(s.as_str().to_owned());
        }
    }
    (out, *d.stats())
}

fn socketcand_messages<M: Message>(chunks: &[&[u8]]) -> (Vec<M>, socketcand::Stats) {
    let mut d = socketcand::Decoder::<M>::new();
    let mut out = Vec::new();
    for c in chunks {
        d.push(c);
        while let Some(m) = d.next_message() {
            out.push(m);
        }
    }
    (out, *d.stats())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    // ---- totality and chunking invariance on arbitrary bytes ----

    #[test]
    fn slcan_decoders_total_and_chunk_invariant(
        data in noisy_bytes(b"\r\n\x07tTrRzZVNFSOLC"),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        prop_assert_eq!(slcan_responses(&chunked(&data, &cuts)), slcan_responses(&[&data]));
        prop_assert_eq!(slcan_commands(&chunked(&data, &cuts)), slcan_commands(&[&data]));
        let _ = Response::parse(&data);
        let _ = Command::parse(&data);
        let _ = slcan::parse_frame(&data);
    }

    #[test]
    fn candump_decoder_total_and_chunk_invariant(
        data in noisy_bytes(b"()# .\nR T##can0"),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        prop_assert_eq!(candump_entries(&chunked(&data, &cuts)), candump_entries(&[&data]));
        let _ = LogEntry::parse(&data);
        let _ = candump::parse_frame(&data);
    }

    #[test]
    fn nmea_decoder_total_and_chunk_invariant(
        data in noisy_bytes(b"$!*,\r\nXDRMTWPABC."),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        prop_assert_eq!(nmea_sentences(&chunked(&data, &cuts)), nmea_sentences(&[&data]));
        if let Ok(s) = Sentence::parse(&data) {
            let _ = Xdr::parse(&s);
            let _ = Mtw::parse(&s);
        }
    }

    #[test]
    fn socketcand_decoders_total_and_chunk_invariant(
        data in noisy_bytes(b"<> frame send hi ok error open rawmode 123 1.5"),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        prop_assert_eq!(
            socketcand_messages::<ServerMessage>(&chunked(&data, &cuts)),
            socketcand_messages::<ServerMessage>(&[&data])
        );
        prop_assert_eq!(
            socketcand_messages::<ClientMessage>(&chunked(&data, &cuts)),
            socketcand_messages::<ClientMessage>(&[&data])
        );
    }

    // ---- round trips, through the streaming decoders, in random chunks ----

    #[test]
    fn slcan_responses_round_trip(
        msgs in prop::collection::vec(response(), 0..20),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        let mut wire = Vec::new();
        for m in &msgs {
            m.emit(&mut wire);
            let mut buf = [0u8; slcan::MAX_ENCODED_LEN];
            let n = m.emit_slice(&mut buf).unwrap();
            prop_assert_eq!(&buf[..n], &wire[wire.len() - n..]);
        }
        let (got, stats) = slcan_responses(&chunked(&wire, &cuts));
        prop_assert_eq!(got, msgs);
        prop_assert_eq!(stats.dropped(), 0);
    }

    #[test]
    fn slcan_commands_round_trip(
        msgs in prop::collection::vec(command(), 0..20),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        let mut wire = Vec::new();
        for m in &msgs {
            m.emit(&mut wire);
        }
        let (got, stats) = slcan_commands(&chunked(&wire, &cuts));
        prop_assert_eq!(got, msgs);
        prop_assert_eq!(stats.dropped(), 0);
    }

    #[test]
    fn candump_round_trip(
        entries in prop::collection::vec(log_entry(), 0..10),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        let mut wire = Vec::new();
        for e in &entries {
            e.emit(&mut wire);
        }
        let (got, stats) = candump_entries(&chunked(&wire, &cuts));
        prop_assert_eq!(got, entries);
        prop_assert_eq!(stats.malformed + stats.overlong, 0);
    }

    #[test]
    fn xdr_round_trip(x in xdr()) {
        let mut out = Vec::new();
        match x.emit(&mut out) {
            Ok(n) => {
                prop_assert_eq!(n, out.len());
                prop_assert!(out.len() <= nmea::MAX_SENTENCE);
                let s = Sentence::parse(&out).unwrap();
                prop_assert_eq!(Xdr::parse(&s).unwrap(), x);
            }
            Err(e) => {
                prop_assert_eq!(e, nmea::NmeaError::TooLong);
                prop_assert!(out.is_empty());
            }
        }
    }

    #[test]
    fn mtw_round_trip(talker in talker(), celsius in value()) {
        let m = Mtw { talker, celsius };
        let mut out = Vec::new();
        m.emit(&mut out).unwrap();
        let mut d = nmea::Decoder::new();
        d.push(&out);
        let s = d.next_sentence().unwrap();
        prop_assert_eq!(Mtw::parse(&s).unwrap(), m);
    }

    #[test]
    fn socketcand_round_trip(
        server in prop::collection::vec(server_message(), 0..10),
        client in prop::collection::vec(client_message(), 0..10),
        cuts in prop::collection::vec(any::<usize>(), 0..8),
    ) {
        let mut wire = Vec::new();
        for m in &server {
            m.emit(&mut wire).unwrap();
        }
        let (got, stats) = socketcand_messages::<ServerMessage>(&chunked(&wire, &cuts));
        prop_assert_eq!(got, server);
        prop_assert_eq!(stats.malformed + stats.unknown + stats.noise_bytes, 0);

        let mut wire = Vec::new();
        for m in &client {
            m.emit(&mut wire).unwrap();
            wire.push(b'\n');
        }
        let (got, _) = socketcand_messages::<ClientMessage>(&chunked(&wire, &cuts));
        prop_assert_eq!(got, client);
    }

    // ---- resynchronisation: a good message after any garbage is decoded ----

    #[test]
    fn slcan_resyncs_after_garbage(garbage in noisy_bytes(b"\r\x07tT"), frame in slcan_frame()) {
        let mut wire = garbage.clone();
        wire.push(b'\r');
        let r = Response::Frame { frame, timestamp: None };
        r.emit(&mut wire);
        let (got, _) = slcan_responses(&[&wire]);
        prop_assert_eq!(got.last(), Some(&r));
    }

    #[test]
    fn candump_resyncs_after_garbage(garbage in noisy_bytes(b"\n(#"), e in log_entry()) {
        let mut wire = garbage.clone();
        wire.push(b'\n');
        e.emit(&mut wire);
        let (got, _) = candump_entries(&[&wire]);
        prop_assert_eq!(got.last(), Some(&e));
    }

    #[test]
    fn nmea_resyncs_after_garbage(garbage in noisy_bytes(b"\n$*,"), m in (talker(), value())) {
        let mtw = Mtw { talker: m.0, celsius: m.1 };
        let mut wire = garbage.clone();
        wire.push(b'\n');
        mtw.emit(&mut wire).unwrap();
        let (got, _) = nmea_sentences(&[&wire]);
        let last = got.last().expect("the good sentence is decoded");
        prop_assert_eq!(Mtw::parse(&Sentence::parse(last.as_bytes()).unwrap()).unwrap(), mtw);
    }

    #[test]
    fn socketcand_resyncs_after_garbage(garbage in noisy_bytes(b"<>"), m in server_message()) {
        let mut wire = garbage.clone();
        wire.push(b'>');
        m.emit(&mut wire).unwrap();
        let (got, _) = socketcand_messages::<ServerMessage>(&[&wire]);
        prop_assert_eq!(got.last(), Some(&m));
    }
}
