//! The gateway's configuration: one TOML file, every table `deny_unknown_fields`, checked whole
//! (including the `[zenoh]` section, through zenoh's own parser) before anything is opened.
//!
//! ```toml
//! name = "surface"                       # names the health keys
//! [[input.mavlink_serial]]
//! name = "radio"; path = "/dev/ttyUSB0"; baud = [57600, 115200]
//! [[input.mavlink_udp]]
//! name = "sim"; listen = "127.0.0.1:14551"
//! [[input.mavlink_tcp]]
//! name = "sitl"; connect = "127.0.0.1:5760"
//! [[input.can]]
//! name = "can0"; address = "socketcand:127.0.0.1:29536/can0"  # dbc = "my.dbc" (default: salvage.dbc)
//! [[input.nmea_serial]]
//! name = "gps"; path = "/dev/ttyUSB1"; baud = 4800
//! [output.zenoh]
//! prefix = ""                            # "" for BlueOS drop-in compatibility
//! [output.mcap]
//! dir = "logs"; rotate_size_mb = 512; rotate_minutes = 60; min_free_mb = 200
//! [output.foxglove]                      # the MCAP's channels live to Foxglove (loopback only)
//! listen = "127.0.0.1:8765"
//! [zenoh]                                # passed to zenoh's configuration as it is
//! mode = "peer"
//! connect.endpoints = ["tcp/127.0.0.1:7447"]
//! ```

use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;
use thiserror::Error;

/// A configuration that could not be used.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema; the message names the key.
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What toml/serde said (with the key path).
        message: String,
    },
    /// A value is out of range or inconsistent with another.
    #[error("{path}: {key}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Dotted key.
        key: String,
        /// Why.
        reason: String,
    },
}

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// This gateway's name (health keys `gateway/<name>/...`).
    #[serde(default = "default_name")]
    pub name: String,
    /// Where traffic comes from.
    #[serde(default)]
    pub input: Inputs,
    /// Where it goes.
    #[serde(default)]
    pub output: OutputsConfig,
    /// Health reporting.
    #[serde(default)]
    pub health: HealthConfig,
    /// The gateway's MAVLink identity and command settings.
    #[serde(default)]
    pub command: Command,
    /// Bounds on what the wire can make the gateway hold.
    #[serde(default)]
    pub limits: Limits,
    /// Zenoh's own configuration (mode, connect/listen endpoints, TLS, access control, ...),
    /// passed through. When it does not say, the gateway listens nowhere (zenoh's own default
    /// is every interface) and multicast and gossip scouting are off.
    #[serde(default)]
    pub zenoh: toml::Table,
}

fn default_name() -> String {
    "gateway".into()
}

/// The inputs.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    /// MAVLink on serial ports.
    #[serde(default)]
    pub mavlink_serial: Vec<MavlinkSerial>,
    /// MAVLink on UDP (datagrams received on a bound socket).
    #[serde(default)]
    pub mavlink_udp: Vec<MavlinkUdp>,
    /// MAVLink on TCP (a client connection, reconnected).
    #[serde(default)]
    pub mavlink_tcp: Vec<MavlinkTcp>,
    /// CAN buses.
    #[serde(default)]
    pub can: Vec<CanInput>,
    /// NMEA 0183 on serial ports.
    #[serde(default)]
    pub nmea_serial: Vec<NmeaSerial>,
}

/// One baud rate, or several tried in turn until valid frames arrive.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum Bauds {
    /// A single rate.
    One(u32),
    /// Rates tried in turn.
    Many(Vec<u32>),
}

impl Bauds {
    /// As a list.
    pub fn list(&self) -> Vec<u32> {
        match self {
            Bauds::One(b) => vec![*b],
            Bauds::Many(v) => v.clone(),
        }
    }
}

/// A MAVLink serial input.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkSerial {
    /// Link name (MCAP raw channel, health).
    pub name: String,
    /// Device path.
    pub path: PathBuf,
    /// Baud rate(s).
    #[serde(default = "default_baud")]
    pub baud: Bauds,
    /// How long to listen at one baud rate for valid frames before trying the next, ms.
    #[serde(default = "default_probe_ms")]
    pub probe_ms: u64,
    /// Routing filters of the link.
    #[serde(default)]
    pub filters: crate::route::LinkFilters,
    /// MAVLink 2 signing of the link (a signed link refuses unsigned or badly signed frames).
    #[serde(default)]
    pub signing: Option<crate::signing::SigningConfig>,
}

fn default_baud() -> Bauds {
    Bauds::One(57600)
}
fn default_probe_ms() -> u64 {
    2000
}

/// A MAVLink UDP input: a link of the router; what the router has for it goes to the address
/// the last datagram came from.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkUdp {
    /// Link name.
    pub name: String,
    /// Address to bind.
    pub listen: SocketAddr,
    /// Routing filters of the link.
    #[serde(default)]
    pub filters: crate::route::LinkFilters,
    /// MAVLink 2 signing of the link.
    #[serde(default)]
    pub signing: Option<crate::signing::SigningConfig>,
}

/// A MAVLink TCP input (client): a link of the router, read and written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkTcp {
    /// Link name.
    pub name: String,
    /// Server to connect to.
    pub connect: SocketAddr,
    /// Routing filters of the link.
    #[serde(default)]
    pub filters: crate::route::LinkFilters,
    /// MAVLink 2 signing of the link.
    #[serde(default)]
    pub signing: Option<crate::signing::SigningConfig>,
}

/// A CAN input.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanInput {
    /// Bus name (key `can/<name>/...`).
    pub name: String,
    /// Transport address (`socketcan:can0`, `slcan:/dev/ttyACM0@500000`,
    /// `socketcand:127.0.0.1:29536/can0`).
    pub address: String,
    /// DBC file; the bench's `protocols/can/salvage.dbc` (compiled in) when absent.
    pub dbc: Option<PathBuf>,
}

/// An NMEA 0183 serial input.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NmeaSerial {
    /// Link name.
    pub name: String,
    /// Device path.
    pub path: PathBuf,
    /// Baud rate.
    #[serde(default = "default_nmea_baud")]
    pub baud: u32,
}

fn default_nmea_baud() -> u32 {
    4800
}

/// The outputs (`[output]`), as written; the running outputs are built from it.
#[derive(Debug, Clone, Default, Deserialize)]
// The name serde's messages use ("expected struct Outputs") stays what it was.
#[serde(deny_unknown_fields, rename = "Outputs")]
pub struct OutputsConfig {
    /// Zenoh publication.
    #[serde(default)]
    pub zenoh: ZenohOut,
    /// MCAP recording (none when absent).
    pub mcap: Option<McapOut>,
    /// MAVLink forwarding endpoints (QGroundControl, MAVProxy): links of the router.
    #[serde(default)]
    pub mavlink_forward: Vec<MavlinkForward>,
    /// The recording's channels live over the Foxglove WebSocket protocol (none when absent).
    pub foxglove: Option<FoxgloveOut>,
}

/// `[output.foxglove]`: a Foxglove WebSocket server with the MCAP's channels, live.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveOut {
    /// Where it listens: a loopback address (the protocol has no authentication), e.g.
    /// `127.0.0.1:8765`.
    pub listen: SocketAddr,
}

impl FoxgloveOut {
    /// Where a Foxglove server may listen (the live gateway's and a replay's): a loopback
    /// address only, since the protocol has no authentication.
    pub fn check_listen(addr: SocketAddr) -> Result<(), String> {
        if addr.ip().is_loopback() {
            Ok(())
        } else {
            Err(format!(
                "{addr} must be a loopback address: the Foxglove WebSocket has no authentication \
                 (reach it from another machine through an SSH tunnel, ssh -L 8765:127.0.0.1:8765)"
            ))
        }
    }
}

/// A MAVLink forwarding endpoint: exactly one of `udp` (datagrams sent to that address, and
/// whatever it sends back taken in), `tcp_connect` (a client connection, reconnected) or
/// `tcp_listen` (a server that ground stations connect to; as in mavlink-router, each accepted
/// connection is a link of the router of its own, so one client's frames reach the others and
/// the board but never come back to it).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MavlinkForward {
    /// Link name (health, router counts).
    pub name: String,
    /// Address to send datagrams to, e.g. `127.0.0.1:14550`.
    #[serde(default)]
    pub udp: Option<SocketAddr>,
    /// Local address of the UDP socket (default `127.0.0.1:0`).
    #[serde(default)]
    pub bind: Option<SocketAddr>,
    /// TCP server to connect to, e.g. MAVProxy's `tcpin:127.0.0.1:5760`.
    #[serde(default)]
    pub tcp_connect: Option<SocketAddr>,
    /// Address to listen on for TCP clients, e.g. `127.0.0.1:5760` (MAVProxy
    /// `--master tcp:127.0.0.1:5760`, QGroundControl's TCP link).
    #[serde(default)]
    pub tcp_listen: Option<SocketAddr>,
    /// Routing filters of the link.
    #[serde(default)]
    pub filters: crate::route::LinkFilters,
    /// MAVLink 2 signing of the link.
    #[serde(default)]
    pub signing: Option<crate::signing::SigningConfig>,
}

/// The gateway's own MAVLink identity and the command protocol's settings; a key left out
/// takes its default (the protocol's from [`crate::command::CommandConfig`]).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Command {
    /// The gateway's system id (a ground station's: 245 by default).
    pub system_id: u8,
    /// The gateway's component id (190: `MAV_COMP_ID_MISSIONPLANNER`).
    pub component_id: u8,
    /// The board's system id.
    pub target_system: u8,
    /// The board's component id.
    pub target_component: u8,
    /// Wait this long for an ACK before sending again, ms.
    pub retry_ms: u64,
    /// Retransmissions after the first send.
    pub retries: u8,
    /// After `MAV_RESULT_IN_PROGRESS`, wait this long for the final ACK, ms.
    pub in_progress_ms: u64,
    /// The MAVLink input the board lives on (`input.mavlink_serial`/`_udp`/`_tcp` name):
    /// frames of the board's system id are believed only from there. When absent, the first
    /// input where the board's frames arrive (authenticated, where that input signs) is taken.
    pub board_link: Option<String>,
    /// Take messages put on Zenoh `mavlink/in` (off by default: nothing put on Zenoh reaches
    /// the board). A salvage command on it is run as the gateway's own command (the
    /// queryables' signing, retries and deadline); who may put there is Zenoh's access control.
    pub mavlink_in: bool,
    /// The MAVLink links (inputs, forwarding endpoints, `zenoh_mavlink_in`) whose commands,
    /// mode changes, parameter and mission writes may reach the board; from any other link they
    /// are not routed (counted as `commands_denied`). Empty by default: only the command
    /// queryables command the board.
    pub commands_from: Vec<String>,
}

impl Default for Command {
    fn default() -> Self {
        let c = crate::command::CommandConfig::default();
        Command {
            system_id: 245,
            component_id: 190,
            target_system: c.target_system,
            target_component: c.target_component,
            retry_ms: c.retry_ms,
            retries: c.retries,
            in_progress_ms: c.in_progress_ms,
            board_link: None,
            mavlink_in: false,
            commands_from: Vec::new(),
        }
    }
}

impl Command {
    /// The commander's settings.
    pub fn commander(&self) -> crate::command::CommandConfig {
        crate::command::CommandConfig {
            target_system: self.target_system,
            target_component: self.target_component,
            retry_ms: self.retry_ms,
            retries: self.retries,
            in_progress_ms: self.in_progress_ms,
        }
    }
}

/// Zenoh publication settings.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohOut {
    /// Key prefix, e.g. `"boat1/"`; empty (the default) for BlueOS compatibility.
    #[serde(default)]
    pub prefix: String,
    /// Congestion control of the telemetry: `"drop"` (the default: under congestion the
    /// newest sample matters, a slow subscriber must not stall the gateway) or `"block"`
    /// (every sample is delivered; the put waits for room). Commands and their
    /// acknowledgements always block.
    #[serde(default)]
    pub telemetry: Congestion,
    /// Let the gateway listen on an address outside loopback without Zenoh access control
    /// (anyone who reaches it may then command the board). Off by default: such a
    /// configuration is refused at start, and when allowed the status carries an alarm.
    #[serde(default)]
    pub allow_unauthenticated: bool,
}

/// A Zenoh congestion control choice.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Congestion {
    /// Dropped when the link is congested.
    #[default]
    Drop,
    /// Wait for room.
    Block,
}

impl Congestion {
    /// As zenoh's setting.
    pub fn zenoh(self) -> zenoh::qos::CongestionControl {
        match self {
            Congestion::Drop => zenoh::qos::CongestionControl::Drop,
            Congestion::Block => zenoh::qos::CongestionControl::Block,
        }
    }
}

/// MCAP recording settings.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct McapOut {
    /// Folder of the log files.
    pub dir: PathBuf,
    /// Start a new file after this many MiB.
    #[serde(default = "default_rotate_size")]
    pub rotate_size_mb: u64,
    /// Start a new file after this many minutes (fractions allowed: `0.5` is 30 s; the age is
    /// checked every `flush_ms`).
    #[serde(default = "default_rotate_minutes")]
    pub rotate_minutes: f64,
    /// Stop writing (and say so in the health status) below this much free space, MiB (at
    /// least [`MIN_FREE_FLOOR_MB`]).
    #[serde(default = "default_min_free")]
    pub min_free_mb: u64,
    /// End the open chunk at least this often, ms (at most 1000).
    #[serde(default = "default_flush_ms")]
    pub flush_ms: u64,
}

/// The least `output.mcap.min_free_mb` accepted, MiB.
pub const MIN_FREE_FLOOR_MB: u64 = 16;

fn default_rotate_size() -> u64 {
    512
}
fn default_rotate_minutes() -> f64 {
    60.0
}
fn default_min_free() -> u64 {
    200
}
fn default_flush_ms() -> u64 {
    500
}

impl McapOut {
    /// Rotation size in bytes.
    pub fn rotate_bytes(&self) -> u64 {
        self.rotate_size_mb.saturating_mul(1 << 20)
    }
    /// Rotation age.
    pub fn rotate_after(&self) -> Duration {
        Duration::try_from_secs_f64(self.rotate_minutes * 60.0).unwrap_or(Duration::MAX)
    }
    /// Minimum free bytes.
    pub fn min_free_bytes(&self) -> u64 {
        self.min_free_mb.saturating_mul(1 << 20)
    }
}

/// Health reporting (`[health]`; the running health is [`crate::health::Health`]).
#[derive(Debug, Clone, Deserialize)]
// The name serde's messages use ("expected struct Health") stays what it was.
#[serde(deny_unknown_fields, rename = "Health")]
pub struct HealthConfig {
    /// Period of the status message, ms.
    #[serde(default = "default_status_ms")]
    pub status_ms: u64,
    /// A link with no valid frame for this long is reported down, ms.
    #[serde(default = "default_link_timeout_ms")]
    pub link_timeout_ms: u64,
}

/// Bounds on what traffic from the wire can make the gateway hold: each input's Zenoh
/// publishers and MCAP channels (one per key or topic seen: the sysid, compid and message name
/// come from the wire), the sources listed per link in the status, the clients of a TCP server
/// endpoint. What goes past a limit is counted (`limits` in the status) and raises an alarm;
/// no sample is lost for it: past the publisher limit a sample is put without a publisher, past
/// the channel limit a record is kept on the input's raw channel only.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Zenoh publishers declared per input.
    pub zenoh_publishers: usize,
    /// JSON channels per input in the recording.
    pub mcap_channels: usize,
    /// Sources (`sysid/compid`) listed per link in the status.
    pub status_sources: usize,
    /// Clients at once per TCP server endpoint.
    pub tcp_clients: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            zenoh_publishers: 1024,
            mcap_channels: 512,
            status_sources: 64,
            tcp_clients: 8,
        }
    }
}

impl Default for HealthConfig {
    fn default() -> Self {
        HealthConfig {
            status_ms: default_status_ms(),
            link_timeout_ms: default_link_timeout_ms(),
        }
    }
}

fn default_status_ms() -> u64 {
    1000
}
fn default_link_timeout_ms() -> u64 {
    3000
}

impl Config {
    /// Reads, parses and validates a file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates `text`; `path` names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let de = toml::de::Deserializer::parse(text).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let cfg: Config = serde_path_to_error::deserialize(de).map_err(|e| ConfigError::Parse {
            path: path.to_owned(),
            message: format!("{}: {}", e.path(), e.inner().message()),
        })?;
        cfg.validate(path)?;
        Ok(cfg)
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let bad = |key: String, reason: &str| ConfigError::Invalid {
            path: path.to_owned(),
            key,
            reason: reason.into(),
        };
        if self.name.is_empty() || !is_key_chunk(&self.name) {
            return Err(bad("name".into(), "must be a non-empty key chunk"));
        }
        let l = &self.limits;
        for (key, v) in [
            ("limits.zenoh_publishers", l.zenoh_publishers),
            ("limits.mcap_channels", l.mcap_channels),
            ("limits.status_sources", l.status_sources),
            ("limits.tcp_clients", l.tcp_clients),
        ] {
            if v == 0 {
                return Err(bad(key.into(), "must be at least 1"));
            }
        }
        let mut names = std::collections::BTreeSet::new();
        let mut link = |key: String, name: &str| -> Result<(), ConfigError> {
            if !is_key_chunk(name) {
                return Err(bad(
                    key,
                    "must be non-empty, without '/', '*', '$', '?', '#'",
                ));
            }
            if !names.insert(name.to_owned()) {
                return Err(bad(key, "names another input too"));
            }
            Ok(())
        };
        for (i, s) in self.input.mavlink_serial.iter().enumerate() {
            link(format!("input.mavlink_serial[{i}].name"), &s.name)?;
            let bauds = s.baud.list();
            if bauds.is_empty() || bauds.contains(&0) {
                return Err(bad(
                    format!("input.mavlink_serial[{i}].baud"),
                    "needs at least one non-zero rate",
                ));
            }
            if s.probe_ms == 0 {
                return Err(bad(
                    format!("input.mavlink_serial[{i}].probe_ms"),
                    "must be positive",
                ));
            }
            s.filters
                .validate()
                .map_err(|e| bad(format!("input.mavlink_serial[{i}].filters"), &e.to_string()))?;
            if let Some(sg) = &s.signing {
                sg.key().map_err(|e| {
                    bad(format!("input.mavlink_serial[{i}].signing"), &e.to_string())
                })?;
            }
        }
        let udp = self
            .input
            .mavlink_udp
            .iter()
            .map(|s| ("mavlink_udp", &s.name, &s.filters, &s.signing));
        let tcp = self
            .input
            .mavlink_tcp
            .iter()
            .map(|s| ("mavlink_tcp", &s.name, &s.filters, &s.signing));
        let mut index = std::collections::HashMap::new();
        for (table, name, filters, signing) in udp.chain(tcp) {
            let i = index.entry(table).or_insert(0usize);
            let at = format!("input.{table}[{i}]");
            *i += 1;
            link(format!("{at}.name"), name)?;
            filters
                .validate()
                .map_err(|e| bad(format!("{at}.filters"), &e.to_string()))?;
            if let Some(sg) = signing {
                sg.key()
                    .map_err(|e| bad(format!("{at}.signing"), &e.to_string()))?;
            }
        }
        for (i, c) in self.input.can.iter().enumerate() {
            link(format!("input.can[{i}].name"), &c.name)?;
            c.address
                .parse::<transport::CanAddress>()
                .map_err(|e| bad(format!("input.can[{i}].address"), &e.to_string()))?;
            if let Some(dbc) = &c.dbc {
                let text = std::fs::read(dbc)
                    .map_err(|e| bad(format!("input.can[{i}].dbc"), &e.to_string()))?;
                protocols::dbc::Database::from_bytes(&text)
                    .map_err(|e| bad(format!("input.can[{i}].dbc"), &e.to_string()))?;
            }
        }
        for (i, s) in self.input.nmea_serial.iter().enumerate() {
            link(format!("input.nmea_serial[{i}].name"), &s.name)?;
            if s.baud == 0 {
                return Err(bad(
                    format!("input.nmea_serial[{i}].baud"),
                    "must be positive",
                ));
            }
        }
        let p = &self.output.zenoh.prefix;
        if !p.is_empty()
            && (!p.ends_with('/') || p.starts_with('/') || p.contains(['*', '$', '?', '#']))
        {
            return Err(bad(
                "output.zenoh.prefix".into(),
                "must be empty or end with '/' (no leading '/', no wildcards)",
            ));
        }
        if let Some(m) = &self.output.mcap {
            if m.rotate_size_mb == 0 {
                return Err(bad("output.mcap.rotate_size_mb".into(), "must be positive"));
            }
            if !(m.rotate_minutes.is_finite() && m.rotate_minutes > 0.0) {
                return Err(bad(
                    "output.mcap.rotate_minutes".into(),
                    "must be a positive number",
                ));
            }
            if m.min_free_mb < MIN_FREE_FLOOR_MB {
                return Err(bad(
                    "output.mcap.min_free_mb".into(),
                    &format!(
                        "must be at least {MIN_FREE_FLOOR_MB}: a log that fills the disk takes \
                         the system (and the log's own summary) with it"
                    ),
                ));
            }
            if m.flush_ms == 0 || m.flush_ms > 1000 {
                return Err(bad("output.mcap.flush_ms".into(), "must be in 1..=1000"));
            }
        }
        for (i, f) in self.output.mavlink_forward.iter().enumerate() {
            link(format!("output.mavlink_forward[{i}].name"), &f.name)?;
            let given = [f.udp, f.tcp_connect, f.tcp_listen]
                .iter()
                .filter(|a| a.is_some())
                .count();
            if given != 1 {
                return Err(bad(
                    format!("output.mavlink_forward[{i}]"),
                    "give exactly one of udp, tcp_connect, tcp_listen",
                ));
            }
            if f.bind.is_some() && f.udp.is_none() {
                return Err(bad(
                    format!("output.mavlink_forward[{i}].bind"),
                    "only with udp",
                ));
            }
            f.filters.validate().map_err(|e| {
                bad(
                    format!("output.mavlink_forward[{i}].filters"),
                    &e.to_string(),
                )
            })?;
            if let Some(s) = &f.signing {
                s.key().map_err(|e| {
                    bad(
                        format!("output.mavlink_forward[{i}].signing"),
                        &e.to_string(),
                    )
                })?;
            }
        }
        if let Some(f) = &self.output.foxglove {
            FoxgloveOut::check_listen(f.listen)
                .map_err(|e| bad("output.foxglove.listen".into(), &e))?;
        }
        if let Some(b) = &self.command.board_link {
            let inputs = self
                .input
                .mavlink_serial
                .iter()
                .map(|s| &s.name)
                .chain(self.input.mavlink_udp.iter().map(|s| &s.name))
                .chain(self.input.mavlink_tcp.iter().map(|s| &s.name));
            if !inputs.into_iter().any(|n| n == b) {
                return Err(bad(
                    "command.board_link".into(),
                    &format!("`{b}` is not the name of a MAVLink input"),
                ));
            }
        }
        for (i, n) in self.command.commands_from.iter().enumerate() {
            let known = n == "zenoh_mavlink_in"
                || self.input.mavlink_serial.iter().any(|s| &s.name == n)
                || self.input.mavlink_udp.iter().any(|s| &s.name == n)
                || self.input.mavlink_tcp.iter().any(|s| &s.name == n)
                || self.output.mavlink_forward.iter().any(|s| &s.name == n);
            if !known {
                return Err(bad(
                    format!("command.commands_from[{i}]"),
                    &format!(
                        "`{n}` is not a MAVLink link (an input, a forward endpoint or zenoh_mavlink_in)"
                    ),
                ));
            }
        }
        if let Err(e) = self.command.commander().validate() {
            return Err(bad(format!("command.{e}"), "invalid"));
        }
        if self.health.status_ms == 0 {
            return Err(bad("health.status_ms".into(), "must be positive"));
        }
        self.zenoh_config()
            .map_err(|e| bad("zenoh".into(), &e.to_string()))?;
        if let Some(open) = self.unauthenticated_listen()
            && !self.output.zenoh.allow_unauthenticated
        {
            return Err(bad(
                "zenoh.listen.endpoints".into(),
                &format!(
                    "{open} is reachable from outside this machine and zenoh.access_control is \
                     not enabled: anyone on that network could command the board. Enable \
                     access control (with TLS), listen on loopback only, or set \
                     output.zenoh.allow_unauthenticated = true"
                ),
            ));
        }
        Ok(())
    }

    /// The first listen endpoint of `[zenoh]` outside loopback, when Zenoh access control is
    /// not enabled (the gateway would take commands from anyone who reaches it).
    pub fn unauthenticated_listen(&self) -> Option<String> {
        let acl_on = self
            .zenoh
            .get("access_control")
            .and_then(|a| a.get("enabled"))
            .and_then(toml::Value::as_bool)
            == Some(true);
        if acl_on {
            return None;
        }
        listen_endpoints(&self.zenoh)
            .into_iter()
            .find(|e| !is_local_endpoint(e))
    }

    /// The zenoh configuration: the `[zenoh]` table as zenoh's JSON5, with multicast scouting
    /// off unless the table says otherwise.
    pub fn zenoh_config(&self) -> Result<zenoh::Config, zenoh::Error> {
        let mut value = serde_json::to_value(&self.zenoh)?;
        let top = value.as_object_mut().expect("a table");
        // Zenoh's default in peer mode is `tcp/[::]:0`: every interface, a random port.
        let listen = top.entry("listen").or_insert_with(|| serde_json::json!({}));
        if let Some(l) = listen.as_object_mut() {
            l.entry("endpoints")
                .or_insert_with(|| serde_json::json!([]));
        }
        let scouting = top
            .entry("scouting")
            .or_insert_with(|| serde_json::json!({}));
        if let Some(s) = scouting.as_object_mut() {
            for kind in ["multicast", "gossip"] {
                let k = s.entry(kind).or_insert_with(|| serde_json::json!({}));
                if let Some(m) = k.as_object_mut() {
                    m.entry("enabled").or_insert(serde_json::Value::Bool(false));
                }
            }
        }
        zenoh::Config::from_json5(&value.to_string())
    }
}

/// Every listen endpoint of a `[zenoh]` table (`listen.endpoints` as a list, or per mode).
fn listen_endpoints(zenoh: &toml::Table) -> Vec<String> {
    let Some(e) = zenoh.get("listen").and_then(|l| l.get("endpoints")) else {
        return Vec::new();
    };
    let lists: Vec<&toml::Value> = match e {
        toml::Value::Table(per_mode) => per_mode.values().collect(),
        other => vec![other],
    };
    lists
        .into_iter()
        .filter_map(toml::Value::as_array)
        .flatten()
        .filter_map(|v| v.as_str().map(str::to_owned))
        .collect()
}

/// Whether a Zenoh endpoint (`proto/address[?meta][#config]`) can be reached only from this
/// machine: a loopback IP address, `localhost`, or a Unix socket / pipe.
pub fn is_local_endpoint(endpoint: &str) -> bool {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return false;
    };
    if proto.starts_with("unixsock") || proto.starts_with("unixpipe") || proto == "vsock" {
        return true;
    }
    let addr = rest.split(['?', '#']).next().unwrap_or("");
    if let Ok(a) = addr.parse::<SocketAddr>() {
        return a.ip().is_loopback();
    }
    // `host:port` with a name: only `localhost` is known to stay on the machine.
    addr.rsplit_once(':')
        .is_some_and(|(host, _)| host.eq_ignore_ascii_case("localhost"))
}

/// Whether a configuration key names a secret: a signing key given inline (`key_hex`), a TLS
/// private key given inline or a password (in `[zenoh]`).
fn is_secret_key(key: &str) -> bool {
    let k = key.to_ascii_lowercase();
    k == "key_hex" || k.contains("private_key") || k.contains("password") || k.contains("secret")
}

/// The configuration text as it may be stored (in every MCAP file) or shown: every secret's
/// value replaced by `"<redacted>"`, everything else (comments included) as written. Text that
/// does not parse is not returned at all (it could hold a secret in a form not recognised).
pub fn redacted(text: &str) -> Option<String> {
    fn walk_table(t: &mut dyn toml_edit::TableLike) {
        for (k, item) in t.iter_mut() {
            if is_secret_key(k.get()) && !item.is_table_like() {
                *item = toml_edit::value("<redacted>");
            } else {
                walk_item(item);
            }
        }
    }
    fn walk_item(item: &mut toml_edit::Item) {
        match item {
            toml_edit::Item::Table(t) => walk_table(t),
            toml_edit::Item::ArrayOfTables(a) => a.iter_mut().for_each(|t| walk_table(t)),
            toml_edit::Item::Value(v) => walk_value(v),
            toml_edit::Item::None => {}
        }
    }
    fn walk_value(v: &mut toml_edit::Value) {
        match v {
            toml_edit::Value::InlineTable(t) => walk_table(t),
            toml_edit::Value::Array(a) => a.iter_mut().for_each(walk_value),
            _ => {}
        }
    }
    let mut doc: toml_edit::DocumentMut = text.parse().ok()?;
    walk_table(doc.as_table_mut());
    Some(doc.to_string())
}

/// A name usable as one chunk of a key expression.
pub fn is_key_chunk(s: &str) -> bool {
    !s.is_empty() && !s.contains(['/', '*', '$', '?', '#'])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Config, ConfigError> {
        Config::parse(s, Path::new("t.toml"))
    }

    #[test]
    fn a_full_file_parses() {
        let c = parse(
            r#"
name = "boat"
[[input.mavlink_serial]]
name = "radio"
path = "/dev/ttyUSB0"
baud = [57600, 115200]
[[input.mavlink_udp]]
name = "udp"
listen = "127.0.0.1:14551"
[[input.can]]
name = "can0"
address = "socketcand:127.0.0.1:29536/can0"
[output.zenoh]
prefix = "boat/"
[output.mcap]
dir = "logs"
[zenoh]
mode = "peer"
listen.endpoints = ["tcp/127.0.0.1:17447"]
"#,
        )
        .unwrap();
        assert_eq!(c.input.mavlink_serial[0].baud.list(), vec![57600, 115200]);
        assert_eq!(c.output.zenoh.prefix, "boat/");
        assert_eq!(c.output.zenoh.telemetry, Congestion::Drop);
        let block = parse("[output.zenoh]\ntelemetry = \"block\"\n").unwrap();
        assert_eq!(
            block.output.zenoh.telemetry.zenoh(),
            zenoh::qos::CongestionControl::Block
        );
        let m = c.output.mcap.unwrap();
        assert_eq!(m.rotate_size_mb, 512);
        assert_eq!(m.rotate_after(), Duration::from_secs(3600));
        let m = parse("[output.mcap]\ndir = \"x\"\nrotate_minutes = 0.5\n")
            .unwrap()
            .output
            .mcap
            .unwrap();
        assert_eq!(m.rotate_after(), Duration::from_secs(30));
        let e = parse("[output.mcap]\ndir = \"x\"\nrotate_minutes = -1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("output.mcap.rotate_minutes"), "{e}");
    }

    /// The inodes of the TCP sockets this process listens on.
    fn listening_inodes() -> std::collections::BTreeSet<String> {
        let mine: std::collections::BTreeSet<String> = std::fs::read_dir("/proc/self/fd")
            .unwrap()
            .flatten()
            .filter_map(|e| std::fs::read_link(e.path()).ok())
            .filter_map(|l| {
                let l = l.to_string_lossy().into_owned();
                Some(l.strip_prefix("socket:[")?.strip_suffix(']')?.to_owned())
            })
            .collect();
        let mut out = std::collections::BTreeSet::new();
        for table in ["/proc/self/net/tcp", "/proc/self/net/tcp6"] {
            let text = std::fs::read_to_string(table).unwrap_or_default();
            for line in text.lines().skip(1) {
                let f: Vec<&str> = line.split_whitespace().collect();
                // st 0A is LISTEN; the inode is the tenth field.
                if f.len() > 9 && f[3] == "0A" && mine.contains(f[9]) {
                    out.insert(f[9].to_owned());
                }
            }
        }
        out
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_config_without_a_zenoh_table_listens_nowhere() {
        // zenoh's own default in peer mode is `tcp/[::]:0`: every interface, gossip on.
        for text in ["", "[zenoh]\nmode = \"peer\"\n"] {
            let c = parse(text).unwrap();
            let z = c.zenoh_config().unwrap();
            assert_eq!(z.get_json("listen/endpoints").unwrap(), "[]", "{text:?}");
            assert_eq!(
                z.get_json("scouting/gossip/enabled").unwrap(),
                "false",
                "{text:?}"
            );
            let before = listening_inodes();
            let s = zenoh::open(z).await.unwrap();
            let after = listening_inodes();
            let new: Vec<_> = after.difference(&before).collect();
            assert!(new.is_empty(), "{text:?}: listening sockets {new:?}");
            s.close().await.unwrap();
        }
    }

    #[test]
    fn listening_outside_loopback_without_access_control_is_refused() {
        let e = parse("[zenoh]\nmode = \"peer\"\nlisten.endpoints = [\"tcp/0.0.0.0:7447\"]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("zenoh.listen.endpoints"), "{e}");
        assert!(e.contains("tcp/0.0.0.0:7447"), "{e}");
        let per_mode = "[zenoh]\nmode = \"peer\"\nlisten.endpoints.peer = [\"tcp/127.0.0.1:1\", \"tls/192.168.2.5:7447\"]\n";
        assert!(parse(per_mode).is_err());
        // Loopback, a Unix socket: fine.
        for ok in [
            "tcp/127.0.0.1:7447",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "unixsock-stream//tmp/z.sock",
        ] {
            let text = format!("[zenoh]\nmode = \"peer\"\nlisten.endpoints = [\"{ok}\"]\n");
            let c = parse(&text).unwrap_or_else(|e| panic!("{ok}: {e}"));
            assert_eq!(c.unauthenticated_listen(), None);
        }
        // Explicitly allowed: accepted, and remembered (the status says so).
        let c = parse("[output.zenoh]\nallow_unauthenticated = true\n[zenoh]\nmode = \"peer\"\nlisten.endpoints = [\"tcp/0.0.0.0:7447\"]\n").unwrap();
        assert_eq!(
            c.unauthenticated_listen().as_deref(),
            Some("tcp/0.0.0.0:7447")
        );
        // With access control on: accepted.
        let c = parse("[zenoh]\nmode = \"peer\"\nlisten.endpoints = [\"tcp/0.0.0.0:7447\"]\naccess_control.enabled = true\naccess_control.default_permission = \"deny\"\n").unwrap();
        assert_eq!(c.unauthenticated_listen(), None);
    }

    #[test]
    fn the_recorded_config_has_every_secret_redacted_and_the_rest_as_written() {
        let key = "5a".repeat(32);
        let text = format!(
            r#"# the boat's gateway
name = "boat"
[[input.mavlink_serial]]
name = "radio"
path = "/dev/ttyUSB0"
signing = {{ key_hex = "{key}", link_id = 1 }}
[[output.mavlink_forward]]
name = "qgc"
udp = "127.0.0.1:14550"
[output.mavlink_forward.signing]
key_hex = "{key}"  # inline
[zenoh.transport.link.tls]
connect_private_key_base64 = "LS0tLS1CRUdJTi..."
[zenoh.transport.auth.usrpwd]
user = "gw"
password = "hunter2"
"#
        );
        let r = redacted(&text).unwrap();
        for secret in [key.as_str(), "LS0tLS1CRUdJTi", "hunter2"] {
            assert!(!r.contains(secret), "{secret} left in:\n{r}");
        }
        assert_eq!(r.matches("<redacted>").count(), 4, "{r}");
        assert!(r.starts_with("# the boat's gateway\n"), "{r}");
        assert!(r.contains("user = \"gw\""), "{r}");
        assert!(r.contains("link_id = 1"), "{r}");
        assert_eq!(redacted("key_hex = "), None);
    }

    #[test]
    fn the_example_files_are_valid() {
        use std::os::unix::fs::PermissionsExt;
        // boat.toml reads its key from /etc/salvage/board.key: one of this test's own here.
        let dir = tempfile::tempdir().unwrap();
        let key = dir.path().join("board.key");
        std::fs::write(&key, "5a".repeat(32)).unwrap();
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o600)).unwrap();
        let boat_text = include_str!("../config/boat.toml")
            .replace("/etc/salvage/board.key", &key.display().to_string());
        for (name, text) in [
            ("boat.toml", boat_text.as_str()),
            ("loopback.toml", include_str!("../config/loopback.toml")),
        ] {
            Config::parse(text, Path::new(name)).unwrap_or_else(|e| panic!("{e}"));
        }
        let boat = Config::parse(&boat_text, Path::new("boat.toml")).unwrap();
        // As shipped: no listening, the board's link named and signed with a key file.
        assert_eq!(boat.unauthenticated_listen(), None);
        assert_eq!(boat.command.board_link.as_deref(), Some("radio"));
        let sg = boat.input.mavlink_serial[0].signing.as_ref().unwrap();
        assert!(sg.key_file.is_some() && sg.key_hex.is_none());
        let z = boat.zenoh_config().unwrap();
        assert_eq!(z.get_json("listen/endpoints").unwrap(), "[]");
        assert_eq!(z.get_json("mode").unwrap(), "\"client\"");
        zenoh::Config::from_json5(include_str!("../config/boat-router.json5"))
            .unwrap_or_else(|e| panic!("boat-router.json5: {e}"));
    }

    #[test]
    fn errors_name_the_key() {
        let e = parse("[[input.mavlink_serial]]\nname = \"a\"\npath = \"/x\"\nbuad = 9600\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("buad"), "{e}");
        let e = parse("[output.mcap]\ndir = \"x\"\nmin_free_mb = 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("output.mcap.min_free_mb"), "{e}");
        let e = parse("[output.mcap]\ndir = \"x\"\nflush_ms = 5000\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("output.mcap.flush_ms"), "{e}");
        let e = parse("[[input.can]]\nname = \"c\"\naddress = \"bogus:1\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("input.can[0].address"), "{e}");
        let e = parse("[output.zenoh]\nprefix = \"x\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("output.zenoh.prefix"), "{e}");
        let e = parse("[output.zenoh]\ntelemetry = \"maybe\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("output.zenoh.telemetry"), "{e}");
        let e = parse("[zenoh]\nmode = \"wizard\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("zenoh"), "{e}");
        let e = parse("[[input.mavlink_udp]]\nname = \"a\"\nlisten = \"127.0.0.1:1\"\n[[input.mavlink_tcp]]\nname = \"a\"\nconnect = \"127.0.0.1:2\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("input.mavlink_tcp[0].name"), "{e}");
        let e = parse("[[output.mavlink_forward]]\nname = \"q\"\ntcp_listen = \"127.0.0.1:5760\"\nudp = \"127.0.0.1:14550\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("output.mavlink_forward[0]"), "{e}");
        let c =
            parse("[[output.mavlink_forward]]\nname = \"q\"\ntcp_listen = \"127.0.0.1:5760\"\n")
                .unwrap();
        assert_eq!(
            c.output.mavlink_forward[0].tcp_listen,
            Some("127.0.0.1:5760".parse().unwrap())
        );
    }
}
