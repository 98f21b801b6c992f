//! Whom the gateway believes: ACKs only from the board's link, refused frames kept apart,
//! spoofed traffic on an input, ground stations' commands routed only where allowed.

use super::*;

/// A spoofer behind a ground station's UDP endpoint answers the gateway's hold command with
/// ACKs claiming to be the board (system 1) while the real board, on the radio, stays silent:
/// the query's answer is the timeout, the spoofed frames are refused and counted, and none of
/// them is published as the board's.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_spoofed_ack_from_a_ground_station_link_does_not_answer_a_command() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/spoof/status");
    let (acks, _a) = collect(&session, "mavlink/1/1/COMMAND_ACK");
    let (hb, _h) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    // The board does not answer commands.
    let _board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra = format!("[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n");
    let gw = Gateway::start(&config("spoof", &link, port, "", &extra));
    wait_alive(&session, "spoof").await;
    wait_until(30, "the board's heartbeats", || hb.len() > 2).await;
    let (_, endpoint) = recv_datagram(&gcs).await;
    let gcs = Arc::new(gcs);
    let spoofer = {
        let gcs = gcs.clone();
        tokio::spawn(async move {
            let mut seq = 0u8;
            loop {
                seq = seq.wrapping_add(1);
                let f = ack(seq, salvage::MavCmd::MAV_CMD_SALVAGE_HOLD);
                let _ = gcs.send_to(f.as_bytes(), endpoint).await;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
    };
    wait_until(30, "spoofed frames refused", || {
        last_status(&status)
            .is_some_and(|s| s["links"]["qgc"]["refused_not_board"].as_u64() > Some(3))
    })
    .await;
    let reply = query(&session, "salvage/command/hold").await;
    spoofer.abort();
    assert_eq!(
        reply["outcome"], "timeout",
        "a spoofed ACK answered: {reply}"
    );
    assert_eq!(acks.len(), 0, "a spoofed ACK was published as the board's");
    gw.stop().await;
}

/// The board's link signs and the board (here) does not: each of its frames is refused. None
/// reaches Zenoh or the log's MAVLink channels; each is counted and recorded on
/// `/mavlink/refused` with the link and the reason.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn frames_the_signing_check_refuses_reach_neither_zenoh_nor_the_log_as_genuine() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let logs = dir.path().join("logs");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/refuse/status");
    let (mav, _m) = collect(&session, "mavlink/**");
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let _board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    let gw = Gateway::start(&config("refuse", &link, port, &signing, &mcap(&logs)));
    wait_alive(&session, "refuse").await;
    wait_until(30, "refused frames counted", || {
        last_status(&status).is_some_and(|s| {
            s["links"]["radio"]["refused"].as_u64() > Some(5)
                && s["links"]["radio"]["signing"]["refused_unsigned"].as_u64() > Some(5)
        })
    })
    .await;
    gw.stop().await;
    assert_eq!(
        raw_of(&raw, 1).len(),
        0,
        "refused frames on mavlink_raw/out"
    );
    let board_json: Vec<_> = mav
        .samples()
        .iter()
        .filter(|s| s.key_expr().as_str().starts_with("mavlink/1/"))
        .map(|s| s.key_expr().to_string())
        .collect();
    assert!(
        board_json.is_empty(),
        "refused frames published: {board_json:?}"
    );
    assert_eq!(json_of(&mav, 1).len(), 0, "refused frames on mavlink/out");
    assert!(logged(&logs, "/mavlink_raw/radio").is_empty());
    assert!(logged(&logs, "/mavlink/HEARTBEAT").is_empty());
    let refused = logged(&logs, "/mavlink/refused");
    assert!(
        refused.len() > 5,
        "{} refused frames recorded",
        refused.len()
    );
    for r in &refused {
        let v: serde_json::Value = serde_json::from_slice(r).unwrap();
        assert_eq!(v["link"], "radio", "{v}");
        assert_eq!(v["reason"], "unsigned", "{v}");
        assert_eq!(
            (v["sysid"].as_u64(), v["msgid"].as_u64()),
            (Some(1), Some(0)),
            "{v}"
        );
        let text = v["frame"].as_str().unwrap();
        let bytes: Vec<u8> = (0..text.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&text[i..i + 2], 16).unwrap())
            .collect();
        assert!(FrameRef::parse(&bytes).is_ok(), "{v}");
    }
}

/// A peer behind a UDP input is known by its valid frames. A stranger's garbage datagram,
/// and its frame claiming the board's system id, teach the input nothing: what the router
/// has for the link keeps going to the peer, and the stranger receives none of it.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn garbage_or_a_spoofed_frame_on_a_udp_input_does_not_divert_its_traffic() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/divert/status");
    let (hb, _h) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let udp_port = free_port();
    let _board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra =
        format!("[[input.mavlink_udp]]\nname = \"companion\"\nlisten = \"127.0.0.1:{udp_port}\"\n");
    let gw = Gateway::start(&config("divert", &link, port, "", &extra));
    wait_alive(&session, "divert").await;
    wait_until(30, "the board's heartbeats", || hb.len() > 2).await;
    let companion = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    companion
        .send_to(heartbeat(0, 2, 1, 0xc0).as_bytes(), ("127.0.0.1", udp_port))
        .await
        .unwrap();
    // The board's frames now come to the companion.
    let (d, _) = recv_datagram(&companion).await;
    assert_eq!(FrameRef::parse(&d).unwrap().header().sysid, 1);
    let stranger = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let junk = garbage(64, 9);
    stranger
        .send_to(&junk, ("127.0.0.1", udp_port))
        .await
        .unwrap();
    stranger
        .send_to(
            heartbeat(0, 1, 1, 0xbad).as_bytes(),
            ("127.0.0.1", udp_port),
        )
        .await
        .unwrap();
    wait_until(30, "the stranger's datagrams taken in", || {
        last_status(&status).is_some_and(|s| {
            let l = &s["links"]["companion"];
            l["garbage_bytes"].as_u64() >= Some(junk.len() as u64)
                && l["refused_not_board"].as_u64() >= Some(1)
        })
    })
    .await;
    // Whatever the router writes on the link from now on goes to the companion.
    for _ in 0..10 {
        let (d, _) = recv_datagram(&companion).await;
        assert_eq!(FrameRef::parse(&d).unwrap().header().sysid, 1);
    }
    let mut buf = [0u8; 2048];
    assert!(
        stranger.try_recv_from(&mut buf).is_err(),
        "the stranger received the link's traffic"
    );
    gw.stop().await;
}

/// Deny by default: a ground station on a forwarding endpoint not listed in
/// `[command] commands_from` sends an ARM command to the board: it is not routed (counted as
/// `commands_denied`), while its heartbeat sent after it still reaches the board.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_ground_stations_command_is_not_routed_to_the_board_unless_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/deny/status");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra = format!("[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n");
    let gw = Gateway::start(&config("deny", &link, port, "", &extra));
    wait_alive(&session, "deny").await;
    let (_, from) = recv_datagram(&gcs).await;
    let arm = arm_command(9);
    let after = heartbeat(10, 255, 190, 0xa1);
    gcs.send_to(arm.as_bytes(), from).await.unwrap();
    gcs.send_to(after.as_bytes(), from).await.unwrap();
    wait_until(
        30,
        "the heartbeat sent after the command at the board",
        || board.received(after.as_bytes()).is_some(),
    )
    .await;
    assert_eq!(
        board.received(arm.as_bytes()),
        None,
        "the command reached the board"
    );
    wait_until(30, "the denied command counted", || {
        last_status(&status)
            .is_some_and(|s| s["links"]["qgc"]["commands_denied"].as_u64() >= Some(1))
    })
    .await;
    gw.stop().await;
}
