//! `gateway run`: opens the recorder and the Zenoh session (retried in the background, so
//! recording starts at once), starts every input, publishes the status, and on cancellation
//! stops the inputs and finishes the current MCAP file.

use crate::cancel::Cancel;
use crate::clock::now_ns;
use crate::command::{CommandKind, Commander, SalvageCommand};
use crate::config::Config;
use crate::forward;
use crate::health::Health;
use crate::hub::{HubBuilder, ToHub};
use crate::input;
use crate::input::HubPort;
use crate::keys::Keys;
use crate::mavjson::Catalogue;
use crate::outputs::Outputs;
use crate::recorder::{Attachment, ChannelKind, ChannelSpec, Record, Recorder};
use crate::route::LinkId;
use crate::signing::{LinkSigning, SigningConfig};
use crate::trust::{Board, Gate, Verdict};
use std::collections::BTreeMap;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};
use thiserror::Error;
use zenoh::Wait;

/// Why the gateway could not start.
#[derive(Debug, Error)]
pub enum RunError {
    /// The MAVLink definitions did not parse.
    #[error(transparent)]
    Catalogue(#[from] crate::mavjson::CatalogueError),
    /// A DBC file did not load.
    #[error("input.can[{index}].dbc: {reason}")]
    Dbc {
        /// Which input.
        index: usize,
        /// Why.
        reason: String,
    },
    /// The recorder could not start (its folder cannot be made).
    #[error("output.mcap.dir {path}: {source}")]
    Recorder {
        /// The folder.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The Foxglove output could not start.
    #[error("output.foxglove: {0}")]
    Foxglove(#[from] crate::foxglove::FoxgloveError),
    /// A MAVLink link could not be set up (filters, signing key).
    #[error("{0}")]
    Link(String),
    /// The zenoh configuration was refused.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Runs the gateway until `cancel` turns true. `config_text` (the file as given) is stored in
/// every log, its secrets redacted ([`crate::config::redacted`]).
pub async fn run(cfg: Config, config_text: String, cancel: Cancel) -> Result<(), RunError> {
    let catalogue = Arc::new(Catalogue::load()?);
    let health = Health::new(&cfg.name);
    let keys = Keys::new(&cfg.output.zenoh.prefix);
    if let Some(open) = cfg.unauthenticated_listen() {
        // Allowed by `output.zenoh.allow_unauthenticated` (validation refuses it otherwise).
        health.alarm(format!(
            "zenoh listens on {open} without access control (output.zenoh.allow_unauthenticated): \
             anyone who reaches it may command the board"
        ));
    }

    // DBC catalogues, loaded before anything opens.
    let mut dbcs = Vec::new();
    for (index, c) in cfg.input.can.iter().enumerate() {
        let (name, text) = match &c.dbc {
            Some(p) => (
                p.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "catalogue.dbc".into()),
                std::fs::read_to_string(p).map_err(|e| RunError::Dbc {
                    index,
                    reason: format!("{}: {e}", p.display()),
                })?,
            ),
            None => (
                "salvage.dbc".to_owned(),
                protocols::dbc::SALVAGE_DBC.to_owned(),
            ),
        };
        let db = protocols::dbc::Database::parse(&text).map_err(|e| RunError::Dbc {
            index,
            reason: e.to_string(),
        })?;
        dbcs.push((format!("can/{}/{name}", c.name), text, db));
    }

    // Recorder.
    let mut recorder = None;
    let mut recorder_tx = None;
    if let Some(m) = &cfg.output.mcap {
        let mut attachments: Vec<Attachment> =
            protocols::mavlink::dialect::definitions::DEFINITION_FILES
                .iter()
                .map(|(name, text)| Attachment {
                    name: format!("mavlink/{name}"),
                    media_type: "application/xml".into(),
                    data: Arc::from(text.as_bytes()),
                })
                .collect();
        for (name, text, _) in &dbcs {
            attachments.push(Attachment {
                name: name.clone(),
                media_type: "text/plain; dbc".into(),
                data: Arc::from(text.as_bytes()),
            });
        }
        // Secrets (signing keys, TLS private keys, passwords) never reach a log.
        if let Some(text) = crate::config::redacted(&config_text) {
            attachments.push(Attachment {
                name: "gateway.toml".into(),
                media_type: "application/toml".into(),
                data: Arc::from(text.as_bytes()),
            });
        }
        let metadata = BTreeMap::from([
            ("gateway".to_owned(), cfg.name.clone()),
            ("version".to_owned(), env!("CARGO_PKG_VERSION").to_owned()),
            (
                "mavlink_dialects".to_owned(),
                "salvage (mavlink/salvage.xml), ardupilotmega, common".to_owned(),
            ),
        ]);
        let (r, tx) = Recorder::start(
            m.clone(),
            cfg.name.clone(),
            attachments,
            metadata,
            health.clone(),
            65536,
        )
        .map_err(|source| RunError::Recorder {
            path: m.dir.display().to_string(),
            source,
        })?;
        recorder = Some(r);
        recorder_tx = Some(tx);
    }

    let foxglove = match &cfg.output.foxglove {
        Some(f) => Some(Arc::new(
            crate::foxglove::Foxglove::start(f.listen, &cfg.name, None).await?,
        )),
        None => None,
    };

    let zconfig = cfg
        .zenoh_config()
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let outputs = Outputs {
        session: Arc::new(OnceLock::new()),
        keys: keys.clone(),
        records: crate::outputs::Records {
            mcap: recorder_tx,
            foxglove: foxglove.clone(),
        },
        health: health.clone(),
        catalogue,
        telemetry: cfg.output.zenoh.telemetry.zenoh(),
        limits: cfg.limits.clone(),
    };

    let mut tasks = Vec::new();
    // The MAVLink hub: router, signing, commander.
    let mut hub = HubBuilder::new(
        cfg.command.system_id,
        cfg.command.component_id,
        health.clone(),
    );
    let signing_of = |s: &Option<SigningConfig>| -> Result<LinkSigning, RunError> {
        match s {
            None => Ok(LinkSigning::unsigned()),
            Some(c) => Ok(LinkSigning::signed(
                c.key().map_err(|e| RunError::Link(e.to_string()))?,
                c,
            )),
        }
    };
    // Where the board lives: frames of its system id are believed only from there.
    let board = Board::new(cfg.command.target_system);
    let board_link = cfg.command.board_link.clone();
    hub.guard_board(cfg.command.target_system);
    let may_command = |name: &str| cfg.command.commands_from.iter().any(|n| n == name);
    // Each MAVLink link: a router link in the hub (which signs what is written to it) and a
    // gate in its driver (which checks what it receives, with a signing state of its own).
    let port_of = |hub: &mut HubBuilder,
                   name: &str,
                   kind: &'static str,
                   filters: crate::route::LinkFilters,
                   signing: &Option<SigningConfig>,
                   input: bool,
                   what: &str|
     -> Result<HubPort, RunError> {
        let (id, rx) = hub
            .add_link(name, kind, filters, signing_of(signing)?, true)
            .map_err(|e| RunError::Link(format!("{what} {name}: {e}")))?;
        if input && board_link.as_deref() == Some(name) {
            board.fix(id);
        }
        if may_command(name) {
            hub.allow_commands(id);
        }
        Ok(HubPort {
            id,
            tx: hub.sender(),
            rx: rx.expect("writable"),
            gate: Gate::new(id, input, signing_of(signing)?, board.clone()),
        })
    };
    let mut ports = Vec::new();
    for c in &cfg.input.mavlink_serial {
        let p = port_of(
            &mut hub,
            &c.name,
            "mavlink_serial",
            c.filters.clone(),
            &c.signing,
            true,
            "input.mavlink_serial",
        )?;
        ports.push(p);
    }
    let mut udp_ports = Vec::new();
    for c in &cfg.input.mavlink_udp {
        let p = port_of(
            &mut hub,
            &c.name,
            "mavlink_udp",
            c.filters.clone(),
            &c.signing,
            true,
            "input.mavlink_udp",
        )?;
        udp_ports.push(p);
    }
    let mut tcp_ports = Vec::new();
    for c in &cfg.input.mavlink_tcp {
        let p = port_of(
            &mut hub,
            &c.name,
            "mavlink_tcp",
            c.filters.clone(),
            &c.signing,
            true,
            "input.mavlink_tcp",
        )?;
        tcp_ports.push(p);
    }
    for (c, port) in cfg.input.mavlink_serial.clone().into_iter().zip(ports) {
        tasks.push(tokio::spawn(input::mavlink_serial(
            c,
            outputs.clone(),
            Some(port),
            cancel.clone(),
        )));
    }
    for (c, port) in cfg.input.mavlink_udp.clone().into_iter().zip(udp_ports) {
        tasks.push(tokio::spawn(input::mavlink_udp(
            c,
            outputs.clone(),
            Some(port),
            cancel.clone(),
        )));
    }
    for (c, port) in cfg.input.mavlink_tcp.clone().into_iter().zip(tcp_ports) {
        tasks.push(tokio::spawn(input::mavlink_tcp(
            c,
            outputs.clone(),
            Some(port),
            cancel.clone(),
        )));
    }
    let shared = forward::Shared {
        catalogue: outputs.catalogue.clone(),
        health: health.clone(),
        records: outputs.records.clone(),
        tcp_clients: cfg.limits.tcp_clients,
    };
    for c in cfg.output.mavlink_forward.clone() {
        if c.tcp_listen.is_some() {
            // Each accepted client becomes a link of its own, with fresh signing state.
            let keyed = match &c.signing {
                None => None,
                Some(s) => Some((
                    s.key().map_err(|e| RunError::Link(e.to_string()))?,
                    s.clone(),
                )),
            };
            let signing = move || match &keyed {
                None => LinkSigning::unsigned(),
                Some((k, s)) => LinkSigning::signed(k.clone(), s),
            };
            let allowed = may_command(&c.name);
            tasks.push(tokio::spawn(forward::tcp_listen(
                c,
                signing,
                hub.sender(),
                board.clone(),
                allowed,
                shared.clone(),
                cancel.clone(),
            )));
            continue;
        }
        let kind = if c.udp.is_some() {
            "mavlink_forward_udp"
        } else {
            "mavlink_forward_tcp"
        };
        let port = port_of(
            &mut hub,
            &c.name,
            kind,
            c.filters.clone(),
            &c.signing,
            false,
            "output.mavlink_forward",
        )?;
        tasks.push(tokio::spawn(forward::endpoint(
            c,
            port,
            shared.clone(),
            cancel.clone(),
        )));
    }
    // Every recorder sender must go for the recorder to finish its file at the end.
    drop(shared);
    let (zenoh_in, _) = hub
        .add_link(
            "zenoh_mavlink_in",
            "zenoh",
            Default::default(),
            LinkSigning::unsigned(),
            false,
        )
        .map_err(|e| RunError::Link(e.to_string()))?;
    if may_command("zenoh_mavlink_in") {
        hub.allow_commands(zenoh_in);
    }
    let zenoh_in_gate = Gate::new(zenoh_in, false, LinkSigning::unsigned(), board.clone());
    let hub_tx = hub.sender();
    tasks.push(tokio::spawn(hub.run(
        Commander::new(
            cfg.command.system_id,
            cfg.command.component_id,
            cfg.command.commander(),
        ),
        cancel.clone(),
    )));

    // Zenoh: opened in the background, retried until it opens; the liveliness token is held
    // by that task until cancellation.
    {
        let session = outputs.session.clone();
        let mut cancel = cancel.clone();
        let alive = keys.alive(&cfg.name);
        let health = health.clone();
        let keys_z = keys.clone();
        let hub_tx = hub_tx.clone();
        let ack_records = outputs.records.clone();
        let mavlink_in = cfg.command.mavlink_in.then(|| MavlinkIn {
            link: zenoh_in,
            gate: zenoh_in_gate,
            target: (cfg.command.target_system, cfg.command.target_component),
            records: outputs.records.clone(),
        });
        tasks.push(tokio::spawn(async move {
            let mut retry = transport::Retry::new(transport::Backoff::default());
            let s = loop {
                let opened = tokio::select! {
                    s = zenoh::open(zconfig.clone()) => s,
                    _ = cancel.cancelled() => return,
                };
                match opened {
                    Ok(s) => break s,
                    Err(e) => {
                        let msg = format!("opening the session: {e}");
                        health.publisher(|p| p.last_error = Some(msg));
                        if !crate::supervisor::wait_after_failure(&mut retry, &mut cancel).await {
                            return;
                        }
                    }
                }
            };
            let token = s.liveliness().declare_token(alive).await;
            if let Err(e) = &token {
                let msg = format!("liveliness token: {e}");
                health.publisher(|p| p.last_error = Some(msg));
            }
            let mut served = serve_commands(&s, &keys_z, hub_tx, mavlink_in, health.clone()).await;
            if let Some(t) = record_acks(&s, &keys_z, ack_records, health.clone()).await {
                served._tasks.push(t);
            }
            let _ = session.set(s);
            cancel.cancelled().await;
            drop(served);
            drop(token);
        }));
    }

    for (c, (_, _, db)) in cfg.input.can.clone().into_iter().zip(dbcs) {
        tasks.push(tokio::spawn(input::can(
            c,
            db,
            outputs.clone(),
            cancel.clone(),
        )));
    }
    for c in cfg.input.nmea_serial.clone() {
        tasks.push(tokio::spawn(input::nmea_serial(
            c,
            outputs.clone(),
            cancel.clone(),
        )));
    }

    // Status.
    {
        let out = outputs.clone();
        let mut cancel = cancel.clone();
        let period = Duration::from_millis(cfg.health.status_ms);
        let timeout_ns = cfg.health.link_timeout_ms.saturating_mul(1_000_000);
        let key = keys.status(&cfg.name);
        tasks.push(tokio::spawn(async move {
            let started = Instant::now();
            let mut last = Instant::now();
            let channel = Arc::new(ChannelSpec {
                topic: crate::topics::GATEWAY_STATUS.into(),
                kind: ChannelKind::Json(
                    "gateway.Status".into(),
                    Arc::from(
                        serde_json::to_string(&schemars::schema_for!(crate::health::Status))
                            .unwrap_or_else(|_| "{}".into())
                            .as_str(),
                    ),
                ),
            });
            let mut tick = tokio::time::interval(period);
            loop {
                tokio::select! {
                    _ = tick.tick() => {},
                    _ = cancel.cancelled() => return,
                }
                let now = now_ns();
                let st = out.health.snapshot(
                    now,
                    started.elapsed().as_secs_f64(),
                    last.elapsed().as_secs_f64(),
                    timeout_ns,
                );
                last = Instant::now();
                let Ok(json) = serde_json::to_vec(&st) else {
                    continue;
                };
                if let Some(s) = out.session.get() {
                    let _ = s
                        .put(key.as_str(), json.clone())
                        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                        .wait();
                }
                out.records.send(Record {
                    channel: channel.clone(),
                    log_ns: now,
                    publish_ns: now,
                    data: json,
                });
            }
        }));
    }

    let session = outputs.session.clone();
    drop(outputs);
    for t in tasks {
        let _ = t.await;
    }
    if let Some(r) = recorder {
        tokio::task::spawn_blocking(move || r.join()).await.ok();
    }
    // Every task's handle on it is gone with the tasks: the clients are told the end.
    if let Some(f) = foxglove.and_then(|f| Arc::try_unwrap(f).ok()) {
        f.stop().await;
    }
    if let Some(s) = session.get() {
        let _ = s.close().await;
    }
    Ok(())
}

/// What keeps the command queryables and the `mavlink/in` subscriber alive.
struct Served {
    _tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Drop for Served {
    fn drop(&mut self) {
        for t in &self._tasks {
            t.abort();
        }
    }
}

/// Subscribes to the crew's alarm acknowledgements ([`Keys::alarm_ack`], from
/// `gateway watch --http`) and records each on [`crate::topics::ALARM_ACK`], so the post-mortem
/// sees who acknowledged what and when. A payload that is not an acknowledgement is not
/// recorded (the publisher's last error says so).
async fn record_acks(
    s: &zenoh::Session,
    keys: &Keys,
    records: crate::outputs::Records,
    health: Health,
) -> Option<tokio::task::JoinHandle<()>> {
    let key = keys.alarm_ack();
    let sub = match s.declare_subscriber(key.as_str()).await {
        Ok(sub) => sub,
        Err(e) => {
            let msg = format!("subscriber {key}: {e}");
            health.publisher(|p| p.last_error = Some(msg));
            return None;
        }
    };
    let channel = Arc::new(ChannelSpec {
        topic: crate::topics::ALARM_ACK.into(),
        kind: ChannelKind::Json(
            "gateway.AlarmAck".into(),
            Arc::from(
                serde_json::to_string(&schemars::schema_for!(crate::watch::AlarmAck))
                    .unwrap_or_else(|_| "{}".into())
                    .as_str(),
            ),
        ),
    });
    Some(tokio::spawn(async move {
        while let Ok(sample) = sub.recv_async().await {
            let data = sample.payload().to_bytes().into_owned();
            if let Err(e) = serde_json::from_slice::<crate::watch::AlarmAck>(&data) {
                let msg = format!("{key}: not an acknowledgement: {e}");
                health.publisher(|p| p.last_error = Some(msg));
                continue;
            }
            let now = now_ns();
            records.send(Record {
                channel: channel.clone(),
                log_ns: now,
                publish_ns: now,
                data,
            });
        }
    }))
}

/// What `mavlink/in` needs when it is on (`[command] mavlink_in`).
struct MavlinkIn {
    /// Its link in the router.
    link: LinkId,
    /// What it believes (never the board's system id: the board is not on Zenoh).
    gate: Gate,
    /// The board (system, component): a salvage command to it runs as the gateway's own.
    target: (u8, u8),
    /// Where a refused frame is recorded (`/mavlink/refused`).
    records: crate::outputs::Records,
}

/// Declares a queryable per salvage command and the `mavlink/in` subscriber on `s`. A query
/// becomes a command to the hub; its reply is the board's answer as JSON (the
/// [`crate::command::Outcome`]), or an error reply naming what was wrong. Replies are sent
/// with the query's congestion control (a querier asking `Block` gets them never dropped).
async fn serve_commands(
    s: &zenoh::Session,
    keys: &Keys,
    hub: tokio::sync::mpsc::Sender<ToHub>,
    mavlink_in: Option<MavlinkIn>,
    health: Health,
) -> Served {
    let mut tasks = Vec::new();
    for kind in CommandKind::ALL {
        let key = keys.command(kind.name());
        let q = match s.declare_queryable(key.as_str()).await {
            Ok(q) => q,
            Err(e) => {
                let msg = format!("queryable {key}: {e}");
                health.publisher(|p| p.last_error = Some(msg));
                continue;
            }
        };
        let hub = hub.clone();
        tasks.push(tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let hub = hub.clone();
                let key = key.clone();
                tokio::spawn(async move {
                    let params = query.parameters().as_str().to_owned();
                    let body = query.payload().map(|p| p.to_bytes().into_owned());
                    let answer = match SalvageCommand::from_query(kind, &params, body.as_deref()) {
                        Err(e) => Err(e.to_string()),
                        Ok(cmd) => {
                            let (tx, rx) = tokio::sync::oneshot::channel();
                            if hub.send(ToHub::Command(cmd, tx)).await.is_err() {
                                Err("the gateway is stopping".to_owned())
                            } else {
                                rx.await
                                    .unwrap_or_else(|_| Err("the gateway is stopping".into()))
                            }
                        }
                    };
                    match answer.and_then(|o| serde_json::to_vec(&o).map_err(|e| e.to_string())) {
                        Ok(json) => {
                            let _ = query
                                .reply(key.as_str(), json)
                                .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
                                .await;
                        }
                        Err(e) => {
                            let _ = query.reply_err(e).await;
                        }
                    }
                });
            }
        }));
    }
    let Some(MavlinkIn {
        link: zenoh_in,
        mut gate,
        target,
        records,
    }) = mavlink_in
    else {
        // Off unless `[command] mavlink_in = true`: nothing put on Zenoh reaches the board.
        return Served { _tasks: tasks };
    };
    let key = keys.mavlink_in();
    match s.declare_subscriber(key.as_str()).await {
        Ok(sub) => tasks.push(tokio::spawn(async move {
            while let Ok(sample) = sub.recv_async().await {
                let bytes = sample.payload().to_bytes();
                let f = match crate::command::mavlink_in_frame(&bytes) {
                    Ok(f) => f,
                    Err(e) => {
                        let msg = e.to_string();
                        health.link("zenoh_mavlink_in", "zenoh", |l| {
                            l.malformed += 1;
                            l.last_error = Some(msg);
                        });
                        continue;
                    }
                };
                health.link("zenoh_mavlink_in", "zenoh", |l| l.frames += 1);
                // A salvage command is a command, whichever way it comes: the commander
                // sends it as the gateway's own (signed where the board's link signs).
                match crate::command::salvage_command_of(f.as_frame(), target) {
                    Some(Ok(cmd)) => {
                        let (tx, rx) = tokio::sync::oneshot::channel();
                        if hub.send(ToHub::Command(cmd, tx)).await.is_err() {
                            return;
                        }
                        let health = health.clone();
                        tokio::spawn(async move {
                            if let Ok(Err(e)) = rx.await {
                                health
                                    .link("zenoh_mavlink_in", "zenoh", |l| l.last_error = Some(e));
                            }
                        });
                        continue;
                    }
                    Some(Err(e)) => {
                        let msg = e.to_string();
                        health.link("zenoh_mavlink_in", "zenoh", |l| {
                            l.malformed += 1;
                            l.last_error = Some(msg);
                        });
                        continue;
                    }
                    None => {}
                }
                match gate.admit(f.as_frame(), now_ns() / 1000) {
                    Verdict::Accepted(o) => {
                        let _ = hub.send(ToHub::Frame(zenoh_in, f, o)).await;
                    }
                    Verdict::Refused(r) => {
                        // Like every link's refusals: recorded, never as genuine.
                        records.send(crate::outputs::refused_record(
                            "zenoh_mavlink_in",
                            r,
                            f.as_frame(),
                            now_ns(),
                        ));
                        let (refused, not_board) = gate.refused();
                        let msg = format!("refused: {r}");
                        health.link("zenoh_mavlink_in", "zenoh", |l| {
                            l.refused = refused;
                            l.refused_not_board = not_board;
                            l.last_error = Some(msg);
                        });
                    }
                }
            }
        })),
        Err(e) => {
            let msg = format!("subscriber {key}: {e}");
            health.publisher(|p| p.last_error = Some(msg));
        }
    }
    Served { _tasks: tasks }
}
