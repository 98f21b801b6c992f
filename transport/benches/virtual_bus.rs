//! Virtual-bus throughput: frames per second put onto a hub with three members over loopback
//! TCP (socketcand raw mode, our client on each member), every frame delivered to the two
//! other members. The hub's queues are made deeper than one round, so nothing is dropped and
//! the figure is the sustained rate; the bench checks that no frame was lost.
//!
//! `cargo bench -p transport --bench virtual_bus`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::sync::Arc;
use std::time::{Duration, Instant};
use transport::hub::VirtualBusConfig;
use transport::{CanFrame, CanId, CanInterface, LocalMember, SocketcandBus, VirtualBus};

/// Frames put onto the bus per round.
const N: usize = 12_000;
const BATCH: usize = 64;

fn frame(member: usize, i: usize) -> CanFrame {
    let id = CanId::standard(0x100 + member as u32).unwrap();
    CanFrame::new_data(id, &(i as u64).to_be_bytes()).unwrap()
}

async fn receive(bus: Arc<impl CanInterface + 'static>, n: usize) {
    for _ in 0..n {
        tokio::time::timeout(Duration::from_secs(10), bus.recv())
            .await
            .expect("a frame was lost")
            .unwrap();
    }
}

/// `senders` of the members each put `N / senders` frames onto the bus, one `send` per frame
/// (`batch == 1`) or `batch` frames per write; every member receives what the others sent.
async fn round_tcp(members: &[Arc<SocketcandBus>], senders: usize, batch: usize) {
    let per_sender = N / senders;
    let mut tasks = Vec::new();
    for (m, bus) in members.iter().enumerate() {
        let incoming = if m < senders {
            per_sender * (senders - 1)
        } else {
            per_sender * senders
        };
        tasks.push(tokio::spawn(receive(bus.clone(), incoming)));
        if m < senders {
            let bus = bus.clone();
            tasks.push(tokio::spawn(async move {
                let frames: Vec<CanFrame> = (0..per_sender).map(|i| frame(m, i)).collect();
                if batch == 1 {
                    for f in &frames {
                        bus.send(f).await.unwrap();
                    }
                } else {
                    for chunk in frames.chunks(batch) {
                        bus.send_batch(chunk).await.unwrap();
                    }
                }
            }));
        }
    }
    for t in tasks {
        t.await.unwrap();
    }
}

async fn round_local(members: &[Arc<LocalMember>]) {
    let receivers: Vec<_> = members[1..]
        .iter()
        .map(|m| tokio::spawn(receive(m.clone(), N)))
        .collect();
    for i in 0..N {
        members[0].send(&frame(0, i)).await.unwrap();
        if i % 1024 == 1023 {
            // Let the receivers drain: an in-process sender is far faster than they are.
            tokio::task::yield_now().await;
        }
    }
    for r in receivers {
        r.await.unwrap();
    }
}

fn virtual_bus(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let config = VirtualBusConfig {
        queue_depth: 4 * N,
        ..VirtualBusConfig::default()
    };
    let (hub, members, locals) = rt.block_on(async {
        let hub = VirtualBus::start_with("127.0.0.1:0", config).await.unwrap();
        let addr = hub.addr().to_string();
        let mut members = Vec::new();
        for _ in 0..3 {
            members.push(Arc::new(
                SocketcandBus::connect(&addr, "vcan0").await.unwrap(),
            ));
        }
        let locals: Vec<_> = (0..3)
            .map(|_| Arc::new(hub.join("local0", false).unwrap()))
            .collect();
        (hub, members, locals)
    });

    let mut g = c.benchmark_group("virtual_bus_3_members");
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(8));
    for (name, senders, batch) in [
        ("tcp_1_sender_send", 1, 1),
        ("tcp_3_senders_send", 3, 1),
        ("tcp_1_sender_batch64", 1, BATCH),
    ] {
        g.bench_function(name, |b| {
            b.to_async(&rt).iter_custom(|iters| {
                let members = members.clone();
                async move {
                    let start = Instant::now();
                    for _ in 0..iters {
                        round_tcp(&members, senders, batch).await;
                    }
                    start.elapsed()
                }
            })
        });
    }
    g.bench_function("in_process_1_sender", |b| {
        b.to_async(&rt).iter_custom(|iters| {
            let locals = locals.clone();
            async move {
                let start = Instant::now();
                for _ in 0..iters {
                    round_local(&locals).await;
                }
                start.elapsed()
            }
        })
    });
    g.finish();
    let s = hub.stats();
    assert_eq!(s.dropped, 0, "the bench queues are deep enough: {s:?}");
    eprintln!("hub after the bench: {s:?}");
}

criterion_group!(benches, virtual_bus);
criterion_main!(benches);
