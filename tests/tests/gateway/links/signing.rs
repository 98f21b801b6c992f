//! A signed board, a peer's frames the gateway never signs for it, and a key given inline
//! kept out of the recorded configuration.

use super::*;

/// A board that signs with the link's key: its frames are admitted, the gateway's start
/// command reaches it signed with the key (the board's own verifier accepts it) and the query's
/// reply is the board's (signed) ACK.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_signed_board_answers_a_signed_start_command_and_the_reply_is_its_ack() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/sgn/status");
    let (hb, _h) = collect(&session, "mavlink/1/1/HEARTBEAT");
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), Some(KEY), true);
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    let gw = Gateway::start(&config("sgn", &link, port, &signing, ""));
    wait_alive(&session, "sgn").await;
    wait_until(30, "the board's signed heartbeats on zenoh", || {
        hb.len() > 2
    })
    .await;

    let reply = query(&session, "salvage/command/start?depth=7.5").await;
    assert_eq!(reply["outcome"], "ack", "{reply}");
    assert_eq!(reply["result"], "MAV_RESULT_ACCEPTED", "{reply}");
    let starts: Vec<_> = board
        .got
        .lock()
        .unwrap()
        .iter()
        .filter(|(f, _)| {
            matches!(dialect::decode_salvage(f.as_frame()),
                Ok(salvage::MavMessage::COMMAND_LONG(c)) if c.command == salvage::MavCmd::MAV_CMD_SALVAGE_START)
        })
        .cloned()
        .collect();
    assert!(!starts.is_empty());
    let (cmd, verdict) = &starts[0];
    assert_eq!(
        *verdict,
        Some(Verdict::Accepted),
        "signed with the link's key"
    );
    assert_eq!(SignatureBlock::of(cmd.as_frame()).unwrap().link_id, 3);
    wait_until(30, "the signing counts", || {
        last_status(&status).is_some_and(|s| {
            let g = &s["links"]["radio"]["signing"];
            g["authenticated"].as_u64() > Some(2)
                && g["signed_out"].as_u64() >= Some(1)
                && g["refused_unsigned"] == 0
                && g["refused_bad_signature"] == 0
        })
    })
    .await;
    gw.stop().await;
}

/// A ground station on an unsigned UDP endpoint sends an ARM command and a frame it signed
/// with a key of its own, towards the signed board link: both reach the board exactly as sent.
/// The gateway never signs for a peer that did not authenticate (MAVProxy #1683): the board's
/// verifier finds the first unsigned and the second's signature not made with the board's key.
/// The board's signed frames reach the ground station with their signatures.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_peers_frame_to_a_signed_link_is_not_signed_by_the_gateway() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/peer/status");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), Some(KEY), true);
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    // The ground station may command the board (deny by default otherwise).
    let extra = format!(
        "commands_from = [\"qgc\"]\n[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n"
    );
    let gw = Gateway::start(&config("peer", &link, port, &signing, &extra));
    wait_alive(&session, "peer").await;
    // The board's frames arrive signed, as the board signed them.
    let (d, from) = recv_datagram(&gcs).await;
    let f = FrameRef::parse(&d).unwrap();
    assert_eq!(f.header().sysid, 1);
    assert!(f.is_signed());
    assert_eq!(
        Verifier::new(SigningKey(KEY)).verify(f),
        Verdict::Accepted,
        "the board's signature, untouched"
    );

    let arm = arm_command(9);
    gcs.send_to(arm.as_bytes(), from).await.unwrap();
    let peer_signed = Signer::new(SigningKey([3; 32]), 9)
        .sign(
            heartbeat(10, 255, 190, 0xbad).as_frame(),
            Timestamp::from_unix_micros(now_us()),
        )
        .unwrap();
    gcs.send_to(peer_signed.as_bytes(), from).await.unwrap();
    wait_until(
        30,
        "both of the ground station's frames at the board",
        || {
            board.received(arm.as_bytes()).is_some()
                && board.received(peer_signed.as_bytes()).is_some()
        },
    )
    .await;
    assert_eq!(
        board.received(arm.as_bytes()),
        Some(Some(Verdict::Unsigned)),
        "the command arrives unsigned, byte for byte"
    );
    assert_eq!(
        board.received(peer_signed.as_bytes()),
        Some(Some(Verdict::BadSignature)),
        "the peer's own signature, untouched"
    );
    // Nothing from the ground station reached the board signed with the board's key.
    for (f, v) in board.got.lock().unwrap().iter() {
        if f.as_frame().header().sysid == 255 {
            assert_ne!(*v, Some(Verdict::Accepted), "{:?}", f.as_bytes());
        }
    }
    wait_until(
        30,
        "the unauthenticated frames counted, none signed",
        || {
            last_status(&status).is_some_and(|s| {
                let g = &s["links"]["radio"]["signing"];
                g["unauthenticated_forwarded"].as_u64() >= Some(2) && g["signed_out"] == 0
            })
        },
    )
    .await;
    gw.stop().await;
}
/// A signing key given inline (`key_hex`) is the attacker's prize in every copy of the log: the
/// configuration recorded in each MCAP file has it redacted, the rest as written.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_signing_key_given_inline_never_reaches_the_recorded_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let port = free_port();
    let session = listening_session(port).await;
    let signing = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 3\n");
    let gw = Gateway::start(&config(
        "redact",
        &dir.path().join("no-radio"),
        port,
        &signing,
        &mcap(&logs),
    ));
    wait_alive(&session, "redact").await;
    wait_until(30, "an MCAP file", || !mcap_files(&logs).is_empty()).await;
    gw.stop().await;
    let files = mcap_files(&logs);
    assert!(!files.is_empty());
    for p in files {
        let attachments = logbook::LogFile::open(&p).unwrap().attachments();
        let (_, _, toml) = attachments
            .iter()
            .find(|(name, _, _)| name == "gateway.toml")
            .expect("the configuration is recorded");
        let toml = String::from_utf8(toml.clone()).unwrap();
        assert!(
            !toml.contains(KEY_HEX),
            "{}: the key is in:\n{toml}",
            p.display()
        );
        assert!(toml.contains("key_hex = \"<redacted>\""), "{toml}");
        assert!(toml.contains("link_id = 3"), "{toml}");
        let bytes = std::fs::read(&p).unwrap();
        assert!(
            !bytes
                .windows(KEY_HEX.len())
                .any(|w| w == KEY_HEX.as_bytes()),
            "{}: the key's text is somewhere in the file",
            p.display()
        );
    }
}
