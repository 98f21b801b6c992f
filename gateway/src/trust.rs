//! Which received frames the gateway believes, sans-IO (the time is an argument).
//!
//! Every MAVLink link that gives frames to the hub (the board's serial port, UDP and TCP inputs,
//! forwarding endpoints, Zenoh `mavlink/in`) owns a [`Gate`], and every frame it receives goes
//! through [`Gate::admit`] *before* anything else sees it: before Zenoh, before the MCAP log,
//! before the router learns where its source lives, before the commander reads it.
//!
//! * The link's signing ([`LinkSigning::incoming`]): a signed link refuses unsigned, badly
//!   signed and replayed frames.
//! * The board ([`Board`]): frames whose source is the board's system id (its telemetry, its
//!   `COMMAND_ACK`s) are believed only from the link where the board lives. That link is
//!   configured (`[command] board_link`), or learned from the first frame of the board's system
//!   id on an input link (never a forwarding endpoint or `mavlink/in`) — on a signed link only
//!   from an authenticated frame. The same system id from any other link is a spoof: refused.
//! * [`Origin::board`] says a frame is the board's own word (from its link, and authenticated
//!   where that link signs): only such a frame may complete a command.
//!
//! A refused frame is counted and recorded apart (`/mavlink/refused`, with the [`Reason`]); it
//! never reaches Zenoh, the log's MAVLink channels, the router or the commander.
//!
//! ```
//! use gateway::route::{LinkFilters, Router};
//! use gateway::signing::LinkSigning;
//! use gateway::trust::{Board, Gate, Reason, Verdict};
//! # use protocols::mavlink::{dialect::{self, common}, Header, Version};
//! # let hb = common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA::default());
//! # let from_board = dialect::encode(Version::V2, Header { seq: 0, sysid: 1, compid: 1 }, &hb).unwrap();
//! let mut router = Router::new();
//! let (radio, udp) = (router.add_link("radio", LinkFilters::default()).unwrap(),
//!                     router.add_link("udp", LinkFilters::default()).unwrap());
//! let board = Board::new(1);
//! board.fix(radio);
//! let mut on_radio = Gate::new(radio, true, LinkSigning::unsigned(), board.clone());
//! let mut on_udp = Gate::new(udp, true, LinkSigning::unsigned(), board);
//! assert!(matches!(on_radio.admit(from_board.as_frame(), 0), Verdict::Accepted(o) if o.board));
//! // The same bytes from anywhere else: a spoof.
//! assert_eq!(on_udp.admit(from_board.as_frame(), 0), Verdict::Refused(Reason::NotTheBoardsLink));
//! ```

use crate::route::LinkId;

/// Messages that act on a vehicle (commands, modes, parameters, missions, manual control,
/// signing set-up, file and serial access): from a link not allowed to command
/// (`[command] commands_from`), one for the board (or every system) is not routed.
pub fn acts_on_the_vehicle(msgid: u32) -> bool {
    matches!(
        msgid,
        11          // SET_MODE
        | 23        // PARAM_SET
        | 39 | 73   // MISSION_ITEM, MISSION_ITEM_INT
        | 41        // MISSION_SET_CURRENT
        | 44 | 45   // MISSION_COUNT, MISSION_CLEAR_ALL
        | 69 | 70   // MANUAL_CONTROL, RC_CHANNELS_OVERRIDE
        | 75 | 76   // COMMAND_INT, COMMAND_LONG
        | 80        // COMMAND_CANCEL
        | 82 | 84 | 86 // SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*
        | 110       // FILE_TRANSFER_PROTOCOL
        | 126       // SERIAL_CONTROL
        | 139       // SET_ACTUATOR_CONTROL_TARGET
        | 256       // SETUP_SIGNING
        | 323 // PARAM_EXT_SET
    )
}
use crate::signing::{Admit, LinkSigning, Refusal, SigningCounts};
use protocols::mavlink::FrameRef;
use std::sync::{Arc, Mutex, OnceLock};

/// Where the board lives, shared by every link's [`Gate`].
#[derive(Debug)]
pub struct Board {
    sysid: u8,
    fixed: OnceLock<LinkId>,
    learned: Mutex<Option<LinkId>>,
}

impl Board {
    /// The board of system id `sysid`, its link not known yet.
    pub fn new(sysid: u8) -> Arc<Board> {
        Arc::new(Board {
            sysid,
            fixed: OnceLock::new(),
            learned: Mutex::new(None),
        })
    }

    /// The board lives on `link` (`[command] board_link`): nothing is learned.
    pub fn fix(&self, link: LinkId) {
        let _ = self.fixed.set(link);
    }

    /// The board's system id.
    pub fn sysid(&self) -> u8 {
        self.sysid
    }

    /// The board's link, configured or learned, if known.
    pub fn link(&self) -> Option<LinkId> {
        self.fixed
            .get()
            .copied()
            .or(*self.learned.lock().expect("board lock"))
    }

    /// A frame of the board's system id on `link`: whether it is believed as the board's word
    /// (`Ok(true)`), admitted as plain traffic (`Ok(false)`: unauthenticated on the board's
    /// signed link), or refused.
    fn judge(
        &self,
        link: LinkId,
        may_host: bool,
        link_signs: bool,
        authenticated: bool,
    ) -> Result<bool, Reason> {
        let word = authenticated || !link_signs;
        if let Some(&b) = self.fixed.get() {
            return if b == link {
                Ok(word)
            } else {
                Err(Reason::NotTheBoardsLink)
            };
        }
        let mut learned = self.learned.lock().expect("board lock");
        match *learned {
            Some(b) if b == link => Ok(word),
            Some(_) => Err(Reason::NotTheBoardsLink),
            None if !may_host => Err(Reason::NotTheBoardsLink),
            None if !word => Ok(false),
            None => {
                *learned = Some(link);
                Ok(true)
            }
        }
    }
}

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reason {
    /// The link's signing refused it.
    Signing(Refusal),
    /// It claims the board's system id on a link that is not the board's.
    NotTheBoardsLink,
}

impl Reason {
    /// A short name for logs and the refused channel.
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::Signing(Refusal::Unsigned) => "unsigned",
            Reason::Signing(Refusal::BadSignature) => "bad_signature",
            Reason::Signing(Refusal::Replayed) => "replayed",
            Reason::NotTheBoardsLink => "board_id_from_another_link",
        }
    }
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What is known of an admitted frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Origin {
    /// Its signature was checked with the link's key.
    pub authenticated: bool,
    /// It is the board's own word: the board's system id, from the board's link, authenticated
    /// where that link signs.
    pub board: bool,
}

/// What [`Gate::admit`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Publish, log, route it.
    Accepted(Origin),
    /// Count it, record it apart, nothing else.
    Refused(Reason),
}

/// One link's admission of received frames. See the [module docs](self).
#[derive(Debug)]
pub struct Gate {
    link: LinkId,
    may_host_board: bool,
    signing: LinkSigning,
    board: Arc<Board>,
    refused: u64,
    refused_not_board: u64,
}

impl Gate {
    /// The gate of `link`, checking with `signing` (a state of its own: the hub signs the
    /// gateway's frames with another); `may_host_board` for the links the board may be learned
    /// on (the inputs).
    pub fn new(
        link: LinkId,
        may_host_board: bool,
        signing: LinkSigning,
        board: Arc<Board>,
    ) -> Gate {
        Gate {
            link,
            may_host_board,
            signing,
            board,
            refused: 0,
            refused_not_board: 0,
        }
    }

    /// A gate admitting everything (a link of no router: nothing reaches the board from it),
    /// its frames never the board's word.
    pub fn open(link: LinkId) -> Gate {
        Gate::new(link, false, LinkSigning::unsigned(), Board::new(0))
    }

    /// Judges a frame received at `now_us` (UNIX microseconds).
    pub fn admit(&mut self, frame: FrameRef<'_>, now_us: u64) -> Verdict {
        let authenticated = match self.signing.incoming(frame, now_us) {
            Admit::Accepted { authenticated } => authenticated,
            Admit::Refused(r) => {
                self.refused += 1;
                return Verdict::Refused(Reason::Signing(r));
            }
        };
        if frame.header().sysid != self.board.sysid || self.board.sysid == 0 {
            return Verdict::Accepted(Origin {
                authenticated,
                board: false,
            });
        }
        match self.board.judge(
            self.link,
            self.may_host_board,
            self.signing.is_signed(),
            authenticated,
        ) {
            Ok(board) => Verdict::Accepted(Origin {
                authenticated,
                board,
            }),
            Err(r) => {
                self.refused += 1;
                self.refused_not_board += 1;
                Verdict::Refused(r)
            }
        }
    }

    /// Whether the link signs.
    pub fn is_signed(&self) -> bool {
        self.signing.is_signed()
    }

    /// The incoming half of the link's signing counts.
    pub fn signing_counts(&self) -> SigningCounts {
        self.signing.counts()
    }

    /// Frames refused so far, and of those, the ones claiming the board from another link.
    pub fn refused(&self) -> (u64, u64) {
        (self.refused, self.refused_not_board)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::route::{LinkFilters, Router};
    use crate::signing::SigningConfig;
    use protocols::mavlink::dialect::{self, common};
    use protocols::mavlink::{Header, RawFrame, Signer, SigningKey, Timestamp, Version};

    const NOW: u64 = 1_765_000_000_000_000;
    const KEY: [u8; 32] = [0x42; 32];

    fn heartbeat(sysid: u8) -> RawFrame {
        let m = common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA::default());
        dialect::encode(
            Version::V2,
            Header {
                seq: 0,
                sysid,
                compid: 1,
            },
            &m,
        )
        .unwrap()
    }

    fn links() -> [LinkId; 3] {
        let mut r = Router::new();
        ["radio", "udp", "qgc"].map(|n| r.add_link(n, LinkFilters::default()).unwrap())
    }

    fn signed() -> LinkSigning {
        let cfg: SigningConfig =
            toml::from_str(&format!("key_hex = \"{}\"\nlink_id = 1", hex::encode(KEY))).unwrap();
        LinkSigning::signed(SigningKey(KEY), &cfg)
    }

    #[test]
    fn a_spoofer_on_another_link_cannot_speak_for_a_configured_board() {
        let [radio, udp, qgc] = links();
        let board = Board::new(1);
        board.fix(radio);
        let mut g_radio = Gate::new(radio, true, LinkSigning::unsigned(), board.clone());
        let mut g_udp = Gate::new(udp, true, LinkSigning::unsigned(), board.clone());
        let mut g_qgc = Gate::new(qgc, false, LinkSigning::unsigned(), board.clone());
        // The spoofer speaks first: refused, and teaches nothing.
        for g in [&mut g_udp, &mut g_qgc] {
            assert_eq!(
                g.admit(heartbeat(1).as_frame(), NOW),
                Verdict::Refused(Reason::NotTheBoardsLink)
            );
            assert_eq!(g.refused(), (1, 1));
        }
        assert!(matches!(
            g_radio.admit(heartbeat(1).as_frame(), NOW),
            Verdict::Accepted(Origin { board: true, .. })
        ));
        // Other systems pass anywhere, never as the board.
        assert_eq!(
            g_udp.admit(heartbeat(255).as_frame(), NOW),
            Verdict::Accepted(Origin::default())
        );
    }

    #[test]
    fn the_board_is_learned_on_an_input_only_and_only_once() {
        let [radio, udp, qgc] = links();
        let board = Board::new(1);
        let mut g_qgc = Gate::new(qgc, false, LinkSigning::unsigned(), board.clone());
        let mut g_radio = Gate::new(radio, true, LinkSigning::unsigned(), board.clone());
        let mut g_udp = Gate::new(udp, true, LinkSigning::unsigned(), board.clone());
        // A forwarding endpoint never hosts the board.
        assert!(matches!(
            g_qgc.admit(heartbeat(1).as_frame(), NOW),
            Verdict::Refused(_)
        ));
        assert_eq!(board.link(), None);
        assert!(matches!(
            g_radio.admit(heartbeat(1).as_frame(), NOW),
            Verdict::Accepted(Origin { board: true, .. })
        ));
        assert_eq!(board.link(), Some(radio));
        assert!(matches!(
            g_udp.admit(heartbeat(1).as_frame(), NOW),
            Verdict::Refused(Reason::NotTheBoardsLink)
        ));
    }

    #[test]
    fn on_a_signed_link_the_board_is_learned_from_authenticated_frames_only() {
        let [radio, udp, _] = links();
        let board = Board::new(1);
        let mut lax = signed();
        // `require = false`: unsigned frames are admitted, not authenticated.
        let cfg: SigningConfig = toml::from_str(&format!(
            "key_hex = \"{}\"\nrequire = false",
            hex::encode(KEY)
        ))
        .unwrap();
        lax = std::mem::replace(&mut lax, LinkSigning::signed(SigningKey(KEY), &cfg));
        drop(lax);
        let mut g_radio = Gate::new(
            radio,
            true,
            LinkSigning::signed(SigningKey(KEY), &cfg),
            board.clone(),
        );
        let mut g_udp = Gate::new(udp, true, LinkSigning::unsigned(), board.clone());
        // Unsigned on the signed link: admitted as traffic, not the board's word, not learned.
        assert_eq!(
            g_radio.admit(heartbeat(1).as_frame(), NOW),
            Verdict::Accepted(Origin::default())
        );
        assert_eq!(board.link(), None);
        let signed_hb = Signer::new(SigningKey(KEY), 1)
            .sign(heartbeat(1).as_frame(), Timestamp::from_unix_micros(NOW))
            .unwrap();
        assert_eq!(
            g_radio.admit(signed_hb.as_frame(), NOW),
            Verdict::Accepted(Origin {
                authenticated: true,
                board: true
            })
        );
        assert_eq!(board.link(), Some(radio));
        assert!(matches!(
            g_udp.admit(heartbeat(1).as_frame(), NOW),
            Verdict::Refused(Reason::NotTheBoardsLink)
        ));
        // A signing refusal is reported as such.
        let mut strict = Gate::new(radio, true, signed(), board);
        assert_eq!(
            strict.admit(heartbeat(1).as_frame(), NOW),
            Verdict::Refused(Reason::Signing(Refusal::Unsigned))
        );
    }
}
