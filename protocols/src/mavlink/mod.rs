//! MAVLink 1 and 2, sans-IO: raw frames, a resynchronising stream scanner that keeps frames of
//! unknown ids, MAVLink 2 signing, `.tlog` files, and the message sets (the salvage dialect
//! generated from `protocols/mavlink/salvage.xml` at build time, plus `common` and
//! `ardupilotmega` from the `mavlink` crate).
//!
//! * [`frame`]: [`FrameRef`] (a checked view) and [`RawFrame`] (owned, inline), built and taken
//!   apart without knowing the message.
//! * [`scanner`]: [`Scanner`] finds frames in a byte stream; checks the checksum with CRC_EXTRA
//!   for known ids, keeps unknown ids, counts what it drops by kind.
//! * [`signing`]: [`Signer`] and [`Verifier`] (replay window per sysid, compid and link id).
//! * [`tlog`]: [`TlogReader`] and [`tlog::append_record`].
//! * [`dialect`]: the generated [`dialect::salvage`] module, [`dialect::decode`] and
//!   [`dialect::encode`].
//!
//! The mavlink crate's own readers drop frames of unknown ids and skip bad signatures without a
//! word; a gateway needs both, so the framing here is done by hand and the crate is used only for
//! its generated message types.
//!
//! Salvage dialect ids (free in `common`, `ardupilotmega` and what they include):
//! message [`SALVAGE_TELEMETRY_ID`], commands [`MAV_CMD_SALVAGE_START`] through
//! [`MAV_CMD_SALVAGE_ABORT`].

mod crc;
pub mod dialect;
pub mod frame;
pub mod known;
pub mod scanner;
pub mod signing;
pub mod tlog;

pub use frame::{FrameError, FrameRef, Header, RawFrame, Version};
pub use scanner::{ScanCounts, Scanner};
pub use signing::{Signer, SigningKey, Timestamp, Verdict, Verifier, VerifyCounts};
pub use tlog::{Record, TlogCounts, TlogReader};

/// Message id of `SALVAGE_TELEMETRY`.
pub const SALVAGE_TELEMETRY_ID: u32 = 53200;
/// `MAV_CMD_SALVAGE_START`: start a lift toward a target depth.
pub const MAV_CMD_SALVAGE_START: u16 = 47100;
/// `MAV_CMD_SALVAGE_SET_TARGET_DEPTH`: change the target depth.
pub const MAV_CMD_SALVAGE_SET_TARGET_DEPTH: u16 = 47101;
/// `MAV_CMD_SALVAGE_HOLD`: hold the current depth.
pub const MAV_CMD_SALVAGE_HOLD: u16 = 47102;
/// `MAV_CMD_SALVAGE_ABORT`: abort the lift.
pub const MAV_CMD_SALVAGE_ABORT: u16 = 47103;
/// The salvage dialect's command ids, in order.
pub const SALVAGE_COMMANDS: [u16; 4] = [
    MAV_CMD_SALVAGE_START,
    MAV_CMD_SALVAGE_SET_TARGET_DEPTH,
    MAV_CMD_SALVAGE_HOLD,
    MAV_CMD_SALVAGE_ABORT,
];
/// Folder of the upstream XML definitions this build generated from (the mavlink crate's).
pub const UPSTREAM_XML_DIR: &str = env!("SALVAGE_MAVLINK_UPSTREAM_XML");
