//! The gateway's MAVLink hub end to end: salvage command queryables answered by a board played
//! by the test on a pty, a UDP forwarding endpoint, and a signed link refusing unsigned frames.

use crate::support;

use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{Header, Version};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use support::board::{Board, heartbeat};
use support::*;
use tokio::io::AsyncWriteExt;

const KEY_HEX: &str = "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a";

/// The radio's gateway: commands retried once after 200 ms, `extra` TOML after the `[command]`
/// table's keys (more of them, then other tables).
fn config(rig: &Rig, extra: &str) -> String {
    let rest = format!("[command]\nretry_ms = 200\nretries = 1\n{extra}");
    radio_config(&rig.name, &rig.link, "", &rest, 200, rig.port)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_start_query_reaches_the_board_and_its_ack_is_the_reply_and_hold_times_out() {
    let rig = Rig::new("cmd").await;
    let session = &rig.session;
    let board = Board::start(rig.pty(), None, true);
    let gw = rig.start(&config(&rig, "")).await;
    // The router must have seen the board before it routes commands to it.
    let _hb = rig.heard().await;

    let reply = query(session, "salvage/command/start?depth=12.5").await;
    assert_eq!(reply["outcome"], "ack", "{reply}");
    assert_eq!(reply["result"], "MAV_RESULT_ACCEPTED", "{reply}");
    let sent = board.commands();
    assert!(!sent.is_empty());
    assert_eq!(sent[0].command, salvage::MavCmd::MAV_CMD_SALVAGE_START);
    assert_eq!(sent[0].param1, 12.5);
    assert_eq!((sent[0].target_system, sent[0].target_component), (1, 1));

    // Nobody answers hold: the reply is a timeout after the retransmission.
    let reply = query(session, "salvage/command/hold").await;
    assert_eq!(reply["outcome"], "timeout", "{reply}");
    assert_eq!(reply["attempts"], 2, "{reply}");
    let holds = board
        .commands()
        .iter()
        .filter(|c| c.command == salvage::MavCmd::MAV_CMD_SALVAGE_HOLD)
        .count();
    assert_eq!(
        holds, 2,
        "the first send and one retransmission reached the board"
    );
    gw.stop().await;
    drop(board);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_udp_forward_endpoint_gets_the_boards_frames_and_its_own_reach_the_board_only() {
    let rig = Rig::new("fwd").await;
    let gcs = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let gcs_addr = gcs.local_addr().unwrap();
    let board = Board::start(rig.pty(), None, false);
    let extra = format!("[[output.mavlink_forward]]\nname = \"qgc\"\nudp = \"{gcs_addr}\"\n");
    let gw = rig.start(&config(&rig, &extra)).await;

    // The board's heartbeats arrive at the endpoint.
    let mut buf = vec![0u8; 2048];
    let (n, from) = tokio::time::timeout(Duration::from_secs(20), gcs.recv_from(&mut buf))
        .await
        .unwrap()
        .unwrap();
    let f = protocols::mavlink::FrameRef::parse(&buf[..n]).unwrap();
    assert_eq!((f.header().sysid, f.msgid()), (1, 0));

    // A frame of the ground station (sysid 255) reaches the board.
    let hb = dialect::encode(
        Version::V2,
        Header {
            seq: 7,
            sysid: 255,
            compid: 190,
        },
        &salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA::default()),
    )
    .unwrap();
    gcs.send_to(hb.as_bytes(), from).await.unwrap();
    wait_until(20, "the ground station's frames at the board", || {
        board.received(hb.as_bytes()).is_some()
    })
    .await;
    // Nothing of its own comes back to the ground station: read what it gets next and
    // check every frame is the board's (its heartbeats keep coming, so a fixed count).
    let mut back = 0;
    while back < 10
        && let Ok(Ok((n, _))) =
            tokio::time::timeout(Duration::from_secs(5), gcs.recv_from(&mut buf)).await
    {
        let f = protocols::mavlink::FrameRef::parse(&buf[..n]).unwrap();
        assert_eq!(
            f.header().sysid,
            1,
            "only the board's frames come to the endpoint"
        );
        back += 1;
    }
    assert_eq!(back, 10, "the board's frames keep coming");
    gw.stop().await;
    drop(board);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_signed_link_refuses_the_boards_unsigned_ack_and_counts_it() {
    let rig = Rig::new("sig").await;
    // The board answers unsigned; the link requires signatures.
    let board = Board::start(rig.pty(), None, true);
    let extra = format!("[input.mavlink_serial.signing]\nkey_hex = \"{KEY_HEX}\"\nlink_id = 1\n");
    let gw = rig.start(&config(&rig, &extra)).await;
    wait_until(20, "refused heartbeats counted", || {
        rig.last_status()
            .is_some_and(|s| s["links"]["radio"]["signing"]["refused_unsigned"].as_u64() > Some(0))
    })
    .await;
    // The board never becomes routable (its frames are refused): the command goes nowhere,
    // and the answer says so.
    let reply = query(&rig.session, "salvage/command/start?depth=3").await;
    assert_eq!(reply["outcome"], "not_written", "{reply}");
    assert_eq!(reply["reason"], "no link has seen the board yet", "{reply}");
    gw.stop().await;
    drop(board);
}

/// A Zenoh peer with a fixed id connecting to `tcp/127.0.0.1:port`, no scouting.
async fn peer_with_id(zid: &str, port: u16) -> zenoh::Session {
    let cfg = format!(
        r#"{{id: "{zid}", mode: "peer", connect: {{endpoints: ["tcp/127.0.0.1:{port}"]}},
            scouting: {{multicast: {{enabled: false}}, gossip: {{enabled: false}}}}}}"#
    );
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

/// The gateway's `[zenoh.access_control]` (passed to Zenoh as it is) lets everybody see the
/// telemetry but only the crew's peer query the command keys: a stranger's start never reaches
/// the board, the crew's is acknowledged. Zenoh ids stand for the subject here because they
/// need no certificates; on a boat the subject is a TLS certificate's common name
/// (`cert_common_names`) or a user name, which Zenoh authenticates and a zid is not.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn zenoh_access_control_lets_only_the_crew_send_commands() {
    const CREW: &str = "c4e3";
    const STRANGER: &str = "5e1f";
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("radio");
    let port = free_port();
    let board = Board::start(transport::Pty::open_linked(&link).unwrap(), None, true);
    let toml = format!(
        r#"
name = "acl"
[[input.mavlink_serial]]
name = "radio"
path = "{}"
baud = 115200
[command]
retry_ms = 200
retries = 1
[zenoh]
mode = "peer"
listen.endpoints = ["tcp/127.0.0.1:{port}"]
scouting.multicast.enabled = false
scouting.gossip.enabled = false
[zenoh.access_control]
enabled = true
default_permission = "deny"
[[zenoh.access_control.rules]]
id = "telemetry"
messages = ["put", "delete", "declare_subscriber", "reply", "declare_queryable",
            "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"]
flows = ["ingress", "egress"]
permission = "allow"
key_exprs = ["**"]
[[zenoh.access_control.rules]]
id = "commands"
messages = ["query"]
flows = ["ingress"]
permission = "allow"
key_exprs = ["salvage/command/**"]
[[zenoh.access_control.subjects]]
id = "anyone"
[[zenoh.access_control.subjects]]
id = "crew"
zids = ["{CREW}"]
[[zenoh.access_control.policies]]
rules = ["telemetry"]
subjects = ["anyone"]
[[zenoh.access_control.policies]]
rules = ["commands"]
subjects = ["crew"]
"#,
        link.display()
    );
    let gw = Gateway::start(&toml);
    // Wait for the gateway's listener before connecting.
    wait_until(20, "the gateway's Zenoh listener", || {
        std::net::TcpStream::connect(("127.0.0.1", port)).is_ok()
    })
    .await;
    let crew = peer_with_id(CREW, port).await;
    let stranger = peer_with_id(STRANGER, port).await;
    wait_alive(&crew, "acl").await;
    wait_alive(&stranger, "acl").await;
    // Both see the telemetry.
    let (hb_crew, _s1) = collect(&crew, "mavlink/1/1/HEARTBEAT");
    let (hb_stranger, _s2) = collect(&stranger, "mavlink/1/1/HEARTBEAT");
    wait_until(20, "heartbeats at both peers", || {
        hb_crew.len() > 2 && hb_stranger.len() > 2
    })
    .await;

    // The stranger's query is dropped on the gateway's ingress: no reply, nothing sent.
    let replies = stranger
        .get("salvage/command/start?depth=7")
        .timeout(Duration::from_secs(3))
        .await
        .unwrap();
    let mut answered = 0;
    while let Ok(r) = replies.recv_async().await {
        if r.result().is_ok() {
            answered += 1;
        }
    }
    assert_eq!(answered, 0, "the stranger's command was answered");
    assert!(
        board.commands().is_empty(),
        "the stranger's command reached the board"
    );

    // The crew's is sent and acknowledged.
    let reply = query(&crew, "salvage/command/start?depth=7").await;
    assert_eq!(reply["outcome"], "ack", "{reply}");
    let sent = board.commands();
    assert_eq!(
        sent.len(),
        1,
        "exactly the crew's command reached the board"
    );
    assert_eq!(sent[0].param1, 7.0);
    gw.stop().await;
    drop(board);
}

/// A salvage command as mavlink2rest JSON (the BlueOS way to send) for `mavlink/in`.
fn set_depth_json(depth: f64) -> Vec<u8> {
    serde_json::to_vec(&serde_json::json!({
        "header": {"system_id": 255, "component_id": 190, "sequence": 9},
        "message": {
            "type": "COMMAND_LONG",
            "target_system": 1, "target_component": 1,
            "command": {"type": "MAV_CMD_SALVAGE_SET_TARGET_DEPTH"},
            "confirmation": 0,
            "param1": depth, "param2": 0.0, "param3": 0.0, "param4": 0.0,
            "param5": 0.0, "param6": 0.0, "param7": 0.0
        }
    }))
    .unwrap()
}

/// `mavlink/in` is off unless enabled: a salvage command put there by anyone who can reach the
/// gateway never reaches the board (a query sent after it does, and is answered).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_command_put_on_mavlink_in_reaches_nothing_unless_mavlink_in_is_enabled() {
    let rig = Rig::new("off").await;
    let session = &rig.session;
    let board = Board::start(rig.pty(), None, false);
    let gw = rig.start(&config(&rig, "")).await;
    let _hb = rig.heard().await;
    session
        .put("mavlink/in", set_depth_json(6.5))
        .await
        .unwrap();
    // The board does not answer hold: the query ends after its retries.
    let reply = query(session, "salvage/command/hold").await;
    assert_eq!(reply["outcome"], "timeout", "{reply}");
    let kinds: Vec<_> = board.commands().iter().map(|c| c.command).collect();
    assert!(
        kinds
            .iter()
            .all(|c| *c == salvage::MavCmd::MAV_CMD_SALVAGE_HOLD),
        "something put on mavlink/in reached the board: {kinds:?}"
    );
    assert!(!kinds.is_empty(), "the hold reached the board");
    gw.stop().await;
    drop(board);
}

/// With `mavlink_in = true`, a salvage command put on `mavlink/in` is a command like a
/// queryable's: the gateway sends it as its own (its system id, its sequence, signed where the
/// board's link signs), never the sender's frame as it came; a command that is not a salvage
/// command is not routed (the path is not in `commands_from`); a put that is not a message is
/// counted and goes nowhere.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_salvage_command_on_mavlink_in_is_sent_as_the_gateways_own_command() {
    let rig = Rig::new("in").await;
    let session = &rig.session;
    let board = Board::start(rig.pty(), None, false);
    let gw = rig.start(&config(&rig, "mavlink_in = true\n")).await;
    let _hb = rig.heard().await;

    let arm = serde_json::json!({
        "header": {"system_id": 255, "component_id": 190, "sequence": 8},
        "message": {
            "type": "COMMAND_LONG",
            "target_system": 1, "target_component": 1,
            "command": {"type": "MAV_CMD_COMPONENT_ARM_DISARM"},
            "confirmation": 0,
            "param1": 1.0, "param2": 0.0, "param3": 0.0, "param4": 0.0,
            "param5": 0.0, "param6": 0.0, "param7": 0.0
        }
    });
    session
        .put("mavlink/in", serde_json::to_vec(&arm).unwrap())
        .await
        .unwrap();
    session
        .put("mavlink/in", set_depth_json(4.5))
        .await
        .unwrap();
    session.put("mavlink/in", "not a message").await.unwrap();
    wait_until(20, "the command at the board", || {
        !board.commands().is_empty()
    })
    .await;
    let c = board.commands()[0].clone();
    assert_eq!(c.command, salvage::MavCmd::MAV_CMD_SALVAGE_SET_TARGET_DEPTH);
    assert_eq!(c.param1, 4.5);
    let frames = board.got.lock().unwrap().clone();
    let (f, _) = frames
        .iter()
        .find(|(f, _)| f.as_frame().msgid() == 76)
        .expect("the frame");
    let h = f.as_frame().header();
    assert_eq!((h.sysid, h.compid), (245, 190), "the gateway's own header");
    wait_until(20, "the bad put and the denied command counted", || {
        rig.last_status().is_some_and(|s| {
            let l = &s["links"]["zenoh_mavlink_in"];
            l["malformed"].as_u64() >= Some(1) && l["commands_denied"].as_u64() >= Some(1)
        })
    })
    .await;
    assert!(
        board
            .commands()
            .iter()
            .all(|c| c.command != salvage::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        "the ARM command reached the board"
    );
    gw.stop().await;
    drop(board);
}

/// The radio drops out while a command is on its way: the querier is told it was not written,
/// and when the radio returns the board never receives that stale command (the crew may have
/// decided otherwise in the meantime; sending it again is a new command).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_command_held_up_by_a_radio_outage_is_never_written_when_the_radio_returns() {
    let rig = Rig::new("outage").await;
    let first = Board::start(rig.pty(), None, true);
    let gw = rig.start(&config(&rig, "")).await;
    let (hb, _s) = rig.heard().await;

    // The radio goes: its pty closes and its path leads nowhere.
    first.unplug().await;
    assert!(!rig.link.exists(), "the closed pty took its path with it");
    let reply = query(&rig.session, "salvage/command/start?depth=4").await;
    assert_eq!(reply["outcome"], "not_written", "{reply}");
    assert_eq!(reply["attempts"], 2, "{reply}");

    // The radio returns on the same path; the gateway reopens it and reads the board again.
    let second = Board::start(rig.pty(), None, true);
    let before = hb.len();
    wait_until(30, "the board heard again after the outage", || {
        hb.len() > before + 20
    })
    .await;
    wait_until(20, "the dropped attempts counted on the radio", || {
        rig.last_status()
            .is_some_and(|s| s["links"]["radio"]["commands_unwritten"].as_u64() == Some(2))
    })
    .await;
    assert!(
        second.commands().is_empty(),
        "a command answered as not written reached the board after the outage: {:?}",
        second.commands()
    );
    gw.stop().await;
    drop(second);
}

/// A board that sends but reads nothing (its port's flow control stuck): what the gateway has
/// for it piles up. The hub must neither wait for it nor stop: the command is answered, and a
/// ground station's frames are still routed to another link.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_board_link_that_takes_nothing_stops_neither_the_hub_nor_another_link() {
    const FLOOD: usize = 20_000;
    const MARK: u32 = 42;
    let rig = Rig::new("deaf").await;
    let session = &rig.session;
    let pty = rig.pty();
    // The deaf board: heartbeats out, nothing read.
    let board = tokio::spawn(async move {
        let (_rd, mut wr) = tokio::io::split(pty);
        let mut tick = tokio::time::interval(Duration::from_millis(50));
        for seq in 0u8.. {
            tick.tick().await;
            let _ = wr.write_all(heartbeat(seq, 1, 1, 0).as_bytes()).await;
        }
    });
    // A monitor on a UDP endpoint counts the ground station's marked heartbeats it is sent.
    let monitor = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let monitor_addr = monitor.local_addr().unwrap();
    let marks = Arc::new(Mutex::new(0usize));
    let m = marks.clone();
    let watcher = tokio::spawn(async move {
        let mut buf = vec![0u8; 65536];
        while let Ok(n) = monitor.recv(&mut buf).await {
            if let Ok(f) = protocols::mavlink::FrameRef::parse(&buf[..n])
                && let Ok(salvage::MavMessage::HEARTBEAT(h)) = dialect::decode_salvage(f)
                && h.custom_mode == MARK
            {
                *m.lock().unwrap() += 1;
            }
        }
    });
    let gcs_port = free_port();
    let extra = format!(
        "[[output.mavlink_forward]]\nname = \"qgc\"\ntcp_listen = \"127.0.0.1:{gcs_port}\"\n\
         [[output.mavlink_forward]]\nname = \"monitor\"\nudp = \"{monitor_addr}\"\n"
    );
    let gw = rig.start(&config(&rig, &extra)).await;
    let _hb = rig.heard().await;

    // The ground station's heartbeats are broadcast: the router has them for the board too.
    let mut gcs = tokio::net::TcpStream::connect(("127.0.0.1", gcs_port))
        .await
        .unwrap();
    let gcs_frame = |seq: usize, custom_mode: u32| {
        dialect::encode(
            Version::V2,
            Header {
                seq: seq as u8,
                sysid: 255,
                compid: 190,
            },
            &salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
                custom_mode,
                ..Default::default()
            }),
        )
        .unwrap()
    };
    let flood: Vec<u8> = (0..FLOOD)
        .flat_map(|i| gcs_frame(i, 0).as_bytes().to_vec())
        .collect();
    gcs.write_all(&flood).await.unwrap();
    wait_until(
        60,
        "the board's full queue dropping its oldest frames",
        || {
            rig.last_status()
                .is_some_and(|s| s["links"]["radio"]["forward_dropped"].as_u64() > Some(0))
        },
    )
    .await;

    let reply = query(session, "salvage/command/start?depth=4").await;
    assert_eq!(reply["outcome"], "not_written", "{reply}");
    // After the command, the ground station's traffic still goes through the hub.
    for i in 0..200 {
        gcs.write_all(gcs_frame(i, MARK).as_bytes()).await.unwrap();
        if *marks.lock().unwrap() >= 10 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(
        *marks.lock().unwrap() >= 10,
        "the hub stopped routing after the command to a link that takes nothing"
    );
    gw.stop().await;
    board.abort();
    watcher.abort();
}

/// A frame in the board's name put on `mavlink/in` (a spoofer forging the board's telemetry
/// through Zenoh) is refused like on any link that is not the board's: counted, and recorded on
/// `/mavlink/refused` with the link and the reason, never published or routed.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_boards_name_forged_on_mavlink_in_is_refused_and_recorded_as_such() {
    let rig = Rig::new("forged").await;
    let logs = rig.dir.path().join("logs");
    let board = Board::start(rig.pty(), None, false);
    let extra = format!(
        "mavlink_in = true\n[output.mcap]\ndir = \"{}\"\nflush_ms = 100\n",
        logs.display()
    );
    let gw = rig.start(&config(&rig, &extra)).await;
    // The board's own heartbeat, as mavlink2rest JSON (the gateway's encoder, so the shape is
    // what a BlueOS client would put).
    let hb = heartbeat(3, 1, 1, 0);
    let mut forged = Vec::new();
    gateway::mavjson::write_json(
        hb.as_frame(),
        &gateway::mavjson::decode(hb.as_frame()).unwrap(),
        &mut forged,
    );
    rig.session.put("mavlink/in", forged).await.unwrap();
    wait_until(20, "the forged frame refused", || {
        rig.last_status().is_some_and(|s| {
            s["links"]["zenoh_mavlink_in"]["refused_not_board"].as_u64() == Some(1)
        })
    })
    .await;
    gw.stop().await;
    drop(board);
    let refused: Vec<serde_json::Value> = logged(&logs, "/mavlink/refused")
        .iter()
        .map(|d| serde_json::from_slice(d).unwrap())
        .collect();
    assert_eq!(refused.len(), 1, "{refused:?}");
    assert_eq!(refused[0]["link"], "zenoh_mavlink_in", "{}", refused[0]);
    assert_eq!(refused[0]["sysid"], 1, "{}", refused[0]);
}
