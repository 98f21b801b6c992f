//! The controller replay: today's board (the firmware shell [`Board`] around the scenario's
//! controller, as `bench controller` runs it) fed again what the recorded board heard, in the
//! recorded order: the bus's frames but its own, and the surface's commands. Open loop: its
//! commands do not move the recording. Its valve commands beside the recorded ones: frame for
//! frame in a lockstep log (whose `Sync` frames are the board's clock, so the same controller
//! answers every `Sync` with the same frame), the first divergence and the RMS difference in any
//! log.

use plant_sim::ScenarioFile;
use protocols::can::CanFrame;
use protocols::catalog::{self, Decoded, messages::Message};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;

use super::obs::{BoardInput, Clock, Event, Observations};
use crate::board::{Board, BoardConfig, BoardEvent, Timing};
use crate::controller::ControllerEvent;

/// The commands diverge where a valve's set-points differ by more than this fraction of the
/// valve's capacity (a lockstep replay is also compared frame for frame, exactly).
pub const DIVERGENCE: f64 = 0.01;

/// An answer is to the `Sync` being fed when the board's control time is this close to it, s
/// (the board keeps the Sync's time rounded to its millisecond; the log has the frame's).
const SAME_SYNC: f64 = 5e-4;

/// Where the replayed commands first left the recorded ones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Divergence {
    /// When, s.
    pub t: f64,
    /// The recorded command then.
    pub recorded: ValveCommand,
    /// The replayed command then.
    pub replayed: ValveCommand,
}

/// One valve's difference, replayed minus recorded.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Difference {
    /// Time-weighted RMS over the span both cover, Nm3/s.
    pub rms: f64,
    /// Largest `|difference|`, Nm3/s, and its time.
    pub max: (f64, f64),
}

/// The replay and how it compares.
#[derive(Debug, Clone)]
pub struct ControllerReplay {
    /// Lockstep (the log has the plant's `Sync` frames) or real time (the log's clock).
    pub timing: Timing,
    /// CAN frames and MAVLink commands fed to the board.
    pub fed: (u64, u64),
    /// Where the recorded commands come from.
    pub recorded_source: String,
    /// Recorded `ValveCommand` frames (0 when the commands come from the telemetry).
    pub recorded_frames: usize,
    /// `ValveCommand` frames the replayed board sent.
    pub replayed_frames: usize,
    /// Lockstep: answers equal to the recorded ones, frame for frame (time, set-points and
    /// sequence counter), before the first that is not.
    pub frames_equal: usize,
    /// Lockstep: every answer equal to the recorded one, and as many.
    pub identical: bool,
    /// The first instant the commands in force differ by more than [`DIVERGENCE`].
    pub first_divergence: Option<Divergence>,
    /// Fill valve, replayed minus recorded.
    pub fill: Difference,
    /// Dump valve, replayed minus recorded.
    pub dump: Difference,
    /// The replayed commands as they changed.
    pub commands: Vec<(f64, ValveCommand)>,
    /// The replayed board's controller events, each with the recorded one of its kind nearest.
    pub events: Vec<(Event, Option<f64>)>,
    /// What the reader should know about this replay.
    pub notes: Vec<String>,
}

impl ControllerReplay {
    /// The verdict in a line.
    pub fn verdict(&self) -> String {
        let exact = match self.timing {
            Timing::Lockstep if self.identical => format!(
                "all {} answers identical to the recorded ones, frame for frame",
                self.replayed_frames
            ),
            Timing::Lockstep => format!(
                "{} of {} answers identical before the first that differs ({} recorded)",
                self.frames_equal, self.replayed_frames, self.recorded_frames
            ),
            Timing::Realtime => {
                "real-time log: compared on the log's clock, not frame for frame".into()
            }
        };
        let diverged = match &self.first_divergence {
            None => "no divergence".to_string(),
            Some(d) => format!(
                "first divergence at {:.3} s (recorded fill {:.4} dump {:.4}, replayed fill {:.4} dump {:.4} Nm3/s)",
                d.t, d.recorded.fill, d.recorded.dump, d.replayed.fill, d.replayed.dump
            ),
        };
        format!("{exact}; {diverged}")
    }
}

/// Replays the log's board inputs through a board made from `file`. `None` when the log has no
/// CAN readings (nothing the controller would have heard) or no recorded commands to compare.
pub fn replay(obs: &Observations, file: &ScenarioFile) -> Option<ControllerReplay> {
    let readings = obs.board_inputs.iter().any(|i| {
        matches!(i, BoardInput::Can(_, f)
            if matches!(catalog::from_frame(f), Ok(Decoded::Measurement { .. })))
    });
    if !readings {
        return None;
    }
    let (recorded, recorded_source) = if obs.board_answers.is_empty() {
        (obs.commands.clone(), obs.command_source.clone())
    } else {
        (
            commanded(&obs.board_answers),
            "the board's ValveCommand frames on the bus".to_string(),
        )
    };
    if recorded.is_empty() {
        return None;
    }
    let timing = match obs.clock {
        Some(Clock::PlantSync) => Timing::Lockstep,
        _ => Timing::Realtime,
    };
    let mut notes = Vec::new();
    let mut board = Board::new(
        BoardConfig::from_scenario(file, timing),
        crate::sim::make_controller(file),
    );
    let mut run = Run::default();
    run.drain(&mut board, 0.0);
    let (mut fed_can, mut fed_mav, mut marks) = (0u64, 0u64, 0u64);
    for input in &obs.board_inputs {
        let t = input.t();
        let now = SimTime::from_secs_f64(t.max(0.0));
        while board.poll_timeout() <= now {
            let at = board.poll_timeout();
            board.handle_timeout(at);
            run.drain(&mut board, at.as_secs_f64());
        }
        match input {
            BoardInput::Can(_, f) => {
                // The backup serial line is not in the log: a board told of bytes on it would
                // wait for them at every Sync.
                if matches!(
                    catalog::from_frame(f),
                    Ok(Decoded::Other(Message::SerialMark(_)))
                ) {
                    marks += 1;
                    continue;
                }
                fed_can += 1;
                board.handle_can(now, f);
            }
            BoardInput::Mavlink(_, bytes) => {
                fed_mav += 1;
                board.handle_mavlink(now, bytes);
            }
        }
        run.drain(&mut board, t);
    }
    notes.push(format!(
        "The backup sensors' serial line is not in the log: the replayed board had no backup readings (the controller uses them only while a primary sensor is stale){}.",
        if marks > 0 {
            format!("; {marks} SerialMark frames left out so that it did not wait for them")
        } else {
            String::new()
        }
    ));
    if fed_mav > 0 {
        notes.push(format!(
            "{fed_mav} surface commands fed at their recorded time (a lockstep plant does not wait for the radio, so a command's step is the recording's, not necessarily the board's)."
        ));
    }
    notes.push(match timing {
        Timing::Lockstep => "Lockstep log: the board's clock is the plant's Sync frames, as in the run; each answer is compared with the recorded answer to the same Sync.".into(),
        Timing::Realtime => "Real-time log: readings fed at the recorder's time and the controller ticked on that clock, so the replayed commands can differ from the board's by its clock's jitter.".into(),
    });

    let model = plant_sim::Model::new(file);
    let replayed = commanded(&run.answers);
    let compared = compare(
        &recorded,
        &replayed,
        end_of(obs),
        model.fill_max,
        model.dump_max,
    );
    let (frames_equal, identical) = if timing == Timing::Lockstep && !obs.board_answers.is_empty() {
        let equal = obs
            .board_answers
            .iter()
            .zip(&run.answers)
            .take_while(|(a, b)| a == b)
            .count();
        (
            equal,
            equal == run.answers.len() && equal == obs.board_answers.len(),
        )
    } else {
        (0, false)
    };
    let events = run
        .events
        .into_iter()
        .map(|e| {
            let nearest = obs
                .events
                .iter()
                .filter(|r| r.kind == e.kind)
                .map(|r| r.t)
                .min_by(|a, b| (a - e.t).abs().total_cmp(&(b - e.t).abs()));
            (e, nearest)
        })
        .collect();
    Some(ControllerReplay {
        timing,
        fed: (fed_can, fed_mav),
        recorded_source,
        recorded_frames: obs.board_answers.len(),
        replayed_frames: run.answers.len(),
        frames_equal,
        identical,
        first_divergence: compared.0,
        fill: compared.1,
        dump: compared.2,
        commands: replayed,
        events,
        notes,
    })
}

/// What the replayed board sent.
#[derive(Default)]
struct Run {
    answers: Vec<(f64, CanFrame)>,
    events: Vec<Event>,
}

impl Run {
    /// Takes the board's output after an input at `t`: its `ValveCommand` frames, dated by its
    /// control clock (in lockstep the Sync they answer, with the log's time of it), and its
    /// controller events.
    fn drain(&mut self, board: &mut Board, t: f64) {
        while let Some(f) = board.poll_can() {
            if command(&f).is_some() {
                let at = match board.config().timing {
                    Timing::Lockstep => {
                        let sync = board.control_time().as_secs_f64();
                        if (sync - t).abs() < SAME_SYNC {
                            t
                        } else {
                            sync
                        }
                    }
                    Timing::Realtime => t,
                };
                self.answers.push((at, f));
            }
        }
        while board.poll_mavlink().is_some() {}
        while let Some(e) = board.poll_event() {
            if let BoardEvent::Controller(at, ev) = e
                && !matches!(ev, ControllerEvent::Redesign { .. })
            {
                self.events.push(Event {
                    t: at.as_secs_f64(),
                    source: "controller replay".into(),
                    kind: ev.name().into(),
                    text: ev.describe().1,
                });
            }
        }
    }
}

fn command(f: &CanFrame) -> Option<ValveCommand> {
    match catalog::from_frame(f) {
        Ok(Decoded::ValveCommand { command, .. }) => Some(command),
        _ => None,
    }
}

/// The commands of `ValveCommand` frames as they changed.
fn commanded(answers: &[(f64, CanFrame)]) -> Vec<(f64, ValveCommand)> {
    let mut out: Vec<(f64, ValveCommand)> = Vec::new();
    for (t, c) in answers
        .iter()
        .filter_map(|(t, f)| command(f).map(|c| (*t, c)))
    {
        if out.last().is_none_or(|x| x.1 != c) {
            out.push((t, c));
        }
    }
    out
}

/// The last time of anything the board heard.
fn end_of(obs: &Observations) -> f64 {
    let inputs = obs.board_inputs.last().map_or(f64::MIN, BoardInput::t);
    let answers = obs.board_answers.last().map_or(f64::MIN, |a| a.0);
    inputs.max(answers)
}

/// The first divergence and the differences of two step functions of the commands in force,
/// over the span both cover up to `end`.
fn compare(
    recorded: &[(f64, ValveCommand)],
    replayed: &[(f64, ValveCommand)],
    end: f64,
    fill_max: f64,
    dump_max: f64,
) -> (Option<Divergence>, Difference, Difference) {
    let (mut fill, mut dump) = (Difference::default(), Difference::default());
    let (Some(r0), Some(p0)) = (recorded.first(), replayed.first()) else {
        return (None, fill, dump);
    };
    let start = r0.0.max(p0.0);
    let mut times: Vec<f64> = recorded
        .iter()
        .chain(replayed)
        .map(|x| x.0)
        .filter(|&t| t > start && t < end)
        .collect();
    times.push(start);
    times.sort_by(f64::total_cmp);
    times.dedup();
    let at = |s: &[(f64, ValveCommand)], t: f64| {
        let i = s.partition_point(|x| x.0 <= t);
        s[i.max(1) - 1].1
    };
    let (mut first, mut span, mut sum_f, mut sum_d) = (None, 0.0, 0.0, 0.0);
    for (i, &t) in times.iter().enumerate() {
        let next = times.get(i + 1).copied().unwrap_or(end.max(t));
        let (r, p) = (at(recorded, t), at(replayed, t));
        let (df, dd) = (p.fill - r.fill, p.dump - r.dump);
        if first.is_none() && (df.abs() > DIVERGENCE * fill_max || dd.abs() > DIVERGENCE * dump_max)
        {
            first = Some(Divergence {
                t,
                recorded: r,
                replayed: p,
            });
        }
        if df.abs() > fill.max.0 {
            fill.max = (df.abs(), t);
        }
        if dd.abs() > dump.max.0 {
            dump.max = (dd.abs(), t);
        }
        let w = next - t;
        span += w;
        sum_f += df * df * w;
        sum_d += dd * dd * w;
    }
    if span > 0.0 {
        fill.rms = (sum_f / span).sqrt();
        dump.rms = (sum_d / span).sqrt();
    }
    (first, fill, dump)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(fill: f64, dump: f64) -> ValveCommand {
        ValveCommand { fill, dump }
    }

    #[test]
    fn equal_commands_do_not_diverge() {
        let s = vec![(0.0, c(0.1, 0.0)), (5.0, c(0.0, 0.02))];
        let (first, fill, dump) = compare(&s, &s, 10.0, 0.2, 0.1);
        assert_eq!(first, None);
        assert_eq!((fill.rms, dump.rms), (0.0, 0.0));
    }

    #[test]
    fn a_late_change_is_the_first_divergence_and_weighs_by_its_length() {
        let rec = vec![(0.0, c(0.1, 0.0)), (5.0, c(0.0, 0.0))];
        let rep = vec![(0.0, c(0.1, 0.0)), (6.0, c(0.0, 0.0))];
        let (first, fill, dump) = compare(&rec, &rep, 10.0, 0.2, 0.1);
        let d = first.unwrap();
        assert_eq!(d.t, 5.0);
        assert_eq!((d.recorded, d.replayed), (c(0.0, 0.0), c(0.1, 0.0)));
        // 0.1 for 1 s of 10.
        assert!(
            (fill.rms - (0.01f64 * 0.1).sqrt()).abs() < 1e-12,
            "{fill:?}"
        );
        assert_eq!(fill.max, (0.1, 5.0));
        assert_eq!(dump.rms, 0.0);
    }

    #[test]
    fn a_difference_below_the_threshold_is_not_a_divergence() {
        let rec = vec![(0.0, c(0.1, 0.0))];
        let rep = vec![(1.0, c(0.1 + 0.001, 0.0))];
        let (first, fill, _) = compare(&rec, &rep, 3.0, 0.2, 0.1);
        assert_eq!(first, None);
        // Compared from 1 s, where both have a command.
        assert!((fill.rms - 0.001).abs() < 1e-12);
    }
}
