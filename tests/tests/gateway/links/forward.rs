//! Forward endpoints: the TCP server endpoint (each client its own router link) and frames of
//! unknown message ids forwarded untouched.

use super::*;

/// `tcp_listen`: two ground stations connect; both get the board's frames; what one sends
/// reaches the board and the other client, never itself (each accepted connection is its own
/// router link, as in mavlink-router); a client that leaves does not disturb the others, and a
/// new one is served.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_tcp_listen_endpoint_serves_each_client_as_a_link_of_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (status, _st) = collect(&session, "gateway/tcpl/status");
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let listen = free_port();
    let extra = format!(
        "[[output.mavlink_forward]]\nname = \"gcs\"\ntcp_listen = \"127.0.0.1:{listen}\"\n"
    );
    let gw = Gateway::start(&config("tcpl", &link, port, "", &extra));
    wait_alive(&session, "tcpl").await;

    let (ra, mut wa) = connect_retry(listen).await.into_split();
    let (rb, wb) = connect_retry(listen).await.into_split();
    let mut a = FrameReader::new(ra);
    let mut b = FrameReader::new(rb);
    // The board's frames reach both clients, as the board sent them.
    for c in [&mut a, &mut b] {
        let f = c.next().await;
        assert_eq!(f.as_frame().header().sysid, 1);
        assert!(custom_mode(f.as_frame()).is_some());
    }

    // Client A (a ground station, 255/190) sends a heartbeat.
    let from_a = heartbeat(3, 255, 190, 0xa1);
    wa.write_all(from_a.as_bytes()).await.unwrap();
    wait_until(30, "client A's frame at the board", || {
        board.received(from_a.as_bytes()).is_some()
    })
    .await;
    // Client B gets it, bytes as sent.
    let got_b = b.until(|f| f.as_frame().header().sysid == 255).await;
    assert!(got_b.iter().all(|f| f.as_frame().header().sysid == 1));
    // Client A does not: it was routed before the board's marker, so it would come first.
    let m = board.marker(200);
    let before_marker = a.until(|f| f.as_bytes() == m.as_bytes()).await;
    for f in &before_marker {
        assert_eq!(
            f.as_frame().header().sysid,
            1,
            "only the board's frames come back to the client that sent one"
        );
    }
    // B received A's frame untouched.
    let b_rest = b.until(|f| f.as_bytes() == m.as_bytes()).await;
    assert!(b_rest.iter().all(|f| f.as_frame().header().sysid == 1));

    // B leaves; A is still a link: its next frame reaches the board.
    drop((b, wb));
    let from_a2 = heartbeat(4, 255, 190, 0xa2);
    wa.write_all(from_a2.as_bytes()).await.unwrap();
    wait_until(30, "client A's second frame at the board", || {
        board.received(from_a2.as_bytes()).is_some()
    })
    .await;
    // A third client is served, and gets what A sends from now on.
    let (rc, _wc) = connect_retry(listen).await.into_split();
    let mut c = FrameReader::new(rc);
    assert_eq!(c.next().await.as_frame().header().sysid, 1);
    let from_a3 = heartbeat(5, 255, 190, 0xa3);
    wa.write_all(from_a3.as_bytes()).await.unwrap();
    c.until(|f| f.as_bytes() == from_a3.as_bytes()).await;
    wait_until(30, "three clients counted on the endpoint", || {
        last_status(&status).is_some_and(|s| {
            let l = &s["links"]["gcs"];
            l["kind"] == "mavlink_forward_tcp_listen"
                && l["open"] == true
                && l["opens"] == 3
                && l["frames"].as_u64() >= Some(3)
                && l["forwarded"].as_u64() > Some(0)
        })
    })
    .await;
    gw.stop().await;
}

/// A frame whose message id no dialect knows goes from the board to a UDP endpoint byte for
/// byte (and to Zenoh raw), and one from the endpoint reaches the board untouched too (a UDP
/// datagram ends the frame: nothing waits for a next start byte).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_frame_of_an_unknown_message_id_is_forwarded_untouched_both_ways() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let session = listening_session(port).await;
    let (raw, _r) = collect(&session, "mavlink_raw/out");
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, false);
    let extra = format!("[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n");
    let gw = Gateway::start(&config("unk", &link, port, "", &extra));
    wait_alive(&session, "unk").await;
    let (_, from) = recv_datagram(&gcs).await;

    let unknown = unknown_frame(99);
    board.send.send(unknown.clone()).unwrap();
    loop {
        let (d, _) = recv_datagram(&gcs).await;
        let f = FrameRef::parse_unchecked(&d).unwrap();
        if f.msgid() == UNKNOWN_ID {
            assert_eq!(d, unknown.as_bytes(), "forwarded byte for byte");
            break;
        }
    }
    wait_until(30, "the unknown frame on mavlink_raw/out", || {
        raw.samples()
            .iter()
            .any(|s| s.payload().to_bytes().as_ref() == unknown.as_bytes())
    })
    .await;

    // The other way: a ground station's frame of an unknown id, alone in its datagram.
    let up = RawFrame::build(
        Version::V2,
        Header {
            seq: 5,
            sysid: 255,
            compid: 190,
        },
        UNKNOWN_ID,
        &[9, 8, 7, 6, 5],
        0x11,
    )
    .unwrap();
    gcs.send_to(up.as_bytes(), from).await.unwrap();
    // The board's own scanner (like any stream reader) takes a frame of an unknown id once the
    // next start byte follows: the ground station's next datagram gives it one. Had the
    // gateway waited for a start byte within the datagram, the frame would be lost.
    let after = heartbeat(6, 255, 190, 0xa6);
    gcs.send_to(after.as_bytes(), from).await.unwrap();
    wait_until(
        30,
        "the ground station's unknown frame at the board",
        || board.received(up.as_bytes()).is_some(),
    )
    .await;
    gw.stop().await;
}
