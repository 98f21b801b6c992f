//! DBC signal decode throughput, in signals/s (criterion's elements/s).
//!
//! Each benchmark decodes the same prepared set of 10 000 classic frames of the salvage
//! catalogue (every message in turn, random payloads), so frames/s = signals/s divided by the
//! mean signals per frame (about 4.3). `typed` is the code generated from `can/salvage.dbc`;
//! `runtime` is `dbc::Database` loaded from the same text, decoding into a reused vector
//! (`runtime_alloc` builds a fresh `DecodedFrame` per frame); `runtime_layouts` runs the
//! run-time decoder on the Motorola/float/multiplex fixture.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use protocols::can::CanFrame;
use protocols::catalog::{self, messages::MESSAGES, messages::Message};
use protocols::dbc::{Database, SALVAGE_DBC};
use std::hint::black_box;

const FRAMES: usize = 10_000;

/// A small deterministic generator (xorshift) so the inputs are the same on every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

fn frames(db: &Database, seed: u64) -> Vec<CanFrame> {
    let mut rng = Rng(seed);
    let messages = db.messages();
    (0..FRAMES)
        .map(|i| {
            let m = &messages[i % messages.len()];
            let data = rng.next().to_le_bytes();
            CanFrame::new_data(m.id, &data[..m.len]).unwrap()
        })
        .collect()
}

fn signal_count(db: &Database, frames: &[CanFrame]) -> u64 {
    frames
        .iter()
        .map(|f| db.decode(f).unwrap().signals.len() as u64)
        .sum()
}

fn bench_salvage(c: &mut Criterion) {
    let db = Database::parse(SALVAGE_DBC).unwrap();
    assert_eq!(db.messages().len(), MESSAGES.len());
    let frames = frames(&db, 0xDBC0_BE9C);
    let signals = signal_count(&db, &frames);
    let mut g = c.benchmark_group("dbc_salvage");
    g.throughput(Throughput::Elements(signals));
    g.bench_function("typed", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for f in &frames {
                if let Ok(m) = Message::decode(black_box(f)) {
                    n += black_box(m).signal_count();
                }
            }
            assert_eq!(n as u64, signals);
        })
    });
    g.bench_function("typed_to_boundary", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for f in &frames {
                n += black_box(catalog::from_frame(black_box(f))).is_ok() as usize;
            }
            assert_eq!(n, FRAMES);
        })
    });
    g.bench_function("runtime", |b| {
        let mut out = Vec::with_capacity(16);
        b.iter(|| {
            let mut n = 0usize;
            for f in &frames {
                if db.decode_into(black_box(f), &mut out).is_ok() {
                    n += black_box(&out).len();
                }
            }
            assert_eq!(n as u64, signals);
        })
    });
    g.bench_function("runtime_alloc", |b| {
        b.iter(|| {
            let mut n = 0usize;
            for f in &frames {
                if let Ok(d) = db.decode(black_box(f)) {
                    n += black_box(d).signals.len();
                }
            }
            assert_eq!(n as u64, signals);
        })
    });
    g.finish();
}

fn bench_layouts(c: &mut Criterion) {
    let db = Database::parse(include_str!("../tests/fixtures/dbc/layouts.dbc")).unwrap();
    let frames = frames(&db, 0xDBC0_1A70);
    let signals = signal_count(&db, &frames);
    let mut g = c.benchmark_group("dbc_layouts");
    g.throughput(Throughput::Elements(signals));
    g.bench_function("runtime", |b| {
        let mut out = Vec::with_capacity(16);
        b.iter(|| {
            let mut n = 0usize;
            for f in &frames {
                if db.decode_into(black_box(f), &mut out).is_ok() {
                    n += black_box(&out).len();
                }
            }
            assert_eq!(n as u64, signals);
        })
    });
    g.finish();
}

criterion_group!(benches, bench_salvage, bench_layouts);
criterion_main!(benches);
