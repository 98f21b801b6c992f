//! `--to foxglove:HOST:PORT`: the recording to the Foxglove app over its WebSocket protocol, on
//! the recorded topics and schemas. The app's timeline follows the replay, and its playback
//! controls (play, pause, seek, speed) drive the replay as the Zenoh queryables do: each is a
//! [`Request`] to the driver, and the state it leads to is the answer the app gets.

use super::control::Request;
use super::engine::{Command, Rate, State, Status};
use crate::foxglove::{Foxglove, FoxgloveError, Playback};
use foxglove::websocket::{PlaybackCommand, PlaybackControlRequest, PlaybackState, PlaybackStatus};
use logbook::{ChannelInfo, Message};
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// How far the recording's time moves between two time messages to the app (ns of log time).
const TIME_STEP_NS: u64 = 50_000_000;

/// The output; clones share the server.
#[derive(Clone)]
pub struct FoxgloveOut {
    server: Arc<Foxglove>,
    /// The log time last sent to the app as its clock.
    told: Arc<AtomicU64>,
    shown: Arc<Mutex<Shown>>,
}

/// What the app knows of the replay.
#[derive(Default)]
struct Shown {
    /// The replay's last status.
    status: Option<Status>,
    /// The state and rate the app was last told (a change is told at once).
    told: Option<(State, Option<f64>)>,
}

impl std::fmt::Debug for FoxgloveOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoxgloveOut")
            .field("port", &self.server.port())
            .finish_non_exhaustive()
    }
}

impl FoxgloveOut {
    /// Starts the server on `listen` for a recording spanning `range` with these `channels`
    /// (advertised at once, so the app subscribes before anything plays); the app's controls go
    /// to the driver through `requests`.
    pub async fn start(
        listen: SocketAddr,
        name: &str,
        range: (u64, u64),
        channels: &[Arc<ChannelInfo>],
        requests: tokio::sync::mpsc::Sender<Request>,
    ) -> Result<FoxgloveOut, FoxgloveError> {
        let shown = Arc::new(Mutex::new(Shown::default()));
        // The app's requests come at the pace of a hand on a mouse: unbounded is bounded enough.
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<Vec<Command>>();
        let on_request = {
            let shown = shown.clone();
            Box::new(move |r: PlaybackControlRequest| {
                let _ = tx.send(commands(&r));
                let Ok(mut shown) = shown.lock() else {
                    return expected(&r, None, range.0);
                };
                // The answer is the state the request leads to; the replay's next status says
                // the state it reached (the same, unless a command was refused).
                shown.told = None;
                expected(&r, shown.status.as_ref(), range.0)
            })
        };
        let server =
            Arc::new(Foxglove::start(listen, name, Some(Playback { range, on_request })).await?);
        for c in channels {
            server.declare(c.as_ref().into());
        }
        tokio::spawn(async move {
            while let Some(cmds) = rx.recv().await {
                for cmd in cmds {
                    let (reply, answer) = tokio::sync::oneshot::channel();
                    if requests.send((cmd, reply)).await.is_err() {
                        return;
                    }
                    // In order: the next command goes once this one is applied.
                    let _ = answer.await;
                }
            }
        });
        Ok(FoxgloveOut {
            server,
            told: Arc::new(AtomicU64::new(0)),
            shown,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// One recorded message to the app's subscribers, and the app's clock moved with it.
    pub fn send(&self, m: &Message) {
        self.server
            .log(m.channel.as_ref().into(), m.log_time, &m.data);
        let told = self.told.load(Ordering::Relaxed);
        if m.log_time >= told.saturating_add(TIME_STEP_NS) || m.log_time < told {
            self.told.store(m.log_time, Ordering::Relaxed);
            self.server.time(m.log_time);
        }
    }

    /// The replay's status: the app's clock, and its playback state when that changed.
    pub fn status(&self, s: &Status) {
        self.told.store(s.position_ns, Ordering::Relaxed);
        self.server.time(s.position_ns);
        let Ok(mut shown) = self.shown.lock() else {
            return;
        };
        shown.status = Some(*s);
        if shown.told != Some((s.state, s.rate)) {
            shown.told = Some((s.state, s.rate));
            self.server.playback_state(state(s, false, None));
        }
    }

    /// Stops the server (the app is told the connection ended).
    pub async fn stop(self) {
        if let Ok(server) = Arc::try_unwrap(self.server) {
            server.stop().await;
        }
    }
}

/// The engine commands one of the app's requests stands for, in the order they apply: the seek
/// first (the state there is delivered), then the speed, then play or pause.
pub fn commands(r: &PlaybackControlRequest) -> Vec<Command> {
    let mut out = Vec::new();
    if let Some(t) = r.seek_time {
        out.push(Command::Seek(t));
    }
    // The app's speeds (0.1x to 20x and so on) are within the engine's; another is refused
    // by the engine and the answer says the rate it kept.
    if let Ok(rate) = Rate::times(f64::from(r.playback_speed)) {
        out.push(Command::Rate(rate));
    }
    out.push(match r.playback_command {
        PlaybackCommand::Play => Command::Play,
        PlaybackCommand::Pause => Command::Pause,
    });
    out
}

/// The app's view of a status.
fn state(s: &Status, did_seek: bool, request_id: Option<String>) -> PlaybackState {
    PlaybackState {
        status: match s.state {
            State::Playing => PlaybackStatus::Playing,
            State::Paused => PlaybackStatus::Paused,
            State::Ended => PlaybackStatus::Ended,
        },
        current_time: s.position_ns,
        // At `--max` the app is told the fastest speed the replay has.
        playback_speed: s.rate.unwrap_or(*super::engine::RATES.end()) as f32,
        did_seek,
        request_id,
    }
}

/// The state a request leads to from the last status (`None`: none yet, at `start`).
fn expected(r: &PlaybackControlRequest, last: Option<&Status>, start: u64) -> PlaybackState {
    let speed = if Rate::times(f64::from(r.playback_speed)).is_ok() {
        r.playback_speed
    } else {
        last.and_then(|s| s.rate).unwrap_or(1.0) as f32
    };
    PlaybackState {
        status: match r.playback_command {
            PlaybackCommand::Play => PlaybackStatus::Playing,
            PlaybackCommand::Pause => PlaybackStatus::Paused,
        },
        current_time: r
            .seek_time
            .unwrap_or_else(|| last.map_or(start, |s| s.position_ns)),
        playback_speed: speed,
        did_seek: r.seek_time.is_some(),
        request_id: Some(r.request_id.clone()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request(cmd: PlaybackCommand, speed: f32, seek: Option<u64>) -> PlaybackControlRequest {
        PlaybackControlRequest {
            playback_command: cmd,
            playback_speed: speed,
            seek_time: seek,
            request_id: "r1".into(),
        }
    }

    #[test]
    fn a_seek_comes_before_the_speed_and_the_play() {
        assert_eq!(
            commands(&request(PlaybackCommand::Play, 2.0, Some(5))),
            vec![
                Command::Seek(5),
                Command::Rate(Rate::Times(2.0)),
                Command::Play
            ]
        );
        assert_eq!(
            commands(&request(PlaybackCommand::Pause, 1.0, None)),
            vec![Command::Rate(Rate::Times(1.0)), Command::Pause]
        );
    }

    #[test]
    fn a_speed_the_engine_refuses_is_left_out() {
        assert_eq!(
            commands(&request(PlaybackCommand::Play, 0.0, None)),
            vec![Command::Play]
        );
        assert_eq!(
            commands(&request(PlaybackCommand::Pause, f32::NAN, None)),
            vec![Command::Pause]
        );
    }
}
