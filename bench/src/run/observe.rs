//! What the bench observes of a run: the bus as one more member ([`BusView`]: stamps frames with
//! the Sync time, logs them, reads the board's commands and phase changes) and the judge fed
//! from the truth link and the bus in plant-time order ([`JudgeFeed`]). Only typed values reach
//! the judge: the board's commands and the phase changes its status reports.

use std::time::Duration;

use bench::controller::Phase;
use bench::judge::{Judge, Summary};
use bench::record::McapSink;
use bench::sink::Sink;
use plant_sim::{ScenarioFile, Truth};
use protocols::can::CanFrame;
use protocols::catalog::{self, Decoded, messages};
use protocols::sensor::Reading;
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use transport::{CanBus, CanInterface, LocalMember};

use super::records::{BusCounts, CommandRecord, FrameRecord, PhaseRecord, topics};

/// What the truth link gives the judge.
enum TruthInput {
    Step(SimTime, plant_sim::model::StateVector),
    Event(plant_sim::Event),
}

/// What the bus gives the judge: the board's commands and the phase changes on its status.
enum BusInput {
    Command(Phase, ValveCommand),
    Phase { from: Phase, to: Phase },
}

/// Feeds the judge the truth link's steps and the bus's commands in plant-time order, the
/// order `bench sim` gives them (a step, its plant events, then the board's command at that
/// time), whichever link the bench happens to read ahead: the two are separate sockets, and a
/// phase change judged before or after a step it did not precede would make the verdict
/// depend on the machine's load. Each input waits until the other link has shown that
/// nothing of its own can still come before it.
pub(super) struct JudgeFeed {
    judge: Judge,
    /// Keyed by the time of the step they came with.
    truth: std::collections::VecDeque<(SimTime, TruthInput)>,
    bus: std::collections::VecDeque<(SimTime, BusInput)>,
    /// The last step's time on the truth link.
    truth_time: Option<SimTime>,
    /// The last Sync's time on the bus.
    bus_time: SimTime,
}

impl JudgeFeed {
    pub(super) fn new(judge: Judge) -> JudgeFeed {
        JudgeFeed {
            judge,
            truth: Default::default(),
            bus: Default::default(),
            truth_time: None,
            bus_time: SimTime::ZERO,
        }
    }

    pub(super) fn step(&mut self, t: SimTime, x: plant_sim::model::StateVector) {
        self.truth_time = Some(t);
        self.truth.push_back((t, TruthInput::Step(t, x)));
    }

    pub(super) fn plant_event(&mut self, e: plant_sim::Event) {
        let key = self.truth_time.unwrap_or(SimTime::ZERO);
        self.truth.push_back((key, TruthInput::Event(e)));
    }

    fn command(&mut self, t: SimTime, phase: Phase, command: ValveCommand) {
        self.bus.push_back((t, BusInput::Command(phase, command)));
    }

    fn board_phase(&mut self, t: SimTime, from: Phase, to: Phase) {
        self.bus.push_back((t, BusInput::Phase { from, to }));
    }

    pub(super) fn bus_time(&mut self, t: SimTime) {
        self.bus_time = self.bus_time.max(t);
    }

    fn apply_truth(&mut self) {
        match self.truth.pop_front() {
            Some((_, TruthInput::Step(t, x))) => self.judge.step(t, &x),
            Some((_, TruthInput::Event(e))) => self.judge.plant_event(&e),
            None => {}
        }
    }

    fn apply_bus(&mut self) {
        match self.bus.pop_front() {
            Some((t, BusInput::Command(phase, c))) => self.judge.command(t, phase, &c),
            Some((t, BusInput::Phase { from, to })) => self.judge.board_phase(t, from, to),
            None => {}
        }
    }

    /// Judges what can be judged now; with `all` (both links have ended), everything.
    pub(super) fn release(&mut self, all: bool) {
        loop {
            match (self.truth.front(), self.bus.front()) {
                // A step goes before the board's command at its own time.
                (Some((t, _)), Some((b, _))) => {
                    if t <= b {
                        self.apply_truth()
                    } else {
                        self.apply_bus()
                    }
                }
                // Whatever the bus still brings is at or after its last Sync.
                (Some((t, _)), None) if all || *t <= self.bus_time => self.apply_truth(),
                // Whatever the truth link still brings comes with a later step.
                (None, Some((b, _))) if all || self.truth_time.is_some_and(|tt| tt > *b) => {
                    self.apply_bus()
                }
                _ => return,
            }
        }
    }

    pub(super) fn finish(mut self, last: &Truth) -> Summary {
        self.release(true);
        self.judge.finish(last)
    }
}

/// The bus member of the bench: the hub's in-process member, or an interface of its own.
pub(super) enum Monitor {
    Local(LocalMember),
    Bus(CanBus),
}

impl Monitor {
    pub(super) async fn recv(&self) -> Result<CanFrame, transport::TransportError> {
        match self {
            Monitor::Local(m) => m.recv().await,
            Monitor::Bus(b) => b.recv().await,
        }
    }

    /// The next frame of a member still on the bus; a member gone waits forever.
    pub(super) async fn recv_opt(
        m: &Option<Monitor>,
    ) -> Result<CanFrame, transport::TransportError> {
        match m {
            Some(m) => m.recv().await,
            None => std::future::pending().await,
        }
    }
}

/// How long a bus the bench hosts waits at the end for its members to read it to its end.
pub(super) const BUS_CLOSE: Duration = Duration::from_secs(20);

/// Reads the bench's member to the end of a bus that ends in order (the hub closes every
/// member's connection once it has written everything), then drops it so the hub sees it
/// close. Bounded, for a hub that never ends.
pub(super) async fn read_to_end(
    monitor: &mut Option<Monitor>,
    view: &mut BusView,
    judge: &mut JudgeFeed,
    sink: &mut McapSink,
) {
    if let Some(m) = monitor.as_ref() {
        let deadline = tokio::time::Instant::now() + BUS_CLOSE;
        while let Ok(Ok(f)) = tokio::time::timeout_at(deadline, m.recv()).await {
            view.on_frame(&f, judge, sink);
        }
    }
    *monitor = None;
}

/// Follows the bus: stamps what it sees with the Sync time, feeds the judge the board's
/// commands and phase, and logs every frame.
pub(super) struct BusView {
    time: SimTime,
    pending: Vec<Reading>,
    phase: Phase,
    command: ValveCommand,
    ctrl_ns: u64,
    pub(super) counts: BusCounts,
    seq: [catalog::SeqTracker; 8],
    frames_ch: logbook::Channel,
    command_ch: logbook::Channel,
    phase_ch: logbook::Channel,
}

impl BusView {
    pub(super) fn new(file: &ScenarioFile, sink: &mut McapSink) -> anyhow::Result<BusView> {
        Ok(BusView {
            time: SimTime::ZERO,
            pending: Vec::new(),
            phase: Phase::Inflate,
            command: ValveCommand::CLOSED,
            ctrl_ns: ((1e9 / file.controller.rate).round() as u64).max(1),
            counts: BusCounts::default(),
            seq: [catalog::SeqTracker::new(); 8],
            frames_ch: sink.channel::<FrameRecord>(topics::CAN_FRAMES, "salvage.CanFrame")?,
            command_ch: sink.channel::<CommandRecord>(topics::COMMAND, "salvage.HilCommand")?,
            phase_ch: sink.channel::<PhaseRecord>(topics::PHASE, "salvage.HilPhase")?,
        })
    }

    /// The plant time of the last Sync.
    pub(super) fn time(&self) -> SimTime {
        self.time
    }

    pub(super) fn on_frame(&mut self, f: &CanFrame, judge: &mut JudgeFeed, sink: &mut McapSink) {
        self.counts.frames += 1;
        let decoded = catalog::from_frame(f);
        let text = match &decoded {
            Ok(Decoded::Other(m)) => Some(format!("{m:?}")),
            Ok(Decoded::Measurement { measurement, seq }) => {
                Some(format!("{measurement:?} seq {seq}"))
            }
            Ok(Decoded::ValveCommand { command, seq }) => Some(format!("{command:?} seq {seq}")),
            Err(_) => None,
        };
        let record = FrameRecord {
            time: self.time,
            id: f.id().raw(),
            data: hex::encode(f.data()),
            decoded: text,
        };
        match decoded {
            Ok(Decoded::Measurement { measurement, seq }) => {
                self.counts.sensor_frames += 1;
                let idx = (measurement.sensor() as usize).min(7);
                self.counts.sensor_seq_gaps += u64::from(self.seq[idx].observe(seq));
                self.pending.push(Reading {
                    sampled_at: SimTime::ZERO,
                    value: measurement,
                });
            }
            Ok(Decoded::Other(messages::Message::Sync(s))) => {
                self.counts.syncs += 1;
                self.time = SimTime::from_nanos((s.sim_time * 1e3).round() as u64 * 1_000_000);
                judge.bus_time(self.time);
                for mut r in self.pending.drain(..) {
                    r.sampled_at = self.time;
                    sink.reading(self.time, &r);
                }
            }
            Ok(Decoded::ValveCommand { command, .. }) => {
                self.counts.commands += 1;
                let changed = command != self.command;
                self.command = command;
                // The judge sees the command at the control rate, as `bench sim` shows it each
                // tick (a lockstep board answers every Sync; its ticks fall on this grid).
                if changed || self.time.as_nanos().is_multiple_of(self.ctrl_ns) {
                    judge.command(self.time, self.phase, command);
                }
                if changed {
                    sink.write(
                        self.command_ch,
                        self.time,
                        &CommandRecord {
                            time: self.time,
                            command,
                            phase: self.phase,
                        },
                    );
                }
            }
            Ok(Decoded::Other(messages::Message::ControllerStatus(st))) => {
                self.counts.statuses += 1;
                if let Some(p) = bench::board::phase::from_can(st.phase)
                    && p != self.phase
                {
                    // What the board's status says, no more: the detector and the depths of
                    // its events are on its telemetry line, not on the bus.
                    judge.board_phase(self.time, self.phase, p);
                    let record = PhaseRecord {
                        time: self.time,
                        from: self.phase,
                        to: p,
                    };
                    sink.write(self.phase_ch, self.time, &record);
                    sink.log_line(
                        self.time,
                        2,
                        "board",
                        format!("phase {:?} -> {p:?}", self.phase),
                    );
                    self.phase = p;
                }
            }
            Ok(Decoded::Other(
                messages::Message::PlantHeartbeat(_)
                | messages::Message::ControllerHeartbeat(_)
                | messages::Message::GatewayHeartbeat(_),
            )) => self.counts.heartbeats += 1,
            Ok(Decoded::Other(_)) => {}
            Err(_) => self.counts.undecodable += 1,
        }
        sink.write(self.frames_ch, record.time, &record);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plant_sim::model::{NX, ix};

    fn step(ms: u64, ascent: f64) -> (SimTime, plant_sim::model::StateVector) {
        let mut x = [0.0; NX];
        x[ix::W] = -ascent;
        (SimTime::from_nanos(ms * 1_000_000), x)
    }

    /// Steps 1..=100 ms, the fastest ascent at `peak_ms`; the board's commands every 10 ms
    /// from 0, ascending from 50 ms. Fed in the order `order` picks (true: a truth-link
    /// input next), releasing after each input as the run loop does.
    fn judged(peak_ms: u64, mut order: impl FnMut(usize) -> bool) -> Summary {
        let file = ScenarioFile::default();
        let mut feed = JudgeFeed::new(Judge::new(&file));
        let mut truth: std::collections::VecDeque<_> = (1..=100)
            .map(|ms| step(ms, if ms == peak_ms { 0.5 } else { 0.1 }))
            .collect();
        let mut bus: std::collections::VecDeque<_> = (0..=10)
            .map(|k| {
                let ms = k * 10;
                let phase = if ms >= 50 {
                    Phase::Ascend
                } else {
                    Phase::Inflate
                };
                (ms, phase)
            })
            .collect();
        let mut i = 0;
        while !truth.is_empty() || !bus.is_empty() {
            let from_truth = bus.is_empty() || (!truth.is_empty() && order(i));
            if from_truth {
                let (t, x) = truth.pop_front().unwrap();
                feed.step(t, x);
            } else {
                let (ms, phase) = bus.pop_front().unwrap();
                let t = SimTime::from_nanos(ms * 1_000_000);
                feed.bus_time(t);
                feed.command(t, phase, ValveCommand::CLOSED);
            }
            feed.release(false);
            i += 1;
        }
        feed.finish(&plant_sim::Plant::new(&file).truth())
    }

    #[test]
    fn the_judge_sees_the_phase_of_the_step_whichever_link_is_ahead() {
        for peak in [49, 50, 51, 60] {
            let truth_first = judged(peak, |_| true);
            let bus_first = judged(peak, |_| false);
            let alternating = judged(peak, |i| i % 2 == 0);
            let lumpy = judged(peak, |i| (i / 7) % 3 != 0);
            // The command at 50 ms drives the steps after it (as in `bench sim`).
            let want = if peak > 50 {
                Phase::Ascend
            } else {
                Phase::Inflate
            };
            for s in [&truth_first, &bus_first, &alternating, &lumpy] {
                assert_eq!(s.max_ascent_phase, Some(want), "peak at {peak} ms");
                assert_eq!(
                    s.max_ascent_time,
                    SimTime::from_nanos(peak * 1_000_000).as_secs_f64()
                );
            }
        }
    }
}
