//! The salvage command path, sans-IO (time is an argument, in ns on any monotonic clock).
//!
//! * [`CommandKind`] names the four salvage commands (ids 47100..=47103 of
//!   `protocols/mavlink/salvage.xml`), one Zenoh queryable each.
//! * [`SalvageCommand::from_query`] turns a query's parameters (selector `depth=5;speed=0.2`,
//!   and/or a JSON body `{"depth": 5.0}`) into a typed command, with errors that name the
//!   parameter.
//! * [`Commander`] runs MAVLink's command protocol for them: [`Commander::submit`] gives the
//!   `COMMAND_LONG` frame to send (the board's target system and component, confirmation 0, the
//!   gateway's sysid/compid and its own [`Sequence`]) and a [`Ticket`]; [`Commander::on_frame`]
//!   completes the pending command when the board's `COMMAND_ACK` for that command, addressed to
//!   the gateway, arrives; [`Commander::poll`] retransmits with confirmation + 1 after each
//!   `retry_ms` without answer, up to `retries` times, then gives [`Outcome::Timeout`]. An ACK
//!   with `MAV_RESULT_IN_PROGRESS` stops the retransmissions and waits `in_progress_ms` for the
//!   final ACK.
//! * [`mavlink_in_frame`] turns a message put on `mavlink/in` (mavlink2rest JSON,
//!   `{"header": {...}, "message": {"type": NAME, ...}}`) into a frame for the router.
//!
//! The signing of the frames is [`crate::signing`]'s business: the driver passes the frames
//! this module returns through [`crate::signing::LinkSigning::outgoing`].
//!
//! ```
//! use gateway::command::{CommandConfig, CommandKind, Commander, Outcome, SalvageCommand, Sequence};
//!
//! let cfg = CommandConfig { retry_ms: 1000, retries: 2, ..CommandConfig::default() };
//! let mut commander = Commander::new(245, 190, cfg);
//! let mut seq = Sequence::default();
//! let cmd = SalvageCommand::from_query(CommandKind::Start, "depth=12.5", None).unwrap();
//! let (ticket, frame) = commander.submit(cmd, 0, &mut seq).unwrap();
//! // ... write `frame` to the board; nothing came back:
//! let mut events = Vec::new();
//! for t in [1_000_000_000, 2_000_000_000, 3_000_000_000] {
//!     events.extend(commander.poll(t, &mut seq));
//! }
//! assert_eq!(events.len(), 3); // two retransmissions, then the timeout
//! assert!(matches!(events[2], gateway::command::Event::Done(t, Outcome::Timeout { attempts: 3 }) if t == ticket));
//! ```

use protocols::mavlink::dialect::{self, ardupilotmega, salvage};
use protocols::mavlink::{FrameError, FrameRef, Header, RawFrame, Version};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use thiserror::Error;

/// `COMMAND_ACK`'s message id.
const COMMAND_ACK: u32 = 77;

/// The gateway's own sequence counter: every frame the gateway originates takes the next one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sequence(u8);

impl Sequence {
    /// The number for the next frame (wraps at 255).
    pub fn next_seq(&mut self) -> u8 {
        let s = self.0;
        self.0 = self.0.wrapping_add(1);
        s
    }
}

/// One of the salvage dialect's commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandKind {
    /// `MAV_CMD_SALVAGE_START`.
    Start,
    /// `MAV_CMD_SALVAGE_SET_TARGET_DEPTH`.
    SetTargetDepth,
    /// `MAV_CMD_SALVAGE_HOLD`.
    Hold,
    /// `MAV_CMD_SALVAGE_ABORT`.
    Abort,
}

impl CommandKind {
    /// All four, in id order.
    pub const ALL: [CommandKind; 4] = [
        CommandKind::Start,
        CommandKind::SetTargetDepth,
        CommandKind::Hold,
        CommandKind::Abort,
    ];

    /// The name the queryable is declared under (last chunk of its key expression).
    pub fn name(self) -> &'static str {
        match self {
            CommandKind::Start => "start",
            CommandKind::SetTargetDepth => "set_target_depth",
            CommandKind::Hold => "hold",
            CommandKind::Abort => "abort",
        }
    }

    /// The kind of a queryable name.
    pub fn from_name(name: &str) -> Option<CommandKind> {
        CommandKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The `MAV_CMD` id.
    pub fn id(self) -> u16 {
        match self {
            CommandKind::Start => protocols::mavlink::MAV_CMD_SALVAGE_START,
            CommandKind::SetTargetDepth => protocols::mavlink::MAV_CMD_SALVAGE_SET_TARGET_DEPTH,
            CommandKind::Hold => protocols::mavlink::MAV_CMD_SALVAGE_HOLD,
            CommandKind::Abort => protocols::mavlink::MAV_CMD_SALVAGE_ABORT,
        }
    }

    /// The dialect's enum value.
    pub fn mav_cmd(self) -> salvage::MavCmd {
        match self {
            CommandKind::Start => salvage::MavCmd::MAV_CMD_SALVAGE_START,
            CommandKind::SetTargetDepth => salvage::MavCmd::MAV_CMD_SALVAGE_SET_TARGET_DEPTH,
            CommandKind::Hold => salvage::MavCmd::MAV_CMD_SALVAGE_HOLD,
            CommandKind::Abort => salvage::MavCmd::MAV_CMD_SALVAGE_ABORT,
        }
    }

    /// The parameters a query may give, with the `COMMAND_LONG` param index (1-based) each
    /// fills and whether it is required.
    pub fn parameters(self) -> &'static [(&'static str, usize, bool)] {
        match self {
            CommandKind::Start => &[("depth", 1, true), ("flow", 2, false)],
            CommandKind::SetTargetDepth => &[("depth", 1, true), ("speed", 2, false)],
            CommandKind::Hold => &[],
            CommandKind::Abort => &[("dump", 1, false)],
        }
    }
}

/// A salvage command with its arguments, checked against the dialect's ranges.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SalvageCommand {
    /// Start a lift toward `target_depth` m; `initial_flow` m^3/s (0: the board's default).
    Start {
        /// Target depth, m, >= 0.
        target_depth: f32,
        /// Initial fill flow, m^3/s, >= 0 (0: configured default).
        initial_flow: f32,
    },
    /// Change the target depth; `ascent_speed` m/s (0: the board's default).
    SetTargetDepth {
        /// New target depth, m, >= 0.
        depth: f32,
        /// Reference ascent speed, m/s, >= 0 (0: configured default).
        ascent_speed: f32,
    },
    /// Hold the current depth.
    Hold,
    /// Abort: fill closed, dump open at `dump` (0 to 1; 0: fully open).
    Abort {
        /// Dump valve opening, 0 to 1.
        dump: f32,
    },
}

/// Why a query's parameters do not make a command.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ParamError {
    /// A parameter the command does not take.
    #[error("{command}: unknown parameter `{name}` (takes: {takes})")]
    Unknown {
        /// The command.
        command: &'static str,
        /// The parameter given.
        name: String,
        /// What it takes.
        takes: String,
    },
    /// A required parameter is missing.
    #[error("{command}: parameter `{name}` is required")]
    Missing {
        /// The command.
        command: &'static str,
        /// The parameter.
        name: &'static str,
    },
    /// Not a number, or out of range.
    #[error("{command}: parameter `{name}`: {reason}")]
    Invalid {
        /// The command.
        command: &'static str,
        /// The parameter.
        name: String,
        /// Why.
        reason: String,
    },
    /// The same parameter given twice (in the selector and the body, or twice in one).
    #[error("{command}: parameter `{name}` given twice")]
    Duplicate {
        /// The command.
        command: &'static str,
        /// The parameter.
        name: String,
    },
    /// The body is not a JSON object of numbers.
    #[error("{command}: body: {reason}")]
    Body {
        /// The command.
        command: &'static str,
        /// Why.
        reason: String,
    },
}

impl SalvageCommand {
    /// Builds the command from a query: `selector` is the selector's parameters
    /// (`depth=5;flow=0.1`; `&` also separates, a leading `?` is ignored; empty: none), `body`
    /// the query's payload if any (a JSON object such as `{"depth": 5.0}`; empty: none). A
    /// parameter may come from either, not both.
    pub fn from_query(
        kind: CommandKind,
        selector: &str,
        body: Option<&[u8]>,
    ) -> Result<SalvageCommand, ParamError> {
        let command = kind.name();
        let takes = || {
            let names: Vec<_> = kind.parameters().iter().map(|p| p.0).collect();
            if names.is_empty() {
                "nothing".to_owned()
            } else {
                names.join(", ")
            }
        };
        let mut given: Vec<(String, f64)> = Vec::new();
        let mut put = |name: &str, v: f64| -> Result<(), ParamError> {
            if given.iter().any(|(n, _)| n == name) {
                return Err(ParamError::Duplicate {
                    command,
                    name: name.to_owned(),
                });
            }
            given.push((name.to_owned(), v));
            Ok(())
        };
        for part in selector
            .trim_start_matches('?')
            .split([';', '&'])
            .filter(|p| !p.is_empty())
        {
            let (name, value) = part.split_once('=').unwrap_or((part, ""));
            let v: f64 = value.trim().parse().map_err(|_| ParamError::Invalid {
                command,
                name: name.to_owned(),
                reason: format!("`{value}` is not a number"),
            })?;
            put(name.trim(), v)?;
        }
        if let Some(body) = body.filter(|b| !b.iter().all(u8::is_ascii_whitespace)) {
            let value: Value = serde_json::from_slice(body).map_err(|e| ParamError::Body {
                command,
                reason: e.to_string(),
            })?;
            let Value::Object(map) = value else {
                return Err(ParamError::Body {
                    command,
                    reason: "expected a JSON object such as {\"depth\": 5.0}".into(),
                });
            };
            for (name, v) in map {
                let Some(x) = v.as_f64() else {
                    return Err(ParamError::Invalid {
                        command,
                        name,
                        reason: format!("{v} is not a number"),
                    });
                };
                put(&name, x)?;
            }
        }
        if let Some((name, _)) = given
            .iter()
            .find(|(n, _)| !kind.parameters().iter().any(|p| p.0 == n))
        {
            return Err(ParamError::Unknown {
                command,
                name: name.clone(),
                takes: takes(),
            });
        }
        let get = |name: &'static str| -> Result<Option<f32>, ParamError> {
            let Some(&(_, v)) = given.iter().find(|(n, _)| n == name) else {
                return Ok(None);
            };
            let invalid = |reason: &str| ParamError::Invalid {
                command,
                name: name.to_owned(),
                reason: reason.to_owned(),
            };
            if !v.is_finite() {
                return Err(invalid("must be finite"));
            }
            if v < 0.0 {
                return Err(invalid("must be >= 0"));
            }
            if v > f64::from(f32::MAX) {
                return Err(invalid("too large"));
            }
            Ok(Some(v as f32))
        };
        let required = |name: &'static str| -> Result<f32, ParamError> {
            get(name)?.ok_or(ParamError::Missing { command, name })
        };
        Ok(match kind {
            CommandKind::Start => SalvageCommand::Start {
                target_depth: required("depth")?,
                initial_flow: get("flow")?.unwrap_or(0.0),
            },
            CommandKind::SetTargetDepth => SalvageCommand::SetTargetDepth {
                depth: required("depth")?,
                ascent_speed: get("speed")?.unwrap_or(0.0),
            },
            CommandKind::Hold => SalvageCommand::Hold,
            CommandKind::Abort => {
                let dump = get("dump")?.unwrap_or(0.0);
                if dump > 1.0 {
                    return Err(ParamError::Invalid {
                        command,
                        name: "dump".into(),
                        reason: "must be between 0 and 1".into(),
                    });
                }
                SalvageCommand::Abort { dump }
            }
        })
    }

    /// Which command.
    pub fn kind(&self) -> CommandKind {
        match self {
            SalvageCommand::Start { .. } => CommandKind::Start,
            SalvageCommand::SetTargetDepth { .. } => CommandKind::SetTargetDepth,
            SalvageCommand::Hold => CommandKind::Hold,
            SalvageCommand::Abort { .. } => CommandKind::Abort,
        }
    }

    /// `COMMAND_LONG`'s param1..param7 (reserved ones 0).
    pub fn params(&self) -> [f32; 7] {
        let mut p = [0.0; 7];
        match *self {
            SalvageCommand::Start {
                target_depth,
                initial_flow,
            } => (p[0], p[1]) = (target_depth, initial_flow),
            SalvageCommand::SetTargetDepth {
                depth,
                ascent_speed,
            } => (p[0], p[1]) = (depth, ascent_speed),
            SalvageCommand::Hold => {}
            SalvageCommand::Abort { dump } => p[0] = dump,
        }
        p
    }
}

/// Where commands go and how patiently.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandConfig {
    /// The board's system id.
    #[serde(default = "one")]
    pub target_system: u8,
    /// The board's component id (1: `MAV_COMP_ID_AUTOPILOT1`).
    #[serde(default = "one")]
    pub target_component: u8,
    /// Wait this long for an ACK before sending again, ms.
    #[serde(default = "default_retry_ms")]
    pub retry_ms: u64,
    /// Retransmissions after the first send before giving up.
    #[serde(default = "default_retries")]
    pub retries: u8,
    /// After `MAV_RESULT_IN_PROGRESS`, wait this long for the final ACK, ms.
    #[serde(default = "default_in_progress_ms")]
    pub in_progress_ms: u64,
}

fn one() -> u8 {
    1
}
fn default_retry_ms() -> u64 {
    1000
}
fn default_retries() -> u8 {
    3
}
fn default_in_progress_ms() -> u64 {
    10_000
}

impl Default for CommandConfig {
    fn default() -> Self {
        CommandConfig {
            target_system: one(),
            target_component: one(),
            retry_ms: default_retry_ms(),
            retries: default_retries(),
            in_progress_ms: default_in_progress_ms(),
        }
    }
}

impl CommandConfig {
    /// Checks the values; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.target_system == 0 {
            return Err(
                "target_system: 0 is the broadcast address; give the board's system id".into(),
            );
        }
        if self.retry_ms == 0 {
            return Err("retry_ms: must be > 0".into());
        }
        if self.in_progress_ms == 0 {
            return Err("in_progress_ms: must be > 0".into());
        }
        Ok(())
    }
}

/// Names one submitted command until it completes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Ticket(u64);

/// How a command ended: the reply to the query.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Outcome {
    /// The board answered.
    Ack {
        /// `MAV_RESULT` name, e.g. `MAV_RESULT_ACCEPTED`.
        result: String,
        /// `MAV_RESULT` value.
        result_code: u8,
        /// `result_param2` of the ACK (command specific).
        result_param2: i32,
        /// Sends made (1: no retransmission).
        attempts: u8,
    },
    /// No final answer in time.
    Timeout {
        /// Sends made.
        attempts: u8,
    },
    /// No attempt was written to the board's link (none there, or it took nothing before each
    /// attempt's deadline): the board never saw the command. Nothing of it is written later;
    /// sending it again is a new command.
    NotWritten {
        /// Attempts made.
        attempts: u8,
        /// Why.
        reason: String,
    },
}

impl Outcome {
    /// Whether the board accepted the command.
    pub fn accepted(&self) -> bool {
        matches!(self, Outcome::Ack { result_code: 0, .. })
    }
}

/// What [`Commander::poll`] and [`Commander::on_frame`] ask of the driver.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // a frame is inline by design (protocols' RawFrame: no heap)
pub enum Event {
    /// Send this frame (a retransmission of the ticket's command) to the board.
    Send(Ticket, RawFrame),
    /// The board is working on it (`MAV_RESULT_IN_PROGRESS`), `progress` percent (255:
    /// unknown); the final answer is still to come.
    Progress(Ticket, u8),
    /// The command is over: answer the query.
    Done(Ticket, Outcome),
}

/// Why a command could not be submitted.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum SubmitError {
    /// The same command is already waiting for its ACK (the ACKs could not be told apart).
    #[error("{0} is already pending: wait for its answer")]
    Busy(&'static str),
    /// The frame could not be built.
    #[error("building COMMAND_LONG: {0}")]
    Frame(#[from] FrameError),
}

#[derive(Debug)]
struct Pending {
    ticket: Ticket,
    command: SalvageCommand,
    attempts: u8,
    deadline_ns: u64,
    in_progress: bool,
}

/// The command protocol's sender side. See the [module docs](self).
#[derive(Debug)]
pub struct Commander {
    sysid: u8,
    compid: u8,
    cfg: CommandConfig,
    pending: Vec<Pending>,
    next_ticket: u64,
}

impl Commander {
    /// A commander sending as `sysid`/`compid` (the gateway's ids) with `cfg`.
    pub fn new(sysid: u8, compid: u8, cfg: CommandConfig) -> Commander {
        Commander {
            sysid,
            compid,
            cfg,
            pending: Vec::new(),
            next_ticket: 0,
        }
    }

    /// Commands waiting for their answer.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// The earliest time [`Commander::poll`] has something to do, ns.
    pub fn next_deadline(&self) -> Option<u64> {
        self.pending.iter().map(|p| p.deadline_ns).min()
    }

    fn frame(
        &self,
        command: &SalvageCommand,
        confirmation: u8,
        seq: &mut Sequence,
    ) -> Result<RawFrame, FrameError> {
        let p = command.params();
        let m = salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command: command.kind().mav_cmd(),
            target_system: self.cfg.target_system,
            target_component: self.cfg.target_component,
            confirmation,
        });
        let header = Header {
            seq: seq.next_seq(),
            sysid: self.sysid,
            compid: self.compid,
        };
        dialect::encode(Version::V2, header, &m)
    }

    /// How long each attempt may wait to be written to the board's link: until the next
    /// attempt (or the timeout) is due. An attempt not written by then is dropped, never
    /// written late.
    pub fn attempt_window(&self) -> std::time::Duration {
        std::time::Duration::from_millis(self.cfg.retry_ms)
    }

    /// Starts a command at `now_ns`: the `COMMAND_LONG` to send (confirmation 0) and its ticket.
    pub fn submit(
        &mut self,
        command: SalvageCommand,
        now_ns: u64,
        seq: &mut Sequence,
    ) -> Result<(Ticket, RawFrame), SubmitError> {
        if self
            .pending
            .iter()
            .any(|p| p.command.kind() == command.kind())
        {
            return Err(SubmitError::Busy(command.kind().name()));
        }
        let frame = self.frame(&command, 0, seq)?;
        let ticket = Ticket(self.next_ticket);
        self.next_ticket += 1;
        self.pending.push(Pending {
            ticket,
            command,
            attempts: 1,
            deadline_ns: now_ns.saturating_add(self.cfg.retry_ms.saturating_mul(1_000_000)),
            in_progress: false,
        });
        Ok((ticket, frame))
    }

    /// Looks at a frame from the board: a `COMMAND_ACK` for a pending command, addressed to the
    /// gateway (or to nobody: a MAVLink 1 ACK has no target fields) and sent by the board,
    /// completes it (or, `MAV_RESULT_IN_PROGRESS`, stops its retransmissions). Anything else:
    /// `None`.
    pub fn on_frame(&mut self, frame: FrameRef<'_>, now_ns: u64) -> Option<Event> {
        if frame.msgid() != COMMAND_ACK {
            return None;
        }
        let h = frame.header();
        if h.sysid != self.cfg.target_system {
            return None;
        }
        let Ok(salvage::MavMessage::COMMAND_ACK(ack)) = dialect::decode_salvage(frame) else {
            return None;
        };
        let to_us = (ack.target_system == self.sysid && ack.target_component == self.compid)
            || (ack.target_system == 0 && ack.target_component == 0);
        if !to_us {
            return None;
        }
        let i = self
            .pending
            .iter()
            .position(|p| p.command.kind().mav_cmd() == ack.command)?;
        if ack.result == salvage::MavResult::MAV_RESULT_IN_PROGRESS {
            let p = &mut self.pending[i];
            p.in_progress = true;
            p.deadline_ns =
                now_ns.saturating_add(self.cfg.in_progress_ms.saturating_mul(1_000_000));
            return Some(Event::Progress(p.ticket, ack.progress));
        }
        let p = self.pending.swap_remove(i);
        Some(Event::Done(
            p.ticket,
            Outcome::Ack {
                result: format!("{:?}", ack.result),
                result_code: ack.result as u8,
                result_param2: ack.result_param2,
                attempts: p.attempts,
            },
        ))
    }

    /// Advances to `now_ns`: a retransmission (confirmation + 1, next sequence number) for each
    /// command whose retry time passed, a timeout for each that used all its retries (or whose
    /// in-progress wait ran out).
    pub fn poll(&mut self, now_ns: u64, seq: &mut Sequence) -> Vec<Event> {
        let mut events = Vec::new();
        let mut i = 0;
        while i < self.pending.len() {
            let p = &self.pending[i];
            if now_ns < p.deadline_ns {
                i += 1;
                continue;
            }
            if p.in_progress || p.attempts > self.cfg.retries {
                let p = self.pending.remove(i);
                events.push(Event::Done(
                    p.ticket,
                    Outcome::Timeout {
                        attempts: p.attempts,
                    },
                ));
                continue;
            }
            let (command, confirmation, ticket) = (p.command, p.attempts, p.ticket);
            match self.frame(&command, confirmation, seq) {
                Ok(f) => events.push(Event::Send(ticket, f)),
                Err(_) => unreachable!("the same command encoded on submit"),
            }
            let retry_ns = self.cfg.retry_ms.saturating_mul(1_000_000);
            let p = &mut self.pending[i];
            p.attempts += 1;
            p.deadline_ns = now_ns.saturating_add(retry_ns);
            i += 1;
        }
        events
    }
}

/// Why a `mavlink/in` message could not become a frame.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MavlinkInError {
    /// Not JSON, or not `{"header": {...}, "message": {...}}`.
    #[error("mavlink/in: {0}")]
    Shape(String),
    /// No dialect takes the message.
    #[error("mavlink/in: message {name}: {reason}")]
    Message {
        /// The `type` given.
        name: String,
        /// What the dialects said (the last one tried).
        reason: String,
    },
    /// The frame could not be built.
    #[error("mavlink/in: {0}")]
    Frame(#[from] FrameError),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InHeader {
    system_id: u8,
    component_id: u8,
    #[serde(default)]
    sequence: u8,
    /// Informative only (mavlink2rest sends it); the message's type decides the id.
    #[serde(default)]
    #[allow(dead_code)]
    message_id: Option<u32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InEnvelope {
    header: InHeader,
    message: Map<String, Value>,
}

/// `COMMAND_LONG` with a salvage command, read by hand: the salvage dialect's types get serde
/// only with `protocols`' `serde` feature; the `mavlink` crate's dialects (with serde) do not
/// know the salvage `MAV_CMD` values.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SalvageCommandLong {
    #[serde(rename = "type")]
    _type: String,
    #[serde(default)]
    param1: f32,
    #[serde(default)]
    param2: f32,
    #[serde(default)]
    param3: f32,
    #[serde(default)]
    param4: f32,
    #[serde(default)]
    param5: f32,
    #[serde(default)]
    param6: f32,
    #[serde(default)]
    param7: f32,
    command: CommandName,
    target_system: u8,
    target_component: u8,
    #[serde(default)]
    confirmation: u8,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CommandName {
    #[serde(rename = "type")]
    name: String,
}

fn salvage_command_named(name: &str) -> Option<CommandKind> {
    CommandKind::ALL
        .into_iter()
        .find(|k| format!("{:?}", k.mav_cmd()) == name)
}

/// The salvage command a `COMMAND_LONG` or `COMMAND_INT` frame carries, when it carries one
/// for the board `target` (system, component; component 0 meaning any): such a frame from a
/// peer (`mavlink/in`) is run as the gateway's own command (signed like a queryable's, with
/// retries and a deadline), never forwarded as it came. `Some(Err)` for a salvage command whose
/// parameters are out of range.
pub fn salvage_command_of(
    frame: FrameRef<'_>,
    target: (u8, u8),
) -> Option<Result<SalvageCommand, ParamError>> {
    let (command, params, ts, tc) = match dialect::decode_salvage(frame).ok()? {
        salvage::MavMessage::COMMAND_LONG(c) => (
            c.command,
            [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ],
            c.target_system,
            c.target_component,
        ),
        salvage::MavMessage::COMMAND_INT(c) => (
            c.command,
            [
                c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
            ],
            c.target_system,
            c.target_component,
        ),
        _ => return None,
    };
    let kind = CommandKind::ALL
        .into_iter()
        .find(|k| k.mav_cmd() == command)?;
    let for_board = (ts == target.0 || ts == 0) && (tc == target.1 || tc == 0);
    if !for_board {
        return None;
    }
    let body: Map<String, Value> = kind
        .parameters()
        .iter()
        .map(|&(name, index, _)| (name.to_owned(), Value::from(f64::from(params[index - 1]))))
        .collect();
    let body = Value::Object(body).to_string();
    Some(SalvageCommand::from_query(kind, "", Some(body.as_bytes())))
}

/// A message put on `mavlink/in` (mavlink2rest JSON) as an unsigned MAVLink 2 frame with the
/// header's system, component and sequence (the sender's identity: the gateway does not take
/// it over, and it is never signed, see [`crate::signing`]). The message is read with the
/// `mavlink` crate's serde representation through `ardupilotmega` (which includes every `common`
/// message: a second reading through `common` would add nothing, see the `mavlink/in` test of
/// every `common` message); a `COMMAND_LONG` carrying a salvage command through the salvage
/// dialect.
pub fn mavlink_in_frame(json: &[u8]) -> Result<RawFrame, MavlinkInError> {
    let env: InEnvelope =
        serde_json::from_slice(json).map_err(|e| MavlinkInError::Shape(e.to_string()))?;
    let header = Header {
        seq: env.header.sequence,
        sysid: env.header.system_id,
        compid: env.header.component_id,
    };
    let name = env
        .message
        .get("type")
        .and_then(Value::as_str)
        .ok_or_else(|| MavlinkInError::Shape("message has no \"type\"".into()))?
        .to_owned();
    let message = Value::Object(env.message);
    let salvage_cmd = message
        .get("command")
        .and_then(|c| c.get("type"))
        .and_then(Value::as_str)
        .and_then(salvage_command_named);
    if let (Some(kind), "COMMAND_LONG") = (salvage_cmd, name.as_str()) {
        let c: SalvageCommandLong =
            serde_json::from_value(message).map_err(|e| MavlinkInError::Message {
                name: name.clone(),
                reason: e.to_string(),
            })?;
        let m = salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
            param1: c.param1,
            param2: c.param2,
            param3: c.param3,
            param4: c.param4,
            param5: c.param5,
            param6: c.param6,
            param7: c.param7,
            command: kind.mav_cmd(),
            target_system: c.target_system,
            target_component: c.target_component,
            confirmation: c.confirmation,
        });
        debug_assert_eq!(c.command.name, format!("{:?}", kind.mav_cmd()));
        return Ok(dialect::encode(Version::V2, header, &m)?);
    }
    let m = serde_json::from_value::<ardupilotmega::MavMessage>(message).map_err(|e| {
        MavlinkInError::Message {
            name,
            reason: e.to_string(),
        }
    })?;
    Ok(dialect::encode(Version::V2, header, &m)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn ack(from: (u8, u8), command: u16, result: u8, to: (u8, u8), progress: u8) -> RawFrame {
        // Built from raw fields, as the board does, so the test does not share the code under
        // test's view of the message.
        let mut payload = [0u8; 10];
        payload[..2].copy_from_slice(&command.to_le_bytes());
        payload[2] = result;
        payload[3] = progress;
        payload[8] = to.0;
        payload[9] = to.1;
        let len = payload.iter().rposition(|&b| b != 0).map_or(1, |i| i + 1);
        RawFrame::build(
            Version::V2,
            Header {
                seq: 0,
                sysid: from.0,
                compid: from.1,
            },
            77,
            &payload[..len],
            143,
        )
        .unwrap()
    }

    fn long_fields(f: &RawFrame) -> ([f32; 7], u16, u8, u8, u8) {
        let mut p = [0u8; 33];
        let pl = f.as_frame().payload();
        p[..pl.len()].copy_from_slice(pl);
        let params =
            core::array::from_fn(|i| f32::from_le_bytes(p[4 * i..4 * i + 4].try_into().unwrap()));
        (
            params,
            u16::from_le_bytes([p[28], p[29]]),
            p[30],
            p[31],
            p[32],
        )
    }

    #[test]
    fn queries_parse_into_typed_commands() {
        use CommandKind::*;
        let ok: &[(CommandKind, &str, Option<&str>, SalvageCommand)] = &[
            (
                Start,
                "depth=5",
                None,
                SalvageCommand::Start {
                    target_depth: 5.0,
                    initial_flow: 0.0,
                },
            ),
            (
                Start,
                "?depth=5;flow=0.25",
                None,
                SalvageCommand::Start {
                    target_depth: 5.0,
                    initial_flow: 0.25,
                },
            ),
            (
                Start,
                "",
                Some(r#"{"depth": 7.5, "flow": 0.1}"#),
                SalvageCommand::Start {
                    target_depth: 7.5,
                    initial_flow: 0.1,
                },
            ),
            (
                Start,
                "flow=0.1",
                Some(r#"{"depth": 3}"#),
                SalvageCommand::Start {
                    target_depth: 3.0,
                    initial_flow: 0.1,
                },
            ),
            (
                SetTargetDepth,
                "depth=2&speed=0.3",
                None,
                SalvageCommand::SetTargetDepth {
                    depth: 2.0,
                    ascent_speed: 0.3,
                },
            ),
            (Hold, "", None, SalvageCommand::Hold),
            (Hold, "", Some("  "), SalvageCommand::Hold),
            (Abort, "", None, SalvageCommand::Abort { dump: 0.0 }),
            (Abort, "dump=0.5", None, SalvageCommand::Abort { dump: 0.5 }),
        ];
        for (kind, sel, body, want) in ok {
            let got = SalvageCommand::from_query(*kind, sel, body.map(str::as_bytes));
            assert_eq!(got.as_ref(), Ok(want), "{kind:?} {sel:?} {body:?}");
        }
        let bad: &[(CommandKind, &str, Option<&str>, &str)] = &[
            (Start, "", None, "start: parameter `depth` is required"),
            (
                Start,
                "depth=abc",
                None,
                "start: parameter `depth`: `abc` is not a number",
            ),
            (
                Start,
                "depth=-1",
                None,
                "start: parameter `depth`: must be >= 0",
            ),
            (
                Start,
                "depth=inf",
                None,
                "start: parameter `depth`: must be finite",
            ),
            (
                Start,
                "depth=1;deep=2",
                None,
                "start: unknown parameter `deep` (takes: depth, flow)",
            ),
            (
                Start,
                "depth=1",
                Some(r#"{"depth": 2}"#),
                "start: parameter `depth` given twice",
            ),
            (
                Start,
                "",
                Some(r#"{"depth": "5"}"#),
                "start: parameter `depth`: \"5\" is not a number",
            ),
            (
                Start,
                "",
                Some("[5]"),
                "start: body: expected a JSON object such as {\"depth\": 5.0}",
            ),
            (
                Hold,
                "depth=1",
                None,
                "hold: unknown parameter `depth` (takes: nothing)",
            ),
            (
                Abort,
                "dump=1.5",
                None,
                "abort: parameter `dump`: must be between 0 and 1",
            ),
        ];
        for (kind, sel, body, msg) in bad {
            let e = SalvageCommand::from_query(*kind, sel, body.map(str::as_bytes)).unwrap_err();
            assert_eq!(e.to_string(), *msg);
        }
        let e = SalvageCommand::from_query(Start, "", Some(b"{depth")).unwrap_err();
        assert!(matches!(e, ParamError::Body { .. }), "{e}");
        for k in CommandKind::ALL {
            assert_eq!(CommandKind::from_name(k.name()), Some(k));
            assert_eq!(k.mav_cmd() as u16, k.id());
        }
    }

    #[test]
    fn submit_builds_the_dialect_command_long() {
        let mut c = Commander::new(
            245,
            190,
            CommandConfig {
                target_system: 3,
                target_component: 1,
                ..Default::default()
            },
        );
        let mut seq = Sequence::default();
        seq.next_seq(); // the gateway sent one frame of its own before
        let cmd = SalvageCommand::SetTargetDepth {
            depth: 4.5,
            ascent_speed: 0.2,
        };
        let (_, f) = c.submit(cmd, 0, &mut seq).unwrap();
        let h = f.as_frame().header();
        assert_eq!((h.seq, h.sysid, h.compid), (1, 245, 190));
        assert_eq!(f.as_frame().msgid(), 76);
        // Checked with the scanner's own table (CRC_EXTRA of COMMAND_LONG).
        assert!(RawFrame::parse(f.as_bytes()).is_ok());
        let (params, command, ts, tc, conf) = long_fields(&f);
        assert_eq!(params, [4.5, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!((command, ts, tc, conf), (47101, 3, 1, 0));
        // The same command again while it is pending: refused; another one is fine.
        assert!(matches!(
            c.submit(cmd, 0, &mut seq),
            Err(SubmitError::Busy("set_target_depth"))
        ));
        assert!(c.submit(SalvageCommand::Hold, 0, &mut seq).is_ok());
        assert_eq!(c.pending(), 2);
    }

    #[test]
    fn matching_ack_completes_with_its_result() {
        let me = (245, 190);
        let mut c = Commander::new(me.0, me.1, CommandConfig::default());
        let mut seq = Sequence::default();
        let (t_start, _) = c
            .submit(
                SalvageCommand::Start {
                    target_depth: 10.0,
                    initial_flow: 0.0,
                },
                0,
                &mut seq,
            )
            .unwrap();
        let (t_abort, _) = c
            .submit(SalvageCommand::Abort { dump: 0.0 }, 0, &mut seq)
            .unwrap();
        // Not for us, not from the board, not a pending command: ignored.
        let ignored = [
            ack((1, 1), 47100, 0, (255, 190), 0), // another GCS's ACK
            ack((7, 1), 47100, 0, me, 0),         // from another system
            ack((1, 1), 47101, 0, me, 0),         // not pending
        ];
        for f in &ignored {
            assert_eq!(c.on_frame(f.as_frame(), 5), None);
        }
        let done = c.on_frame(ack((1, 1), 47103, 1, me, 0).as_frame(), 10);
        assert_eq!(
            done,
            Some(Event::Done(
                t_abort,
                Outcome::Ack {
                    result: "MAV_RESULT_TEMPORARILY_REJECTED".into(),
                    result_code: 1,
                    result_param2: 0,
                    attempts: 1
                }
            ))
        );
        // Accepted, addressed to nobody (MAVLink 1 style, no target fields).
        let done = c.on_frame(ack((1, 1), 47100, 0, (0, 0), 0).as_frame(), 10);
        let Some(Event::Done(t, o)) = done else {
            panic!("{done:?}")
        };
        assert_eq!(t, t_start);
        assert!(o.accepted());
        assert_eq!(
            serde_json::to_value(&o).unwrap(),
            serde_json::json!({"outcome": "ack", "result": "MAV_RESULT_ACCEPTED", "result_code": 0, "result_param2": 0, "attempts": 1})
        );
        assert_eq!(c.pending(), 0);
        assert_eq!(c.next_deadline(), None);
    }

    #[test]
    fn retransmits_with_confirmation_then_times_out() {
        let cfg = CommandConfig {
            retry_ms: 500,
            retries: 2,
            ..Default::default()
        };
        let mut c = Commander::new(245, 190, cfg);
        let mut seq = Sequence::default();
        let (t, first) = c.submit(SalvageCommand::Hold, 0, &mut seq).unwrap();
        assert_eq!(long_fields(&first).4, 0);
        assert!(c.poll(S / 2 - 1, &mut seq).is_empty(), "not yet");
        let mut sends = Vec::new();
        let mut done = Vec::new();
        for step in 1..=4 {
            for e in c.poll(step * S / 2, &mut seq) {
                match e {
                    Event::Send(_, f) => sends.push(f),
                    Event::Done(t, o) => done.push((step, t, o)),
                    Event::Progress(..) => panic!("no progress"),
                }
            }
        }
        let conf: Vec<u8> = sends.iter().map(|f| long_fields(f).4).collect();
        let seqs: Vec<u8> = sends.iter().map(|f| f.as_frame().header().seq).collect();
        assert_eq!(conf, [1, 2]);
        assert_eq!(seqs, [1, 2]);
        assert_eq!(done, [(3, t, Outcome::Timeout { attempts: 3 })]);
        assert_eq!(c.pending(), 0);
    }

    #[test]
    fn ack_after_a_retransmission_counts_attempts_and_in_progress_waits() {
        let cfg = CommandConfig {
            retry_ms: 1000,
            retries: 3,
            in_progress_ms: 5000,
            ..Default::default()
        };
        let mut c = Commander::new(245, 190, cfg);
        let mut seq = Sequence::default();
        let (t, _) = c
            .submit(
                SalvageCommand::Start {
                    target_depth: 1.0,
                    initial_flow: 0.0,
                },
                0,
                &mut seq,
            )
            .unwrap();
        assert_eq!(c.poll(S, &mut seq).len(), 1); // retransmitted
        let p = c.on_frame(ack((1, 1), 47100, 5, (245, 190), 40).as_frame(), S + 1);
        assert_eq!(p, Some(Event::Progress(t, 40)));
        // No more retransmissions while in progress; the in-progress wait runs from the ACK.
        assert!(c.poll(5 * S, &mut seq).is_empty());
        assert_eq!(c.next_deadline(), Some(6 * S + 1));
        let done = c.on_frame(ack((1, 1), 47100, 0, (245, 190), 0).as_frame(), 5 * S);
        assert!(
            matches!(done, Some(Event::Done(tt, Outcome::Ack { attempts: 2, result_code: 0, .. })) if tt == t)
        );
        // In progress, then silence: timeout.
        let (t2, _) = c.submit(SalvageCommand::Hold, 10 * S, &mut seq).unwrap();
        c.on_frame(ack((1, 1), 47102, 5, (245, 190), 255).as_frame(), 10 * S);
        assert_eq!(
            c.poll(15 * S, &mut seq),
            vec![Event::Done(t2, Outcome::Timeout { attempts: 1 })]
        );
    }

    #[test]
    fn command_config_is_strict() {
        let c: CommandConfig = toml::from_str("target_system = 2\nretries = 5\n").unwrap();
        assert_eq!(
            (c.target_system, c.target_component, c.retries, c.retry_ms),
            (2, 1, 5, 1000)
        );
        assert!(toml::from_str::<CommandConfig>("retry = 5\n").is_err());
        let zero: CommandConfig = toml::from_str("target_system = 0\n").unwrap();
        assert!(zero.validate().unwrap_err().starts_with("target_system"));
    }

    #[test]
    fn mavlink_in_json_becomes_frames() {
        // A HEARTBEAT as mavlink2rest writes it (the mavlink crate's serde representation).
        let hb = r#"{"header": {"system_id": 255, "component_id": 190, "sequence": 7},
            "message": {"type": "HEARTBEAT", "custom_mode": 0, "mavtype": {"type": "MAV_TYPE_GCS"},
                "autopilot": {"type": "MAV_AUTOPILOT_INVALID"}, "base_mode": "",
                "system_status": {"type": "MAV_STATE_ACTIVE"}, "mavlink_version": 3}}"#;
        let f = mavlink_in_frame(hb.as_bytes()).unwrap();
        let h = f.as_frame().header();
        assert_eq!(
            (h.seq, h.sysid, h.compid, f.as_frame().msgid()),
            (7, 255, 190, 0)
        );
        let Ok(dialect::Decoded::Ardupilotmega(ardupilotmega::MavMessage::HEARTBEAT(d))) =
            dialect::decode(f.as_frame())
        else {
            panic!("not a heartbeat")
        };
        assert_eq!(d.mavtype, ardupilotmega::MavType::MAV_TYPE_GCS);
        assert_eq!(d.system_status, ardupilotmega::MavState::MAV_STATE_ACTIVE);

        // An ArduPilot-only message.
        let ahrs2 = r#"{"header": {"system_id": 1, "component_id": 1},
            "message": {"type": "AHRS2", "roll": 0.5, "pitch": 0, "yaw": 0, "altitude": 0, "lat": 0, "lng": 0}}"#;
        assert_eq!(
            mavlink_in_frame(ahrs2.as_bytes())
                .unwrap()
                .as_frame()
                .msgid(),
            178
        );

        // A salvage command: the board reads it like the gateway's own.
        let start = r#"{"header": {"system_id": 255, "component_id": 190, "sequence": 0},
            "message": {"type": "COMMAND_LONG", "param1": 6.5, "param2": 0, "param3": 0, "param4": 0,
                "param5": 0, "param6": 0, "param7": 0, "command": {"type": "MAV_CMD_SALVAGE_START"},
                "target_system": 1, "target_component": 1, "confirmation": 0}}"#;
        let f = mavlink_in_frame(start.as_bytes()).unwrap();
        let (params, command, ts, tc, _) = long_fields(&f);
        assert_eq!((params[0], command, ts, tc), (6.5, 47100, 1, 1));
        // A common command goes through the crate's dialects.
        let arm = start.replace("MAV_CMD_SALVAGE_START", "MAV_CMD_COMPONENT_ARM_DISARM");
        assert_eq!(
            long_fields(&mavlink_in_frame(arm.as_bytes()).unwrap()).1,
            400
        );

        let bad: &[(&str, &str)] = &[
            ("not json", "mavlink/in: expected"),
            (
                r#"{"message": {"type": "HEARTBEAT"}}"#,
                "mavlink/in: missing field `header`",
            ),
            (
                r#"{"header": {"system_id": 1, "component_id": 1}, "message": {}}"#,
                "mavlink/in: message has no \"type\"",
            ),
            (
                r#"{"header": {"system_id": 1, "component_id": 1}, "message": {"type": "NO_SUCH_MESSAGE"}}"#,
                "mavlink/in: message NO_SUCH_MESSAGE: unknown variant",
            ),
            (
                r#"{"header": {"system_id": 1, "component_id": 1}, "message": {"type": "AHRS2", "roll": "x"}}"#,
                "mavlink/in: message AHRS2: invalid type",
            ),
        ];
        for (json, prefix) in bad {
            let e = mavlink_in_frame(json.as_bytes()).unwrap_err().to_string();
            assert!(e.starts_with(prefix), "{json}: {e}");
        }
    }
}
