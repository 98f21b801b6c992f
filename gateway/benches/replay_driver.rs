//! The replay driver to Zenoh, in-process: a recording made here at the board's rates (CAN
//! readings raw and decoded at 10-100 Hz, MAVLink telemetry raw and as JSON at 1-10 Hz), played
//! by `gateway::replay::play` through a client session to a listening peer whose subscriber
//! counts every sample:
//!
//! * `--max`: how many times real time, and that the subscriber got every sample (target:
//!   1000x or more, nothing lost);
//! * real rate (1x) for 20 s: the lateness against the schedule, p50/p99/max (target: p99
//!   under 2 ms).
//!
//! `cargo bench -p gateway --bench replay_driver` prints the figures (harness = false);
//! `REPLAY_BENCH_MINUTES` sets the recording's length (default 10).

use gateway::replay::engine::Rate;
use gateway::replay::source::{Source, TopicFilter};
use gateway::replay::zenoh::ZenohOut;
use gateway::replay::{Controls, Options, Outputs, play};
use logbook::JsonLog;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use zenoh::Wait;

const MS: u64 = 1_000_000;
const T0: u64 = 1_765_000_000_000_000_000;

/// (topic, rate in Hz, samples on Zenoh per message): decoded channels; each also writes its
/// raw frame on the bus's raw channel (one sample).
const DECODED: &[(&str, u64, u64)] = &[
    ("/can/can0/Attitude", 100, 1),
    ("/can/can0/HullPressure", 100, 1),
    ("/can/can0/BagStatus", 20, 1),
    ("/can/can0/ValveCommand", 50, 1),
    ("/can/can0/ControllerStatus", 10, 1),
    ("/mavlink/SALVAGE_TELEMETRY", 10, 2),
    ("/mavlink/ATTITUDE", 10, 2),
    ("/mavlink/HEARTBEAT", 1, 2),
];

/// Writes `minutes` of traffic; returns (messages, samples a subscriber of everything gets).
fn make(path: &std::path::Path, minutes: u64) -> (u64, u64) {
    let mut log = JsonLog::create(path).unwrap();
    let raw_can = log
        .raw_channel("/can_raw/can0", "candump", BTreeMap::new())
        .unwrap();
    let raw_mav = log
        .raw_channel("/mavlink_raw/radio", "mavlink", BTreeMap::new())
        .unwrap();
    let chans: Vec<_> = DECODED
        .iter()
        .map(|(t, _, _)| log.channel_with_schema(t, "bench", b"{}").unwrap())
        .collect();
    let json = br#"{"header":{"system_id":1,"component_id":1,"sequence":0},"message":{"x":0}}"#;
    let (mut messages, mut samples) = (0, 0);
    for ms in 0..minutes * 60_000 {
        let t = T0 + ms * MS;
        for (i, (topic, hz, per)) in DECODED.iter().enumerate() {
            if ms % (1000 / hz) != 0 {
                continue;
            }
            let (raw, frame): (_, &[u8]) = if topic.starts_with("/can/") {
                (raw_can, b"110#0001BC4D")
            } else {
                (raw_mav, &[0xfd; 40])
            };
            log.write_bytes(raw, t, t, frame).unwrap();
            log.write_bytes(chans[i], t, t, json).unwrap();
            messages += 2;
            samples += 1 + per;
        }
    }
    log.finish().unwrap();
    (messages, samples)
}

async fn peer(port: u16) -> zenoh::Session {
    let cfg = test_support::zenoh_listening_peer(port);
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

async fn client(port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{mode: "client", connect: {{endpoints: ["tcp/127.0.0.1:{port}"]}},
            scouting: {{multicast: {{enabled: false}}, gossip: {{enabled: false}}}}}}"#
    );
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

/// Plays the recording (up to `end_s`) at `rate` to Zenoh through a client of `port`, or to no
/// output at all (the reader and the driver alone).
async fn run(
    path: &std::path::Path,
    rate: Rate,
    end_s: Option<u64>,
    port: Option<u16>,
) -> (f64, gateway::replay::Summary) {
    let source = Source::open(
        &[path.to_owned()],
        &TopicFilter::default(),
        &Default::default(),
        |first| (None, end_s.map(|s| first + s * 1000 * MS)),
    )
    .unwrap();
    let mut outs = Outputs::default();
    if let Some(port) = port {
        let keys = gateway::keys::Keys::new("").replayed();
        outs.zenoh = Some(ZenohOut::new(client(port).await, keys));
    }
    let opts = Options {
        rate,
        paused: false,
        looping: false,
        stay: false,
    };
    let (_tx, rx) = tokio::sync::watch::channel(false);
    let t = Instant::now();
    let summary = play(
        source,
        &mut outs,
        opts,
        Controls::none(),
        &mut |_| {},
        gateway::Cancel(rx),
    )
    .await
    .unwrap();
    let dt = t.elapsed().as_secs_f64();
    outs.close().await;
    (dt, summary)
}

fn main() {
    let minutes: u64 = std::env::var("REPLAY_BENCH_MINUTES")
        .ok()
        .and_then(|m| m.parse().ok())
        .unwrap_or(10);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("trial.mcap");
    let (messages, samples) = make(&path, minutes);
    println!(
        "made a {minutes}-minute recording: {messages} messages ({samples} Zenoh samples), {:.1} MiB",
        std::fs::metadata(&path).unwrap().len() as f64 / (1u64 << 20) as f64
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let port = test_support::free_port();
        let peer = peer(port).await;
        let got = Arc::new(AtomicU64::new(0));
        let g = got.clone();
        let _sub = peer
            .declare_subscriber("replay/**")
            .callback(move |_| {
                g.fetch_add(1, Ordering::Relaxed);
            })
            .wait()
            .unwrap();

        let (dt, s) = run(&path, Rate::Max, None, None).await;
        println!(
            "--max, no output (the reader and the driver alone): {} messages in {dt:.2} s: {:.0}x real time, {:.2} M messages/s",
            s.status.sent,
            (minutes * 60) as f64 / dt,
            s.status.sent as f64 / dt / 1e6
        );

        let (dt, s) = run(&path, Rate::Max, None, Some(port)).await;
        // The last samples may still be on their way through the peer.
        let deadline = Instant::now() + Duration::from_secs(10);
        while got.load(Ordering::Relaxed) < samples && Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let received = got.load(Ordering::Relaxed);
        println!(
            "--max: {} messages in {dt:.2} s: {:.0}x real time, {:.2} M messages/s; subscriber got {received} of {samples} samples ({} lost)",
            s.status.sent,
            (minutes * 60) as f64 / dt,
            s.status.sent as f64 / dt / 1e6,
            samples - received.min(samples)
        );

        got.store(0, Ordering::Relaxed);
        let (dt, s) = run(&path, Rate::Times(1.0), Some(20), Some(port)).await;
        let (p50, p99, max, n) = s.lateness;
        println!(
            "1x for 20 s ({dt:.2} s): lateness over {n} messages: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms (target p99 < 2 ms)",
            p50 as f64 * 1e-6,
            p99 as f64 * 1e-6,
            max as f64 * 1e-6
        );
        peer.close().await.unwrap();
    });
}
