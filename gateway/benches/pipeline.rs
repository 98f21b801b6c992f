//! The gateway as a process under load, measured from outside:
//!
//! * ingest: ATTITUDE frames written into its serial input (a pty) at a target rate for a few
//!   seconds, decoded, published on Zenoh (three samples per frame: raw, `mavlink/out`, the
//!   per-type key) and logged to MCAP; a Zenoh subscriber in this process counts the raw frames,
//!   the MCAP file is read back and counted; loss is reported, not hidden.
//! * latency: frames written one by one at 10 000 frames/s; serial write to Zenoh subscriber
//!   callback, p50 / p99 / max.
//!
//! With the gateway's CPU time (utime + stime from /proc/PID/stat over the run) and memory
//! (VmRSS, VmHWM from /proc/PID/status).
//!
//! `cargo bench -p gateway --bench pipeline` (env `GATEWAY_BENCH_RATE` = ingest frames/s,
//! default 100000; `GATEWAY_BENCH_SECS` = ingest seconds, default 5; `GATEWAY_BENCH_SPIN=1`
//! paces the latency writer by spinning instead of sleeping; `GATEWAY_BENCH_ONLY=latency` or
//! `=ingest` runs one half).

use protocols::mavlink::{Header, Version, dialect};
use std::collections::HashMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::AsyncWriteExt;
use zenoh::Wait;

const BIN: &str = env!("CARGO_BIN_EXE_gateway");

fn frame(i: u32) -> Vec<u8> {
    let m = dialect::common::MavMessage::ATTITUDE(dialect::common::ATTITUDE_DATA {
        time_boot_ms: i,
        roll: 0.1,
        pitch: 0.2,
        yaw: 0.3,
        rollspeed: 0.01,
        pitchspeed: 0.02,
        yawspeed: 0.03,
    });
    dialect::encode(
        Version::V2,
        Header {
            seq: i as u8,
            sysid: 1,
            compid: 1,
        },
        &m,
    )
    .unwrap()
    .as_bytes()
    .to_vec()
}

/// The frame's index, from its time_boot_ms (payload bytes 0..4).
fn index_of(raw: &[u8]) -> u32 {
    let p = &raw[10..];
    let mut b = [0u8; 4];
    for (k, x) in b.iter_mut().enumerate() {
        *x = p.get(k).copied().unwrap_or(0);
    }
    u32::from_le_bytes(b)
}

fn cpu_ticks(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let rest = s.rsplit_once(')').map(|r| r.1).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Fields after the command: state is 0, utime is 11, stime is 12.
    f.get(11).and_then(|x| x.parse::<u64>().ok()).unwrap_or(0)
        + f.get(12).and_then(|x| x.parse::<u64>().ok()).unwrap_or(0)
}

fn mem_kib(pid: u32, key: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix(key))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

struct Proc(Child);
impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_gateway(dir: &Path, port: u16) -> Proc {
    let cfg = dir.join("g.toml");
    std::fs::write(
        &cfg,
        format!(
            "name = \"bench\"\n[[input.mavlink_serial]]\nname = \"radio\"\npath = \"{}\"\nbaud = 115200\n\
             [output.mcap]\ndir = \"{}\"\nflush_ms = 500\n\
             [zenoh]\nmode = \"peer\"\nlisten.endpoints = [\"tcp/127.0.0.1:{port}\"]\n",
            dir.join("radio").display(),
            dir.join("logs").display()
        ),
    )
    .unwrap();
    Proc(
        Command::new(BIN)
            .args(["run", "--config"])
            .arg(&cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    )
}

async fn session(port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{mode: "peer", connect: {{endpoints: ["tcp/127.0.0.1:{port}"]}},
            scouting: {{multicast: {{enabled: false}}, gossip: {{enabled: false}}}}}}"#
    );
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

async fn wait_alive(s: &zenoh::Session) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let r = s.liveliness().get("gateway/bench/alive").await.unwrap();
        if r.recv_async().await.is_ok() {
            return;
        }
        assert!(Instant::now() < deadline, "the gateway never came up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let k = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[k.min(sorted.len() - 1)]
}

async fn ingest(rate: u64, secs: u64) {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut pty = transport::Pty::open_linked(dir.path().join("radio")).unwrap();
    let gw = start_gateway(dir.path(), port);
    let pid = gw.0.id();
    let s = session(port).await;
    let received = Arc::new(Mutex::new(0u64));
    let r2 = received.clone();
    let _sub = s
        .declare_subscriber("mavlink_raw/out")
        .callback(move |_| *r2.lock().unwrap() += 1)
        .wait()
        .unwrap();
    wait_alive(&s).await;
    tokio::time::sleep(Duration::from_millis(500)).await;

    let total = rate * secs;
    let frames: Vec<Vec<u8>> = (0..total as u32).map(frame).collect();
    let cpu0 = cpu_ticks(pid);
    let t0 = Instant::now();
    let tick = Duration::from_millis(2);
    let mut i = 0;
    let mut n = 0u32;
    while i < frames.len() {
        n += 1;
        tokio::time::sleep_until((t0 + tick * n).into()).await;
        let due = (t0.elapsed().as_secs_f64() * rate as f64) as usize;
        let end = due.min(frames.len());
        if end <= i {
            continue;
        }
        let mut chunk = Vec::with_capacity((end - i) * 40);
        for f in &frames[i..end] {
            chunk.extend_from_slice(f);
        }
        pty.write_all(&chunk).await.unwrap();
        i = end;
    }
    let written_in = t0.elapsed();
    let deadline = Instant::now() + Duration::from_secs(30);
    while *received.lock().unwrap() < total && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let drained_in = t0.elapsed();
    let cpu1 = cpu_ticks(pid);
    let rss = mem_kib(pid, "VmRSS:");
    let hwm = mem_kib(pid, "VmHWM:");
    let got = *received.lock().unwrap();
    // Stop the gateway cleanly (SIGTERM) so the log is finished, then count what it holds.
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(pid.to_string())
        .status();
    let mut gw = gw;
    let _ = gw.0.wait();
    let mut logged = 0;
    for f in std::fs::read_dir(dir.path().join("logs"))
        .unwrap()
        .flatten()
    {
        let log = logbook::LogFile::open(&f.path()).unwrap();
        logged += log
            .messages_until_damage()
            .0
            .iter()
            .filter(|m| m.topic == "/mavlink_raw/radio")
            .count() as u64;
    }
    let hz = 100.0; // USER_HZ on Linux
    let cpu_s = (cpu1 - cpu0) as f64 / hz;
    println!(
        "ingest: {total} frames offered at {rate}/s, written in {:.2} s ({:.0} frames/s); \
         Zenoh subscriber got {got} ({} lost), MCAP holds {logged} ({} lost); drained {:.2} s after start",
        written_in.as_secs_f64(),
        total as f64 / written_in.as_secs_f64(),
        total - got.min(total),
        total - logged.min(total),
        drained_in.as_secs_f64()
    );
    println!(
        "ingest: gateway CPU {:.2} s over {:.2} s = {:.0} % of one core; VmRSS {} MiB, VmHWM {} MiB",
        cpu_s,
        drained_in.as_secs_f64(),
        100.0 * cpu_s / drained_in.as_secs_f64(),
        rss / 1024,
        hwm / 1024
    );
}

async fn latency(rate: u64, secs: u64, spin: bool) {
    let dir = tempfile::tempdir().unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut pty = transport::Pty::open_linked(dir.path().join("radio")).unwrap();
    let gw = start_gateway(dir.path(), port);
    let pid = gw.0.id();
    let s = session(port).await;
    let arrivals: Arc<Mutex<HashMap<u32, Instant>>> = Arc::default();
    let a2 = arrivals.clone();
    let _sub = s
        .declare_subscriber("mavlink_raw/out")
        .callback(move |sample| {
            let now = Instant::now();
            let i = index_of(&sample.payload().to_bytes());
            a2.lock().unwrap().insert(i, now);
        })
        .wait()
        .unwrap();
    wait_alive(&s).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let total = (rate * secs) as u32;
    let period = Duration::from_secs_f64(1.0 / rate as f64);
    let mut sent_at = Vec::with_capacity(total as usize);
    let cpu0 = cpu_ticks(pid);
    let t0 = Instant::now();
    for i in 0..total {
        let due = t0 + period * i;
        if spin {
            // Sleep to within a millisecond, then spin: the frames go out one by one on time,
            // but the spinning writer takes one of the machine's cores from the gateway.
            if let Some(d) = due.checked_duration_since(Instant::now())
                && d > Duration::from_millis(1)
            {
                tokio::time::sleep(d - Duration::from_millis(1)).await;
            }
            while Instant::now() < due {
                std::hint::spin_loop();
            }
        } else if due > Instant::now() {
            // The timer's 1 ms grain: the frames go out in bursts of rate/1000, each written
            // (and timed) on its own; the writer leaves the cores to the gateway in between.
            tokio::time::sleep_until(due.into()).await;
        }
        pty.write_all(&frame(i)).await.unwrap();
        sent_at.push(Instant::now());
    }
    let sent_in = t0.elapsed();
    let deadline = Instant::now() + Duration::from_secs(10);
    while arrivals.lock().unwrap().len() < total as usize && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let elapsed = t0.elapsed();
    let cpu_s = (cpu_ticks(pid) - cpu0) as f64 / 100.0;
    let arr = arrivals.lock().unwrap();
    let mut lat: Vec<Duration> = (0..total)
        .filter_map(|i| {
            arr.get(&i)
                .map(|a| a.saturating_duration_since(sent_at[i as usize]))
        })
        .collect();
    lat.sort();
    println!(
        "latency at {rate} frames/s ({}; {total} frames sent in {:.2} s), serial write -> \
         Zenoh subscriber: received {}, p50 {:?}, p99 {:?}, max {:?}",
        if spin {
            "spinning writer, one frame per period"
        } else {
            "sleeping writer, 1 ms bursts"
        },
        sent_in.as_secs_f64(),
        lat.len(),
        percentile(&lat, 0.5),
        percentile(&lat, 0.99),
        lat.last().copied().unwrap_or_default()
    );
    println!(
        "latency: gateway CPU {:.2} s over {:.2} s = {:.0} % of one core; VmRSS {} MiB",
        cpu_s,
        elapsed.as_secs_f64(),
        100.0 * cpu_s / elapsed.as_secs_f64(),
        mem_kib(pid, "VmRSS:") / 1024
    );
    drop(gw);
}

fn main() {
    // `cargo test --benches` runs bench targets with --test (or no --bench): skip the work.
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let rate: u64 = std::env::var("GATEWAY_BENCH_RATE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(100_000);
    let secs: u64 = std::env::var("GATEWAY_BENCH_SECS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        // GATEWAY_BENCH_ONLY=latency or =ingest runs one half.
        let only = std::env::var("GATEWAY_BENCH_ONLY").unwrap_or_default();
        if only != "latency" {
            ingest(rate, secs).await;
        }
        if only == "ingest" {
            return;
        }
        // GATEWAY_BENCH_SPIN=1: pace the latency writer by spinning (see `latency`).
        let spin = std::env::var("GATEWAY_BENCH_SPIN").is_ok_and(|v| v == "1");
        latency(10_000, 3, spin).await;
    });
}
