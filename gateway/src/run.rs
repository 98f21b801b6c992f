//! `gateway run`: opens the recorder and the Zenoh session (retried in the background, so
//! recording starts at once), starts every input, publishes the status, and on cancellation
//! stops the inputs and finishes the current MCAP file.

use crate::Cancel;
use crate::config::Config;
use crate::health::Health;
use crate::input;
use crate::keys::Keys;
use crate::mavjson::Catalogue;
use crate::now_ns;
use crate::outputs::Outputs;
use crate::recorder::{Attachment, ChannelKind, ChannelSpec, Record, Recorder};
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
    /// The zenoh configuration was refused.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Runs the gateway until `cancel` turns true. `config_text` (the file as given) is stored in
/// every log.
pub async fn run(cfg: Config, config_text: String, cancel: Cancel) -> Result<(), RunError> {
    let catalogue = Arc::new(Catalogue::load()?);
    let health = Health::new(&cfg.name);
    let keys = Keys::new(&cfg.output.zenoh.prefix);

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
        attachments.push(Attachment {
            name: "gateway.toml".into(),
            media_type: "application/toml".into(),
            data: Arc::from(config_text.as_bytes()),
        });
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

    let zconfig = cfg
        .zenoh_config()
        .map_err(|e| RunError::Zenoh(e.to_string()))?;
    let outputs = Outputs {
        session: Arc::new(OnceLock::new()),
        keys: keys.clone(),
        recorder: recorder_tx,
        health: health.clone(),
        catalogue,
    };

    // Zenoh: opened in the background, retried until it opens; the liveliness token is held
    // by that task until cancellation.
    let mut tasks = Vec::new();
    {
        let session = outputs.session.clone();
        let mut cancel = cancel.clone();
        let alive = keys.alive(&cfg.name);
        let health = health.clone();
        tasks.push(tokio::spawn(async move {
            let mut wait = Duration::from_millis(100);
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
                        tokio::select! {
                            _ = tokio::time::sleep(wait) => {},
                            _ = cancel.cancelled() => return,
                        }
                        wait = (wait * 2).min(Duration::from_secs(5));
                    }
                }
            };
            let token = s.liveliness().declare_token(alive).await;
            if let Err(e) = &token {
                let msg = format!("liveliness token: {e}");
                health.publisher(|p| p.last_error = Some(msg));
            }
            let _ = session.set(s);
            cancel.cancelled().await;
            drop(token);
        }));
    }

    for c in cfg.input.mavlink_serial.clone() {
        tasks.push(tokio::spawn(input::mavlink_serial(
            c,
            outputs.clone(),
            cancel.clone(),
        )));
    }
    for c in cfg.input.mavlink_udp.clone() {
        tasks.push(tokio::spawn(input::mavlink_udp(
            c,
            outputs.clone(),
            cancel.clone(),
        )));
    }
    for c in cfg.input.mavlink_tcp.clone() {
        tasks.push(tokio::spawn(input::mavlink_tcp(
            c,
            outputs.clone(),
            cancel.clone(),
        )));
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
                topic: "/gateway/status".into(),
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
                if let Some(r) = &out.recorder {
                    r.send(Record {
                        channel: channel.clone(),
                        log_ns: now,
                        publish_ns: now,
                        data: json,
                    });
                }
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
    if let Some(s) = session.get() {
        let _ = s.close().await;
    }
    Ok(())
}
