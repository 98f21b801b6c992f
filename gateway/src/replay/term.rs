//! The replay in a terminal: keys read as they are pressed (the terminal out of line mode while
//! the replay runs, restored when it ends) and a progress bar on standard error.

use super::control::{self, Key};
use super::engine::{State, Status};
use rustix::termios::{self, LocalModes, OptionalActions, SpecialCodeIndex, Termios};
use std::io::Read;

/// The terminal's keys, while held: standard input out of line mode (no echo, each key as it
/// is pressed; Ctrl-C still interrupts). Dropped, the terminal is as it was.
pub struct Keys {
    saved: Termios,
}

impl Keys {
    /// Reads keys from standard input if it is a terminal (`None` otherwise: a script's replay).
    pub fn start() -> Option<(Keys, tokio::sync::mpsc::Receiver<Key>)> {
        let stdin = rustix::stdio::stdin();
        if !termios::isatty(stdin) {
            return None;
        }
        let saved = termios::tcgetattr(stdin).ok()?;
        let mut raw = saved.clone();
        raw.local_modes
            .remove(LocalModes::ICANON | LocalModes::ECHO);
        raw.special_codes[SpecialCodeIndex::VMIN] = 1;
        raw.special_codes[SpecialCodeIndex::VTIME] = 0;
        termios::tcsetattr(stdin, OptionalActions::Now, &raw).ok()?;
        let (tx, rx) = tokio::sync::mpsc::channel(64);
        // Blocked in read for as long as the process runs; it ends with it.
        let spawned = std::thread::Builder::new()
            .name("replay-keys".into())
            .spawn(move || {
                let mut buf = [0u8; 64];
                let mut stdin = std::io::stdin();
                while let Ok(n) = stdin.read(&mut buf) {
                    if n == 0 {
                        return;
                    }
                    for k in control::keys(&buf[..n]) {
                        if tx.blocking_send(k).is_err() {
                            return;
                        }
                    }
                }
            });
        let keys = Keys { saved };
        spawned.ok()?;
        Some((keys, rx))
    }
}

impl Drop for Keys {
    fn drop(&mut self) {
        let _ = termios::tcsetattr(rustix::stdio::stdin(), OptionalActions::Now, &self.saved);
    }
}

/// The progress bar: position over length, rate, state, messages sent. Drawn only when
/// standard error is a terminal.
pub struct Progress {
    bar: indicatif::ProgressBar,
}

impl Progress {
    /// A bar for a range of `length_s` seconds.
    pub fn new(length_s: f64) -> Progress {
        let bar = indicatif::ProgressBar::new((length_s * 1000.0).ceil() as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {msg}")
                .expect("a valid template")
                .progress_chars("=> "),
        );
        Progress { bar }
    }

    /// Shows `s`. The bar's draws are rate-limited (bursts of 20, then 20 a second), and one
    /// left out is made up only by the next: while playing the next status comes within
    /// [`STATUS_PERIOD`](super::STATUS_PERIOD), but paused or ended none comes until a command,
    /// so a quick run of keys (`.` held down) would leave the bar showing an older count and
    /// position than the replay's. Those statuses are drawn whatever the limit.
    pub fn show(&self, s: &Status) {
        self.bar.set_position((s.offset_s * 1000.0) as u64);
        self.bar.set_message(line(s));
        if s.state != State::Playing {
            self.bar.force_draw();
        }
    }

    /// Leaves the last line on the screen.
    pub fn finish(&self) {
        self.bar.abandon();
    }
}

/// The progress line's words: `12.3 / 60.0 s  10x  playing  1234 sent`.
pub fn line(s: &Status) -> String {
    let state = match s.state {
        State::Playing => "playing",
        State::Paused => "paused",
        State::Ended => "ended",
    };
    let rate = match s.rate {
        Some(x) => format!("{x}x"),
        None => "max".into(),
    };
    format!(
        "{:.1} / {:.1} s  {rate}  {state}  {} sent",
        s.offset_s, s.length_s, s.sent
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_progress_line_says_position_rate_state_and_count() {
        let s = Status {
            state: State::Paused,
            position_ns: 0,
            offset_s: 12.34,
            length_s: 60.0,
            rate: Some(10.0),
            sent: 1234,
        };
        assert_eq!(line(&s), "12.3 / 60.0 s  10x  paused  1234 sent");
        let s = Status {
            rate: None,
            state: State::Ended,
            ..s
        };
        assert_eq!(line(&s), "12.3 / 60.0 s  max  ended  1234 sent");
    }
}
