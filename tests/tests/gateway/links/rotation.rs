//! MCAP rotation by size and by age: the files together hold every frame once.

use super::*;

/// ATTITUDE frames with seeded pseudo-random angles (JSON that compresses poorly, so the log
/// grows), `n` of them from sequence `first`.
fn attitudes(first: u32, n: u32) -> Vec<RawFrame> {
    let mut x = 0x2545_f491_u32 ^ first;
    (first..first + n)
        .map(|i| {
            let mut r = || {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                f32::from_bits(0x3f80_0000 | (x >> 9)) - 1.0
            };
            encode(
                i as u8,
                1,
                1,
                &salvage::MavMessage::ATTITUDE(salvage::ATTITUDE_DATA {
                    time_boot_ms: i,
                    roll: r(),
                    pitch: r(),
                    yaw: r(),
                    rollspeed: r(),
                    pitchspeed: r(),
                    yawspeed: r(),
                }),
            )
        })
        .collect()
}

/// Checks a finished set of rotated files: each is complete (read through its summary by
/// logbook's reader) and carries the MAVLink definitions; together their raw frames are
/// exactly `sent`, each once, in order, and each frame's decoded message is logged once.
/// Returns each file's raw frame count.
fn check_rotated(logs: &Path, sent: &[RawFrame]) -> Vec<usize> {
    let files = mcap_files(logs);
    let mut all = Vec::new();
    let mut per_file = Vec::new();
    let mut decoded_all = 0;
    for p in &files {
        let log = logbook::LogFile::open(p).unwrap();
        let msgs = log
            .messages()
            .unwrap_or_else(|e| panic!("{} reads: {e}", p.display()));
        assert!(
            log.attachments()
                .iter()
                .any(|a| a.0 == "mavlink/common.xml"),
            "{} carries its dialect",
            p.display()
        );
        let raw: Vec<Vec<u8>> = msgs
            .iter()
            .filter(|m| m.topic == "/mavlink_raw/radio")
            .map(|m| m.data.clone())
            .collect();
        let decoded = msgs
            .iter()
            .filter(|m| m.topic.starts_with("/mavlink/"))
            .count();
        // A rotation may fall between a frame's raw record and its decoded one.
        assert!(
            decoded.abs_diff(raw.len()) <= 1,
            "{}: {decoded} decoded, {} raw",
            p.display(),
            raw.len()
        );
        decoded_all += decoded;
        per_file.push(raw.len());
        all.extend(raw);
    }
    let want: Vec<Vec<u8>> = sent.iter().map(|f| f.as_bytes().to_vec()).collect();
    assert_eq!(all.len(), want.len(), "frames in all files together");
    assert_eq!(
        decoded_all,
        want.len(),
        "decoded messages in all files together"
    );
    assert!(all == want, "every frame once, in order, across the files");
    per_file
}

fn recorder_files(status: &Collected) -> u64 {
    last_status(status)
        .and_then(|s| s["recorder"]["files"].as_u64())
        .unwrap_or(0)
}

/// `rotate_size_mb = 1`: frames are written until the recorder has started a third file;
/// after the stop every file reads back on its own, every file but the last reached the size,
/// and together they hold every frame once.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn mcap_files_rotate_by_size_and_together_hold_every_frame_once() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (status, _s) = collect(&session, "gateway/rotsize/status");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let logs = dir.path().join("logs");
    let extra = format!("{}rotate_size_mb = 1\n", mcap(&logs));
    let gw = Gateway::start(&config("rotsize", &link, port, "", &extra));
    wait_alive(&session, "rotsize").await;
    wait_until(30, "the first file", || recorder_files(&status) >= 1).await;

    let mut sent = Vec::new();
    while recorder_files(&status) < 3 {
        assert!(
            sent.len() < 400_000,
            "no rotation after {} frames",
            sent.len()
        );
        let batch = attitudes(sent.len() as u32, 1000);
        let bytes: Vec<u8> = batch.iter().flat_map(|f| f.as_bytes().to_vec()).collect();
        pty.write_all(&bytes).await.unwrap();
        sent.extend(batch);
        let want = sent.len();
        wait_until(60, "the batch on zenoh", || raw.len() >= want).await;
        // Let the recorder catch up before deciding whether to send more.
        wait_until(60, "the batch recorded", || {
            last_status(&status)
                .is_some_and(|s| s["recorder"]["records"].as_u64().unwrap_or(0) >= 2 * want as u64)
        })
        .await;
    }
    gw.stop().await;
    let files = mcap_files(&logs);
    assert!(files.len() >= 3, "{files:?}");
    let per_file = check_rotated(&logs, &sent);
    assert!(
        per_file.iter().filter(|&&n| n > 0).count() >= 2,
        "{per_file:?}"
    );
    for p in &files[..files.len() - 1] {
        let size = std::fs::metadata(p).unwrap().len();
        assert!(size >= 1 << 20, "{}: {size} bytes", p.display());
    }
}

/// `rotate_minutes = 0.01` (0.6 s): a batch of frames, then a wait until the recorder has
/// started another file, four times; after the stop there are at least five files, each
/// readable on its own, and together they hold every frame once.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn mcap_files_rotate_by_age_and_together_hold_every_frame_once() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (status, _s) = collect(&session, "gateway/rotage/status");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let logs = dir.path().join("logs");
    let extra = format!("{}rotate_minutes = 0.01\n", mcap(&logs));
    let gw = Gateway::start(&config("rotage", &link, port, "", &extra));
    wait_alive(&session, "rotage").await;
    wait_until(30, "the first file", || recorder_files(&status) >= 1).await;

    let mut sent = Vec::new();
    for _ in 0..4 {
        let batch = attitudes(sent.len() as u32, 50);
        let bytes: Vec<u8> = batch.iter().flat_map(|f| f.as_bytes().to_vec()).collect();
        pty.write_all(&bytes).await.unwrap();
        sent.extend(batch);
        let want = sent.len();
        wait_until(30, "the batch on zenoh", || raw.len() >= want).await;
        let files = recorder_files(&status);
        wait_until(30, "another file", || recorder_files(&status) > files).await;
    }
    gw.stop().await;
    assert!(mcap_files(&logs).len() >= 5, "{:?}", mcap_files(&logs));
    let per_file = check_rotated(&logs, &sent);
    assert!(
        per_file.iter().filter(|&&n| n > 0).count() >= 2,
        "{per_file:?}"
    );
}
