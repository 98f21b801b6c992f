//! `gateway watch --http` as a process under the load of a trial, measured from outside:
//! 10 boards at the board's telemetry rates on `mavlink/out` (HEARTBEAT 1 Hz, SALVAGE_TELEMETRY
//! 10 Hz, ATTITUDE 10 Hz, SCALED_PRESSURE 5 Hz each: 260 samples/s) from a Zenoh peer in this
//! process, and 5 pages open (WebSocket clients of this process reading every snapshot, as the
//! page's script does).
//!
//! * latency: each SALVAGE_TELEMETRY carries a depth that names it; when a page's snapshot
//!   shows a board's depth, the time since that sample's put is one measure (a value replaced
//!   before the next push is never shown, and not measured): p50, p99, max over all 5 pages;
//! * the dashboard's CPU time (utime + stime from /proc/PID/stat over the run) and memory
//!   (VmRSS, VmHWM from /proc/PID/status).
//!
//! `cargo bench -p gateway --bench dashboard` (env `DASHBOARD_BENCH_SECS`, default 20;
//! `DASHBOARD_BENCH_BOARDS`, default 10; `DASHBOARD_BENCH_PAGES`, default 5).

use futures_util::StreamExt;
use std::collections::HashMap;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

const BIN: &str = env!("CARGO_BIN_EXE_gateway");

struct Guard(Child);

impl Drop for Guard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    // Fields 14 and 15 of stat (utime, stime) are 11 and 12 after the command's ')'.
    (ticks(11) + ticks(12)) / 100.0
}

fn mem_kib(pid: u32, field: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0)
}

fn message(sys: u8, kind: &str, depth: f64) -> Vec<u8> {
    let header =
        serde_json::json!({"system_id": sys, "component_id": 1, "sequence": 0, "message_id": 0});
    let message = match kind {
        "SALVAGE_TELEMETRY" => serde_json::json!({
            "type": "SALVAGE_TELEMETRY", "time_boot_ms": 1, "depth": depth, "depth_rate": -0.2,
            "target_depth": 5.0, "pitch": 0.05, "pitch_rate": 0.0, "gas_volume": 2.0,
            "fill_valve": 0.3, "dump_valve": 0.0, "sliding": 0.0, "alarms": "",
            "phase": {"type": "SALVAGE_PHASE_ASCEND"}}),
        "HEARTBEAT" => serde_json::json!({
            "type": "HEARTBEAT", "custom_mode": 0, "mavtype": {"type": "MAV_TYPE_SUBMARINE"},
            "autopilot": {"type": "MAV_AUTOPILOT_GENERIC"}, "base_mode": "",
            "system_status": {"type": "MAV_STATE_ACTIVE"}, "mavlink_version": 3}),
        "ATTITUDE" => serde_json::json!({
            "type": "ATTITUDE", "time_boot_ms": 1, "roll": 0.0, "pitch": 0.05, "yaw": 0.0,
            "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": 0.0}),
        _ => serde_json::json!({
            "type": "SCALED_PRESSURE", "time_boot_ms": 1, "press_abs": 1200.0,
            "press_diff": 0.0, "temperature": 1500}),
    };
    serde_json::to_vec(&serde_json::json!({"header": header, "message": message})).unwrap()
}

fn main() {
    let secs = env_or("DASHBOARD_BENCH_SECS", 20);
    let boards = env_or("DASHBOARD_BENCH_BOARDS", 10) as u8;
    let pages = env_or("DASHBOARD_BENCH_PAGES", 5) as usize;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let zport = test_support::free_port();
        let session = zenoh::open(
            zenoh::Config::from_json5(&test_support::zenoh_listening_peer(zport)).unwrap(),
        )
        .await
        .unwrap();
        let http = format!("127.0.0.1:{}", test_support::free_port());
        let mut child = Guard(
            Command::new(BIN)
                .args(["watch", "--connect", &format!("tcp/127.0.0.1:{zport}")])
                .args(["--http", &http])
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                .spawn()
                .unwrap(),
        );
        let pid = child.0.id();
        let mut out = std::io::BufReader::new(child.0.stdout.take().unwrap());
        let mut line = String::new();
        std::io::BufRead::read_line(&mut out, &mut line).unwrap();
        assert!(line.contains("dashboard: open"), "{line}");

        // Put times by (board, depth value), shared with the pages.
        let puts: Arc<Mutex<HashMap<(String, u64), Instant>>> = Default::default();
        let lat: Arc<Mutex<Vec<f64>>> = Default::default();
        let bytes = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let mut readers = Vec::new();
        for _ in 0..pages {
            let mut req = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
                format!("ws://{http}/ws"),
            )
            .unwrap();
            req.headers_mut()
                .insert("Origin", format!("http://{http}").parse().unwrap());
            let (mut ws, _) = tokio_tungstenite::connect_async(req).await.unwrap();
            let puts = puts.clone();
            let lat = lat.clone();
            let bytes = bytes.clone();
            readers.push(tokio::spawn(async move {
                let mut seen: HashMap<String, u64> = HashMap::new();
                while let Some(Ok(m)) = ws.next().await {
                    let now = Instant::now();
                    let Ok(text) = m.into_text() else { continue };
                    bytes.fetch_add(text.len() as u64, std::sync::atomic::Ordering::Relaxed);
                    let v: serde_json::Value = match serde_json::from_str(&text) {
                        Ok(v) => v,
                        Err(_) => continue,
                    };
                    for b in v["boards"].as_array().into_iter().flatten() {
                        let (Some(id), Some(d)) =
                            (b["id"].as_str(), b["telemetry"]["depth_m"].as_f64())
                        else {
                            continue;
                        };
                        let n = (d * 1000.0).round() as u64;
                        if seen.get(id) == Some(&n) {
                            continue;
                        }
                        seen.insert(id.to_owned(), n);
                        if let Some(t) = puts.lock().unwrap().get(&(id.to_owned(), n)) {
                            lat.lock().unwrap().push(now.duration_since(*t).as_secs_f64() * 1e3);
                        }
                    }
                }
            }));
        }

        // The boards: a 10 ms tick; each message kind on its period, boards spread over it.
        let publisher = session.declare_publisher("mavlink/out").await.unwrap();
        let start = Instant::now();
        let cpu0 = cpu_s(pid);
        let mut tick = tokio::time::interval(Duration::from_millis(10));
        let mut k: u64 = 0;
        let mut sent = 0u64;
        while start.elapsed() < Duration::from_secs(secs) {
            tick.tick().await;
            for b in 1..=boards {
                let slot = (k + u64::from(b) * 7) % 100; // 10 ms slots of a second
                let mut send = |kind: &str, depth: f64| {
                    let payload = message(b, kind, depth);
                    if kind == "SALVAGE_TELEMETRY" {
                        let n = (depth * 1000.0).round() as u64;
                        puts.lock().unwrap().insert((format!("{b}/1"), n), Instant::now());
                    }
                    publisher.put(payload).wait().unwrap();
                    sent += 1;
                };
                if slot.is_multiple_of(10) {
                    // A new depth each time: 10 m + k mm, unique per board over the run.
                    send("SALVAGE_TELEMETRY", 10.0 + k as f64 / 1000.0);
                }
                if slot % 10 == 5 {
                    send("ATTITUDE", 0.0);
                }
                if slot % 20 == 3 {
                    send("SCALED_PRESSURE", 0.0);
                }
                if slot == 50 {
                    send("HEARTBEAT", 0.0);
                }
            }
            k += 1;
        }
        let wall = start.elapsed().as_secs_f64();
        let cpu = cpu_s(pid) - cpu0;
        let rss = mem_kib(pid, "VmRSS:");
        let hwm = mem_kib(pid, "VmHWM:");
        drop(child);
        for r in readers {
            let _ = tokio::time::timeout(Duration::from_secs(5), r).await;
        }
        let mut l = lat.lock().unwrap().clone();
        l.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| l.get(((l.len() as f64 - 1.0) * p) as usize).copied().unwrap_or(f64::NAN);
        println!(
            "dashboard: {boards} boards, {sent} samples in {wall:.1} s ({:.0}/s), {pages} pages",
            sent as f64 / wall
        );
        println!(
            "sample to page update over {} shown values: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms",
            l.len(),
            q(0.5),
            q(0.99),
            l.last().copied().unwrap_or(f64::NAN)
        );
        println!(
            "dashboard process: {:.1} % of one core, VmRSS {} KiB, VmHWM {} KiB; pages received {:.1} KiB/s each",
            100.0 * cpu / wall,
            rss,
            hwm,
            bytes.load(std::sync::atomic::Ordering::Relaxed) as f64 / 1024.0 / wall / pages as f64
        );
        let _ = session.close().await;
    });
}
