//! A Zenoh router that goes away and comes back: logging goes on, publishing resumes.

use super::*;

fn no_scouting() -> &'static str {
    r#"scouting: {multicast: {enabled: false}, gossip: {enabled: false}}"#
}

/// A Zenoh router in this process on `tcp/127.0.0.1:port`; the port may still be held by a
/// router just closed, so opening is retried (30 s guard).
async fn router(port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{mode: "router", listen: {{endpoints: ["tcp/127.0.0.1:{port}"]}}, {}}}"#,
        no_scouting()
    );
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        match zenoh::open(zenoh::Config::from_json5(&cfg).unwrap()).await {
            Ok(s) => return s,
            Err(e) => {
                assert!(
                    tokio::time::Instant::now() < deadline,
                    "no router on {port}: {e}"
                );
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
    }
}

/// A Zenoh client of the router on `port`.
async fn client_of(port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{mode: "client", connect: {{endpoints: ["tcp/127.0.0.1:{port}"]}}, {}}}"#,
        no_scouting()
    );
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

/// The gateway as a Zenoh client of a router, the board's frames flowing. The router is
/// closed: the gateway keeps running and keeps logging (the open MCAP file, read while it is
/// written, grows). A new router on the same port: a subscriber through it receives the
/// board's frames again. After the stop, the log holds the board's frames with no sequence
/// gap from the first to the last: nothing was lost while no router was there.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_zenoh_router_going_away_stops_neither_logging_nor_later_publishing() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let rport = free_port();
    let r1 = router(rport).await;
    let s1 = client_of(rport).await;
    let (raw1, sub1) = collect(&s1, "mavlink_raw/out");
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let logs = dir.path().join("logs");
    let cfg = config("rtr", &link, rport, "", &mcap(&logs))
        .replace("mode = \"peer\"", "mode = \"client\"");
    let gw = Gateway::start(&cfg);
    wait_until(60, "the board's frames through the first router", || {
        raw1.len() > 5
    })
    .await;

    drop(sub1);
    s1.close().await.unwrap();
    r1.close().await.unwrap();
    let at_close = logged(&logs, "/mavlink_raw/radio").len();
    wait_until(60, "the log growing with no router", || {
        logged(&logs, "/mavlink_raw/radio").len() >= at_close + 40
    })
    .await;
    assert!(
        gw.is_running(),
        "the gateway does not exit without its router"
    );

    let _r2 = router(rport).await;
    let s2 = client_of(rport).await;
    let (raw2, _sub2) = collect(&s2, "mavlink_raw/out");
    wait_until(90, "the board's frames through the new router", || {
        raw2.len() > 5
    })
    .await;
    assert!(gw.is_running());
    gw.stop().await;
    drop(board);

    let frames = logged(&logs, "/mavlink_raw/radio");
    assert!(frames.len() >= at_close + 40 + 5, "{} frames", frames.len());
    let seqs: Vec<u8> = frames
        .iter()
        .map(|b| FrameRef::parse(b).unwrap().header().seq)
        .collect();
    for (i, w) in seqs.windows(2).enumerate() {
        assert_eq!(w[1], w[0].wrapping_add(1), "sequence gap in the log at {i}");
    }
    // What came through the second router was logged too.
    for s in raw2.samples() {
        let b = s.payload().to_bytes();
        assert!(frames.iter().any(|f| f.as_slice() == b.as_ref()));
    }
}
