//! Baud probing: moving on without valid frames, locking once frames arrive.

use super::*;

/// Baud probing with `baud = [9600, 57600, 115200]`.
///
/// What a pty can and cannot show: a pty ignores the baud rate (bytes pass whatever rate
/// either end sets), so this test cannot show the probe finding the rate a board really
/// writes at — on a pty every rate "works". What it shows is the probe's logic, which is
/// the same on a real port: while only garbage arrives, the input gives up on each rate after
/// `probe_ms` without a valid frame, says so in the health (`no valid frames at N baud`) and
/// reopens the port at the next rate of the list, round and round; once valid frames arrive
/// it locks on the rate in use (health `baud`), clears the probe's error, and keeps that rate
/// when the port is later lost and reopened, even if the first bytes after the reopen are
/// garbage.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_baud_probe_moves_on_without_valid_frames_and_locks_once_frames_arrive() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let (status, _s) = collect(&session, "gateway/baud/status");
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    let cfg = config("baud", &link, port, "", "")
        .replace(
            "baud = 115200",
            "baud = [9600, 57600, 115200]\nprobe_ms = 300",
        )
        .replace("[health]\n", "[health]\nlink_timeout_ms = 1000\n");
    let gw = Gateway::start(&cfg);
    wait_alive(&session, "baud").await;

    // Garbage only, until the probe has given up on every rate of the list.
    let radio = |s: &serde_json::Value| s["links"]["radio"].clone();
    let mut errors = std::collections::BTreeSet::new();
    let mut bauds = std::collections::BTreeSet::new();
    let mut k = 0u8;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while errors.len() < 3 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the probe's errors seen: {errors:?}"
        );
        k = k.wrapping_add(1);
        pty.write_all(&garbage(64, k)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        for s in status.samples() {
            let st: serde_json::Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
            let l = radio(&st);
            if let Some(e) = l["last_error"].as_str() {
                errors.insert(e.to_owned());
            }
            if let Some(b) = l["baud"].as_u64() {
                bauds.insert(b);
            }
        }
    }
    let want: std::collections::BTreeSet<String> = [9600, 57600, 115200]
        .iter()
        .map(|b| format!("no valid frames at {b} baud"))
        .collect();
    assert_eq!(errors, want);
    assert!(
        bauds.iter().all(|b| [9600, 57600, 115200].contains(b)),
        "{bauds:?}"
    );
    assert_eq!(raw.len(), 0);
    let probing = last_status(&status).map(|s| radio(&s)).unwrap();
    assert_eq!(probing["frames"], 0);
    assert!(probing["garbage_bytes"].as_u64() > Some(0));

    // Valid frames: the probe locks on the rate it is at.
    let mut sent = 0usize;
    let mut seq = 0u8;
    while raw.len() == 0 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "no frame got through"
        );
        seq = seq.wrapping_add(1);
        pty.write_all(heartbeat(seq, 1, 1, 1).as_bytes())
            .await
            .unwrap();
        sent += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(sent > 0);
    wait_until(30, "the link up, locked", || {
        last_status(&status).is_some_and(|s| {
            let l = radio(&s);
            l["up"] == true && l["frames"].as_u64() > Some(0)
        })
    })
    .await;
    let locked = radio(&last_status(&status).unwrap());
    let baud = locked["baud"].as_u64().unwrap();
    let opens = locked["opens"].as_u64().unwrap();
    assert!([9600, 57600, 115200].contains(&baud));
    assert_eq!(
        locked["last_error"],
        serde_json::Value::Null,
        "the probe's error is cleared once it locks"
    );

    // The port goes away and comes back with garbage first: reopened once, at the locked rate,
    // no probing (a probe would give up after 300 ms and reopen at another rate).
    drop(pty);
    wait_until(30, "the link reported closed", || {
        last_status(&status).is_some_and(|s| radio(&s)["open"] == false)
    })
    .await;
    let mut pty = transport::Pty::open_linked(&link).unwrap();
    wait_until(30, "the link reopened", || {
        last_status(&status).is_some_and(|s| radio(&s)["opens"].as_u64() > Some(opens))
    })
    .await;
    let g0 = radio(&last_status(&status).unwrap())["garbage_bytes"]
        .as_u64()
        .unwrap();
    // Garbage for much longer than a probe would wait (counted, not timed: 2 KiB at 64 B a
    // 20 ms write is over half a second).
    while radio(&last_status(&status).unwrap())["garbage_bytes"]
        .as_u64()
        .unwrap()
        < g0 + 2048
    {
        assert!(tokio::time::Instant::now() < deadline + Duration::from_secs(60));
        k = k.wrapping_add(1);
        pty.write_all(&garbage(64, k)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let before = raw.len();
    let f = heartbeat(seq.wrapping_add(1), 1, 1, 2);
    pty.write_all(f.as_bytes()).await.unwrap();
    wait_until(30, "the frame after the reopen", || raw.len() > before).await;
    let after = radio(&last_status(&status).unwrap());
    assert_eq!(after["baud"].as_u64(), Some(baud), "still the locked rate");
    assert_eq!(
        after["opens"].as_u64(),
        Some(opens + 1),
        "reopened once, no probing"
    );
    assert!(
        !after["last_error"]
            .as_str()
            .is_some_and(|e| e.starts_with("no valid frames")),
        "{after}"
    );
    gw.stop().await;
}
