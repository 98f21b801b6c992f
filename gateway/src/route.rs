//! MAVLink routing between links, as mavlink-router does it, sans-IO (no sockets, no clock).
//!
//! * Each link (a serial port, a UDP or TCP endpoint, the Zenoh `mavlink/in` path) is added with
//!   [`Router::add_link`] and named by the [`LinkId`] it returns.
//! * Every frame received on a link goes through [`Router::route`]: the router learns that the
//!   frame's source `(sysid, compid)` lives behind that link and returns the links the frame
//!   must be written to. The frame's bytes are never changed: the caller writes
//!   `frame.as_bytes()` as received (signature included), whatever its message id.
//! * A frame goes to every link except the one it came from, and except links where its own
//!   source was seen (a system reachable two ways must not get its frames back).
//! * A *targeted* message (its definition has `target_system` / `target_component`, e.g.
//!   `COMMAND_LONG`, `PARAM_SET`, `COMMAND_ACK`) goes only to the links where the target was
//!   seen: target system 0 is a broadcast, target component 0 means any component of that
//!   system. The field offsets come from the generated dialects (salvage, which includes
//!   `common`, and `ardupilotmega`), see [`targets_of`]. A message id no dialect knows has no
//!   known target: it is broadcast, untouched.
//! * A targeted frame for a system the gateway itself answers for ([`Router::add_local`]) is
//!   reported in [`Route::local`] instead of being counted as dropped.
//! * Per-link [`LinkFilters`] (from the configuration, serde with `deny_unknown_fields`) allow or
//!   deny frames by message id or source system, separately for frames coming in on the link and
//!   frames going out on it.
//! * [`LinkCounts`] per link: received, forwarded (written out on it), filtered (in and out),
//!   dropped (targeted at a system seen on no other link).
//!
//! ```
//! use gateway::route::{LinkFilters, Router};
//! use protocols::mavlink::dialect::{self, common};
//! use protocols::mavlink::{Header, Version};
//!
//! let mut router = Router::new();
//! let board = router.add_link("board", LinkFilters::default()).unwrap();
//! let qgc = router.add_link("qgc", LinkFilters::default()).unwrap();
//! let hb = common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA::default());
//! let from_board = dialect::encode(Version::V2, Header { seq: 0, sysid: 1, compid: 1 }, &hb).unwrap();
//! // A heartbeat from the board goes to QGroundControl, never back to the board.
//! assert_eq!(router.route(board, from_board.as_frame()).links, [qgc]);
//! ```

use protocols::mavlink::FrameRef;
use protocols::mavlink::dialect::{ardupilotmega, salvage};
use protocols::mavlink::frame::MAX_V2_MSGID;
use serde::Deserialize;
use std::collections::HashMap;
use std::sync::LazyLock;
use thiserror::Error;

/// A link of the router (given by [`Router::add_link`], never reused).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct LinkId(u32);

impl LinkId {
    /// The number behind the id (for logs and health keys).
    pub fn index(self) -> u32 {
        self.0
    }
}

/// Allow or deny frames by message id or source system. Empty allow lists allow everything;
/// a deny list wins over an allow list.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Filter {
    /// Only these message ids pass (empty: all).
    #[serde(default)]
    pub allow_msg_ids: Vec<u32>,
    /// These message ids never pass.
    #[serde(default)]
    pub deny_msg_ids: Vec<u32>,
    /// Only frames from these source systems pass (empty: all).
    #[serde(default)]
    pub allow_sysids: Vec<u8>,
    /// Frames from these source systems never pass.
    #[serde(default)]
    pub deny_sysids: Vec<u8>,
}

impl Filter {
    /// Whether a frame of `msgid` from `sysid` passes.
    pub fn passes(&self, msgid: u32, sysid: u8) -> bool {
        (self.allow_msg_ids.is_empty() || self.allow_msg_ids.contains(&msgid))
            && !self.deny_msg_ids.contains(&msgid)
            && (self.allow_sysids.is_empty() || self.allow_sysids.contains(&sysid))
            && !self.deny_sysids.contains(&sysid)
    }

    fn is_open(&self) -> bool {
        self == &Filter::default()
    }

    fn validate(&self, prefix: &str) -> Result<(), FilterError> {
        for (key, ids) in [
            ("allow_msg_ids", &self.allow_msg_ids),
            ("deny_msg_ids", &self.deny_msg_ids),
        ] {
            if let Some(&id) = ids.iter().find(|&&id| id > MAX_V2_MSGID) {
                return Err(FilterError {
                    key: format!("{prefix}.{key}"),
                    reason: format!("message id {id} is above 16777215 (24 bits)"),
                });
            }
        }
        for (key, ids) in [
            ("allow_sysids", &self.allow_sysids),
            ("deny_sysids", &self.deny_sysids),
        ] {
            if ids.contains(&0) {
                return Err(FilterError {
                    key: format!("{prefix}.{key}"),
                    reason: "system id 0 is the broadcast address, no frame comes from it".into(),
                });
            }
        }
        if let Some(id) = self
            .allow_msg_ids
            .iter()
            .find(|id| self.deny_msg_ids.contains(id))
        {
            return Err(FilterError {
                key: format!("{prefix}.allow_msg_ids"),
                reason: format!("message id {id} is both allowed and denied"),
            });
        }
        if let Some(id) = self
            .allow_sysids
            .iter()
            .find(|id| self.deny_sysids.contains(id))
        {
            return Err(FilterError {
                key: format!("{prefix}.allow_sysids"),
                reason: format!("system id {id} is both allowed and denied"),
            });
        }
        Ok(())
    }
}

/// The filters of one link: `incoming` for frames received on it, `outgoing` for frames the
/// router would write to it.
///
/// ```toml
/// [incoming]
/// deny_msg_ids = [256]      # never accept SETUP_SIGNING from this link
/// [outgoing]
/// allow_sysids = [1]        # only the board's own traffic goes out on it
/// ```
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFilters {
    /// Frames received on the link.
    #[serde(default)]
    pub incoming: Filter,
    /// Frames written to the link.
    #[serde(default)]
    pub outgoing: Filter,
}

impl LinkFilters {
    /// Checks the lists: ids in range, no sysid 0, nothing both allowed and denied. The error
    /// names the key (`incoming.deny_msg_ids`, ...), relative to the link's table.
    pub fn validate(&self) -> Result<(), FilterError> {
        self.incoming.validate("incoming")?;
        self.outgoing.validate("outgoing")
    }
}

/// A filter list that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{key}: {reason}")]
pub struct FilterError {
    /// The key, e.g. `outgoing.allow_msg_ids`.
    pub key: String,
    /// Why.
    pub reason: String,
}

/// Counts of one link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkCounts {
    /// Frames received on the link and routed.
    pub received: u64,
    /// Frames written out on the link (routed to it from other links).
    pub forwarded: u64,
    /// Frames received on the link refused by its incoming filter.
    pub filtered_in: u64,
    /// Frames for the link refused by its outgoing filter.
    pub filtered_out: u64,
    /// Targeted frames received on the link whose target was seen on no other link (and is
    /// not the gateway itself): nowhere to go.
    pub dropped: u64,
}

/// Where a frame goes.
#[derive(Debug, PartialEq, Eq)]
pub struct Route<'a> {
    /// The links to write the frame to, in the order they were added.
    pub links: &'a [LinkId],
    /// The frame is (also) for the gateway itself: a broadcast, or targeted at a system or
    /// component added with [`Router::add_local`].
    pub local: bool,
}

/// Byte offsets, in a message's payload, of its target fields.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Targets {
    /// Offset of `target_system` (or `target` for `MANUAL_CONTROL`).
    pub system: Option<u8>,
    /// Offset of `target_component`.
    pub component: Option<u8>,
}

impl Targets {
    /// The target `(system, component)` of a payload (0 where a field is absent or truncated
    /// away by MAVLink 2: a truncated field is zero), `None` if the message has no target.
    pub fn read(&self, payload: &[u8]) -> Option<(u8, u8)> {
        let at = |o: Option<u8>| o.map_or(0, |o| payload.get(usize::from(o)).copied().unwrap_or(0));
        self.system.map(|_| (at(self.system), at(self.component)))
    }
}

/// Finds the target fields of message `id` in a generated dialect: a default message is
/// serialised once as is and once with its target field set, and the byte that changed is the
/// field's offset.
fn offsets<M: mavlink::Message + Clone>(id: u32) -> Option<Targets> {
    let plain = M::default_message_from_id(id)?;
    let ser = |m: &M| {
        let mut buf = [0u8; 255];
        m.ser(mavlink::MavlinkVersion::V2, &mut buf);
        buf
    };
    let base = ser(&plain);
    let changed = |set: &dyn Fn(&mut M) -> bool| -> Option<u8> {
        let mut m = plain.clone();
        if !set(&mut m) {
            return None;
        }
        let b = ser(&m);
        base.iter()
            .zip(b.iter())
            .position(|(x, y)| x != y)
            .and_then(|i| u8::try_from(i).ok())
    };
    Some(Targets {
        system: changed(&|m: &mut M| m.target_system_id_mut().map(|t| *t = 0xA5).is_some()),
        component: changed(&|m: &mut M| m.target_component_id_mut().map(|t| *t = 0x5A).is_some()),
    })
}

struct TargetTable {
    low: [Targets; 256],
    high: HashMap<u32, Targets>,
}

static TARGETS: LazyLock<TargetTable> = LazyLock::new(|| {
    let mut t = TargetTable {
        low: [Targets::default(); 256],
        high: HashMap::new(),
    };
    for known in protocols::mavlink::known::all() {
        let id = known.id;
        let found = offsets::<salvage::MavMessage>(id)
            .or_else(|| offsets::<ardupilotmega::MavMessage>(id))
            .unwrap_or_default();
        if found.system.is_none() {
            continue;
        }
        match usize::try_from(id) {
            Ok(i) if i < 256 => t.low[i] = found,
            _ => {
                t.high.insert(id, found);
            }
        }
    }
    t
});

/// The target fields of message `id`, if a dialect knows it and it has a `target_system`.
pub fn targets_of(id: u32) -> Option<Targets> {
    let t = &*TARGETS;
    let found = match usize::try_from(id) {
        Ok(i) if i < 256 => t.low[i],
        _ => t.high.get(&id).copied().unwrap_or_default(),
    };
    found.system.map(|_| found)
}

/// The target `(system, component)` of a frame, `None` for a message without target fields or
/// unknown to every dialect.
pub fn target_of(frame: FrameRef<'_>) -> Option<(u8, u8)> {
    targets_of(frame.msgid())?.read(frame.payload())
}

/// Which `(sysid, compid)` were seen on a link: one bit each.
struct Seen {
    comps: Box<[u64; 1024]>,
    systems: [u64; 4],
}

impl Seen {
    fn new() -> Seen {
        Seen {
            comps: Box::new([0; 1024]),
            systems: [0; 4],
        }
    }

    fn insert(&mut self, sys: u8, comp: u8) {
        let i = usize::from(sys) << 8 | usize::from(comp);
        self.comps[i / 64] |= 1 << (i % 64);
        self.systems[usize::from(sys) / 64] |= 1 << (sys % 64);
    }

    fn has(&self, sys: u8, comp: u8) -> bool {
        let i = usize::from(sys) << 8 | usize::from(comp);
        self.comps[i / 64] & (1 << (i % 64)) != 0
    }

    fn has_system(&self, sys: u8) -> bool {
        self.systems[usize::from(sys) / 64] & (1 << (sys % 64)) != 0
    }

    fn clear(&mut self) {
        *self.comps = [0; 1024];
        self.systems = [0; 4];
    }
}

struct Link {
    id: LinkId,
    name: String,
    filters: LinkFilters,
    open_in: bool,
    open_out: bool,
    seen: Seen,
    counts: LinkCounts,
}

/// The router. See the [module docs](self).
#[derive(Default)]
pub struct Router {
    links: Vec<Link>,
    next_id: u32,
    local: Vec<(u8, u8)>,
    scratch: Vec<LinkId>,
}

impl std::fmt::Debug for Router {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Router")
            .field(
                "links",
                &self.links.iter().map(|l| &l.name).collect::<Vec<_>>(),
            )
            .field("local", &self.local)
            .finish()
    }
}

impl Router {
    /// A router without links.
    pub fn new() -> Router {
        Router::default()
    }

    /// Adds a link with its filters (checked first: see [`LinkFilters::validate`]).
    pub fn add_link(
        &mut self,
        name: impl Into<String>,
        filters: LinkFilters,
    ) -> Result<LinkId, FilterError> {
        filters.validate()?;
        let id = LinkId(self.next_id);
        self.next_id += 1;
        self.links.push(Link {
            id,
            name: name.into(),
            open_in: filters.incoming.is_open(),
            open_out: filters.outgoing.is_open(),
            filters,
            seen: Seen::new(),
            counts: LinkCounts::default(),
        });
        Ok(id)
    }

    /// Removes a link (a TCP client gone): nothing is routed to it any more.
    pub fn remove_link(&mut self, id: LinkId) {
        self.links.retain(|l| l.id != id);
    }

    /// Forgets what was learned on a link (its port was reopened, what is behind it may have
    /// changed); its counts stay.
    pub fn forget(&mut self, id: LinkId) {
        if let Some(l) = self.links.iter_mut().find(|l| l.id == id) {
            l.seen.clear();
        }
    }

    /// Declares a `(sysid, compid)` the gateway itself answers for (its command sender): frames
    /// targeted at it are reported in [`Route::local`], not counted as dropped.
    pub fn add_local(&mut self, sysid: u8, compid: u8) {
        self.local.push((sysid, compid));
    }

    /// The counts of a link.
    pub fn counts(&self, id: LinkId) -> Option<LinkCounts> {
        self.links.iter().find(|l| l.id == id).map(|l| l.counts)
    }

    /// Every link's name and counts, in the order they were added.
    pub fn all_counts(&self) -> impl Iterator<Item = (LinkId, &str, LinkCounts)> + '_ {
        self.links.iter().map(|l| (l.id, l.name.as_str(), l.counts))
    }

    /// Whether `(sysid, compid)` was seen on a link.
    pub fn has_seen(&self, id: LinkId, sysid: u8, compid: u8) -> bool {
        self.links
            .iter()
            .find(|l| l.id == id)
            .is_some_and(|l| l.seen.has(sysid, compid))
    }

    /// Routes a frame received on `from`: learns its source there and returns where it goes.
    /// A frame from a link the router does not know goes nowhere.
    pub fn route(&mut self, from: LinkId, frame: FrameRef<'_>) -> Route<'_> {
        self.scratch.clear();
        let h = frame.header();
        let msgid = frame.msgid();
        let Some(src) = self.links.iter_mut().find(|l| l.id == from) else {
            return Route {
                links: &self.scratch,
                local: false,
            };
        };
        src.counts.received += 1;
        if !src.open_in && !src.filters.incoming.passes(msgid, h.sysid) {
            src.counts.filtered_in += 1;
            return Route {
                links: &self.scratch,
                local: false,
            };
        }
        src.seen.insert(h.sysid, h.compid);
        let target = target_of(frame);
        let mut reached = false;
        for l in &mut self.links {
            if l.id == from || l.seen.has(h.sysid, h.compid) {
                continue;
            }
            let wanted = match target {
                None | Some((0, _)) => true,
                Some((s, 0)) => l.seen.has_system(s),
                Some((s, c)) => l.seen.has(s, c),
            };
            if !wanted {
                continue;
            }
            reached = true;
            if !l.open_out && !l.filters.outgoing.passes(msgid, h.sysid) {
                l.counts.filtered_out += 1;
                continue;
            }
            l.counts.forwarded += 1;
            self.scratch.push(l.id);
        }
        let local = match target {
            None | Some((0, _)) => true,
            Some((s, c)) => self
                .local
                .iter()
                .any(|&(ls, lc)| ls == s && (c == 0 || c == lc)),
        };
        if target.is_some_and(|(s, _)| s != 0)
            && !reached
            && !local
            && let Some(src) = self.links.iter_mut().find(|l| l.id == from)
        {
            src.counts.dropped += 1;
        }
        Route {
            links: &self.scratch,
            local,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::mavlink::dialect::{self, common};
    use protocols::mavlink::{Header, RawFrame, Version};

    fn hdr(sysid: u8, compid: u8) -> Header {
        Header {
            seq: 0,
            sysid,
            compid,
        }
    }

    fn heartbeat(sysid: u8, compid: u8) -> RawFrame {
        let m = common::MavMessage::HEARTBEAT(common::HEARTBEAT_DATA::default());
        dialect::encode(Version::V2, hdr(sysid, compid), &m).unwrap()
    }

    fn param_request(from: (u8, u8), to: (u8, u8)) -> RawFrame {
        let m = common::MavMessage::PARAM_REQUEST_LIST(common::PARAM_REQUEST_LIST_DATA {
            target_system: to.0,
            target_component: to.1,
        });
        dialect::encode(Version::V2, hdr(from.0, from.1), &m).unwrap()
    }

    /// Links A (board 1/1), B (QGC 255/190), C (companion 2/1, and a camera 1/100 of the board's
    /// system behind it), D (silent listener).
    fn setup() -> (Router, [LinkId; 4]) {
        let mut r = Router::new();
        let ids = ["a", "b", "c", "d"].map(|n| r.add_link(n, LinkFilters::default()).unwrap());
        let [a, b, c, _] = ids;
        r.route(a, heartbeat(1, 1).as_frame());
        r.route(b, heartbeat(255, 190).as_frame());
        r.route(c, heartbeat(2, 1).as_frame());
        r.route(c, heartbeat(1, 100).as_frame());
        (r, ids)
    }

    #[test]
    fn target_offsets_come_from_the_definitions() {
        // COMMAND_LONG: 7 floats, command u16, then target_system, target_component.
        assert_eq!(
            targets_of(76),
            Some(Targets {
                system: Some(30),
                component: Some(31)
            })
        );
        // COMMAND_ACK: the targets are MAVLink 2 extensions after progress and result_param2.
        assert_eq!(
            targets_of(77),
            Some(Targets {
                system: Some(8),
                component: Some(9)
            })
        );
        // MANUAL_CONTROL names its target field `target` (after x, y, z, r and buttons); it has
        // no component.
        assert_eq!(
            targets_of(69),
            Some(Targets {
                system: Some(10),
                component: None
            })
        );
        assert_eq!(targets_of(0), None); // HEARTBEAT
        assert_eq!(targets_of(protocols::mavlink::SALVAGE_TELEMETRY_ID), None);
        assert_eq!(targets_of(0xABCDE), None); // unknown id
        // Every target read from a real frame matches the field the crate decodes.
        let m = common::MavMessage::PARAM_SET(common::PARAM_SET_DATA {
            target_system: 7,
            target_component: 9,
            ..Default::default()
        });
        let f = dialect::encode(Version::V2, hdr(1, 1), &m).unwrap();
        assert_eq!(target_of(f.as_frame()), Some((7, 9)));
    }

    /// Every known message with target fields: a frame encoded by the crate with targets set
    /// reads back those targets (MAVLink 2 truncation included), and with targets 0 reads as a
    /// broadcast.
    fn check_all<M: mavlink::Message + Clone>() -> usize {
        let mut n = 0;
        for known in protocols::mavlink::known::all() {
            let Some(mut m) = M::default_message_from_id(known.id) else {
                continue;
            };
            let Some(t) = targets_of(known.id) else {
                assert!(
                    m.target_system_id().is_none(),
                    "{} has a target",
                    known.name
                );
                continue;
            };
            if let Some(s) = m.target_system_id_mut() {
                *s = 0x11;
            }
            let comp = m.target_component_id_mut().map(|c| {
                *c = 0x22;
                0x22
            });
            assert_eq!(t.component.is_some(), comp.is_some(), "{}", known.name);
            let f = dialect::encode(Version::V2, hdr(1, 1), &m).unwrap();
            assert_eq!(
                target_of(f.as_frame()),
                Some((0x11, comp.unwrap_or(0))),
                "{}",
                known.name
            );
            let zero = M::default_message_from_id(known.id).unwrap();
            let f = dialect::encode(Version::V2, hdr(1, 1), &zero).unwrap();
            assert_eq!(
                target_of(f.as_frame()).map(|t| t.0),
                Some(0),
                "{}",
                known.name
            );
            n += 1;
        }
        n
    }

    #[test]
    fn every_targeted_message_reads_its_targets() {
        let salvage = check_all::<salvage::MavMessage>();
        let apm = check_all::<ardupilotmega::MavMessage>();
        // common alone has well over fifty targeted messages; ardupilotmega adds its own.
        assert!(salvage > 50, "{salvage}");
        assert!(apm > salvage, "{apm} vs {salvage}");
    }

    #[test]
    fn routes_by_target_as_mavlink_router_does() {
        let (mut r, [a, b, c, d]) = setup();
        // (from, frame, expected links, local)
        let cases: Vec<(&str, LinkId, RawFrame, Vec<LinkId>)> = vec![
            ("broadcast message", a, heartbeat(1, 1), vec![b, c, d]),
            (
                "target 0: broadcast",
                b,
                param_request((255, 190), (0, 0)),
                vec![a, c, d],
            ),
            // System 1 lives behind A (1/1) and C (1/100): component 0 means any component.
            (
                "any component of 1",
                b,
                param_request((255, 190), (1, 0)),
                vec![a, c],
            ),
            ("exact 1/1", b, param_request((255, 190), (1, 1)), vec![a]),
            (
                "exact 1/100",
                b,
                param_request((255, 190), (1, 100)),
                vec![c],
            ),
            (
                "unknown component",
                b,
                param_request((255, 190), (1, 50)),
                vec![],
            ),
            (
                "unknown system",
                b,
                param_request((255, 190), (9, 1)),
                vec![],
            ),
            // The target is behind the source itself: never sent back.
            ("target on source", a, param_request((1, 1), (1, 1)), vec![]),
        ];
        for (what, from, frame, want) in cases {
            let got = r.route(from, frame.as_frame());
            assert_eq!(got.links, want.as_slice(), "{what}");
        }
        let cb = r.counts(b).unwrap();
        assert_eq!(
            cb.dropped, 2,
            "unknown component and unknown system: {cb:?}"
        );
        assert_eq!(
            r.counts(a).unwrap().dropped,
            1,
            "target only behind the source"
        );
        // D, silent, got the four heartbeats of the setup and the two broadcasts.
        assert_eq!(r.counts(d).unwrap().forwarded, 6);
    }

    #[test]
    fn never_back_to_a_link_where_the_source_was_seen() {
        let (mut r, [a, b, c, d]) = setup();
        // System 1/1 now also reaches us through C (a second radio): its frames arriving on A
        // must not be looped back to it through C.
        r.route(c, heartbeat(1, 1).as_frame());
        assert_eq!(r.route(a, heartbeat(1, 1).as_frame()).links, [b, d]);
    }

    #[test]
    fn unknown_message_ids_are_broadcast_untouched() {
        let (mut r, [a, b, c, d]) = setup();
        // A message id no dialect knows; its bytes (checksum made with some CRC_EXTRA) must pass
        // as they are: the router only says where, the caller writes `as_bytes()`.
        let f = RawFrame::build(Version::V2, hdr(1, 1), 0xABCDE, &[1, 2, 3, 4, 5], 77).unwrap();
        let before = f.as_bytes().to_vec();
        let route = r.route(a, f.as_frame());
        assert_eq!(route.links, [b, c, d]);
        assert!(route.local);
        assert_eq!(f.as_bytes(), before.as_slice());
    }

    #[test]
    fn acks_for_the_gateway_are_local_not_dropped() {
        let (mut r, [a, _, _, _]) = setup();
        r.add_local(245, 190);
        let ack = common::MavMessage::COMMAND_ACK(common::COMMAND_ACK_DATA {
            command: common::MavCmd::MAV_CMD_NAV_WAYPOINT,
            result: common::MavResult::MAV_RESULT_ACCEPTED,
            target_system: 245,
            target_component: 190,
            ..Default::default()
        });
        let f = dialect::encode(Version::V2, hdr(1, 1), &ack).unwrap();
        let route = r.route(a, f.as_frame());
        assert!(route.links.is_empty());
        assert!(route.local);
        assert_eq!(r.counts(a).unwrap().dropped, 0);
        // A MAVLink 1 ACK has no target fields (extensions): a broadcast.
        let v1 = dialect::encode(Version::V1, hdr(1, 1), &ack).unwrap();
        assert_eq!(target_of(v1.as_frame()), Some((0, 0)));
    }

    #[test]
    fn filters_in_and_out_are_counted() {
        let mut r = Router::new();
        let a = r
            .add_link(
                "a",
                LinkFilters {
                    incoming: Filter {
                        deny_msg_ids: vec![256],
                        ..Filter::default()
                    },
                    ..LinkFilters::default()
                },
            )
            .unwrap();
        let b = r
            .add_link(
                "b",
                LinkFilters {
                    outgoing: Filter {
                        allow_sysids: vec![1],
                        ..Filter::default()
                    },
                    ..LinkFilters::default()
                },
            )
            .unwrap();
        let c = r.add_link("c", LinkFilters::default()).unwrap();
        let setup_signing = RawFrame::build(Version::V2, hdr(3, 1), 256, &[0; 42], 71).unwrap();
        assert!(r.route(a, setup_signing.as_frame()).links.is_empty());
        assert_eq!(r.route(a, heartbeat(1, 1).as_frame()).links, [b, c]);
        assert_eq!(r.route(a, heartbeat(3, 1).as_frame()).links, [c]);
        let ca = r.counts(a).unwrap();
        let cb = r.counts(b).unwrap();
        assert_eq!((ca.received, ca.filtered_in), (3, 1));
        assert_eq!((cb.forwarded, cb.filtered_out), (1, 1));
        // A refused frame teaches nothing: system 3 was learned from the heartbeat only.
        assert!(r.has_seen(a, 3, 1));
    }

    #[test]
    fn filter_config_is_strict_and_validated() {
        let ok: LinkFilters =
            toml::from_str("[incoming]\ndeny_msg_ids = [256]\n[outgoing]\nallow_sysids = [1]\n")
                .unwrap();
        assert_eq!(ok.incoming.deny_msg_ids, [256]);
        assert!(ok.validate().is_ok());
        let unknown = toml::from_str::<LinkFilters>("[outgoing]\nallow_msgid = [1]\n");
        assert!(unknown.unwrap_err().to_string().contains("allow_msgid"));
        let bad: &[(&str, &str)] = &[
            (
                "[outgoing]\nallow_msg_ids = [16777216]\n",
                "outgoing.allow_msg_ids",
            ),
            ("[incoming]\ndeny_sysids = [0]\n", "incoming.deny_sysids"),
            (
                "[incoming]\nallow_msg_ids = [1]\ndeny_msg_ids = [1]\n",
                "incoming.allow_msg_ids",
            ),
        ];
        for (text, key) in bad {
            let f: LinkFilters = toml::from_str(text).unwrap();
            let e = f.validate().unwrap_err();
            assert_eq!(e.key, *key, "{text}: {e}");
            let mut r = Router::new();
            assert!(r.add_link("x", f).is_err());
        }
    }

    #[test]
    fn removed_and_forgotten_links() {
        let (mut r, [a, b, c, d]) = setup();
        r.remove_link(d);
        assert_eq!(r.route(a, heartbeat(1, 1).as_frame()).links, [b, c]);
        r.forget(c);
        // 1/100 is no longer known behind C.
        assert!(
            r.route(b, param_request((255, 190), (1, 100)).as_frame())
                .links
                .is_empty()
        );
        assert!(r.counts(d).is_none());
    }
}
