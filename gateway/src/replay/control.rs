//! The replay's controls as requests: a query's control name and parameters (`seek?t=90s`,
//! `rate?x=10`, `step?n=5`) and a terminal key, each turned into an engine [`Command`].
//! Sans-IO: the Zenoh queryables and the terminal only carry the text and the answer.

use super::engine::{Command, Rate, Status};
use crate::logs::TimeArg;

/// A control request from outside the terminal (a Zenoh query, the Foxglove app): the command
/// and where its answer goes.
pub type Request = (
    Command,
    tokio::sync::oneshot::Sender<Result<Status, String>>,
);

/// The controls, as named in their keys (`replay/<name>/<control>`).
pub const CONTROLS: [&str; 5] = ["play", "pause", "seek", "rate", "step"];

/// Seek step of the arrow keys, ns.
pub const ARROW_SEEK_NS: i64 = 10_000_000_000;

/// The rates `+` and `-` go through.
const RATES: [f64; 12] = [
    0.01, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 1000.0,
];

/// The command a query of `control` with `params` asks for; `start` is the recording's first
/// log time, which offsets count from. An error names what is wrong.
pub fn query(control: &str, params: &str, start: u64) -> Result<Command, String> {
    let mut values = Vec::new();
    for part in params.split([';', '&']).filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').unwrap_or((part, ""));
        values.push((k, v));
    }
    let takes: &[&str] = match control {
        "play" | "pause" => &[],
        "seek" => &["t"],
        "rate" => &["x"],
        "step" => &["n"],
        other => return Err(format!("unknown control `{other}` (one of {CONTROLS:?})")),
    };
    if let Some((k, _)) = values.iter().find(|(k, _)| !takes.contains(k)) {
        return Err(format!(
            "{control}: unknown parameter `{k}` (takes: {})",
            if takes.is_empty() {
                "none".to_owned()
            } else {
                takes.join(", ")
            }
        ));
    }
    let value = |name: &str| values.iter().find(|(k, _)| *k == name).map(|(_, v)| *v);
    match control {
        "play" => Ok(Command::Play),
        "pause" => Ok(Command::Pause),
        "seek" => {
            let t =
                value("t").ok_or("seek: parameter `t` is required (90s, 1m30s, or a UTC time)")?;
            let at = match t.parse::<f64>() {
                Ok(s) if s.is_finite() && s >= 0.0 => start.saturating_add((s * 1e9) as u64),
                Ok(_) => return Err(format!("seek: t={t}: must be an offset >= 0")),
                Err(_) => t
                    .parse::<TimeArg>()
                    .map_err(|e| format!("seek: t={e}"))?
                    .resolve(start),
            };
            Ok(Command::Seek(at))
        }
        "rate" => {
            let x = value("x").ok_or("rate: parameter `x` is required (0.01 to 1000, or max)")?;
            if x == "max" {
                return Ok(Command::Rate(Rate::Max));
            }
            let x: f64 = x
                .parse()
                .map_err(|_| format!("rate: x={x}: not a number"))?;
            Rate::times(x)
                .map(Command::Rate)
                .map_err(|e| format!("rate: {e}"))
        }
        "step" => {
            let n = match value("n") {
                None => 1,
                Some(n) => n
                    .parse::<u32>()
                    .ok()
                    .filter(|n| *n > 0)
                    .ok_or_else(|| format!("step: n={n}: must be a whole number > 0"))?,
            };
            Ok(Command::Step(n))
        }
        _ => unreachable!("checked above"),
    }
}

/// A key pressed in the terminal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// Space: pause or resume.
    Space,
    /// Seek forward.
    Right,
    /// Seek back.
    Left,
    /// Faster.
    Plus,
    /// Slower.
    Minus,
    /// One message.
    Dot,
    /// `q`: stop the replay.
    Quit,
}

/// Splits terminal input into keys (arrows are `ESC [ C` / `ESC [ D`); other bytes are ignored.
pub fn keys(bytes: &[u8]) -> Vec<Key> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b' ' => out.push(Key::Space),
            b'+' | b'=' => out.push(Key::Plus),
            b'-' | b'_' => out.push(Key::Minus),
            b'.' => out.push(Key::Dot),
            b'q' | b'Q' | 0x03 => out.push(Key::Quit),
            0x1b if bytes.get(i + 1) == Some(&b'[') => {
                match bytes.get(i + 2) {
                    Some(b'C') => out.push(Key::Right),
                    Some(b'D') => out.push(Key::Left),
                    _ => {}
                }
                i += 2;
            }
            _ => {}
        }
        i += 1;
    }
    out
}

/// The command a key asks for, given whether the replay plays and its rate; `None` for quit.
pub fn key_command(key: Key, playing: bool, rate: Rate) -> Option<Command> {
    Some(match key {
        Key::Space if playing => Command::Pause,
        Key::Space => Command::Play,
        Key::Right => Command::SeekBy(ARROW_SEEK_NS),
        Key::Left => Command::SeekBy(-ARROW_SEEK_NS),
        Key::Plus => Command::Rate(match rate {
            Rate::Max => Rate::Max,
            Rate::Times(x) => RATES
                .iter()
                .find(|r| **r > x * 1.0001)
                .map(|r| Rate::Times(*r))
                .unwrap_or(Rate::Max),
        }),
        Key::Minus => Command::Rate(Rate::Times(match rate {
            Rate::Max => *RATES.last().expect("rates"),
            Rate::Times(x) => RATES
                .iter()
                .rev()
                .find(|r| **r < x / 1.0001)
                .copied()
                .unwrap_or(RATES[0]),
        })),
        Key::Dot => Command::Step(1),
        Key::Quit => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const T0: u64 = 1_765_000_000_000_000_000;
    const S: u64 = 1_000_000_000;

    #[test]
    fn queries_become_commands() {
        assert_eq!(query("play", "", T0), Ok(Command::Play));
        assert_eq!(query("pause", "", T0), Ok(Command::Pause));
        assert_eq!(query("seek", "t=90", T0), Ok(Command::Seek(T0 + 90 * S)));
        assert_eq!(query("seek", "t=1m30s", T0), Ok(Command::Seek(T0 + 90 * S)));
        assert_eq!(
            query("seek", "t=2025-12-06T05:46:40Z", 0),
            Ok(Command::Seek(T0))
        );
        assert_eq!(
            query("rate", "x=10", T0),
            Ok(Command::Rate(Rate::Times(10.0)))
        );
        assert_eq!(query("rate", "x=max", T0), Ok(Command::Rate(Rate::Max)));
        assert_eq!(query("step", "", T0), Ok(Command::Step(1)));
        assert_eq!(query("step", "n=5", T0), Ok(Command::Step(5)));
    }

    #[test]
    fn bad_queries_say_what_is_wrong() {
        let e = |c: &str, p: &str| query(c, p, T0).unwrap_err();
        assert!(e("jump", "").contains("unknown control `jump`"));
        assert!(e("seek", "").contains("`t` is required"));
        assert!(e("seek", "t=-3").contains("must be an offset"));
        assert!(e("seek", "t=soon").contains("neither an offset"));
        assert!(e("rate", "x=5000").contains("0.01 to 1000"));
        assert!(e("rate", "x=fast").contains("not a number"));
        assert!(e("step", "n=0").contains("> 0"));
        assert!(e("play", "x=1").contains("unknown parameter `x` (takes: none)"));
    }

    #[test]
    fn terminal_keys() {
        assert_eq!(
            keys(b" \x1b[C\x1b[D+-.q\x1b[A"),
            vec![
                Key::Space,
                Key::Right,
                Key::Left,
                Key::Plus,
                Key::Minus,
                Key::Dot,
                Key::Quit
            ]
        );
        let x = |r| Rate::Times(r);
        assert_eq!(key_command(Key::Space, true, x(1.0)), Some(Command::Pause));
        assert_eq!(key_command(Key::Space, false, x(1.0)), Some(Command::Play));
        assert_eq!(
            key_command(Key::Plus, true, x(1.0)),
            Some(Command::Rate(x(2.0)))
        );
        assert_eq!(
            key_command(Key::Plus, true, x(3.0)),
            Some(Command::Rate(x(5.0)))
        );
        assert_eq!(
            key_command(Key::Plus, true, x(1000.0)),
            Some(Command::Rate(Rate::Max))
        );
        assert_eq!(
            key_command(Key::Minus, true, x(0.01)),
            Some(Command::Rate(x(0.01)))
        );
        assert_eq!(
            key_command(Key::Minus, true, Rate::Max),
            Some(Command::Rate(x(1000.0)))
        );
        assert_eq!(
            key_command(Key::Left, true, x(1.0)),
            Some(Command::SeekBy(-ARROW_SEEK_NS))
        );
        assert_eq!(key_command(Key::Quit, true, x(1.0)), None);
    }
}
