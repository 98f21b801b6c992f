//! The typed, time-ordered observations a post-mortem is made of: what the sensors, the bus and
//! the board's telemetry said, each with its time on the analysis clock and its source. Built by
//! [`super::read`] from any log kind; read by the analysis, the re-simulation and the page.

use std::collections::BTreeMap;

use protocols::can::CanFrame;
use protocols::valve::ValveCommand;

/// Which clock the observations' times are on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Clock {
    /// A bench recording: the run's simulated time, from 0 at the start of the run.
    BenchTime,
    /// The plant's time from the CAN `Sync` frames of the bus (a lockstep HIL log): each message
    /// takes the time of the `Sync` before it; before the first `Sync`, wall time back from it.
    PlantSync,
    /// Seconds since the log's first message (wall time of the recorder).
    LogTime,
}

impl Clock {
    /// In words, for the page.
    pub fn describe(self) -> &'static str {
        match self {
            Clock::BenchTime => "the bench run's simulated time",
            Clock::PlantSync => {
                "the plant's time from the CAN Sync frames (each message dated by the Sync before it)"
            }
            Clock::LogTime => "seconds since the log's first message (the recorder's clock)",
        }
    }
}

/// One signal: samples `(t, y)` in time order, and where they came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Signal {
    /// Where the values come from (`CAN HullPressure`, `MAVLink SALVAGE_TELEMETRY.depth`, ...).
    pub source: String,
    /// Times, s, on the analysis clock.
    pub t: Vec<f64>,
    /// Values.
    pub y: Vec<f64>,
}

impl Signal {
    /// Appends a sample, naming the source on the first one.
    pub fn push(&mut self, source: &str, t: f64, y: f64) {
        if self.source.is_empty() {
            self.source = source.to_string();
        }
        self.t.push(t);
        self.y.push(y);
    }

    /// Whether it has no sample.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// The value at `t` by linear interpolation (held beyond the ends); `None` when empty.
    pub fn at(&self, t: f64) -> Option<f64> {
        let n = self.t.len();
        if n == 0 {
            return None;
        }
        let i = self.t.partition_point(|&x| x <= t);
        if i == 0 {
            return Some(self.y[0]);
        }
        if i >= n {
            return Some(self.y[n - 1]);
        }
        let (t0, t1, y0, y1) = (self.t[i - 1], self.t[i], self.y[i - 1], self.y[i]);
        if t1 > t0 {
            Some(y0 + (y1 - y0) * (t - t0) / (t1 - t0))
        } else {
            Some(y1)
        }
    }

    /// The largest `|y|` (or `y` when `abs` is false) and its time.
    pub fn peak(&self, abs: bool) -> Option<(f64, f64)> {
        let mut best: Option<(f64, f64)> = None;
        for (&t, &y) in self.t.iter().zip(&self.y) {
            let v = if abs { y.abs() } else { y };
            if v.is_finite() && best.is_none_or(|(b, _)| v > b) {
                best = Some((v, t));
            }
        }
        best
    }
}

/// Something that happened, with its time and who said so.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// When, s, on the analysis clock.
    pub t: f64,
    /// Who said so: `board STATUSTEXT`, `CAN ControllerStatus`, `gateway`, `bench plant`, ...
    pub source: String,
    /// A short machine name (`phase`, `statustext`, `breakout_reported`, `alarm_on`, ...).
    pub kind: String,
    /// In words.
    pub text: String,
}

/// One MAVLink link's quality.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkStats {
    /// Frames read.
    pub frames: u64,
    /// Frames whose checksum (or framing) was wrong.
    pub crc_errors: u64,
    /// Frames missing by the senders' sequence numbers.
    pub seq_lost: u64,
    /// Heartbeat gaps longer than [`HEARTBEAT_GAP`] (start, length s).
    pub heartbeat_gaps: Vec<(f64, f64)>,
    /// Frames and losses per [`QUALITY_BIN`] seconds: `(bin start, frames, lost, crc errors)`.
    pub bins: Vec<(f64, u64, u64, u64)>,
}

/// One CAN id's traffic.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CanStats {
    /// Its DBC name, when the catalogue knows it.
    pub name: String,
    /// Frames seen.
    pub frames: u64,
    /// Frames missing by the 4-bit sequence counter.
    pub seq_lost: u64,
    /// Silences longer than its usual period allows (start, length s).
    pub gaps: Vec<(f64, f64)>,
    /// First and last time.
    pub span: (f64, f64),
}

/// Something the recorded board heard, at its time on the analysis clock: what the controller
/// replay feeds a board again.
#[derive(Debug, Clone, PartialEq)]
pub enum BoardInput {
    /// A CAN frame from another node (the plant's readings, `Sync`, `SerialMark`, heartbeats).
    Can(f64, CanFrame),
    /// A MAVLink frame from the surface to the board (a command).
    Mavlink(f64, Vec<u8>),
}

impl BoardInput {
    /// Its time, s.
    pub fn t(&self) -> f64 {
        match self {
            BoardInput::Can(t, _) | BoardInput::Mavlink(t, _) => *t,
        }
    }
}

/// A heartbeat missing for longer than this is a link loss, s (MAVLink's usual 1 Hz, with a
/// margin for a busy radio).
pub const HEARTBEAT_GAP: f64 = 3.0;
/// Bin of the link-quality figure, s.
pub const QUALITY_BIN: f64 = 10.0;

/// Everything a log said, decoded.
#[derive(Debug, Clone, Default)]
pub struct Observations {
    /// The kinds of input read (`gateway MCAP`, `bench recording`, `.tlog`, `candump`).
    pub inputs: Vec<String>,
    /// The clock of every time below.
    pub clock: Option<Clock>,
    /// UTC of the analysis clock's zero, ns since the epoch (`None` for a bench recording).
    pub utc_zero_ns: Option<u64>,
    /// First and last time of any message, s.
    pub span: Option<(f64, f64)>,
    /// Primary depth, m (the CAN hull pressure transducer, or what the log has best).
    pub depth: Signal,
    /// The board's (or vehicle's) own depth on its telemetry, m: the second opinion.
    pub depth_board: Signal,
    /// The board's estimated ascent speed (minus its depth rate), m/s.
    pub ascent_board: Signal,
    /// Pitch, deg.
    pub pitch_deg: Signal,
    /// Pitch rate, deg/s.
    pub pitch_rate_deg: Signal,
    /// Heave acceleration, m/s2, positive down.
    pub heave_accel: Signal,
    /// Bag fill fraction, 0 to 1.
    pub bag_fill: Signal,
    /// Measured fill flow, Nm3/s.
    pub fill_flow: Signal,
    /// Measured dump flow, Nm3/s.
    pub dump_flow: Signal,
    /// Gas supply left, Nm3.
    pub supply_left: Signal,
    /// The commanded target depth, m (telemetry or commands).
    pub target_depth: Signal,
    /// Valve commands as they changed: `(t, command)`.
    pub commands: Vec<(f64, ValveCommand)>,
    /// Where the valve commands came from.
    pub command_source: String,
    /// What the board heard on the bus and from the surface, in log order (CAN logs only).
    pub board_inputs: Vec<BoardInput>,
    /// Every `ValveCommand` frame the board sent, with its time (CAN logs only).
    pub board_answers: Vec<(f64, CanFrame)>,
    /// The timeline.
    pub events: Vec<Event>,
    /// MAVLink links by name.
    pub links: BTreeMap<String, LinkStats>,
    /// CAN ids by `(bus, id)`.
    pub can: BTreeMap<(String, u32), CanStats>,
    /// Where reading stopped or skipped (damage), in words.
    pub damage: Vec<String>,
    /// A bench recording's scenario (TOML), from its metadata.
    pub scenario_toml: Option<String>,
    /// Messages read.
    pub messages: u64,
}

impl Observations {
    /// Adds an event.
    pub fn event(&mut self, t: f64, source: &str, kind: &str, text: impl Into<String>) {
        self.events.push(Event {
            t,
            source: source.into(),
            kind: kind.into(),
            text: text.into(),
        });
    }

    /// The valve command in effect at `t` (the latest at or before it).
    pub fn command_at(&self, t: f64) -> Option<ValveCommand> {
        let i = self.commands.partition_point(|(ct, _)| *ct <= t);
        (i > 0).then(|| self.commands[i - 1].1)
    }

    /// Sorts the timeline by time (stable: same-time events keep their reading order).
    pub fn sort_events(&mut self) {
        self.events.sort_by(|a, b| a.t.total_cmp(&b.t));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signal_interpolates_and_holds_its_ends() {
        let mut s = Signal::default();
        assert_eq!(s.at(1.0), None);
        s.push("x", 0.0, 0.0);
        s.push("y", 2.0, 4.0);
        assert_eq!(s.source, "x");
        assert_eq!(s.at(-1.0), Some(0.0));
        assert_eq!(s.at(1.0), Some(2.0));
        assert_eq!(s.at(5.0), Some(4.0));
        assert_eq!(s.peak(false), Some((4.0, 2.0)));
    }

    #[test]
    fn the_command_in_effect_is_the_latest_before() {
        let mut o = Observations::default();
        let c = |f| ValveCommand { fill: f, dump: 0.0 };
        o.commands = vec![(1.0, c(0.1)), (2.0, c(0.2))];
        assert_eq!(o.command_at(0.5), None);
        assert_eq!(o.command_at(1.0), Some(c(0.1)));
        assert_eq!(o.command_at(3.0), Some(c(0.2)));
    }
}
