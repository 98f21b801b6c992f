//! The Foxglove output: the recording's channels (JSON with their schemas, the raw frames with
//! their encodings) served live over the Foxglove WebSocket protocol (`foxglove/ws-protocol`),
//! by the official SDK's server. The live gateway (`[output.foxglove]`) and `gateway replay --to
//! foxglove:HOST:PORT` both publish through one [`Foxglove`]: a topic here is the recording's
//! topic, so a Foxglove layout made for our MCAP files works on both.
//!
//! The protocol has no authentication and carries the whole recording: the server listens on a
//! loopback address only (an engineer on another machine reaches it through an SSH tunnel).
//! Each client has the SDK's bounded backlog: a viewer that cannot keep up loses messages, the
//! gateway and the replay never wait for it.

use foxglove::websocket::{Capability, PlaybackControlRequest, PlaybackState, ServerListener};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

/// Why the output could not start.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    /// Not a loopback address ([`crate::config::FoxgloveOut::check_listen`] says why).
    #[error("{0}")]
    NotLoopback(String),
    /// The server did not start (the port is taken, ...).
    #[error("starting the Foxglove WebSocket server on {addr}: {reason}")]
    Start {
        /// Where.
        addr: SocketAddr,
        /// The SDK's error.
        reason: String,
    },
}

/// A channel as the recording has it.
#[derive(Debug, Clone, Copy)]
pub struct ChannelRef<'a> {
    /// The recording's topic.
    pub topic: &'a str,
    /// Message encoding (`json`, `mavlink`, `candump`, `nmea0183`).
    pub encoding: &'a str,
    /// Schema name, schema encoding and schema text, if it has one.
    pub schema: Option<(&'a str, &'a str, &'a [u8])>,
}

impl<'a> From<&'a crate::recorder::ChannelSpec> for ChannelRef<'a> {
    fn from(c: &'a crate::recorder::ChannelSpec) -> Self {
        use crate::recorder::ChannelKind;
        match &c.kind {
            ChannelKind::Raw(encoding) => ChannelRef {
                topic: &c.topic,
                encoding,
                schema: None,
            },
            // As the recorder writes them (logbook's JSON channels).
            ChannelKind::Json(name, schema) => ChannelRef {
                topic: &c.topic,
                encoding: logbook::JSON_ENCODING,
                schema: Some((name, logbook::JSON_SCHEMA_ENCODING, schema.as_bytes())),
            },
        }
    }
}

impl<'a> From<&'a logbook::ChannelInfo> for ChannelRef<'a> {
    fn from(c: &'a logbook::ChannelInfo) -> Self {
        ChannelRef {
            topic: &c.topic,
            encoding: &c.message_encoding,
            schema: c
                .schema
                .as_deref()
                .map(|s| (s.name.as_str(), s.encoding.as_str(), s.data.as_slice())),
        }
    }
}

/// The app's playback controls: each request is passed on, and answered at once with the
/// state it leads to (the protocol wants the answer in the same exchange).
pub type OnRequest = Box<dyn Fn(PlaybackControlRequest) -> PlaybackState + Send + Sync>;

/// A replay's place in time, for Foxglove's timeline and playback controls.
pub struct Playback {
    /// The recording's range, ns since the epoch.
    pub range: (u64, u64),
    /// What a control request does.
    pub on_request: OnRequest,
}

/// The server and its channels.
pub struct Foxglove {
    ctx: Arc<Context>,
    server: foxglove::WebSocketServerHandle,
    /// By topic; `None`: the SDK refused the channel (said once on stderr).
    channels: Mutex<HashMap<String, Option<Arc<RawChannel>>>>,
}

impl std::fmt::Debug for Foxglove {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Foxglove")
            .field("port", &self.server.port())
            .finish_non_exhaustive()
    }
}

/// Passes the Foxglove app's playback controls to the replay.
struct Controls(OnRequest);

impl ServerListener for Controls {
    fn on_playback_control_request(
        &self,
        request: PlaybackControlRequest,
    ) -> Option<PlaybackState> {
        Some((self.0)(request))
    }
}

impl Foxglove {
    /// Starts the server on `listen` (loopback only). `name` is what the app shows; with
    /// `playback` (a replay) the server offers the app's timeline and playback controls.
    pub async fn start(
        listen: SocketAddr,
        name: &str,
        playback: Option<Playback>,
    ) -> Result<Foxglove, FoxgloveError> {
        crate::config::FoxgloveOut::check_listen(listen).map_err(FoxgloveError::NotLoopback)?;
        let ctx = Context::new();
        let mut server = WebSocketServer::new()
            .context(&ctx)
            .name(name)
            .bind(listen.ip().to_string(), listen.port());
        if let Some(p) = playback {
            server = server
                .capabilities([Capability::Time, Capability::PlaybackControl])
                .playback_time_range(p.range.0, p.range.1)
                .listener(Arc::new(Controls(p.on_request)));
        }
        let server = server.start().await.map_err(|e| FoxgloveError::Start {
            addr: listen,
            reason: e.to_string(),
        })?;
        Ok(Foxglove {
            ctx,
            server,
            channels: Mutex::new(HashMap::new()),
        })
    }

    /// The port it listens on (the one asked for, or the one given for port 0).
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// Sends one message on its channel (advertised on first use) to the clients subscribed to
    /// it; `log_ns` is its log time, ns since the epoch.
    pub fn log(&self, ch: ChannelRef<'_>, log_ns: u64, data: &[u8]) {
        if let Some(c) = self.declare(ch) {
            c.log_with_meta(data, PartialMetadata::with_log_time(log_ns));
        }
    }

    /// Advertises a channel before its first message (a replay knows its channels at the start:
    /// the app can subscribe before anything plays); `None` if the SDK refused it.
    pub fn declare(&self, ch: ChannelRef<'_>) -> Option<Arc<RawChannel>> {
        let Ok(mut channels) = self.channels.lock() else {
            return None;
        };
        match channels.get(ch.topic) {
            Some(c) => c.clone(),
            None => {
                let c = self.advertise(ch);
                channels.insert(ch.topic.to_owned(), c.clone());
                c
            }
        }
    }

    fn advertise(&self, ch: ChannelRef<'_>) -> Option<Arc<RawChannel>> {
        let mut b = ChannelBuilder::new(ch.topic)
            .context(&self.ctx)
            .message_encoding(ch.encoding);
        if let Some((name, encoding, data)) = ch.schema {
            b = b.schema(Schema::new(name, encoding, data.to_vec()));
        }
        match b.build_raw() {
            Ok(c) => Some(c),
            Err(e) => {
                eprintln!(
                    "warning: Foxglove output: channel {} not advertised: {e}",
                    ch.topic
                );
                None
            }
        }
    }

    /// A replay's position: the app's clock follows it.
    pub fn time(&self, position_ns: u64) {
        self.server.broadcast_time(position_ns);
    }

    /// A replay's state when it changed of its own (the end, a terminal's key, a query).
    pub fn playback_state(&self, state: PlaybackState) {
        self.server.broadcast_playback_state(state);
    }

    /// Stops the server: clients are disconnected.
    pub async fn stop(self) {
        self.server.stop().wait().await;
    }
}
