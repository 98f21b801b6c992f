//! `gateway replay`: a recording played back on an absolute schedule to Zenoh, to a CAN bus, to
//! a MAVLink peer or an NMEA port, driven from the terminal or by Zenoh queries.
//!
//! * [`engine`]: the sans-IO schedule (when each message is due; pause, seek, rate, step,
//!   loop; the lateness).
//! * [`control`]: the queries' parameters and the terminal's keys as engine commands.
//! * [`source`]: the recording opened and checked, read ahead on a thread of its own.
//! * [`zenoh`]: the live gateway's keys under the replay prefix, the replay's status,
//!   liveliness token and queryables.
//! * [`term`]: the terminal's keys (raw mode while the replay runs) and the progress bar.
//! * [`wire`]: CAN, MAVLink (UDP, TCP, serial) and NMEA outputs.
//! * [`foxglove`]: the Foxglove app's output, its timeline and playback controls.
//! * [`play`] (here): the driver joining them: it waits for what is due, sends it to every
//!   output, and applies the commands as they come.

pub mod control;
pub mod engine;
pub mod foxglove;
pub mod source;
pub mod term;
pub mod wire;
pub mod zenoh;

use crate::cancel::Cancel;
use control::Key;
use engine::{Command, Effect, Engine, Poll, Rate, State, Status};
use logbook::Message;
use source::{Fed, Feed, Source};
use std::time::{Duration, Instant};
use wire::Wire;

/// Status period while playing (and on every change of state, rate or position).
pub const STATUS_PERIOD: Duration = Duration::from_millis(200);

/// How close to a message's due time the driver stops waiting on the runtime's timer (whole
/// milliseconds) and sleeps the rest on its thread.
const FINE_NS: u64 = 2_000_000;

/// How the replay plays.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// The rate it starts at.
    pub rate: Rate,
    /// Start paused (waiting for `play`).
    pub paused: bool,
    /// From the start again at the end.
    pub looping: bool,
    /// Wait at the end for commands (an interactive terminal) instead of ending.
    pub stay: bool,
}

/// Where the messages go.
#[derive(Default)]
pub struct Outputs {
    /// Zenoh, if `--to zenoh`.
    pub zenoh: Option<zenoh::ZenohOut>,
    /// The Foxglove app, if `--to foxglove:HOST:PORT`.
    pub foxglove: Option<foxglove::FoxgloveOut>,
    /// The wires.
    pub wires: Vec<Wire>,
}

impl Outputs {
    /// Ends the wires and closes the Zenoh session (what was put goes out first).
    pub async fn close(&mut self) {
        for w in &mut self.wires {
            w.finish().await;
        }
        if let Some(z) = &self.zenoh {
            z.close().await;
        }
        if let Some(f) = self.foxglove.take() {
            f.stop().await;
        }
    }

    async fn send(&mut self, m: Message) -> Result<(), String> {
        for w in &mut self.wires {
            w.send(&m).await?;
        }
        if let Some(f) = &self.foxglove {
            f.send(&m);
        }
        if let Some(z) = &mut self.zenoh {
            z.send(m);
        }
        Ok(())
    }
}

/// Where the commands come from.
pub struct Controls {
    /// Queries of the Zenoh surface.
    pub requests: tokio::sync::mpsc::Receiver<control::Request>,
    /// Terminal keys.
    pub keys: tokio::sync::mpsc::Receiver<Key>,
}

impl Controls {
    /// No controls (a script's replay plays to the end).
    pub fn none() -> Controls {
        Controls {
            requests: tokio::sync::mpsc::channel(1).1,
            keys: tokio::sync::mpsc::channel(1).1,
        }
    }
}

/// What a replay did.
#[derive(Debug, Clone)]
pub struct Summary {
    /// The last status.
    pub status: Status,
    /// Lateness against the schedule of the messages sent on it: (p50, p99, max) in ns, and
    /// how many were measured.
    pub lateness: (u64, u64, u64, u64),
    /// Damage met while reading (what played is what came before it).
    pub damage: Vec<String>,
    /// Zenoh puts that failed, and the last error.
    pub zenoh_errors: (u64, Option<String>),
    /// Per wire: where, messages written, messages skipped.
    pub wires: Vec<(String, u64, u64)>,
    /// Whether it was stopped (Ctrl-C, `q`) before the end.
    pub stopped: bool,
}

/// Publishes the status (the Zenoh surface, the progress line) whenever asked.
pub type StatusSink<'a> = &'a mut (dyn FnMut(&Status) + Send);

/// Plays `source` to `outs` until the end of the range (or for ever with `loop`/`stay`), or
/// until cancelled. An output failing ends the replay with its error.
pub async fn play(
    source: Source,
    outs: &mut Outputs,
    opts: Options,
    mut controls: Controls,
    status_sink: StatusSink<'_>,
    mut cancel: Cancel,
) -> Result<Summary, String> {
    let (start, end) = source.range();
    let clock = Instant::now();
    let now = move || u64::try_from(clock.elapsed().as_nanos()).unwrap_or(u64::MAX);
    let mut engine = Engine::new(start, end, opts.rate, opts.paused, opts.looping, now());
    let mut feed = source.spawn();
    let mut p = Position::default();
    let mut damage = Vec::new();
    let mut stopped = false;
    let mut shown = engine.status();
    status_sink(&shown);
    let mut next_status = now() + STATUS_PERIOD.as_nanos() as u64;
    loop {
        if *cancel.0.borrow() {
            stopped = true;
            break;
        }
        // Commands waiting are applied before the next send, even at `--max`.
        while let Ok((cmd, reply)) = controls.requests.try_recv() {
            let _ = reply.send(apply(&mut engine, cmd, now(), &mut feed, &mut p));
            status_sink(&engine.status());
        }
        while let Ok(k) = controls.keys.try_recv() {
            if !key(&mut engine, k, now(), &mut feed, &mut p) {
                stopped = true;
            }
            status_sink(&engine.status());
        }
        if stopped {
            break;
        }
        let t = now();
        let status = engine.status();
        if status.state != shown.state
            || status.rate != shown.rate
            || (status.state == State::Playing && t >= next_status)
        {
            status_sink(&status);
            shown = status;
            next_status = t + STATUS_PERIOD.as_nanos() as u64;
        }
        // Without a next message the driver waits for the feed; with one, for its time.
        let fill = p.pending.is_none() && !p.at_end;
        if fill && let Some(item) = feed.ready() {
            // Already read (most of the time): taken without waiting on the channels.
            p.take(item, &mut damage)?;
            continue;
        }
        let wake = if fill {
            None
        } else {
            match engine.poll(p.pending.as_ref().map(|m| m.log_time), t) {
                Poll::Send => {
                    let m = p.pending.take().expect("a message to send");
                    let log_time = m.log_time;
                    outs.send(m).await?;
                    engine.sent(log_time, now());
                    continue;
                }
                Poll::Restart(at) => {
                    feed.seek(at);
                    p = Position::default();
                    status_sink(&engine.status());
                    continue;
                }
                Poll::WaitUntil(due) if due.saturating_sub(t) <= FINE_NS => {
                    // The runtime's timer ticks in whole milliseconds: the last stretch is
                    // slept on the thread, to a tenth of that.
                    std::thread::sleep(Duration::from_nanos(due.saturating_sub(t)));
                    continue;
                }
                Poll::WaitUntil(due) => Some((due - FINE_NS).min(next_status)),
                Poll::Idle if engine.status().state == State::Ended && !opts.stay => break,
                Poll::Idle => {
                    // Reaching the end is a change of state to tell before waiting for
                    // commands (the terminal's bar, the status key, the Foxglove app), and
                    // so is what went out while paused (a step, a seek's latest values).
                    let st = engine.status();
                    if st != shown {
                        status_sink(&st);
                        shown = st;
                    }
                    (st.state == State::Playing).then_some(next_status)
                }
            }
        };
        let sleep = async {
            match wake {
                Some(w) => tokio::time::sleep_until((clock + Duration::from_nanos(w)).into()).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            biased;
            _ = cancel.cancelled() => {}
            Some((cmd, reply)) = controls.requests.recv() => {
                let _ = reply.send(apply(&mut engine, cmd, now(), &mut feed, &mut p));
                status_sink(&engine.status());
            }
            Some(k) = controls.keys.recv() => {
                if !key(&mut engine, k, now(), &mut feed, &mut p) {
                    stopped = true;
                }
                status_sink(&engine.status());
            }
            item = feed.next(), if fill => match item {
                Some(item) => p.take(item, &mut damage)?,
                None => return Err("the recording's reader stopped".into()),
            },
            _ = sleep, if !fill => {}
        }
    }
    let status = engine.status();
    status_sink(&status);
    let l = engine.lateness();
    Ok(Summary {
        status,
        lateness: (l.quantile(0.5), l.quantile(0.99), l.max(), l.count()),
        damage,
        zenoh_errors: outs
            .zenoh
            .as_ref()
            .map(|z| (z.errors, z.last_error.clone()))
            .unwrap_or_default(),
        wires: outs
            .wires
            .iter()
            .map(|w| (w.target().to_string(), w.sent, w.skipped))
            .collect(),
        stopped,
    })
}

/// The driver's place in the feed: the next message, and whether the range's end was read.
#[derive(Default)]
struct Position {
    pending: Option<Message>,
    at_end: bool,
}

impl Position {
    /// Takes what the feed gave: the next message, or the end with its damage (added to
    /// `damage` once each), or the reader's error.
    fn take(&mut self, item: Fed, damage: &mut Vec<String>) -> Result<(), String> {
        match item {
            Fed::Message(m) => self.pending = Some(m),
            Fed::End(d) => {
                self.at_end = true;
                for d in d {
                    if !damage.contains(&d) {
                        damage.push(d);
                    }
                }
            }
            Fed::Error(e) => return Err(e),
        }
        Ok(())
    }
}

/// Applies a command; a seek repositions the feed.
fn apply(
    engine: &mut Engine,
    cmd: Command,
    now: u64,
    feed: &mut Feed,
    p: &mut Position,
) -> Result<Status, String> {
    match engine.command(cmd, now).map_err(|e| e.to_string())? {
        Effect::Seek(at) => {
            feed.seek(at);
            *p = Position::default();
        }
        Effect::None => {}
    }
    Ok(engine.status())
}

/// Applies a key; `false` for quit.
fn key(engine: &mut Engine, k: Key, now: u64, feed: &mut Feed, p: &mut Position) -> bool {
    let s = engine.status();
    let rate = s.rate.map(Rate::Times).unwrap_or(Rate::Max);
    match control::key_command(k, s.state == State::Playing, rate) {
        None => false,
        Some(cmd) => {
            // A key past the range's end is no error worth stopping for.
            let _ = apply(engine, cmd, now, feed, p);
            true
        }
    }
}
