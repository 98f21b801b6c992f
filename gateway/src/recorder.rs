//! The MCAP recorder: a thread of its own that takes records from a bounded queue and writes
//! them through `logbook`, ends the open chunk every `flush_ms`, rotates files by size and by
//! age, keeps a minimum of free disk, and reports what it does (and why it cannot write) in the
//! health status. It never stops the bridge: when it cannot write it counts what it loses and
//! tries again, a new file after each failure, with the wait doubling from the flush period to
//! [`RETRY_MAX`] while the failures go on (a persistent disk error does not leave a trail of
//! files one flush period apart).

use crate::config::McapOut;
use crate::health::Health;
use logbook::{Channel, JsonLog};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant, SystemTime};
use transport::{Backoff, Retry};

/// The longest wait between attempts at a new file after failures.
pub const RETRY_MAX: Duration = Duration::from_secs(60);

/// What a channel carries.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum ChannelKind {
    /// Bytes in this message encoding, no schema (`mavlink`, `candump`, `nmea0183`).
    Raw(&'static str),
    /// JSON with this schema (name, JSON Schema text).
    Json(String, Arc<str>),
}

/// A channel: topic and kind. Producers keep these in `Arc`s and reuse them.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct ChannelSpec {
    /// MCAP topic.
    pub topic: String,
    /// What it carries.
    pub kind: ChannelKind,
}

/// One message to log.
#[derive(Debug)]
pub struct Record {
    /// Its channel.
    pub channel: Arc<ChannelSpec>,
    /// Receive time, ns since the epoch.
    pub log_ns: u64,
    /// Source time (or receive time), ns since the epoch.
    pub publish_ns: u64,
    /// The bytes.
    pub data: Vec<u8>,
}

/// A file stored in every log (the catalogues the log was decoded with).
#[derive(Debug, Clone)]
pub struct Attachment {
    /// Name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Contents.
    pub data: Arc<[u8]>,
}

/// The producers' side.
#[derive(Debug, Clone)]
pub struct RecorderTx {
    tx: SyncSender<Record>,
    health: Health,
}

impl RecorderTx {
    /// Queues a record; when the queue is full the record is dropped and counted.
    pub fn send(&self, r: Record) {
        match self.tx.try_send(r) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.health.recorder(|s| s.queue_drops += 1),
            Err(TrySendError::Disconnected(_)) => self.health.recorder(|s| s.unwritten += 1),
        }
    }
}

/// The recorder thread.
pub struct Recorder {
    handle: std::thread::JoinHandle<()>,
}

impl Recorder {
    /// Starts the thread; drop every [`RecorderTx`] and call [`Recorder::join`] to finish the
    /// current file.
    pub fn start(
        cfg: McapOut,
        gateway: String,
        attachments: Vec<Attachment>,
        metadata: BTreeMap<String, String>,
        health: Health,
        queue: usize,
    ) -> std::io::Result<(Recorder, RecorderTx)> {
        std::fs::create_dir_all(&cfg.dir)?;
        let (tx, rx) = sync_channel(queue);
        health.recorder(|_| {});
        let h2 = health.clone();
        let handle = std::thread::Builder::new()
            .name("mcap-recorder".into())
            .spawn(move || {
                let mut w = Writer::new(cfg, gateway, attachments, metadata, h2);
                w.run(rx)
            })?;
        Ok((Recorder { handle }, RecorderTx { tx, health }))
    }

    /// Waits for the thread to finish its file (after every sender is gone).
    pub fn join(self) {
        let _ = self.handle.join();
    }
}

struct OpenFile {
    log: JsonLog,
    path: PathBuf,
    /// By the producer's `Arc` (pointer identity: no hashing of schemas per record), holding
    /// the `Arc` so the address stays unique.
    by_ptr: HashMap<usize, (Arc<ChannelSpec>, Channel)>,
    /// By topic, so producers with their own `Arc`s of one topic share a channel.
    by_topic: HashMap<String, Channel>,
    opened: Instant,
}

struct Writer {
    cfg: McapOut,
    gateway: String,
    attachments: Vec<Attachment>,
    metadata: BTreeMap<String, String>,
    health: Health,
    file: Option<OpenFile>,
    seq: u64,
    retry: Retry,
    /// No new file before this, after a failure.
    retry_at: Option<Instant>,
}

fn now_ns() -> u64 {
    crate::clock::now_ns()
}

/// Free bytes for unprivileged users on the file system holding `dir`.
pub fn free_bytes(dir: &Path) -> std::io::Result<u64> {
    let s = rustix::fs::statvfs(dir).map_err(std::io::Error::from)?;
    Ok(s.f_bavail.saturating_mul(s.f_frsize))
}

impl Writer {
    fn new(
        cfg: McapOut,
        gateway: String,
        attachments: Vec<Attachment>,
        metadata: BTreeMap<String, String>,
        health: Health,
    ) -> Writer {
        let retry = Retry::new(Backoff {
            initial: Duration::from_millis(cfg.flush_ms),
            max: RETRY_MAX,
        });
        Writer {
            cfg,
            gateway,
            attachments,
            metadata,
            health,
            file: None,
            seq: 0,
            retry,
            retry_at: None,
        }
    }

    fn run(&mut self, rx: Receiver<Record>) {
        let period = Duration::from_millis(self.cfg.flush_ms);
        let mut next = Instant::now();
        self.tick(Instant::now());
        loop {
            let wait = next.saturating_duration_since(Instant::now());
            match rx.recv_timeout(wait) {
                Ok(r) => self.write(r),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            let now = Instant::now();
            if now >= next {
                self.tick(now);
                next = now + period;
            }
        }
        self.close();
    }

    fn fail(&mut self, what: String, now: Instant) {
        // Dropping the writer leaves a file without summary; every flushed chunk reads back.
        self.file = None;
        let wait = self.retry.failed();
        self.retry_at = Some(now + wait);
        let failures = self.retry.failures();
        self.health.recorder(|s| {
            s.writing = false;
            s.error = Some(what);
            s.failures = failures;
            s.retry_in_ms = Some(u64::try_from(wait.as_millis()).unwrap_or(u64::MAX));
        });
    }

    fn write(&mut self, r: Record) {
        let Some(f) = self.file.as_mut() else {
            self.health.recorder(|s| s.unwritten += 1);
            return;
        };
        let ptr = Arc::as_ptr(&r.channel) as usize;
        let ch = match f.by_ptr.get(&ptr) {
            Some((_, c)) => *c,
            None if f.by_topic.contains_key(&r.channel.topic) => {
                let c = f.by_topic[&r.channel.topic];
                f.by_ptr.insert(ptr, (r.channel.clone(), c));
                c
            }
            None => {
                let made = match &r.channel.kind {
                    ChannelKind::Raw(enc) => {
                        f.log.raw_channel(&r.channel.topic, enc, BTreeMap::new())
                    }
                    ChannelKind::Json(name, schema) => {
                        f.log
                            .channel_with_schema(&r.channel.topic, name, schema.as_bytes())
                    }
                };
                match made {
                    Ok(c) => {
                        f.by_ptr.insert(ptr, (r.channel.clone(), c));
                        f.by_topic.insert(r.channel.topic.clone(), c);
                        c
                    }
                    Err(e) => {
                        let msg = format!("writing {}: {e}", f.path.display());
                        return self.fail(msg, Instant::now());
                    }
                }
            }
        };
        match f.log.write_bytes(ch, r.log_ns, r.publish_ns, &r.data) {
            Ok(()) => self.health.recorder(|s| s.records += 1),
            Err(e) => {
                let msg = format!("writing {}: {e}", f.path.display());
                self.health.recorder(|s| s.unwritten += 1);
                self.fail(msg, Instant::now())
            }
        }
    }

    /// Flush, rotate, check the disk, at `now`.
    fn tick(&mut self, now: Instant) {
        let free = free_bytes(&self.cfg.dir).ok();
        let min = self.cfg.min_free_bytes();
        self.health.recorder(|s| s.free_bytes = free);
        if let Some(f) = self.file.as_mut() {
            if let Err(e) = f.log.flush() {
                let msg = format!("flushing {}: {e}", f.path.display());
                return self.fail(msg, now);
            }
            // A file written and flushed: whatever failed before has passed.
            if self.retry.failures() > 0 {
                self.retry.succeeded();
                self.health.recorder(|s| {
                    s.failures = 0;
                    s.retry_in_ms = None;
                });
            }
        }
        if let Some(free) = free
            && free < min
        {
            if self.file.is_some() {
                self.close();
            }
            self.health.recorder(|s| {
                s.writing = false;
                s.error = Some(format!(
                    "disk full: {} MiB free in {}, minimum {} MiB; not recording",
                    free >> 20,
                    self.cfg.dir.display(),
                    self.cfg.min_free_mb
                ))
            });
            return;
        }
        let size = self
            .file
            .as_ref()
            .and_then(|f| std::fs::metadata(&f.path).ok())
            .map(|m| m.len())
            .unwrap_or(0);
        self.health.recorder(|s| s.file_bytes = size);
        let rotate = self.file.as_ref().is_some_and(|f| {
            size >= self.cfg.rotate_bytes() || f.opened.elapsed() >= self.cfg.rotate_after()
        });
        if rotate {
            self.close();
        }
        if self.file.is_none() && self.retry_at.is_none_or(|t| now >= t) {
            self.retry_at = None;
            self.open(now);
        }
    }

    fn open(&mut self, now: Instant) {
        self.seq += 1;
        let stamp = humantime::format_rfc3339_seconds(SystemTime::now())
            .to_string()
            .replace(':', "");
        let path = self
            .cfg
            .dir
            .join(format!("{}-{}-{:04}.mcap", self.gateway, stamp, self.seq));
        let mut log = match JsonLog::create(&path) {
            Ok(l) => l,
            Err(e) => return self.fail(e.to_string(), now),
        };
        let t = now_ns();
        for a in &self.attachments {
            if let Err(e) = log.attach(&a.name, &a.media_type, t, &a.data) {
                return self.fail(e.to_string(), now);
            }
        }
        if let Err(e) = log.metadata("gateway", self.metadata.clone()) {
            return self.fail(e.to_string(), now);
        }
        if let Err(e) = log.flush() {
            return self.fail(e.to_string(), now);
        }
        let shown = path.display().to_string();
        self.file = Some(OpenFile {
            log,
            path,
            by_ptr: HashMap::new(),
            by_topic: HashMap::new(),
            opened: now,
        });
        self.health.recorder(|s| {
            s.writing = true;
            s.error = None;
            s.file = Some(shown);
            s.files += 1;
            s.file_bytes = 0;
        });
    }

    fn close(&mut self) {
        if let Some(f) = self.file.take() {
            let path = f.path.display().to_string();
            if let Err(e) = f.log.finish() {
                self.health
                    .recorder(|s| s.error = Some(format!("closing {path}: {e}")));
            }
            self.health.recorder(|s| s.writing = false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(dir: PathBuf, flush_ms: u64) -> McapOut {
        McapOut {
            dir,
            rotate_size_mb: 512,
            rotate_minutes: 60.0,
            min_free_mb: crate::config::MIN_FREE_FLOOR_MB,
            flush_ms,
        }
    }

    #[test]
    fn a_persistent_error_is_retried_with_a_growing_wait_not_every_flush_period() {
        // A folder inside a regular file: every file the recorder tries to create fails.
        let blocker = tempfile::NamedTempFile::new().unwrap();
        let health = Health::new("t");
        let mut w = Writer::new(
            config(blocker.path().join("logs"), 10),
            "t".into(),
            Vec::new(),
            BTreeMap::new(),
            health.clone(),
        );
        let start = Instant::now();
        let mut attempts = Vec::new();
        // Ten simulated seconds of flush periods.
        for k in 0..1000u64 {
            let now = start + Duration::from_millis(10 * k);
            let before = w.retry.failures();
            w.tick(now);
            if w.retry.failures() > before {
                attempts.push(10 * k);
            }
        }
        // 10 ms doubling: tries at 0, 10, 30, 70, ... 5110 ms, then at most once a minute.
        assert_eq!(attempts, [0, 10, 30, 70, 150, 310, 630, 1270, 2550, 5110]);
        let st = health.snapshot(0, 0.0, 1.0, 0).recorder.unwrap();
        assert_eq!(st.failures, 10);
        assert_eq!(st.retry_in_ms, Some(5_120));
        assert!(!st.writing && st.error.is_some(), "{st:?}");
        assert_eq!(st.files, 0);
    }

    #[test]
    fn a_file_flushed_after_failures_resets_the_wait() {
        let dir = tempfile::tempdir().unwrap();
        let blocked = dir.path().join("logs");
        std::fs::write(&blocked, b"in the way").unwrap();
        let health = Health::new("t");
        let mut w = Writer::new(
            config(blocked.clone(), 10),
            "t".into(),
            Vec::new(),
            BTreeMap::new(),
            health.clone(),
        );
        let start = Instant::now();
        w.tick(start);
        w.tick(start + Duration::from_millis(10));
        assert_eq!(w.retry.failures(), 2);
        // The folder becomes writable: the next attempt opens a file, the flush after it
        // clears the failures.
        std::fs::remove_file(&blocked).unwrap();
        std::fs::create_dir(&blocked).unwrap();
        w.tick(start + Duration::from_millis(30));
        assert!(w.file.is_some());
        w.tick(start + Duration::from_millis(40));
        let st = health.snapshot(0, 0.0, 1.0, 0).recorder.unwrap();
        assert_eq!((st.failures, st.retry_in_ms, st.writing), (0, None, true));
        w.close();
    }
}
