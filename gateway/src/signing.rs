//! MAVLink 2 signing policy per link, on top of `protocols`' [`Signer`] and [`Verifier`], sans-IO
//! (the time is an argument: UNIX microseconds).
//!
//! * A link configured as signed ([`SigningConfig`]: a key, a link id) refuses unsigned frames,
//!   frames with a bad signature and replayed ones, and counts each reason ([`SigningCounts`]);
//!   [`LinkSigning::incoming`] says whether a frame is admitted and whether it was
//!   *authenticated* (its signature checked with the key). A few message ids may be let in
//!   unsigned (`accept_unsigned_msg_ids`, e.g. `RADIO_STATUS` 109 that a SiK radio injects);
//!   they are not authenticated.
//! * The gateway's own frames (its commands) go out signed on a signed link:
//!   [`LinkSigning::own`].
//! * Frames forwarded from a peer ([`LinkSigning::forward`]) keep their bytes: a signed frame
//!   keeps its signature, an unsigned one stays unsigned. **The gateway never signs on behalf
//!   of a peer**: MAVProxy signs unsigned frames arriving on its other links before sending them
//!   to the signed autopilot link, so anyone who can reach those links gets the key's authority
//!   (MAVProxy issue #1683); here a frame that was not authenticated on its way in is written to
//!   a signed link unsigned, as received (`unauthenticated = "forward"`, the default: the far
//!   end, which holds the key, refuses or takes it by its own policy, as a transparent router
//!   should), or not at all (`unauthenticated = "drop"`, counted). Either way it never carries a
//!   signature made with the gateway's key.
//! * A link without signing admits everything; nothing arriving on it is authenticated (the
//!   gateway has no key to check a signature with), so its frames are never signed for it.
//!
//! ```
//! use gateway::signing::{Admit, LinkSigning, SigningConfig};
//!
//! let cfg: SigningConfig = toml::from_str(&format!("key_hex = \"{}\"\nlink_id = 3", "11".repeat(32))).unwrap();
//! let mut board = LinkSigning::signed(cfg.key().unwrap(), &cfg);
//! let mut qgc = LinkSigning::unsigned();
//! # use protocols::mavlink::{dialect::{self, common}, Header, Version};
//! # let hb = common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA::default());
//! # let from_qgc = dialect::encode(Version::V2, Header { seq: 0, sysid: 255, compid: 190 }, &hb).unwrap();
//! let now_us = 1_765_000_000_000_000;
//! // An unsigned frame from QGroundControl: admitted there, not authenticated ...
//! assert_eq!(qgc.incoming(from_qgc.as_frame(), now_us), Admit::Accepted { authenticated: false });
//! // ... and written to the board's signed link as it came: unsigned.
//! let out = board.forward(from_qgc.as_frame(), false).unwrap();
//! assert!(!out.is_signed());
//! // The board's link refuses it the other way round.
//! assert!(matches!(board.incoming(from_qgc.as_frame(), now_us), Admit::Refused(_)));
//! ```

use protocols::mavlink::signing::SignError;
use protocols::mavlink::{FrameRef, RawFrame, Signer, SigningKey, Timestamp, Verdict, Verifier};
use serde::Deserialize;
use std::path::PathBuf;
use thiserror::Error;

/// What to do with a frame that was not authenticated on its way in, when it is to be written
/// to a signed link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Unauthenticated {
    /// Write it as received (unsigned frames stay unsigned).
    #[default]
    Forward,
    /// Do not write it (counted).
    Drop,
}

/// The `signing` table of a link.
///
/// ```toml
/// key_file = "/etc/salvage/board.key"   # 32 raw bytes, or 64 hex digits; mode 0600 or stricter
/// # key_env = "SALVAGE_BOARD_KEY"       # or: 64 hex digits in this environment variable
/// # key_hex = "00112233..."             # or inline (tests; redacted in every recorded copy)
/// link_id = 1
/// require = true                 # refuse unsigned frames (false: admit them, unauthenticated)
/// accept_unsigned_msg_ids = [109]  # RADIO_STATUS from a SiK radio
/// unauthenticated = "forward"    # or "drop"
/// ```
///
/// Its `Debug` shows where the key comes from, never the key.
#[derive(Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigningConfig {
    /// The key, 64 hex digits, in the file itself (the recorded copy of the configuration
    /// has it redacted); prefer `key_file` or `key_env`.
    #[serde(default)]
    pub key_hex: Option<String>,
    /// A file holding the key: 32 raw bytes, or 64 hex digits (surrounding whitespace ignored).
    /// Refused when group or others may read it.
    #[serde(default)]
    pub key_file: Option<PathBuf>,
    /// An environment variable holding the key as 64 hex digits.
    #[serde(default)]
    pub key_env: Option<String>,
    /// The link id the gateway signs its frames with.
    #[serde(default)]
    pub link_id: u8,
    /// Refuse unsigned frames (default true).
    #[serde(default = "yes")]
    pub require: bool,
    /// Message ids admitted unsigned even when `require` is on.
    #[serde(default)]
    pub accept_unsigned_msg_ids: Vec<u32>,
    /// Frames from peers not authenticated on their way in.
    #[serde(default)]
    pub unauthenticated: Unauthenticated,
}

impl std::fmt::Debug for SigningConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SigningConfig")
            .field("key_hex", &self.key_hex.as_ref().map(|_| "<redacted>"))
            .field("key_file", &self.key_file)
            .field("key_env", &self.key_env)
            .field("link_id", &self.link_id)
            .field("require", &self.require)
            .field("accept_unsigned_msg_ids", &self.accept_unsigned_msg_ids)
            .field("unauthenticated", &self.unauthenticated)
            .finish()
    }
}

fn yes() -> bool {
    true
}

/// A signing configuration that cannot be used; the message names the key.
#[derive(Debug, Error)]
pub enum SigningError {
    /// Not exactly one of `key_hex`, `key_file` and `key_env`.
    #[error("signing: give exactly one of key_file, key_env and key_hex")]
    KeySource,
    /// The key text is not 64 hex digits.
    #[error("signing.{key}: {reason}")]
    BadKey {
        /// `key_hex`, `key_file` or `key_env`.
        key: &'static str,
        /// Why.
        reason: String,
    },
    /// The key file cannot be read.
    #[error("signing.key_file {path}: {source}")]
    File {
        /// The path.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The key file may be read by others than its owner.
    #[error(
        "signing.key_file {path}: readable by group or others (mode {mode:04o}); \
         `chmod 600 {path}` and keep it owned by the gateway's user"
    )]
    Permissions {
        /// The path.
        path: String,
        /// Its permission bits.
        mode: u32,
    },
    /// The environment variable is not set.
    #[error("signing.key_env: environment variable {name} is not set (or not UTF-8)")]
    Env {
        /// Its name.
        name: String,
    },
}

fn parse_hex(key: &'static str, text: &str) -> Result<SigningKey, SigningError> {
    let mut out = [0u8; 32];
    // The error never quotes the text: it may be most of a key.
    hex::decode_to_slice(text.trim(), &mut out).map_err(|_| SigningError::BadKey {
        key,
        reason: format!(
            "expected 64 hex digits (32 bytes), got {} characters",
            text.trim().len()
        ),
    })?;
    Ok(SigningKey(out))
}

impl SigningConfig {
    /// The key, from `key_hex`, by reading `key_file` (refused when group or others may read
    /// it) or from the environment variable `key_env`.
    pub fn key(&self) -> Result<SigningKey, SigningError> {
        match (&self.key_hex, &self.key_file, &self.key_env) {
            (Some(h), None, None) => parse_hex("key_hex", h),
            (None, Some(p), None) => {
                use std::os::unix::fs::PermissionsExt;
                let path = p.display().to_string();
                let meta = std::fs::metadata(p).map_err(|source| SigningError::File {
                    path: path.clone(),
                    source,
                })?;
                let mode = meta.permissions().mode() & 0o7777;
                if mode & 0o077 != 0 {
                    return Err(SigningError::Permissions { path, mode });
                }
                let bytes = std::fs::read(p).map_err(|source| SigningError::File {
                    path: path.clone(),
                    source,
                })?;
                if let Ok(raw) = <[u8; 32]>::try_from(bytes.as_slice()) {
                    return Ok(SigningKey(raw));
                }
                let text = std::str::from_utf8(&bytes).map_err(|_| SigningError::BadKey {
                    key: "key_file",
                    reason: format!("{} bytes: neither 32 raw bytes nor hex text", bytes.len()),
                })?;
                parse_hex("key_file", text)
            }
            (None, None, Some(name)) => {
                let text =
                    std::env::var(name).map_err(|_| SigningError::Env { name: name.clone() })?;
                parse_hex("key_env", &text)
            }
            _ => Err(SigningError::KeySource),
        }
    }
}

/// Why a signed link refused a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// No signature.
    Unsigned,
    /// The signature does not match the key.
    BadSignature,
    /// A good signature with an old timestamp.
    Replayed,
}

/// What [`LinkSigning::incoming`] decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// Route it; `authenticated` if its signature was checked with the link's key.
    Accepted {
        /// Signed with the key, timestamp fresh.
        authenticated: bool,
    },
    /// Count it and skip it.
    Refused(Refusal),
}

/// Counts of one link's signing: the incoming half kept by the link's gate (`trust`), the
/// outgoing half by the hub.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, schemars::JsonSchema)]
pub struct SigningCounts {
    /// Frames admitted with a good signature.
    pub authenticated: u64,
    /// Unsigned frames admitted (`require = false`, or an id in `accept_unsigned_msg_ids`, or
    /// a link without signing).
    pub unsigned_admitted: u64,
    /// Unsigned frames refused.
    pub refused_unsigned: u64,
    /// Frames refused for a bad signature.
    pub refused_bad_signature: u64,
    /// Frames refused as replays.
    pub refused_replayed: u64,
    /// The gateway's own frames signed for the link.
    pub signed_out: u64,
    /// Unauthenticated frames written to the link as received.
    pub unauthenticated_forwarded: u64,
    /// Unauthenticated frames not written (`unauthenticated = "drop"`).
    pub unauthenticated_dropped: u64,
}

impl SigningCounts {
    /// Takes the incoming half (admitted, refused) from `o`.
    pub fn set_incoming(&mut self, o: &SigningCounts) {
        self.authenticated = o.authenticated;
        self.unsigned_admitted = o.unsigned_admitted;
        self.refused_unsigned = o.refused_unsigned;
        self.refused_bad_signature = o.refused_bad_signature;
        self.refused_replayed = o.refused_replayed;
    }

    /// Takes the outgoing half (signed out, unauthenticated forwarded or dropped) from `o`.
    pub fn set_outgoing(&mut self, o: &SigningCounts) {
        self.signed_out = o.signed_out;
        self.unauthenticated_forwarded = o.unauthenticated_forwarded;
        self.unauthenticated_dropped = o.unauthenticated_dropped;
    }
}

struct Keyed {
    verifier: Verifier,
    signer: Signer,
    require: bool,
    accept_unsigned: Vec<u32>,
    unauthenticated: Unauthenticated,
}

/// The signing state of one link. See the [module docs](self). Its `Debug` shows whether
/// the link has a key and its counts, never the key.
pub struct LinkSigning {
    keyed: Option<Keyed>,
    counts: SigningCounts,
}

impl std::fmt::Debug for LinkSigning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LinkSigning")
            .field("signed", &self.keyed.is_some())
            .field("counts", &self.counts)
            .finish()
    }
}

impl LinkSigning {
    /// A link without signing.
    pub fn unsigned() -> LinkSigning {
        LinkSigning {
            keyed: None,
            counts: SigningCounts::default(),
        }
    }

    /// A signed link with `key` (from [`SigningConfig::key`]) and the policy of `cfg`.
    pub fn signed(key: SigningKey, cfg: &SigningConfig) -> LinkSigning {
        LinkSigning {
            keyed: Some(Keyed {
                verifier: Verifier::new(key.clone()),
                signer: Signer::new(key, cfg.link_id),
                require: cfg.require,
                accept_unsigned: cfg.accept_unsigned_msg_ids.clone(),
                unauthenticated: cfg.unauthenticated,
            }),
            counts: SigningCounts::default(),
        }
    }

    /// Whether the link has a key.
    pub fn is_signed(&self) -> bool {
        self.keyed.is_some()
    }

    /// Counts so far.
    pub fn counts(&self) -> SigningCounts {
        self.counts
    }

    /// Checks a frame received on the link at `now_us` (UNIX microseconds: new streams more than
    /// a minute older are replays).
    pub fn incoming(&mut self, frame: FrameRef<'_>, now_us: u64) -> Admit {
        let c = &mut self.counts;
        let Some(k) = &mut self.keyed else {
            c.unsigned_admitted += 1;
            return Admit::Accepted {
                authenticated: false,
            };
        };
        k.verifier.observe_time(Timestamp::from_unix_micros(now_us));
        match k.verifier.verify(frame) {
            Verdict::Accepted => {
                c.authenticated += 1;
                Admit::Accepted {
                    authenticated: true,
                }
            }
            Verdict::Unsigned if !k.require || k.accept_unsigned.contains(&frame.msgid()) => {
                c.unsigned_admitted += 1;
                Admit::Accepted {
                    authenticated: false,
                }
            }
            Verdict::Unsigned => {
                c.refused_unsigned += 1;
                Admit::Refused(Refusal::Unsigned)
            }
            Verdict::BadSignature => {
                c.refused_bad_signature += 1;
                Admit::Refused(Refusal::BadSignature)
            }
            Verdict::Replayed => {
                c.refused_replayed += 1;
                Admit::Refused(Refusal::Replayed)
            }
        }
    }

    /// One of the gateway's own frames (an unsigned MAVLink 2 frame it built: a command) as it
    /// goes out on the link: signed at `now_us` if the link has a key, else as it is.
    pub fn own(&mut self, frame: RawFrame, now_us: u64) -> Result<RawFrame, SignError> {
        let Some(k) = &mut self.keyed else {
            return Ok(frame);
        };
        let signed = k
            .signer
            .sign(frame.as_frame(), Timestamp::from_unix_micros(now_us))?;
        self.counts.signed_out += 1;
        Ok(signed)
    }

    /// A frame from a peer (received on another link; `authenticated` as that link's
    /// [`LinkSigning::incoming`] said) as it goes out on this link: the same bytes, or `None`
    /// when this link is signed, the frame was not authenticated and the policy is `drop`.
    /// Never signed here.
    pub fn forward<'a>(
        &mut self,
        frame: FrameRef<'a>,
        authenticated: bool,
    ) -> Option<FrameRef<'a>> {
        let Some(k) = &self.keyed else {
            return Some(frame);
        };
        if authenticated {
            return Some(frame);
        }
        match k.unauthenticated {
            Unauthenticated::Forward => {
                self.counts.unauthenticated_forwarded += 1;
                Some(frame)
            }
            Unauthenticated::Drop => {
                self.counts.unauthenticated_dropped += 1;
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::mavlink::dialect::{self, common};
    use protocols::mavlink::signing::SignatureBlock;
    use protocols::mavlink::{Header, Version};

    const NOW: u64 = 1_765_000_000_000_000; // 2025-12-06, UNIX us
    const KEY: [u8; 32] = [0x42; 32];

    fn hdr(seq: u8, sysid: u8, compid: u8) -> Header {
        Header { seq, sysid, compid }
    }

    fn heartbeat(seq: u8, sysid: u8) -> RawFrame {
        let m = common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA::default());
        dialect::encode(Version::V2, hdr(seq, sysid, 1), &m).unwrap()
    }

    fn cfg(extra: &str) -> SigningConfig {
        toml::from_str(&format!(
            "key_hex = \"{}\"\nlink_id = 7\n{extra}",
            hex::encode(KEY)
        ))
        .unwrap()
    }

    fn board_signer() -> Signer {
        Signer::new(SigningKey(KEY), 1)
    }

    #[test]
    fn signed_link_refuses_and_counts_by_reason() {
        let mut link = LinkSigning::signed(SigningKey(KEY), &cfg(""));
        let mut board = board_signer();
        let mut wrong = Signer::new(SigningKey([7; 32]), 1);
        let good1 = board
            .sign(heartbeat(0, 1).as_frame(), Timestamp::from_unix_micros(NOW))
            .unwrap();
        let good2 = board
            .sign(
                heartbeat(1, 1).as_frame(),
                Timestamp::from_unix_micros(NOW + 10),
            )
            .unwrap();
        let bad = wrong
            .sign(
                heartbeat(2, 1).as_frame(),
                Timestamp::from_unix_micros(NOW + 20),
            )
            .unwrap();
        let mut altered = good2.as_bytes().to_vec();
        altered[12] ^= 0xFF; // a payload byte: the signature no longer matches
        // (frame, expected)
        let cases: Vec<(Vec<u8>, Admit)> = vec![
            (
                good1.as_bytes().to_vec(),
                Admit::Accepted {
                    authenticated: true,
                },
            ),
            (
                heartbeat(3, 1).as_bytes().to_vec(),
                Admit::Refused(Refusal::Unsigned),
            ),
            (
                bad.as_bytes().to_vec(),
                Admit::Refused(Refusal::BadSignature),
            ),
            (altered, Admit::Refused(Refusal::BadSignature)),
            (
                good2.as_bytes().to_vec(),
                Admit::Accepted {
                    authenticated: true,
                },
            ),
            (good1.as_bytes().to_vec(), Admit::Refused(Refusal::Replayed)),
        ];
        for (i, (bytes, want)) in cases.iter().enumerate() {
            let f = FrameRef::parse_unchecked(bytes).unwrap();
            assert_eq!(link.incoming(f, NOW), *want, "case {i}");
        }
        let c = link.counts();
        assert_eq!(
            (
                c.authenticated,
                c.refused_unsigned,
                c.refused_bad_signature,
                c.refused_replayed
            ),
            (2, 1, 2, 1)
        );
    }

    #[test]
    fn exceptions_and_permissive_links_admit_unsigned_unauthenticated() {
        let mut link =
            LinkSigning::signed(SigningKey(KEY), &cfg("accept_unsigned_msg_ids = [109]"));
        let radio = RawFrame::build(
            Version::V2,
            hdr(0, 51, 68),
            109,
            &[1, 2, 3, 4, 5, 6, 7, 8, 9],
            185,
        )
        .unwrap();
        assert_eq!(
            link.incoming(radio.as_frame(), NOW),
            Admit::Accepted {
                authenticated: false
            }
        );
        assert_eq!(
            link.incoming(heartbeat(0, 1).as_frame(), NOW),
            Admit::Refused(Refusal::Unsigned)
        );
        let mut lax = LinkSigning::signed(SigningKey(KEY), &cfg("require = false"));
        assert_eq!(
            lax.incoming(heartbeat(0, 1).as_frame(), NOW),
            Admit::Accepted {
                authenticated: false
            }
        );
        // Permissive about unsigned frames, not about forged ones.
        let forged = Signer::new(SigningKey([9; 32]), 0)
            .sign(heartbeat(1, 1).as_frame(), Timestamp::from_unix_micros(NOW))
            .unwrap();
        assert_eq!(
            lax.incoming(forged.as_frame(), NOW),
            Admit::Refused(Refusal::BadSignature)
        );
        // A link without a key authenticates nothing, even a signed frame.
        let mut plain = LinkSigning::unsigned();
        assert_eq!(
            plain.incoming(forged.as_frame(), NOW),
            Admit::Accepted {
                authenticated: false
            }
        );
    }

    #[test]
    fn own_frames_are_signed_with_the_key_and_link_id() {
        let mut link = LinkSigning::signed(SigningKey(KEY), &cfg(""));
        let out1 = link.own(heartbeat(0, 245), NOW).unwrap();
        let out2 = link.own(heartbeat(1, 245), NOW).unwrap(); // same time: timestamp still grows
        let b1 = SignatureBlock::of(out1.as_frame()).unwrap();
        let b2 = SignatureBlock::of(out2.as_frame()).unwrap();
        assert_eq!(
            (b1.link_id, b1.timestamp),
            (7, Timestamp::from_unix_micros(NOW))
        );
        assert!(b2.timestamp > b1.timestamp);
        // The board (an independent verifier with the same key) accepts both.
        let mut v = Verifier::new(SigningKey(KEY));
        assert_eq!(v.verify(out1.as_frame()), Verdict::Accepted);
        assert_eq!(v.verify(out2.as_frame()), Verdict::Accepted);
        assert!(
            RawFrame::parse(out1.as_bytes()).is_ok(),
            "checksum fixed for the signed flag"
        );
        assert_eq!(link.counts().signed_out, 2);
        // On a link without signing they go as built.
        let mut plain = LinkSigning::unsigned();
        assert_eq!(
            plain.own(heartbeat(0, 245), NOW).unwrap(),
            heartbeat(0, 245)
        );
    }

    #[test]
    fn never_signs_for_a_peer_mavproxy_1683() {
        // A peer on an unsigned link (QGC, or anyone who reaches the UDP port) sends an ARM
        // command toward the signed board link.
        let arm = common::MavMessage::COMMAND_LONG(common::COMMAND_LONG_DATA {
            command: common::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        let from_peer = dialect::encode(Version::V2, hdr(0, 255, 190), &arm).unwrap();
        let mut udp = LinkSigning::unsigned();
        let Admit::Accepted { authenticated } = udp.incoming(from_peer.as_frame(), NOW) else {
            panic!("an unsigned link admits it")
        };
        assert!(!authenticated);
        let mut board_verifier = Verifier::new(SigningKey(KEY));

        // Default policy: forwarded as received, unsigned; the board refuses it.
        let mut fwd = LinkSigning::signed(SigningKey(KEY), &cfg(""));
        let out = fwd.forward(from_peer.as_frame(), authenticated).unwrap();
        assert_eq!(out.as_bytes(), from_peer.as_bytes());
        assert_eq!(board_verifier.verify(out), Verdict::Unsigned);
        assert_eq!(fwd.counts().unauthenticated_forwarded, 1);
        assert_eq!(fwd.counts().signed_out, 0);

        // `drop`: not written at all.
        let mut drop = LinkSigning::signed(SigningKey(KEY), &cfg("unauthenticated = \"drop\""));
        assert!(drop.forward(from_peer.as_frame(), false).is_none());
        assert_eq!(drop.counts().unauthenticated_dropped, 1);

        // A frame a peer signed itself (but with a key this gateway does not check on that
        // link) passes with its own signature untouched: the board judges it.
        let peer_signed = Signer::new(SigningKey([3; 32]), 5)
            .sign(from_peer.as_frame(), Timestamp::from_unix_micros(NOW))
            .unwrap();
        let out = fwd.forward(peer_signed.as_frame(), false).unwrap();
        assert_eq!(out.as_bytes(), peer_signed.as_bytes());
        assert_eq!(board_verifier.verify(out), Verdict::BadSignature);

        // An authenticated frame (from another signed link) goes through unchanged.
        let authentic = board_signer()
            .sign(heartbeat(0, 2).as_frame(), Timestamp::from_unix_micros(NOW))
            .unwrap();
        assert_eq!(
            drop.forward(authentic.as_frame(), true).unwrap().as_bytes(),
            authentic.as_bytes()
        );
    }

    #[test]
    fn keys_from_hex_file_or_environment_with_errors_naming_the_key() {
        use std::os::unix::fs::PermissionsExt;
        assert_eq!(cfg("").key().unwrap(), SigningKey(KEY));
        let dir = tempfile::tempdir().unwrap();
        let raw = dir.path().join("raw.key");
        std::fs::write(&raw, KEY).unwrap();
        let hexf = dir.path().join("hex.key");
        std::fs::write(&hexf, format!("{}\n", hex::encode(KEY))).unwrap();
        for p in [&raw, &hexf] {
            std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o600)).unwrap();
            let c = SigningConfig {
                key_file: Some(p.clone()),
                ..SigningConfig::default()
            };
            assert_eq!(c.key().unwrap(), SigningKey(KEY), "{}", p.display());
        }
        // The variable's name is unique to this test: nothing else in the process reads it.
        let var = format!("GW_SIGNING_TEST_KEY_{}", std::process::id());
        // SAFETY: no other thread of this test binary reads or writes this variable.
        unsafe { std::env::set_var(&var, hex::encode(KEY)) };
        let env = SigningConfig {
            key_env: Some(var.clone()),
            ..SigningConfig::default()
        };
        assert_eq!(env.key().unwrap(), SigningKey(KEY));
        // SAFETY: as above.
        unsafe { std::env::remove_var(&var) };
        let e = env.key().unwrap_err().to_string();
        assert!(e.starts_with("signing.key_env") && e.contains(&var), "{e}");
        let short = SigningConfig {
            key_hex: Some("abcd".into()),
            ..SigningConfig::default()
        };
        let e = short.key().unwrap_err().to_string();
        assert!(
            e.starts_with("signing.key_hex: expected 64 hex digits"),
            "{e}"
        );
        assert!(!e.contains("abcd"), "the error quotes the key: {e}");
        let missing = SigningConfig {
            key_file: Some(dir.path().join("nope")),
            ..SigningConfig::default()
        };
        assert!(
            missing
                .key()
                .unwrap_err()
                .to_string()
                .starts_with("signing.key_file")
        );
        assert!(matches!(
            SigningConfig::default().key(),
            Err(SigningError::KeySource)
        ));
        let two = SigningConfig {
            key_hex: Some(hex::encode(KEY)),
            key_env: Some(var),
            ..SigningConfig::default()
        };
        assert!(matches!(two.key(), Err(SigningError::KeySource)));
        assert!(toml::from_str::<SigningConfig>("key = \"00\"").is_err());
        assert!(toml::from_str::<SigningConfig>("unauthenticated = \"resign\"").is_err());
    }

    #[test]
    fn a_key_file_others_may_read_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("board.key");
        std::fs::write(&p, hex::encode(KEY)).unwrap();
        for mode in [0o644, 0o640, 0o604, 0o660] {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
            let c = SigningConfig {
                key_file: Some(p.clone()),
                ..SigningConfig::default()
            };
            let e = c.key().unwrap_err();
            assert!(
                matches!(e, SigningError::Permissions { mode: m, .. } if m == mode),
                "{mode:o}: {e}"
            );
            assert!(e.to_string().starts_with("signing.key_file"), "{e}");
        }
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o400)).unwrap();
        let c = SigningConfig {
            key_file: Some(p.clone()),
            ..SigningConfig::default()
        };
        assert_eq!(c.key().unwrap(), SigningKey(KEY));
    }

    #[test]
    fn debug_output_never_shows_the_key() {
        let c = cfg("");
        let key_text = hex::encode(KEY);
        let shown = format!("{c:?} {:?}", LinkSigning::signed(SigningKey(KEY), &c));
        assert!(!shown.contains(&key_text), "{shown}");
        assert!(!shown.contains("66, 66, 66"), "{shown}"); // the bytes, as Debug writes them
        assert!(shown.contains("<redacted>"), "{shown}");
    }
}
