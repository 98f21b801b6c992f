//! The replay engine as a sans-IO state machine: it says when each message is due, and the
//! driver (which reads the log and owns the outputs) does the waiting and the sending. Time is
//! an argument (`now`, nanoseconds of a monotonic clock the driver chooses), never read here.
//!
//! Timing is against an absolute schedule: a message logged at `L` is due at
//! `anchor_wall + (L - anchor_log) / rate`, where the anchor is set only when playing starts,
//! resumes, seeks or changes rate. A late send therefore never delays the messages after it
//! (no accumulated drift), and messages always leave in recorded order. Lateness against the
//! schedule is kept in a bounded histogram for the p50/p99/max said at the end.

/// Slowest and fastest rates.
pub const RATES: std::ops::RangeInclusive<f64> = 0.01..=1000.0;

/// The playing speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// This many times real time.
    Times(f64),
    /// As fast as the outputs take them (back-pressure, nothing dropped).
    Max,
}

impl Rate {
    /// A checked rate.
    pub fn times(x: f64) -> Result<Rate, EngineError> {
        if x.is_finite() && RATES.contains(&x) {
            Ok(Rate::Times(x))
        } else {
            Err(EngineError::Rate(x))
        }
    }
}

impl std::fmt::Display for Rate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rate::Times(x) => write!(f, "{x}x"),
            Rate::Max => f.write_str("max"),
        }
    }
}

/// A request the engine refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// A rate out of range.
    #[error("rate {0}: must be from 0.01 to 1000")]
    Rate(f64),
    /// A seek outside the recording.
    #[error("seek to {at} ns: outside the recording ({start} to {end})")]
    Seek {
        /// Where.
        at: u64,
        /// The recording's first log time.
        start: u64,
        /// Its end.
        end: u64,
    },
}

/// The engine's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Sending on schedule.
    Playing,
    /// Waiting for `play` (or `step`).
    Paused,
    /// The end of the range was reached (and not looping).
    Ended,
}

/// What the driver does next, given the log time of the next message (if any).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poll {
    /// Send the next message now, then call [`Engine::sent`].
    Send,
    /// Nothing is due before this time: wait for it (or a command).
    WaitUntil(u64),
    /// Paused or ended: wait for a command.
    Idle,
    /// The range is played and the replay loops: reposition at the start (as for
    /// [`Engine::command`]'s seek) and poll again.
    Restart(u64),
}

/// A request from the terminal, a queryable or a script.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Play (or resume).
    Play,
    /// Pause.
    Pause,
    /// Go to this log time (ns): the driver repositions and delivers the latest value of each
    /// channel before it first.
    Seek(u64),
    /// Seek by this many ns from the position (negative: back), clamped to the range.
    SeekBy(i64),
    /// Play at this rate.
    Rate(Rate),
    /// Send this many messages now, then pause.
    Step(u32),
}

/// What a command asks the driver to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Nothing beyond the engine's own state.
    None,
    /// Reposition the reader at this log time (latest values first).
    Seek(u64),
}

/// What the status says.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Status {
    /// Playing, paused or ended.
    pub state: State,
    /// The log time reached, ns since the epoch.
    pub position_ns: u64,
    /// The position from the start of the range, s.
    pub offset_s: f64,
    /// The range's length, s.
    pub length_s: f64,
    /// The rate (`null`: as fast as possible).
    pub rate: Option<f64>,
    /// Messages sent.
    pub sent: u64,
}

/// A bounded histogram of lateness: buckets of 1/16 of a power of two (error under 7 %), the
/// maximum exact.
#[derive(Debug, Clone)]
pub struct Lateness {
    buckets: Vec<u64>,
    count: u64,
    max: u64,
}

const SUB: u32 = 16;

impl Default for Lateness {
    fn default() -> Self {
        Lateness {
            buckets: vec![0; (64 * SUB) as usize],
            count: 0,
            max: 0,
        }
    }
}

impl Lateness {
    fn bucket(ns: u64) -> usize {
        if ns < u64::from(SUB) {
            return ns as usize;
        }
        let exp = 63 - ns.leading_zeros(); // >= 4
        let sub = (ns >> (exp - 4)) & u64::from(SUB - 1);
        ((exp - 3) * SUB) as usize + sub as usize
    }

    fn lower_bound(bucket: usize) -> u64 {
        let b = bucket as u32;
        if b < SUB {
            return u64::from(b);
        }
        let exp = b / SUB + 3;
        let sub = u64::from(b % SUB);
        (1u64 << exp) | (sub << (exp - 4))
    }

    /// Records one lateness.
    pub fn record(&mut self, ns: u64) {
        self.buckets[Self::bucket(ns)] += 1;
        self.count += 1;
        self.max = self.max.max(ns);
    }

    /// Values recorded.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest, exact.
    pub fn max(&self) -> u64 {
        self.max
    }

    /// The `q` quantile (0..=1), to the bucket's lower bound.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, n) in self.buckets.iter().enumerate() {
            seen += n;
            if seen >= rank {
                return Self::lower_bound(i).min(self.max);
            }
        }
        self.max
    }
}

/// The engine.
#[derive(Debug, Clone)]
pub struct Engine {
    start: u64,
    end: u64,
    rate: Rate,
    state: State,
    looping: bool,
    /// (wall, log): the log time `anchor.1` is due at wall time `anchor.0`.
    anchor: Option<(u64, u64)>,
    position: u64,
    steps: u32,
    sent: u64,
    lateness: Lateness,
}

impl Engine {
    /// An engine for the log times `start..end`, paused or playing from `now`.
    pub fn new(start: u64, end: u64, rate: Rate, paused: bool, looping: bool, now: u64) -> Engine {
        let mut e = Engine {
            start,
            end: end.max(start),
            rate,
            state: if paused {
                State::Paused
            } else {
                State::Playing
            },
            looping,
            anchor: None,
            position: start,
            steps: 0,
            sent: 0,
            lateness: Lateness::default(),
        };
        if !paused {
            e.anchor = Some((now, start));
        }
        e
    }

    /// The wall time the message logged at `log` is due, on the current schedule.
    pub fn due(&self, log: u64) -> Option<u64> {
        let (wall, at) = self.anchor?;
        match self.rate {
            Rate::Max => Some(wall),
            Rate::Times(x) => {
                let ahead = log.saturating_sub(at) as f64 / x;
                Some(wall.saturating_add(ahead.round() as u64))
            }
        }
    }

    /// What to do, `next` being the log time of the next message (`None`: the reader is at
    /// the end of the range).
    pub fn poll(&mut self, next: Option<u64>, now: u64) -> Poll {
        let next = next.filter(|t| *t < self.end);
        if self.steps > 0 && next.is_some() {
            return Poll::Send;
        }
        // The latest values before a seek point (or the start) lie before the position: they
        // go at once, paused or not, so a monitor shows the state there before playing on.
        if self.state != State::Ended && next.is_some_and(|t| t < self.position) {
            return Poll::Send;
        }
        match (self.state, next) {
            (State::Paused | State::Ended, _) => Poll::Idle,
            (State::Playing, None) => {
                if self.looping {
                    self.position = self.start;
                    self.anchor = Some((now, self.start));
                    Poll::Restart(self.start)
                } else {
                    self.state = State::Ended;
                    self.position = self.end;
                    Poll::Idle
                }
            }
            (State::Playing, Some(t)) => match self.due(t) {
                Some(due) if due > now => Poll::WaitUntil(due),
                _ => Poll::Send,
            },
        }
    }

    /// The message logged at `log` was sent at `now`.
    pub fn sent(&mut self, log: u64, now: u64) {
        self.sent += 1;
        if self.steps > 0 {
            self.steps -= 1;
        } else if let Some((_, at)) = self.anchor
            && log >= at
            && matches!(self.rate, Rate::Times(_))
            && let Some(due) = self.due(log)
        {
            // The latest values sent first after a seek lie before the anchor: not on the
            // schedule, not counted.
            self.lateness.record(now.saturating_sub(due));
        }
        self.position = self.position.max(log);
    }

    /// Applies a command at `now`.
    pub fn command(&mut self, c: Command, now: u64) -> Result<Effect, EngineError> {
        match c {
            Command::Play => {
                if self.state != State::Playing {
                    if self.state == State::Ended {
                        self.state = State::Playing;
                        self.anchor = Some((now, self.start));
                        self.position = self.start;
                        return Ok(Effect::Seek(self.start));
                    }
                    self.state = State::Playing;
                    self.anchor = Some((now, self.position));
                }
                Ok(Effect::None)
            }
            Command::Pause => {
                if self.state == State::Playing {
                    self.state = State::Paused;
                    self.anchor = None;
                }
                Ok(Effect::None)
            }
            Command::Seek(at) => {
                if at < self.start || at > self.end {
                    return Err(EngineError::Seek {
                        at,
                        start: self.start,
                        end: self.end,
                    });
                }
                self.position = at;
                if self.state == State::Ended {
                    self.state = State::Paused;
                }
                if self.state == State::Playing {
                    self.anchor = Some((now, at));
                }
                Ok(Effect::Seek(at))
            }
            Command::SeekBy(d) => {
                let at = if d < 0 {
                    self.position
                        .saturating_sub(d.unsigned_abs())
                        .max(self.start)
                } else {
                    self.position.saturating_add(d as u64).min(self.end)
                };
                self.command(Command::Seek(at), now)
            }
            Command::Rate(r) => {
                if let Rate::Times(x) = r {
                    Rate::times(x)?;
                }
                self.rate = r;
                if self.state == State::Playing {
                    self.anchor = Some((now, self.position));
                }
                Ok(Effect::None)
            }
            Command::Step(n) => {
                if self.state == State::Playing {
                    self.state = State::Paused;
                    self.anchor = None;
                }
                self.steps = self.steps.saturating_add(n);
                Ok(Effect::None)
            }
        }
    }

    /// The status now.
    pub fn status(&self) -> Status {
        Status {
            state: self.state,
            position_ns: self.position,
            offset_s: (self.position - self.start) as f64 * 1e-9,
            length_s: (self.end - self.start) as f64 * 1e-9,
            rate: match self.rate {
                Rate::Times(x) => Some(x),
                Rate::Max => None,
            },
            sent: self.sent,
        }
    }

    /// Lateness against the schedule of the messages sent on it.
    pub fn lateness(&self) -> &Lateness {
        &self.lateness
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const MS: u64 = 1_000_000;

    /// Plays `log` times on `e` with a driver that sends `late(i)` ns after each due time.
    fn play(e: &mut Engine, log: &[u64], mut now: u64, late: impl Fn(usize) -> u64) -> Vec<u64> {
        let mut sent_at = Vec::new();
        let mut i = 0;
        loop {
            match e.poll(log.get(i).copied(), now) {
                Poll::Send => {
                    e.sent(log[i], now);
                    sent_at.push(now);
                    i += 1;
                }
                Poll::WaitUntil(t) => {
                    assert!(t > now);
                    now = t + late(i);
                }
                Poll::Idle | Poll::Restart(_) => return sent_at,
            }
        }
    }

    #[test]
    fn at_10x_messages_are_due_on_an_absolute_schedule_and_a_late_one_delays_none_after_it() {
        let log: Vec<u64> = (0..100).map(|i| 1000 * S + i * 100 * MS).collect();
        let mut e = Engine::new(log[0], log[99] + 1, Rate::Times(10.0), false, false, 5 * S);
        // Message 40 is sent 7 ms late; every other one on time.
        let sent = play(&mut e, &log, 5 * S, |i| if i == 40 { 7 * MS } else { 0 });
        assert_eq!(sent.len(), 100);
        for (i, t) in sent.iter().enumerate() {
            let due = 5 * S + i as u64 * 10 * MS;
            let want = if i == 40 { due + 7 * MS } else { due };
            assert_eq!(*t, want, "message {i}");
        }
        assert_eq!(e.lateness().count(), 100);
        assert_eq!(e.lateness().max(), 7 * MS);
        assert_eq!(e.lateness().quantile(0.5), 0);
        assert_eq!(e.status().state, State::Ended);
    }

    #[test]
    fn pause_and_resume_reanchor_at_the_position_and_step_sends_n() {
        let log: Vec<u64> = (0..10).map(|i| i * S).collect();
        let mut e = Engine::new(0, 10 * S, Rate::Times(1.0), true, false, 0);
        assert_eq!(e.poll(Some(0), 0), Poll::Idle);
        e.command(Command::Step(2), 0).unwrap();
        assert_eq!(e.poll(Some(0), 0), Poll::Send);
        e.sent(0, 0);
        assert_eq!(e.poll(Some(S), 0), Poll::Send);
        e.sent(S, 0);
        assert_eq!(e.poll(Some(2 * S), 0), Poll::Idle);
        assert_eq!(e.status().position_ns, S);
        // Resumed 100 s later: the next message (2 s) is due 1 s after the resume.
        e.command(Command::Play, 100 * S).unwrap();
        assert_eq!(e.poll(Some(2 * S), 100 * S), Poll::WaitUntil(101 * S));
        let sent = play(&mut e, &log[2..], 100 * S, |_| 0);
        assert_eq!(sent, (0..8).map(|i| 101 * S + i * S).collect::<Vec<_>>());
        // Step lateness is not counted.
        assert_eq!(e.lateness().count(), 8);
    }

    #[test]
    fn a_rate_change_or_a_seek_reanchors_without_a_jump() {
        let mut e = Engine::new(0, 100 * S, Rate::Times(1.0), false, false, 0);
        assert_eq!(e.poll(Some(10 * S), 0), Poll::WaitUntil(10 * S));
        e.sent(10 * S, 10 * S);
        e.command(Command::Rate(Rate::Times(4.0)), 10 * S).unwrap();
        // 20 s of log ahead at 4x: 5 s of wall.
        assert_eq!(e.poll(Some(30 * S), 10 * S), Poll::WaitUntil(15 * S));
        assert_eq!(
            e.command(Command::Seek(50 * S), 12 * S),
            Ok(Effect::Seek(50 * S))
        );
        assert_eq!(e.poll(Some(54 * S), 12 * S), Poll::WaitUntil(13 * S));
        // The latest values before the seek point go out at once, not on the schedule.
        assert_eq!(e.poll(Some(3 * S), 12 * S), Poll::Send);
        e.sent(3 * S, 12 * S);
        // Only the message at 10 s was on the schedule.
        assert_eq!(e.lateness().count(), 1);
        assert_eq!(
            e.command(Command::SeekBy(-10 * S as i64), 12 * S),
            Ok(Effect::Seek(40 * S))
        );
        assert!(e.command(Command::Seek(200 * S), 12 * S).is_err());
        assert!(
            e.command(Command::Rate(Rate::Times(0.001)), 12 * S)
                .is_err()
        );
        assert!(
            e.command(Command::Rate(Rate::Times(f64::NAN)), 12 * S)
                .is_err()
        );
        e.command(Command::Rate(Rate::Max), 12 * S).unwrap();
        assert_eq!(e.poll(Some(90 * S), 12 * S), Poll::Send);
    }

    #[test]
    fn looping_restarts_at_the_start_and_ended_play_seeks_there() {
        let mut e = Engine::new(5 * S, 6 * S, Rate::Times(1.0), false, true, 0);
        assert_eq!(e.poll(None, 3 * S), Poll::Restart(5 * S));
        assert_eq!(e.poll(Some(5 * S), 3 * S), Poll::Send);
        let mut e = Engine::new(5 * S, 6 * S, Rate::Times(1.0), false, false, 0);
        assert_eq!(e.poll(None, 3 * S), Poll::Idle);
        assert_eq!(e.status().state, State::Ended);
        assert_eq!(e.command(Command::Play, 4 * S), Ok(Effect::Seek(5 * S)));
        assert_eq!(e.status().state, State::Playing);
    }

    #[test]
    fn a_seek_while_paused_delivers_the_latest_values_at_once_and_nothing_after() {
        let mut e = Engine::new(0, 100 * S, Rate::Times(1.0), true, false, 0);
        assert_eq!(
            e.command(Command::Seek(50 * S), S),
            Ok(Effect::Seek(50 * S))
        );
        // The reader gives the latest value of each topic before 50 s first: they go now.
        assert_eq!(e.poll(Some(20 * S), S), Poll::Send);
        e.sent(20 * S, S);
        assert_eq!(e.poll(Some(49 * S), S), Poll::Send);
        e.sent(49 * S, S);
        // Then the recording from 50 s: paused, it waits.
        assert_eq!(e.poll(Some(50 * S), S), Poll::Idle);
        assert_eq!(e.status().position_ns, 50 * S);
        assert_eq!(e.status().sent, 2);
        // Not measured against the schedule: they were not on it.
        assert_eq!(e.lateness().count(), 0);
    }

    #[test]
    fn the_lateness_histogram_is_within_7_percent() {
        let mut h = Lateness::default();
        for v in 1..=10_000u64 {
            h.record(v * 1000);
        }
        for (q, exact) in [(0.5, 5_000_000f64), (0.99, 9_900_000.0)] {
            let got = h.quantile(q) as f64;
            assert!(
                (got - exact).abs() / exact < 0.07,
                "q {q}: {got} vs {exact}"
            );
        }
        assert_eq!(h.max(), 10_000_000);
        for ns in [0u64, 1, 15, 16, 17, 1000, 123_456_789, u64::MAX] {
            let b = Lateness::bucket(ns);
            assert!(Lateness::lower_bound(b) <= ns, "{ns}");
        }
    }
}
