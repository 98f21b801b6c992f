//! Helpers of the gateway's end-to-end tests: a gateway run in-process from a TOML text, a Zenoh
//! peer of the test's own on a loopback port (multicast scouting off), subscribers that collect
//! every sample, and waiting on conditions with generous timeouts.
#![allow(dead_code)]

pub mod board;
pub mod dashboard;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use zenoh::Wait;

// Not every test binary that includes this module uses each of them.
#[allow(unused_imports)]
pub use test_support::{bin_dir, field_log, free_port, python, workspace};

/// A Zenoh peer listening on `tcp/127.0.0.1:port`, no scouting.
pub async fn listening_session(port: u16) -> zenoh::Session {
    let cfg = test_support::zenoh_listening_peer(port);
    zenoh::open(zenoh::Config::from_json5(&cfg).unwrap())
        .await
        .unwrap()
}

/// Every sample received on a key expression, in arrival order.
#[derive(Clone, Default)]
pub struct Collected(pub Arc<Mutex<Vec<zenoh::sample::Sample>>>);

impl Collected {
    /// How many so far.
    pub fn len(&self) -> usize {
        self.0.lock().unwrap().len()
    }
    /// A copy of the samples.
    pub fn samples(&self) -> Vec<zenoh::sample::Sample> {
        self.0.lock().unwrap().clone()
    }
}

/// Subscribes to `key`, collecting into memory (callback: nothing is dropped on our side).
pub fn collect(session: &zenoh::Session, key: &str) -> (Collected, zenoh::pubsub::Subscriber<()>) {
    let c = Collected::default();
    let c2 = c.clone();
    let sub = session
        .declare_subscriber(key.to_owned())
        .callback(move |s| c2.0.lock().unwrap().push(s))
        .wait()
        .unwrap();
    (c, sub)
}

/// Waits until `cond` holds, polling every 20 ms, failing after `secs` seconds with `what`.
pub async fn wait_until(secs: u64, what: &str, mut cond: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + Duration::from_secs(secs);
    while !cond() {
        assert!(
            tokio::time::Instant::now() < deadline,
            "timed out after {secs} s waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Waits until the gateway `name`'s liveliness token is visible from `session`.
pub async fn wait_alive(session: &zenoh::Session, name: &str) {
    let key = gateway::keys::Keys::new("").alive(name);
    let deadline = tokio::time::Instant::now() + Duration::from_secs(30);
    loop {
        let replies = session.liveliness().get(key.as_str()).await.unwrap();
        if replies.recv_async().await.is_ok() {
            return;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "gateway {name} never became alive"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A gateway `name` whose radio (`[[input.mavlink_serial]]` named `radio`) is `pty` at 115200
/// baud with `radio_extra` (its sub-tables, such as `signing`) in its table, then `rest` (the
/// `[command]` table and the tables after it), its status every `status_ms`, Zenoh connecting
/// to the test's peer on `port`.
pub fn radio_config(
    name: &str,
    pty: &Path,
    radio_extra: &str,
    rest: &str,
    status_ms: u64,
    port: u16,
) -> String {
    let tail = test_support::gateway_zenoh_tail(status_ms, port);
    format!(
        r#"
name = "{name}"
[[input.mavlink_serial]]
name = "radio"
path = "{}"
baud = 115200
{radio_extra}
{rest}
{tail}"#,
        pty.display(),
    )
}

/// What a gateway test with a radio starts from: a temporary directory with the radio's path in
/// it (`link`, no pty there yet), the test's Zenoh peer listening on a free port, and gateway
/// `name`'s status collected.
pub struct Rig {
    pub dir: tempfile::TempDir,
    pub name: String,
    pub link: PathBuf,
    pub port: u16,
    pub session: zenoh::Session,
    pub status: Collected,
    _status: zenoh::pubsub::Subscriber<()>,
}

impl Rig {
    pub async fn new(name: &str) -> Rig {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("radio");
        let port = free_port();
        let session = listening_session(port).await;
        let (status, sub) = collect(&session, &format!("gateway/{name}/status"));
        Rig {
            dir,
            name: name.to_owned(),
            link,
            port,
            session,
            status,
            _status: sub,
        }
    }

    /// A pty whose slave end is at the radio's path.
    pub fn pty(&self) -> transport::Pty {
        transport::Pty::open_linked(&self.link).unwrap()
    }

    /// The gateway of `toml` started, and alive on Zenoh.
    pub async fn start(&self, toml: &str) -> Gateway {
        let gw = Gateway::start(toml);
        wait_alive(&self.session, &self.name).await;
        gw
    }

    /// The board's heartbeats (system 1, component 1) collected, once more than two arrived.
    pub async fn heard(&self) -> (Collected, zenoh::pubsub::Subscriber<()>) {
        let (hb, sub) = collect(&self.session, "mavlink/1/1/HEARTBEAT");
        wait_until(30, "the board's heartbeats on zenoh", || hb.len() > 2).await;
        (hb, sub)
    }

    /// The latest status of the gateway, as JSON.
    pub fn last_status(&self) -> Option<serde_json::Value> {
        last_status(&self.status)
    }
}

/// A gateway running in this process.
pub struct Gateway {
    stop: tokio::sync::watch::Sender<bool>,
    task: tokio::task::JoinHandle<Result<(), gateway::run::RunError>>,
}

impl Gateway {
    /// Parses `toml` and runs it.
    pub fn start(toml: &str) -> Gateway {
        let cfg = gateway::config::Config::parse(toml, Path::new("test.toml")).unwrap();
        let (stop, rx) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(gateway::run::run(cfg, toml.to_owned(), gateway::Cancel(rx)));
        Gateway { stop, task }
    }

    /// Whether it is still running (it never ends on its own).
    pub fn is_running(&self) -> bool {
        !self.task.is_finished()
    }

    /// Cancels it and waits until its log is finished.
    pub async fn stop(self) {
        let _ = self.stop.send(true);
        tokio::time::timeout(Duration::from_secs(30), self.task)
            .await
            .expect("the gateway stops within 30 s")
            .unwrap()
            .unwrap();
    }
}

/// The MCAP files in `dir`, sorted by name.
pub fn mcap_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| {
            d.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Every message on `topic` in the MCAP files of `dir`, in file order; an open file (no
/// summary yet) is read up to its last complete chunk.
pub fn logged(dir: &Path, topic: &str) -> Vec<Vec<u8>> {
    mcap_files(dir)
        .iter()
        .flat_map(|p| {
            let (msgs, _) = logbook::LogFile::open(p).unwrap().messages_until_damage();
            msgs.into_iter()
                .filter(|m| m.topic == topic)
                .map(|m| m.data)
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The latest status message the collector holds, as JSON.
pub fn last_status(c: &Collected) -> Option<serde_json::Value> {
    c.samples()
        .last()
        .map(|s| serde_json::from_slice(&s.payload().to_bytes()).unwrap())
}

/// Queries `selector` and returns the first reply's payload as JSON, failing after 30 s.
pub async fn query(session: &zenoh::Session, selector: &str) -> serde_json::Value {
    let replies = session
        .get(selector)
        .timeout(Duration::from_secs(30))
        .await
        .unwrap();
    let r = tokio::time::timeout(Duration::from_secs(30), replies.recv_async())
        .await
        .expect("a reply")
        .expect("a reply");
    let s = r.result().expect("an ok reply");
    serde_json::from_slice(&s.payload().to_bytes()).unwrap()
}
