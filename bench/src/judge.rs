//! The judge: watches every plant step and every control tick and decides whether a run passes
//! MODEL.md section 7 (ascent speed below 0.6 m/s, pitch below 15 deg, holding within 0.5 m of
//! the commanded depth at the end, never breaching).

use plant_sim::config::{Expect, Reference};
use plant_sim::model::{StateVector, ix};
use plant_sim::{Event, EventKind, ScenarioFile, Truth};
use protocols::time::SimTime;
use serde::{Deserialize, Serialize};

use protocols::valve::ValveCommand;

use crate::controller::{ControllerEvent, Detector, Phase};

/// Pass limits of MODEL.md section 7.
pub const MAX_ASCENT_SPEED: f64 = 0.6;
/// Largest allowed pitch, deg.
pub const MAX_PITCH_DEG: f64 = 15.0;
/// Hold tolerance around the commanded depth, m.
pub const HOLD_TOLERANCE: f64 = 0.5;
/// The hold is judged over the last this many seconds of the run: MODEL.md asks that the
/// vessel "holds within 0.5 m of the commanded depth at the end"; a depth passing through the
/// band at the last instant is not a hold, so it must stay in the band this long.
pub const HOLD_WINDOW: f64 = 10.0;
/// Post-breakout flow: averaged over this many seconds after breakout detection.
pub const POST_BREAKOUT_WINDOW: f64 = 10.0;
/// What followed a fault is watched over its window and this many seconds after it.
pub const FAULT_AFTERMATH: f64 = 60.0;

/// An event inside a fault's watch (its window and [`FAULT_AFTERMATH`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultEvent {
    /// When, s.
    pub time: f64,
    /// `plant`, `controller` (`bench sim`: the controller's own events) or `board` (`bench
    /// run`: what the board reported on the bus).
    pub source: String,
    /// The event's snake_case name (`breakout`, `hold_started`, ..., `phase_changed`).
    pub kind: String,
    /// As a sentence.
    pub text: String,
}

/// One injected fault and what followed it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultOutcome {
    /// Its position in `[[faults]]`.
    pub index: usize,
    /// Start of the window, s.
    pub start: f64,
    /// End of the window, s (`None`: to the end of the run).
    pub end: Option<f64>,
    /// What it hit: `sensor hull_pressure`, `valve fill`, ...
    pub target: String,
    /// The mode and its parameters.
    pub mode: String,
    /// Whether the run reached the window's start.
    pub reached: bool,
    /// Depth at the start of the window, m.
    pub depth_at_start: f64,
    /// Depth at the end of the window (or of the run), m.
    pub depth_at_end: f64,
    /// Depth at the end of the watch (window and aftermath, or the run's end), m.
    pub depth_after: f64,
    /// Largest ascent speed over the watch, m/s.
    pub max_ascent_speed: f64,
    /// Largest |pitch| over the watch, deg.
    pub max_pitch_deg: f64,
    /// Shallowest and deepest depth over the watch, m.
    pub depth_range: (f64, f64),
    /// Largest fill and dump commands over the watch, Nm3/s.
    pub max_command: (f64, f64),
    /// The plant's and the controller's events over the watch.
    pub events: Vec<FaultEvent>,
}

impl FaultOutcome {
    /// One line: the fault and what followed.
    pub fn line(&self) -> String {
        let end = self.end.map_or("end".into(), |e| format!("{e:.1} s"));
        if !self.reached {
            return format!(
                "faults[{}] {:.1} s .. {end}: {} {}: never reached (the run ended first)",
                self.index, self.start, self.target, self.mode
            );
        }
        let events = if self.events.is_empty() {
            "no events".to_string()
        } else {
            self.events
                .iter()
                .map(|e| format!("{:.1} s {}", e.time, e.text))
                .collect::<Vec<_>>()
                .join("; ")
        };
        format!(
            "faults[{}] {:.1} s .. {end}: {} {}: depth {:.2} m -> {:.2} m ({:.2} m {FAULT_AFTERMATH} s after; range {:.2} .. {:.2} m), peak ascent {:.3} m/s, peak pitch {:.2} deg, largest command fill {:.3} / dump {:.3} Nm3/s; {events}",
            self.index,
            self.start,
            self.target,
            self.mode,
            self.depth_at_start,
            self.depth_at_end,
            self.depth_after,
            self.depth_range.0,
            self.depth_range.1,
            self.max_ascent_speed,
            self.max_pitch_deg,
            self.max_command.0,
            self.max_command.1,
        )
    }
}

/// A fault being watched.
struct Watch {
    start: SimTime,
    /// The window's end, exclusive (as `plant_sim::faults::Window::contains`), or the run's
    /// end, inclusive, for a fault to the end.
    end: SimTime,
    to_run_end: bool,
    until: SimTime,
}

/// The judged figures of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Scenario name.
    pub name: String,
    /// Seabed depth, m.
    pub seabed_depth: f64,
    /// Commanded depth, m.
    pub target_depth: f64,
    /// Simulated time, s.
    pub duration: f64,
    /// Largest ascent speed, m/s, and when.
    pub max_ascent_speed: f64,
    /// Time of the largest ascent speed, s.
    pub max_ascent_time: f64,
    /// Controller phase then.
    pub max_ascent_phase: Option<Phase>,
    /// Largest |pitch|, deg.
    pub max_pitch_deg: f64,
    /// Time of the largest |pitch|, s.
    pub max_pitch_time: f64,
    /// Largest |pitch rate|, deg/s.
    pub max_pitch_rate_deg: f64,
    /// Breakout time (plant), s.
    pub breakout_time: Option<f64>,
    /// B_a / G at breakout.
    pub breakout_lift_ratio: Option<f64>,
    /// When the controller saw it, s.
    pub detection_time: Option<f64>,
    /// Which detector saw it.
    pub detected_by: Option<Detector>,
    /// First time within the hold tolerance of the commanded depth, s.
    pub arrival_time: Option<f64>,
    /// Time from which the depth stayed within the tolerance to the end, s.
    pub hold_from: Option<f64>,
    /// When the controller started holding (its reference reached the target), s.
    pub hold_phase_time: Option<f64>,
    /// Final depth, m.
    pub final_depth: f64,
    /// Final depth minus the commanded depth, m.
    pub final_depth_error: f64,
    /// Largest |depth error| in the hold window, m.
    pub hold_window_error: f64,
    /// Gas drawn from the supply, Nm3.
    pub gas_filled: f64,
    /// Gas spilled by the relief valves, Nm3.
    pub gas_spilled: f64,
    /// Gas in the bags at the end, Nm3.
    pub gas_final: f64,
    /// Mean net commanded flow over the window after breakout detection, Nm3/s (negative dumps).
    pub post_breakout_flow: Option<f64>,
    /// Largest commanded dump flow, Nm3/s.
    pub peak_dump_command: f64,
    /// When the vessel breached, s.
    pub breach_time: Option<f64>,
    /// Times it landed back on the seabed.
    pub landings: u32,
    /// Whether the run passes MODEL.md section 7.
    pub pass: bool,
    /// Why it fails (empty when it passes).
    pub failures: Vec<String>,
    /// The published figures for this scenario, if the file gives them.
    pub reference: Option<Reference>,
    /// Each injected fault and what followed, in scenario order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultOutcome>,
}

/// Watches a run.
pub struct Judge {
    summary: Summary,
    target: f64,
    last_outside: Option<SimTime>,
    phase: Phase,
    window_start: f64,
    flow_sum: f64,
    flow_n: u32,
    max_window_err: f64,
    watches: Vec<Watch>,
}

impl Judge {
    /// A judge for a scenario.
    pub fn new(file: &ScenarioFile) -> Judge {
        let s = &file.scenario;
        Judge {
            summary: Summary {
                name: s.name.clone(),
                seabed_depth: s.seabed_depth,
                target_depth: s.target_depth,
                duration: s.duration,
                max_ascent_speed: 0.0,
                max_ascent_time: 0.0,
                max_ascent_phase: None,
                max_pitch_deg: s.initial_pitch_deg.abs(),
                max_pitch_time: 0.0,
                max_pitch_rate_deg: 0.0,
                breakout_time: None,
                breakout_lift_ratio: None,
                detection_time: None,
                detected_by: None,
                arrival_time: None,
                hold_from: None,
                hold_phase_time: None,
                final_depth: s.seabed_depth,
                final_depth_error: s.seabed_depth - s.target_depth,
                hold_window_error: 0.0,
                gas_filled: 0.0,
                gas_spilled: 0.0,
                gas_final: 0.0,
                post_breakout_flow: None,
                peak_dump_command: 0.0,
                breach_time: None,
                landings: 0,
                pass: false,
                failures: Vec::new(),
                reference: file.reference.clone(),
                faults: Vec::new(),
            },
            target: s.target_depth,
            last_outside: Some(SimTime::ZERO),
            phase: Phase::Inflate,
            window_start: (s.duration - HOLD_WINDOW).max(0.0),
            flow_sum: 0.0,
            flow_n: 0,
            max_window_err: 0.0,
            watches: Vec::new(),
        }
        .with_faults(file)
    }

    fn with_faults(mut self, file: &ScenarioFile) -> Judge {
        // An invalid schedule cannot reach a run (the plant refuses it); nothing to watch then.
        let schedule = file.fault_schedule().unwrap_or_default();
        let run_end = SimTime::from_secs_f64(file.scenario.duration);
        let after = (FAULT_AFTERMATH * 1e9) as u64;
        for f in schedule.faults() {
            let end = f.window.end.unwrap_or(run_end).min(run_end);
            self.watches.push(Watch {
                start: f.window.start,
                end,
                to_run_end: end == run_end,
                until: end.plus_nanos(after).min(run_end),
            });
            self.summary.faults.push(FaultOutcome {
                index: f.index,
                start: f.window.start.as_secs_f64(),
                end: f.window.end.map(|e| e.as_secs_f64()),
                target: f.target(),
                mode: f.mode(),
                reached: false,
                // Finite placeholders (the summary goes to JSON, which has no NaN); they are
                // set at the first step in the window, and `reached` says whether there was one.
                depth_at_start: 0.0,
                depth_at_end: 0.0,
                depth_after: 0.0,
                max_ascent_speed: 0.0,
                max_pitch_deg: 0.0,
                depth_range: (0.0, 0.0),
                max_command: (0.0, 0.0),
                events: Vec::new(),
            });
        }
        self
    }

    #[cold]
    fn watch_step(&mut self, now: SimTime, x: &StateVector) {
        for (w, o) in self.watches.iter().zip(&mut self.summary.faults) {
            if now < w.start || now > w.until {
                continue;
            }
            let z = x[ix::Z];
            if !o.reached {
                o.reached = true;
                o.depth_at_start = z;
                o.depth_range = (z, z);
            }
            if now < w.end || (w.to_run_end && now == w.end) {
                o.depth_at_end = z;
            }
            o.depth_after = z;
            o.max_ascent_speed = o.max_ascent_speed.max(-x[ix::W]);
            o.max_pitch_deg = o.max_pitch_deg.max(x[ix::THETA].abs().to_degrees());
            o.depth_range = (o.depth_range.0.min(z), o.depth_range.1.max(z));
        }
    }

    fn watch_event(&mut self, t: SimTime, source: &str, kind: String, text: String) {
        for (w, o) in self.watches.iter().zip(&mut self.summary.faults) {
            if t >= w.start && t <= w.until {
                o.events.push(FaultEvent {
                    time: t.as_secs_f64(),
                    source: source.into(),
                    kind: kind.clone(),
                    text: text.clone(),
                });
            }
        }
    }

    /// Every plant step.
    #[inline]
    pub fn step(&mut self, now: SimTime, x: &StateVector) {
        let s = &mut self.summary;
        let ascent = -x[ix::W];
        if ascent > s.max_ascent_speed {
            s.max_ascent_speed = ascent;
            s.max_ascent_time = now.as_secs_f64();
            s.max_ascent_phase = Some(self.phase);
        }
        let pitch = x[ix::THETA].abs().to_degrees();
        if pitch > s.max_pitch_deg {
            s.max_pitch_deg = pitch;
            s.max_pitch_time = now.as_secs_f64();
        }
        s.max_pitch_rate_deg = s.max_pitch_rate_deg.max(x[ix::Q].abs().to_degrees());
        let err = (x[ix::Z] - self.target).abs();
        if err > HOLD_TOLERANCE {
            self.last_outside = Some(now);
        } else if s.arrival_time.is_none() {
            s.arrival_time = Some(now.as_secs_f64());
        }
        // Only a larger error can change the maximum, so the time is converted only then (the
        // same result as max(), which also ignores a NaN error).
        if err > self.max_window_err && now.as_secs_f64() >= self.window_start {
            self.max_window_err = err;
        }
        if !self.watches.is_empty() {
            self.watch_step(now, x);
        }
    }

    /// Every control tick: the command the controller sent at `t` in phase `phase`.
    pub fn command(&mut self, t: SimTime, phase: Phase, command: &ValveCommand) {
        self.phase = phase;
        for (w, o) in self.watches.iter().zip(&mut self.summary.faults) {
            if t >= w.start && t <= w.until {
                o.max_command = (
                    o.max_command.0.max(command.fill),
                    o.max_command.1.max(command.dump),
                );
            }
        }
        let s = &mut self.summary;
        s.peak_dump_command = s.peak_dump_command.max(command.dump);
        if let Some(t0) = s.detection_time {
            let t = t.as_secs_f64();
            if t >= t0 && t < t0 + POST_BREAKOUT_WINDOW {
                self.flow_sum += command.net();
                self.flow_n += 1;
            }
        }
    }

    /// Every plant event.
    pub fn plant_event(&mut self, e: &Event) {
        if !self.watches.is_empty() {
            let text = e.kind.describe().1;
            self.watch_event(e.time, "plant", e.kind.name().into(), text);
        }
        let s = &mut self.summary;
        match e.kind {
            EventKind::Breakout { lift_ratio, .. } if s.breakout_time.is_none() => {
                s.breakout_time = Some(e.time.as_secs_f64());
                s.breakout_lift_ratio = Some(lift_ratio);
            }
            EventKind::Landed { .. } => s.landings += 1,
            EventKind::Breached if s.breach_time.is_none() => {
                s.breach_time = Some(e.time.as_secs_f64())
            }
            _ => {}
        }
    }

    /// Every controller event (`bench sim`: the controller is in the process).
    pub fn controller_event(&mut self, t: SimTime, e: &ControllerEvent) {
        // Redesigns come every quarter metre of depth: not news.
        if !self.watches.is_empty() && !matches!(e, ControllerEvent::Redesign { .. }) {
            self.watch_event(t, "controller", e.name().into(), e.describe().1);
        }
        match *e {
            ControllerEvent::BreakoutDetected { by, .. } => self.detected(t, Some(by)),
            ControllerEvent::HoldStarted { .. } => self.holding(t),
            _ => {}
        }
    }

    /// A phase change a board reported (`bench run`: its `ControllerStatus` on the bus, which
    /// names no detector). Leaving the inflation is the breakout's detection, entering the
    /// hold the start of the hold, as the controller's events say in `bench sim`.
    pub fn board_phase(&mut self, t: SimTime, from: Phase, to: Phase) {
        if !self.watches.is_empty() {
            let text = format!("board phase {from:?} -> {to:?}");
            self.watch_event(t, "board", "phase_changed".into(), text);
        }
        if from == Phase::Inflate && matches!(to, Phase::Ascend | Phase::Hold) {
            self.detected(t, None);
        }
        if to == Phase::Hold {
            self.holding(t);
        }
    }

    fn detected(&mut self, t: SimTime, by: Option<Detector>) {
        let s = &mut self.summary;
        if s.detection_time.is_none() {
            s.detection_time = Some(t.as_secs_f64());
            s.detected_by = by;
        }
    }

    fn holding(&mut self, t: SimTime) {
        let s = &mut self.summary;
        if s.hold_phase_time.is_none() {
            s.hold_phase_time = Some(t.as_secs_f64());
        }
    }

    /// The verdict, given the final state.
    pub fn finish(mut self, last: &Truth) -> Summary {
        let s = &mut self.summary;
        s.final_depth = last.depth;
        s.final_depth_error = last.depth - self.target;
        s.hold_window_error = self.max_window_err;
        s.gas_filled = last.gas_filled;
        s.gas_spilled = last.gas_spilled;
        s.gas_final = last.gas_free;
        s.hold_from = match self.last_outside {
            None => Some(0.0),
            Some(t) if t < last.time => Some(t.as_secs_f64() + 1e-3),
            Some(_) => None,
        };
        if self.flow_n > 0 {
            s.post_breakout_flow = Some(self.flow_sum / self.flow_n as f64);
        }
        s.failures.extend(section7_failures(&Section7 {
            max_ascent_speed: s.max_ascent_speed,
            max_ascent_time: s.max_ascent_time,
            max_pitch_deg: s.max_pitch_deg,
            max_pitch_time: s.max_pitch_time,
            hold_window_error: s.hold_window_error,
            target_depth: self.target,
            breach_time: s.breach_time,
            broke_out: s.breakout_time.is_some(),
        }));
        s.pass = s.failures.is_empty();
        self.summary
    }
}

/// One pass criterion of MODEL.md section 7, as [`Judge::finish`] applies it, for tools that
/// count failures by criterion (the sweep).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Criterion {
    /// Ascent speed below [`MAX_ASCENT_SPEED`].
    AscentSpeed,
    /// |pitch| below [`MAX_PITCH_DEG`].
    Pitch,
    /// Within [`HOLD_TOLERANCE`] of the commanded depth over the last [`HOLD_WINDOW`].
    Hold,
    /// Never breached.
    Breach,
    /// Broke out of the seabed.
    Breakout,
}

impl Criterion {
    /// Every criterion, in the order the judge states them.
    pub const ALL: [Criterion; 5] = [
        Criterion::AscentSpeed,
        Criterion::Pitch,
        Criterion::Hold,
        Criterion::Breach,
        Criterion::Breakout,
    ];

    /// Its name (snake_case, as serialised).
    pub fn name(self) -> &'static str {
        match self {
            Criterion::AscentSpeed => "ascent_speed",
            Criterion::Pitch => "pitch",
            Criterion::Hold => "hold",
            Criterion::Breach => "breach",
            Criterion::Breakout => "breakout",
        }
    }

    /// Whether figures fail it (the one test, for the judge, the post-mortem and the sweep).
    pub fn failed(self, f: &Section7) -> bool {
        match self {
            Criterion::AscentSpeed => f.max_ascent_speed >= MAX_ASCENT_SPEED,
            Criterion::Pitch => f.max_pitch_deg >= MAX_PITCH_DEG,
            Criterion::Hold => f.hold_window_error > HOLD_TOLERANCE,
            Criterion::Breach => f.breach_time.is_some(),
            Criterion::Breakout => !f.broke_out,
        }
    }

    /// How far inside its limit a run stayed, in the limit's unit (negative: beyond it); `None`
    /// for the criteria that are yes or no (breach, breakout).
    pub fn margin(self, f: &Section7) -> Option<f64> {
        match self {
            Criterion::AscentSpeed => Some(MAX_ASCENT_SPEED - f.max_ascent_speed),
            Criterion::Pitch => Some(MAX_PITCH_DEG - f.max_pitch_deg),
            Criterion::Hold => Some(HOLD_TOLERANCE - f.hold_window_error),
            Criterion::Breach | Criterion::Breakout => None,
        }
    }

    /// The margin as a share of the limit (1: nothing used, 0: at the limit); -1 for a failed
    /// yes-or-no criterion, 1 for a met one.
    pub fn relative_margin(self, f: &Section7) -> f64 {
        let limit = match self {
            Criterion::AscentSpeed => MAX_ASCENT_SPEED,
            Criterion::Pitch => MAX_PITCH_DEG,
            Criterion::Hold => HOLD_TOLERANCE,
            Criterion::Breach | Criterion::Breakout => {
                return if self.failed(f) { -1.0 } else { 1.0 };
            }
        };
        self.margin(f).map_or(f64::NAN, |m| m / limit)
    }

    /// Why figures failed it, in words.
    fn reason(self, f: &Section7) -> String {
        match self {
            Criterion::AscentSpeed => format!(
                "ascent speed reached {:.3} m/s at {:.1} s (limit {MAX_ASCENT_SPEED} m/s)",
                f.max_ascent_speed, f.max_ascent_time
            ),
            Criterion::Pitch => format!(
                "pitch reached {:.2} deg at {:.1} s (limit {MAX_PITCH_DEG} deg)",
                f.max_pitch_deg, f.max_pitch_time
            ),
            Criterion::Hold => format!(
                "depth strayed {:.2} m from the commanded {:.1} m in the last {HOLD_WINDOW} s (tolerance {HOLD_TOLERANCE} m)",
                f.hold_window_error, f.target_depth
            ),
            Criterion::Breach => {
                format!(
                    "breached the surface at {:.1} s",
                    f.breach_time.unwrap_or(f64::NAN)
                )
            }
            Criterion::Breakout => "never broke out of the seabed".into(),
        }
    }
}

impl Summary {
    /// The figures section 7 judges, as this run's summary has them.
    pub fn section7(&self) -> Section7 {
        Section7 {
            max_ascent_speed: self.max_ascent_speed,
            max_ascent_time: self.max_ascent_time,
            max_pitch_deg: self.max_pitch_deg,
            max_pitch_time: self.max_pitch_time,
            hold_window_error: self.hold_window_error,
            target_depth: self.target_depth,
            breach_time: self.breach_time,
            broke_out: self.breakout_time.is_some(),
        }
    }
}

/// The figures MODEL.md section 7 judges, however they were obtained: from the plant's state at
/// every step ([`Judge`]), or from a log's measured signals (the post-mortem). One definition of
/// the criteria for both: [`section7_failures`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Section7 {
    /// Largest ascent speed, m/s.
    pub max_ascent_speed: f64,
    /// When, s.
    pub max_ascent_time: f64,
    /// Largest |pitch|, deg.
    pub max_pitch_deg: f64,
    /// When, s.
    pub max_pitch_time: f64,
    /// Largest |depth - target| over the last [`HOLD_WINDOW`] s, m.
    pub hold_window_error: f64,
    /// The commanded depth, m.
    pub target_depth: f64,
    /// When the vessel breached, s.
    pub breach_time: Option<f64>,
    /// Whether it left the seabed.
    pub broke_out: bool,
}

/// Why figures fail MODEL.md section 7 (empty when they pass): ascent speed below
/// [`MAX_ASCENT_SPEED`], pitch below [`MAX_PITCH_DEG`], within [`HOLD_TOLERANCE`] of the
/// commanded depth over the last [`HOLD_WINDOW`] s, no breach, and a breakout at all.
pub fn section7_failures(f: &Section7) -> Vec<String> {
    Criterion::ALL
        .into_iter()
        .filter(|c| c.failed(f))
        .map(|c| c.reason(f))
        .collect()
}

/// `x <= max`, false when either is NaN (a NaN figure never meets a bound).
fn at_most(x: f64, max: f64) -> bool {
    x <= max
}

/// Checks a run's summary against a scenario's `[expect]` table; returns what did not hold
/// (empty when everything did).
pub fn check_expectations(s: &Summary, e: &Expect) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(pass) = e.pass
        && s.pass != pass
    {
        out.push(format!(
            "expected the run to {}, it {}: {}",
            if pass { "pass" } else { "fail" },
            if s.pass { "passed" } else { "failed" },
            s.failures.join("; ")
        ));
    }
    let bound = |out: &mut Vec<String>, name: &str, got: f64, max: Option<f64>| {
        if let Some(m) = max
            && !at_most(got, m)
        {
            out.push(format!("{name} {got:.3} is above the expected {m}"));
        }
    };
    bound(
        &mut out,
        "max ascent speed (m/s)",
        s.max_ascent_speed,
        e.max_ascent_speed,
    );
    bound(
        &mut out,
        "max pitch (deg)",
        s.max_pitch_deg,
        e.max_pitch_deg,
    );
    bound(
        &mut out,
        "hold-window depth error (m)",
        s.hold_window_error,
        e.max_hold_error,
    );
    bound(
        &mut out,
        "|final depth error| (m)",
        s.final_depth_error.abs(),
        e.max_final_depth_error,
    );
    if let Some(m) = e.min_final_depth_error
        && !at_most(m, s.final_depth_error.abs())
    {
        out.push(format!(
            "|final depth error| {:.3} m is below the expected {m} m",
            s.final_depth_error.abs()
        ));
    }
    if let Some(m) = e.min_fault_dump_command {
        let got = s.faults.iter().map(|f| f.max_command.1).fold(0.0, f64::max);
        if !at_most(m, got) {
            out.push(format!(
                "largest dump command while a fault was watched {got:.3} Nm3/s is below the expected {m} Nm3/s"
            ));
        }
    }
    let seen = |source: &str, kind: &str| {
        s.faults
            .iter()
            .flat_map(|f| &f.events)
            .any(|ev| ev.source == source && ev.kind == kind)
    };
    for k in &e.plant_events {
        if !seen("plant", k) {
            out.push(format!("no plant event `{k}` while a fault was watched"));
        }
    }
    for k in &e.controller_events {
        if !seen("controller", k) {
            out.push(format!(
                "no controller event `{k}` while a fault was watched"
            ));
        }
    }
    for k in &e.no_plant_events {
        if seen("plant", k) {
            out.push(format!("plant event `{k}` while a fault was watched"));
        }
    }
    out
}

/// What only `bench run` sees, for the `bench run`-only keys of `[expect]`.
#[derive(Debug, Clone, Copy)]
pub struct HilObservations<'a> {
    /// The plant-sim process's device events (fail-safe).
    pub device_events: &'a [plant_sim::device::DeviceEvent],
    /// Ground truth at the recording rate (the final state last).
    pub truth: &'a [Truth],
    /// The valves' first-order time constant, s.
    pub valve_time_constant: f64,
    /// NMEA sentences the plant sent whose bytes left it unaltered.
    pub nmea_intact_sent: u64,
    /// NMEA sentences that arrived at the board's end with a good checksum.
    pub nmea_arrived: u64,
    /// The controller events the board announced on its telemetry line (their names), in order.
    pub board_events: &'a [&'static str],
    /// The board's `STATUSTEXT`s on its telemetry line, in order (for the failure's message).
    pub board_texts: &'a [String],
}

/// Checks the `bench run`-only keys of `[expect]` (`device_events`, `board_events`,
/// `failsafe_valves_shut`, `nmea_all_intact_arrive`); returns what did not hold.
pub fn check_hil_expectations(e: &Expect, o: &HilObservations<'_>) -> Vec<String> {
    let mut out = Vec::new();
    for k in &e.device_events {
        if !o.device_events.iter().any(|d| d.kind.name() == k) {
            out.push(format!("no device event `{k}` from the plant"));
        }
    }
    for k in &e.board_events {
        if !o.board_events.contains(&k.as_str()) {
            out.push(format!(
                "the board did not announce `{k}` on its telemetry line (its texts: {:?})",
                o.board_texts
            ));
        }
    }
    if e.failsafe_valves_shut {
        use plant_sim::device::DeviceEventKind;
        let settle = (15.0 * o.valve_time_constant * 1e9) as u64;
        let mut engaged = 0;
        for (i, d) in o.device_events.iter().enumerate() {
            if !matches!(d.kind, DeviceEventKind::FailSafeEngaged { .. }) {
                continue;
            }
            engaged += 1;
            let from = d.time.plus_nanos(settle);
            let until = o.device_events[i + 1..]
                .iter()
                .find(|n| matches!(n.kind, DeviceEventKind::FailSafeCleared))
                .map(|n| n.time);
            let open = o.truth.iter().find(|t| {
                t.time >= from
                    && until.is_none_or(|u| t.time < u)
                    && !t.breached
                    && !(t.fill_flow < 1e-6 && t.dump_flow < 1e-6)
            });
            if let Some(t) = open {
                out.push(format!(
                    "valves open at {} after the fail-safe engaged at {}: fill {:.3e}, dump {:.3e} Nm3/s",
                    t.time, d.time, t.fill_flow, t.dump_flow
                ));
            }
            let checked = o
                .truth
                .iter()
                .filter(|t| t.time >= from && until.is_none_or(|u| t.time < u) && !t.breached)
                .count();
            if checked == 0 {
                out.push(format!(
                    "no ground truth to check the valves after the fail-safe engaged at {}",
                    d.time
                ));
            }
        }
        if engaged == 0 {
            out.push("the plant's fail-safe never engaged".into());
        }
    }
    if e.nmea_all_intact_arrive && o.nmea_arrived < o.nmea_intact_sent {
        out.push(format!(
            "{} NMEA sentences left the plant intact but only {} arrived",
            o.nmea_intact_sent, o.nmea_arrived
        ));
    }
    out
}
