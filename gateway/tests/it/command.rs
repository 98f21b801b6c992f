//! The command path as the run loop will wire it: the router, the per-link signing and the
//! commander together, with the board played by `protocols`' own signer and verifier (the
//! board's key) and frames checked with the scanner's table.

use gateway::command::{
    CommandConfig, CommandKind, Commander, Event, Outcome, SalvageCommand, Sequence,
    mavlink_in_frame,
};
use gateway::route::{LinkFilters, Router};
use gateway::signing::{Admit, LinkSigning, SigningConfig};
use protocols::mavlink::dialect::{self, common, salvage};
use protocols::mavlink::{
    FrameRef, Header, RawFrame, Signer, SigningKey, Timestamp, Verdict, Verifier, Version,
};

const KEY: [u8; 32] = [0x5C; 32];
const T0_US: u64 = 1_765_000_000_000_000;
const GW: (u8, u8) = (245, 190);

struct Board {
    signer: Signer,
    verifier: Verifier,
    seq: u8,
}

impl Board {
    fn frame(&mut self, m: &salvage::MavMessage, now_us: u64) -> RawFrame {
        let h = Header {
            seq: self.seq,
            sysid: 1,
            compid: 1,
        };
        self.seq = self.seq.wrapping_add(1);
        let f = dialect::encode(Version::V2, h, m).unwrap();
        self.signer
            .sign(f.as_frame(), Timestamp::from_unix_micros(now_us))
            .unwrap()
    }

    /// What the board makes of a frame written to it: its verdict and the COMMAND_LONG fields.
    fn receive(&mut self, bytes: &[u8]) -> (Verdict, Option<salvage::COMMAND_LONG_DATA>) {
        let f = FrameRef::parse(bytes).expect("a valid frame");
        let v = self.verifier.verify(f);
        let cmd = match dialect::decode_salvage(f) {
            Ok(salvage::MavMessage::COMMAND_LONG(c)) => Some(c),
            _ => None,
        };
        (v, cmd)
    }

    fn ack(&mut self, command: salvage::MavCmd, now_us: u64) -> RawFrame {
        let m = salvage::MavMessage::COMMAND_ACK(salvage::COMMAND_ACK_DATA {
            command,
            result: salvage::MavResult::MAV_RESULT_ACCEPTED,
            target_system: GW.0,
            target_component: GW.1,
            ..Default::default()
        });
        self.frame(&m, now_us)
    }
}

#[test]
fn signed_command_round_trip_through_router_and_signing() {
    let cfg: SigningConfig = toml::from_str(&format!(
        "key_hex = \"{}\"\nlink_id = 2\n",
        hex::encode(KEY)
    ))
    .unwrap();
    let mut router = Router::new();
    let board_link = router.add_link("board", LinkFilters::default()).unwrap();
    let qgc_link = router.add_link("qgc", LinkFilters::default()).unwrap();
    let zenoh_in = router
        .add_link("mavlink/in", LinkFilters::default())
        .unwrap();
    router.add_local(GW.0, GW.1);
    let mut board_signing = LinkSigning::signed(cfg.key().unwrap(), &cfg);
    let mut qgc_signing = LinkSigning::unsigned();

    let mut board = Board {
        signer: Signer::new(SigningKey(KEY), 1),
        verifier: Verifier::new(SigningKey(KEY)),
        seq: 0,
    };
    let ms = |n: u64| n * 1_000_000; // ns
    let now_us = |ns: u64| T0_US + ns / 1000;

    // The board's heartbeat: authenticated on its link, routed to QGC and mavlink/in as it is.
    let hb = board.frame(
        &salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA::default()),
        now_us(0),
    );
    assert_eq!(
        board_signing.incoming(hb.as_frame(), now_us(0)),
        Admit::Accepted {
            authenticated: true
        }
    );
    let route = router.route(board_link, hb.as_frame());
    assert_eq!(route.links, [qgc_link, zenoh_in]);
    assert_eq!(
        qgc_signing.forward(hb.as_frame(), true).unwrap().as_bytes(),
        hb.as_bytes()
    );

    // The gateway starts a lift; the first COMMAND_LONG is lost on the radio.
    let mut commander = Commander::new(
        GW.0,
        GW.1,
        CommandConfig {
            retry_ms: 1000,
            retries: 3,
            ..CommandConfig::default()
        },
    );
    let mut seq = Sequence::default();
    let cmd =
        SalvageCommand::from_query(CommandKind::Start, "", Some(br#"{"depth": 8.0}"#)).unwrap();
    let (ticket, first) = commander.submit(cmd, ms(10), &mut seq).unwrap();
    let first = board_signing.own(first, now_us(ms(10))).unwrap();
    assert!(first.as_frame().is_signed());
    let _lost = first;

    let events = commander.poll(ms(1010), &mut seq);
    let [Event::Send(_, again)] = events.as_slice() else {
        panic!("{events:?}")
    };
    let again = board_signing.own(again.clone(), now_us(ms(1010))).unwrap();
    let (verdict, c) = board.receive(again.as_bytes());
    assert_eq!(verdict, Verdict::Accepted, "signed with the board's key");
    let c = c.expect("a COMMAND_LONG");
    assert_eq!(c.command, salvage::MavCmd::MAV_CMD_SALVAGE_START);
    assert_eq!(
        (
            c.param1,
            c.target_system,
            c.target_component,
            c.confirmation
        ),
        (8.0, 1, 1, 1)
    );
    assert_eq!(again.as_frame().header().sysid, GW.0);

    // A forged unsigned ACK on the board's link is refused before anything sees it.
    let forged = dialect::encode(
        Version::V2,
        Header {
            seq: 0,
            sysid: 1,
            compid: 1,
        },
        &salvage::MavMessage::COMMAND_ACK(salvage::COMMAND_ACK_DATA {
            command: salvage::MavCmd::MAV_CMD_SALVAGE_START,
            result: salvage::MavResult::MAV_RESULT_FAILED,
            target_system: GW.0,
            target_component: GW.1,
            ..Default::default()
        }),
    )
    .unwrap();
    assert!(matches!(
        board_signing.incoming(forged.as_frame(), now_us(ms(1020))),
        Admit::Refused(_)
    ));
    assert_eq!(board_signing.counts().refused_unsigned, 1);

    // The board's real ACK: authenticated, for the gateway itself (routed nowhere), completes.
    let ack = board.ack(salvage::MavCmd::MAV_CMD_SALVAGE_START, now_us(ms(1050)));
    assert!(matches!(
        board_signing.incoming(ack.as_frame(), now_us(ms(1050))),
        Admit::Accepted {
            authenticated: true
        }
    ));
    let route = router.route(board_link, ack.as_frame());
    assert!(route.links.is_empty() && route.local);
    let done = commander.on_frame(ack.as_frame(), ms(1050));
    let Some(Event::Done(t, outcome)) = done else {
        panic!("{done:?}")
    };
    assert_eq!(t, ticket);
    assert!(matches!(outcome, Outcome::Ack { attempts: 2, .. }) && outcome.accepted());
    assert!(commander.poll(ms(10_000), &mut seq).is_empty());

    // QGC's own ARM command reaches the board unsigned, as QGC sent it: the board refuses it.
    let arm = dialect::encode(
        Version::V2,
        Header {
            seq: 0,
            sysid: 255,
            compid: 190,
        },
        &common::MavMessage::COMMAND_LONG(common::COMMAND_LONG_DATA {
            command: common::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    )
    .unwrap();
    let Admit::Accepted { authenticated } = qgc_signing.incoming(arm.as_frame(), now_us(ms(2000)))
    else {
        panic!()
    };
    let route = router.route(qgc_link, arm.as_frame());
    assert_eq!(route.links, [board_link]);
    let out = board_signing
        .forward(arm.as_frame(), authenticated)
        .unwrap();
    assert_eq!(out.as_bytes(), arm.as_bytes());
    assert_eq!(board.receive(out.as_bytes()).0, Verdict::Unsigned);

    // A HOLD put on mavlink/in (BlueOS style) goes to the board under the same rules.
    let hold = br#"{"header": {"system_id": 255, "component_id": 191, "sequence": 3},
        "message": {"type": "COMMAND_LONG", "param1": 0, "param2": 0, "param3": 0, "param4": 0,
        "param5": 0, "param6": 0, "param7": 0, "command": {"type": "MAV_CMD_SALVAGE_HOLD"},
        "target_system": 1, "target_component": 0, "confirmation": 0}}"#;
    let f = mavlink_in_frame(hold).unwrap();
    assert_eq!(router.route(zenoh_in, f.as_frame()).links, [board_link]);
    let out = board_signing.forward(f.as_frame(), false).unwrap();
    let (verdict, c) = board.receive(out.as_bytes());
    assert_eq!(
        verdict,
        Verdict::Unsigned,
        "never signed on behalf of a peer"
    );
    assert_eq!(c.unwrap().command, salvage::MavCmd::MAV_CMD_SALVAGE_HOLD);
    assert_eq!(board_signing.counts().unauthenticated_forwarded, 2);
    assert_eq!(board_signing.counts().signed_out, 2);
}

/// Every `common` message put on `mavlink/in` in the `mavlink` crate's JSON is read through the
/// `ardupilotmega` dialect (which includes `common`) into the frame `common` itself encodes:
/// `mavlink_in_frame` needs no second reading through `common`.
#[test]
fn every_common_message_on_mavlink_in_is_read_as_common_encodes_it() {
    use mavlink::Message;
    let header = Header {
        seq: 7,
        sysid: 255,
        compid: 190,
    };
    for &id in common::MavMessage::all_ids() {
        let m = common::MavMessage::default_message_from_id(id).unwrap();
        let json = serde_json::json!({
            "header": {"system_id": 255, "component_id": 190, "sequence": 7},
            "message": serde_json::to_value(&m).unwrap(),
        });
        let got = mavlink_in_frame(json.to_string().as_bytes())
            .unwrap_or_else(|e| panic!("{}: {e}", m.message_name()));
        let want = dialect::encode(Version::V2, header, &m).unwrap();
        assert_eq!(got.as_bytes(), want.as_bytes(), "{}", m.message_name());
    }
    assert!(common::MavMessage::all_ids().len() > 200);
}
