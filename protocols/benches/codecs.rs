//! Decode throughput of the text codecs (slcan, NMEA 0183, candump, socketcand), in messages/s
//! and bytes/s.
//!
//! Each benchmark decodes a prepared stream of 10 000 messages fed in 4 KiB pieces, the way a
//! serial port or socket read loop would deliver it.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use protocols::can::{AnyFrame, CanFdFrame, CanFrame, CanId};
use protocols::candump::{self, Direction, IfName, LogEntry, Precision, Timestamp};
use protocols::nmea::{self, Measurement, Mtw, Talker, Transducer, Xdr};
use protocols::slcan::{self, Response};
use protocols::socketcand::{self, ServerMessage};
use std::hint::black_box;

const MESSAGES: usize = 10_000;
const READ_SIZE: usize = 4096;

/// A small deterministic generator (xorshift) so the inputs are the same on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

fn classic_frame(rng: &mut Rng) -> CanFrame {
    let id = if rng.below(4) == 0 {
        CanId::extended(rng.below(0x2000_0000) as u32).unwrap()
    } else {
        CanId::standard(rng.below(0x800) as u32).unwrap()
    };
    let len = rng.below(9) as usize;
    let data = rng.next().to_le_bytes();
    CanFrame::new_data(id, &data[..len]).unwrap()
}

fn slcan_stream() -> Vec<u8> {
    let mut rng = Rng(0x5EED_0001);
    let mut out = Vec::new();
    for _ in 0..MESSAGES {
        Response::Frame {
            frame: classic_frame(&mut rng),
            timestamp: Some(rng.below(60_000) as u16),
        }
        .emit(&mut out);
    }
    out
}

fn socketcand_stream() -> Vec<u8> {
    let mut rng = Rng(0x5EED_0004);
    let mut out = Vec::new();
    for i in 0..MESSAGES {
        ServerMessage::Frame {
            frame: classic_frame(&mut rng),
            timestamp: socketcand::Timestamp {
                secs: 1_765_000_000 + i as u64 / 1000,
                usecs: rng.below(1_000_000) as u32,
            },
        }
        .emit(&mut out)
        .unwrap();
    }
    out
}

fn candump_stream() -> Vec<u8> {
    let mut rng = Rng(0x5EED_0002);
    let mut out = Vec::new();
    let can0 = IfName::new(b"can0").unwrap();
    for i in 0..MESSAGES {
        let frame = if i % 10 == 9 {
            let data = [0x5Au8; 16];
            AnyFrame::Fd(
                CanFdFrame::new(CanId::standard(0x123).unwrap(), &data, true, false).unwrap(),
            )
        } else {
            AnyFrame::Classic(classic_frame(&mut rng))
        };
        LogEntry {
            timestamp: Timestamp {
                secs: 1_436_509_052 + i as u64 / 1000,
                nanos: (i as u32 % 1000) * 1_000_000,
                precision: Precision::Micros,
            },
            interface: can0,
            frame,
            direction: (i % 2 == 0).then_some(Direction::Rx),
        }
        .emit(&mut out);
    }
    out
}

fn nmea_stream() -> Vec<u8> {
    let mut rng = Rng(0x5EED_0003);
    let mut out = Vec::new();
    for i in 0..MESSAGES {
        if i % 2 == 0 {
            Mtw {
                talker: Talker::YX,
                celsius: Some(rng.below(3000) as f64 / 100.0),
            }
            .emit(&mut out)
            .unwrap();
        } else {
            let m = |transducer, value: f64, name: &str| Measurement {
                transducer,
                value: Some(value),
                name: name.to_owned(),
            };
            Xdr {
                talker: Talker::II,
                measurements: vec![
                    m(
                        Transducer::PressureBar,
                        1.0 + rng.below(500) as f64 / 1000.0,
                        "BARO",
                    ),
                    m(
                        Transducer::AngleDegrees,
                        rng.below(90) as f64 - 45.0,
                        "PITCH",
                    ),
                    m(
                        Transducer::TemperatureCelsius,
                        rng.below(400) as f64 / 10.0,
                        "ENG",
                    ),
                ],
            }
            .emit(&mut out)
            .unwrap();
        }
    }
    out
}

fn throughput(stream: &[u8]) -> Throughput {
    Throughput::ElementsAndBytes {
        elements: MESSAGES as u64,
        bytes: stream.len() as u64,
    }
}

fn bench_slcan(c: &mut Criterion) {
    let stream = slcan_stream();
    let mut g = c.benchmark_group("slcan");
    g.throughput(throughput(&stream));
    g.bench_function("decode", |b| {
        b.iter(|| {
            let mut d = slcan::ResponseDecoder::new();
            let mut n = 0usize;
            for piece in stream.chunks(READ_SIZE) {
                d.push(piece);
                while let Some(r) = d.next_response() {
                    black_box(&r);
                    n += 1;
                }
            }
            assert_eq!(n, MESSAGES);
        })
    });
    let responses: Vec<Response> = {
        let mut d = slcan::ResponseDecoder::new();
        d.push(&stream);
        std::iter::from_fn(|| d.next_response()).collect()
    };
    g.bench_function("encode", |b| {
        let mut out = Vec::with_capacity(stream.len());
        b.iter(|| {
            out.clear();
            for r in &responses {
                r.emit(&mut out);
            }
            black_box(out.len())
        })
    });
    g.finish();
}

fn bench_nmea(c: &mut Criterion) {
    let stream = nmea_stream();
    let mut g = c.benchmark_group("nmea");
    g.throughput(throughput(&stream));
    g.bench_function("decode", |b| {
        b.iter(|| {
            let mut d = nmea::Decoder::new();
            let mut n = 0usize;
            for piece in stream.chunks(READ_SIZE) {
                d.push(piece);
                while let Some(s) = d.next_sentence() {
                    black_box(s.checksum());
                    n += 1;
                }
            }
            assert_eq!(n, MESSAGES);
        })
    });
    g.bench_function("decode_typed", |b| {
        b.iter(|| {
            let mut d = nmea::Decoder::new();
            let mut n = 0usize;
            for piece in stream.chunks(READ_SIZE) {
                d.push(piece);
                while let Some(s) = d.next_sentence() {
                    match s.formatter() {
                        "XDR" => n += black_box(Xdr::parse(&s)).is_ok() as usize,
                        "MTW" => n += black_box(Mtw::parse(&s)).is_ok() as usize,
                        _ => {}
                    }
                }
            }
            assert_eq!(n, MESSAGES);
        })
    });
    g.finish();
}

fn bench_candump(c: &mut Criterion) {
    let stream = candump_stream();
    let mut g = c.benchmark_group("candump");
    g.throughput(throughput(&stream));
    g.bench_function("decode", |b| {
        b.iter(|| {
            let mut d = candump::Decoder::new();
            let mut n = 0usize;
            for piece in stream.chunks(READ_SIZE) {
                d.push(piece);
                while let Some(e) = d.next_entry() {
                    black_box(&e);
                    n += 1;
                }
            }
            assert_eq!(n, MESSAGES);
        })
    });
    g.finish();
}

fn bench_socketcand(c: &mut Criterion) {
    let stream = socketcand_stream();
    let mut g = c.benchmark_group("socketcand");
    g.throughput(throughput(&stream));
    g.bench_function("decode frames (client side)", |b| {
        b.iter(|| {
            let mut d = socketcand::ServerDecoder::new();
            let mut n = 0usize;
            for piece in stream.chunks(READ_SIZE) {
                d.push(piece);
                while let Some(m) = d.next_message() {
                    black_box(&m);
                    n += 1;
                }
            }
            assert_eq!(n, MESSAGES);
        })
    });
    g.finish();
}

criterion_group!(
    benches,
    bench_slcan,
    bench_nmea,
    bench_candump,
    bench_socketcand
);
criterion_main!(benches);
