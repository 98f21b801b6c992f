//! Reading recordings for replay: a one-hour recording made here at the board's rates (CAN
//! readings raw and decoded, MAVLink telemetry raw and as JSON), then
//!
//! * the seek: a fresh open of the file, the latest value of every channel before minute 50,
//!   and the first message after it (target: under 100 ms); and the same from a fresh
//!   `gateway replay --start 50m` process, from its spawn to its first datagram at a UDP peer;
//! * the read rate of the whole file in log-time order (target: 5 M messages/s);
//! * the peak memory of the process (VmHWM) around the read, and of a fresh `gateway replay
//!   --max` process playing the whole file to a UDP port (`/usr/bin/time`'s maximum RSS).
//!
//! `cargo bench -p gateway --bench replay` prints the figures (harness = false);
//! `REPLAY_BENCH_HOURS` sets the recording's length (default 1; 19 make a file of about 1 GiB,
//! for the memory on a large file).

use logbook::{JsonLog, McapFile, ReadOptions};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const S: u64 = 1_000_000_000;
const T0: u64 = 1_765_000_000 * S;

/// (topic, encoding, rate in Hz, payload bytes): the board's traffic as the gateway records it.
const CHANNELS: &[(&str, &str, u64, usize)] = &[
    ("/can_raw/can0", "candump", 0, 0), // every CAN frame below, raw
    ("/can/can0/Attitude", "json", 100, 150),
    ("/can/can0/HullPressure", "json", 100, 110),
    ("/can/can0/BagStatus", "json", 20, 140),
    ("/can/can0/GasLine", "json", 20, 150),
    ("/can/can0/WaterTemperature", "json", 1, 100),
    ("/can/can0/ValveCommand", "json", 50, 130),
    ("/can/can0/ControllerStatus", "json", 10, 140),
    ("/can/can0/PlantHeartbeat", "json", 1, 110),
    ("/mavlink_raw/radio", "mavlink", 0, 0), // every MAVLink frame below, raw
    ("/mavlink/HEARTBEAT", "json", 1, 250),
    ("/mavlink/SALVAGE_TELEMETRY", "json", 10, 420),
    ("/mavlink/ATTITUDE", "json", 10, 330),
    ("/mavlink/SCALED_PRESSURE", "json", 5, 260),
];

fn vm_hwm_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn make(path: &std::path::Path, seconds: u64) -> u64 {
    let mut log = JsonLog::create(path).unwrap();
    let mut ids = Vec::new();
    for (topic, enc, _, _) in CHANNELS {
        let c = if *enc == "json" {
            log.channel_with_schema(topic, "bench", b"{\"type\":\"object\"}")
                .unwrap()
        } else {
            log.raw_channel(topic, enc, BTreeMap::new()).unwrap()
        };
        ids.push(c);
    }
    let raw_can = ids[0];
    let raw_mav = ids[9];
    let mut n = 0u64;
    let json = vec![b'x'; 512];
    // One millisecond at a time: each channel publishes when its period divides the time.
    for ms in 0..seconds * 1000 {
        let t = T0 + ms * 1_000_000;
        for (i, (_, enc, hz, len)) in CHANNELS.iter().enumerate() {
            if *enc != "json" || 1000 % hz != 0 || ms % (1000 / hz) != 0 {
                continue;
            }
            let raw = if i < 9 { raw_can } else { raw_mav };
            let frame: &[u8] = if i < 9 { b"110#0001BC4D" } else { &[0xfd; 40] };
            log.write_bytes(raw, t, t, frame).unwrap();
            log.write_bytes(ids[i], t, t, &json[..*len]).unwrap();
            n += 2;
        }
        if ms % 500 == 0 {
            log.flush().unwrap();
        }
    }
    log.finish().unwrap();
    n
}

/// From the spawn of `gateway replay PATH --start 50m --to mavlink:udp:...` to the first
/// datagram at the UDP peer (the raw MAVLink channel's latest frame before minute 50, which a
/// seek sends first), ms: the seek as an engineer starting a replay there sees it.
fn fresh_process_seek(path: &Path) -> f64 {
    let peer = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    let to = format!("mavlink:udp:{}", peer.local_addr().unwrap());
    let gateway = test_support::bin_dir().join("gateway");
    let t = Instant::now();
    let mut child = Command::new(&gateway)
        .arg("replay")
        .arg(path)
        .args(["--start", "50m", "--to", &to])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut buf = [0u8; 512];
    let got = peer.recv(&mut buf);
    let dt = t.elapsed().as_secs_f64() * 1e3;
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(
        got.expect("a datagram from the replay"),
        40,
        "the recorded frame"
    );
    dt
}

/// The whole of `path` played at `--max` to a UDP port nobody reads by a fresh `gateway
/// replay` under `/usr/bin/time`: its wall time, s, and maximum resident set, KiB.
fn fresh_process_replay(path: &Path) -> Option<(f64, u64)> {
    let time = Path::new("/usr/bin/time");
    if !time.exists() {
        return None;
    }
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = format!("mavlink:udp:{}", sink.local_addr().unwrap());
    let t = Instant::now();
    let out = Command::new(time)
        .args(["-f", "max-rss-kib %M"])
        .arg(test_support::bin_dir().join("gateway"))
        .arg("replay")
        .arg(path)
        .args(["--max", "--to", &to])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let secs = t.elapsed().as_secs_f64();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "gateway replay: {err}");
    let kib = err
        .lines()
        .find_map(|l| l.strip_prefix("max-rss-kib "))
        .and_then(|v| v.trim().parse().ok())
        .expect("/usr/bin/time's line");
    Some((secs, kib))
}

fn main() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hours.mcap");
    let hours: u64 = std::env::var("REPLAY_BENCH_HOURS")
        .ok()
        .and_then(|h| h.parse().ok())
        .filter(|h| *h > 0)
        .unwrap_or(1);
    let t = Instant::now();
    let n = make(&path, hours * 3600);
    let bytes = std::fs::metadata(&path).unwrap().len();
    println!(
        "made a {hours}-hour recording: {n} messages, {:.1} MiB, in {:.1} s",
        bytes as f64 / (1u64 << 20) as f64,
        t.elapsed().as_secs_f64()
    );

    // Seek to minute 50 in a freshly opened file: the latest values, then the first message.
    let mut best = f64::MAX;
    for _ in 0..5 {
        let t = Instant::now();
        let f = McapFile::open(&path).unwrap();
        let at = T0 + 50 * 60 * S;
        let latest = f.latest_before(at, None).unwrap();
        let mut s = f
            .messages(&ReadOptions {
                start: Some(at),
                ..Default::default()
            })
            .unwrap();
        let first = s.next().unwrap().unwrap();
        let dt = t.elapsed().as_secs_f64() * 1e3;
        assert_eq!(latest.len(), CHANNELS.len());
        assert_eq!(first.log_time, at);
        best = best.min(dt);
        println!(
            "seek to minute 50: open + {} latest values + first message in {dt:.2} ms ({} KiB read after the seek)",
            latest.len(),
            s.bytes_read() >> 10
        );
    }
    println!("seek to minute 50: best {best:.2} ms (target < 100 ms)");
    let mut fresh: Vec<f64> = (0..5).map(|_| fresh_process_seek(&path)).collect();
    fresh.sort_by(f64::total_cmp);
    println!(
        "seek to minute 50 from a fresh `gateway replay --start 50m --to mavlink:udp:...` process, spawn to first datagram: best {:.1} ms, median {:.1} ms of 5 (target < 100 ms)",
        fresh[0], fresh[2]
    );

    // The whole file, in log-time order.
    let before = vm_hwm_kib();
    for _ in 0..3 {
        let t = Instant::now();
        let f = McapFile::open(&path).unwrap();
        let mut count = 0u64;
        let mut sum = 0u64;
        for m in f.messages(&ReadOptions::default()).unwrap() {
            let m = m.unwrap();
            count += 1;
            sum = sum.wrapping_add(m.log_time);
        }
        let dt = t.elapsed().as_secs_f64();
        assert_eq!(count, n);
        std::hint::black_box(sum);
        println!(
            "read: {count} messages in {dt:.2} s: {:.2} M messages/s, {:.0} MiB/s (target 5 M/s)",
            count as f64 / dt / 1e6,
            bytes as f64 / dt / (1u64 << 20) as f64
        );
    }
    match fresh_process_replay(&path) {
        Some((secs, kib)) => println!(
            "the whole file from a fresh `gateway replay --max --to mavlink:udp:...` process: {secs:.1} s, peak RSS {} MiB (target < 100 MB on a 1 GB file)",
            kib >> 10
        ),
        None => println!("the whole file from a fresh process: not measured (no /usr/bin/time)"),
    }
    if let (Some(a), Some(b)) = (before, vm_hwm_kib()) {
        println!(
            "peak memory (VmHWM): {} MiB before the reads, {} MiB after",
            a >> 10,
            b >> 10
        );
    }
}
