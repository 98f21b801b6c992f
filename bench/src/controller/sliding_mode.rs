//! The paper's sliding-mode depth controller (MODEL.md section 5) as a pure state machine.
//!
//! Readings go in through [`Controller::on_reading`]; at each control tick the law of eqs. 27/28,
//! `f = -k x - (s^T B)^-1 eta tanh(s^T x / phi_b)`, is evaluated on the state estimated from those
//! readings and clamped to the valves' range. The design (gain `k`, sliding vector `s`) is made
//! for the current depth and recomputed whenever the estimated depth has moved by
//! `redesign_depth_step` or the reference speed changes.

use plant_sim::Model;
use plant_sim::config::ControllerConfig;
use protocols::sensor::{Measurement, Reading, SensorId};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;

use super::design::{Design, design};
use super::estimator::{DepthEstimator, EstimatorNoise, GasEstimator};
use super::{
    Alarms, ControlOutput, Controller, ControllerEvent, Detector, Estimate, Phase, Request,
    RequestOutcome,
};

/// Default time without a primary reading after which the sensor counts as stale, s.
pub const DEFAULT_STALE_AFTER: f64 = 0.25;

/// The primary sensors whose staleness the controller watches, in the order of its tables.
const WATCHED: [SensorId; 4] = [
    SensorId::HullPressure,
    SensorId::Attitude,
    SensorId::BagStatus,
    SensorId::GasLine,
];
const HULL: usize = 0;
const ATTITUDE: usize = 1;

fn watched_index(id: SensorId) -> Option<usize> {
    WATCHED.iter().position(|&w| w == id)
}

/// Everything the board is configured with: its tuning and its model of the vessel.
#[derive(Debug, Clone)]
pub struct SlidingModeConfig {
    /// Tuning and breakout detection (the scenario's `[controller]`).
    pub tuning: ControllerConfig,
    /// The vessel and sea as the controller's designers know them.
    pub model: Model,
    /// Fill flow of the inflation phase, Nm3/s.
    pub initial_flow: f64,
    /// Target depth, m.
    pub target_depth: f64,
    /// Noise figures of the depth and acceleration readings, for the estimator.
    pub noise: EstimatorNoise,
    /// Standard deviation of the bag fill-fraction reading.
    pub fill_fraction_noise: f64,
    /// Random-walk rate of the integrated flow meters, Nm3/s per sqrt(s).
    pub flow_noise: f64,
    /// A primary sensor with no reading for this long is stale, s: the alarm is raised and a
    /// backup reading of its kind (hull pressure, inclination) is used in its place.
    pub stale_after: f64,
}

impl SlidingModeConfig {
    /// The board as a scenario configures it: the scenario's vessel as its design model, the
    /// scenario's sensor noise figures for its estimators.
    pub fn from_scenario(file: &plant_sim::ScenarioFile) -> Self {
        let model = Model::new(file);
        let rho_g = model.rho * model.g;
        let s = &file.sensors;
        SlidingModeConfig {
            tuning: file.controller.clone(),
            initial_flow: file.scenario.initial_flow,
            target_depth: file.scenario.target_depth,
            noise: EstimatorNoise {
                depth: (s.hull_pressure.pressure.noise / rho_g).max(1e-4),
                accel: s.attitude.heave_accel.noise.max(1e-3),
            },
            fill_fraction_noise: s.bag_status.fill_fraction.noise,
            // The meters' relative noise on a typical 0.1 Nm3/s flow, plus a floor.
            flow_noise: (s.gas_line.flow.noise * 0.1).max(0.002),
            stale_after: DEFAULT_STALE_AFTER,
            model,
        }
    }
}

/// The controller.
#[derive(Debug, Clone)]
pub struct SlidingMode {
    cfg: SlidingModeConfig,
    rho_g: f64,
    est: DepthEstimator,
    pitch: f64,
    pitch_rate: f64,
    gas: GasEstimator,
    phase: Phase,
    rest_sum: f64,
    rest_count: u32,
    accel_run: u32,
    depth_ref: f64,
    velocity_ref: f64,
    last_tick: Option<SimTime>,
    design: Option<Design>,
    urgent: bool,
    rejected: u64,
    events: Vec<(SimTime, ControllerEvent)>,
    now: SimTime,
    stale_after_ns: u64,
    /// Sampling time of the last primary reading of each watched sensor.
    last_primary: [Option<SimTime>; 4],
    /// Whether the backup stands in for the primary (hull pressure, attitude).
    on_backup: [bool; 2],
    /// The last backup inclination: (sampling time, s; pitch, rad).
    backup_pitch: Option<(f64, f64)>,
    design_failed: bool,
    supply_low: bool,
    command_limited: bool,
}

impl SlidingMode {
    /// A controller in the inflation phase.
    pub fn new(cfg: SlidingModeConfig) -> Self {
        SlidingMode {
            rho_g: cfg.model.rho * cfg.model.g,
            est: DepthEstimator::new(cfg.noise),
            pitch: 0.0,
            pitch_rate: 0.0,
            gas: GasEstimator::new(
                cfg.model.v_cap,
                cfg.model.p_atm,
                cfg.fill_fraction_noise,
                cfg.flow_noise,
            ),
            phase: Phase::Inflate,
            rest_sum: 0.0,
            rest_count: 0,
            accel_run: 0,
            depth_ref: 0.0,
            velocity_ref: 0.0,
            last_tick: None,
            design: None,
            urgent: false,
            rejected: 0,
            events: Vec::new(),
            now: SimTime::ZERO,
            stale_after_ns: (cfg.stale_after.max(0.0) * 1e9).round() as u64,
            last_primary: [None; 4],
            on_backup: [false; 2],
            backup_pitch: None,
            design_failed: false,
            supply_low: false,
            command_limited: false,
            cfg,
        }
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Readings refused because a value was not a finite number (a garbled sensor).
    pub fn rejected_readings(&self) -> u64 {
        self.rejected
    }

    /// The design in use, if one has been made.
    pub fn design(&self) -> Option<&Design> {
        self.design.as_ref()
    }

    /// Breakout seen in the reading sampled at `at`.
    fn breakout(&mut self, at: SimTime, by: Detector) {
        if self.phase != Phase::Inflate {
            return;
        }
        self.now = at;
        self.urgent = true;
        self.phase = Phase::Ascend;
        self.depth_ref = self.est.depth;
        self.velocity_ref = -self.cfg.tuning.v_ascent;
        self.events.push((
            self.now,
            ControllerEvent::BreakoutDetected {
                by,
                depth: self.est.depth,
            },
        ));
        self.redesign();
    }

    fn redesign(&mut self) {
        let t = &self.cfg.tuning;
        let z = self.est.depth;
        match design(&self.cfg.model, z, self.velocity_ref, t.p_heave, t.p_depth) {
            Ok(d) => {
                self.design = Some(d);
                self.design_failed = false;
                self.events
                    .push((self.now, ControllerEvent::Redesign { depth: z }));
            }
            Err(_) => {
                self.design_failed = true;
                self.events
                    .push((self.now, ControllerEvent::DesignFailed { depth: z }))
            }
        }
    }

    fn estimate(&self) -> Estimate {
        let z = self.est.depth;
        Estimate {
            depth: z,
            heave_velocity: self.est.speed,
            pitch: self.pitch,
            pitch_rate: self.pitch_rate,
            gas_volume: self.gas.volume().unwrap_or(0.0),
            neutral_volume: self.cfg.model.neutral_volume(z),
        }
    }
}

impl SlidingMode {
    /// Whether the primary sensor at `index` of [`WATCHED`] has been quiet for longer than the
    /// staleness timeout at `now` (never heard counts from time zero, the board's boot).
    fn is_stale(&self, index: usize, now: SimTime) -> bool {
        let last = self.last_primary[index].unwrap_or(SimTime::ZERO);
        now.as_nanos().saturating_sub(last.as_nanos()) > self.stale_after_ns
    }

    /// Whether the primary sensor `id` is stale at the controller's last tick.
    pub fn sensor_stale(&self, id: SensorId) -> bool {
        watched_index(id).is_some_and(|i| self.is_stale(i, self.now))
    }

    fn switch(&mut self, at: SimTime, index: usize, to_backup: bool) {
        if self.on_backup[index] != to_backup {
            self.on_backup[index] = to_backup;
            self.events.push((
                at,
                ControllerEvent::SensorFallback {
                    sensor: WATCHED[index],
                    to_backup,
                },
            ));
        }
    }

    /// A hull pressure reading, from the primary or (while it is stale) the backup.
    fn hull_pressure(&mut self, at: SimTime, pressure: f64) {
        let z = (pressure - self.cfg.model.p_atm) / self.rho_g;
        if self.on_backup[ATTITUDE] || self.is_stale(ATTITUDE, at) {
            // No heave acceleration to propagate with: a constant-speed prediction instead.
            self.est.accel(at.as_secs_f64(), 0.0);
        }
        self.est.depth_reading(z);
        if self.phase == Phase::Inflate {
            self.rest_sum += z;
            self.rest_count += 1;
            let rest = self.rest_sum / self.rest_count as f64;
            if self.rest_count >= 5 && rest - self.est.depth > self.cfg.tuning.breakout_rise {
                self.breakout(at, Detector::DepthRise);
            }
        }
    }
}

/// Whether every value of a measurement is a finite number.
fn is_finite(m: &Measurement) -> bool {
    match *m {
        Measurement::HullPressure { pressure } => pressure.is_finite(),
        Measurement::Attitude {
            pitch,
            roll,
            pitch_rate,
            heave_accel,
        } => [pitch, roll, pitch_rate, heave_accel]
            .iter()
            .all(|v| v.is_finite()),
        Measurement::BagStatus {
            pressure,
            fill_fraction,
            ..
        } => pressure.is_finite() && fill_fraction.is_finite(),
        Measurement::GasLine {
            fill_flow,
            dump_flow,
            supply_left,
        } => [fill_flow, dump_flow, supply_left]
            .iter()
            .all(|v| v.is_finite()),
        Measurement::WaterTemperature { celsius } => celsius.is_finite(),
        Measurement::Inclination { pitch, roll } => pitch.is_finite() && roll.is_finite(),
    }
}

impl Controller for SlidingMode {
    fn on_reading(&mut self, r: &Reading) {
        // A garbled reading (NaN or infinite anywhere) is counted and dropped: one would poison
        // the estimators for the rest of the run.
        if !is_finite(&r.value) {
            self.rejected += 1;
            return;
        }
        // A backup inclination handed in as a primary reading is ignored below; it must not
        // refresh the attitude sensor's freshness either.
        let watched = match r.value {
            Measurement::Inclination { .. } => None,
            _ => watched_index(r.value.sensor()),
        };
        if let Some(i) = watched {
            self.last_primary[i] = Some(r.sampled_at);
            if i < self.on_backup.len() {
                self.switch(r.sampled_at, i, false);
            }
        }
        let t = r.sampled_at.as_secs_f64();
        match r.value {
            Measurement::HullPressure { pressure } => self.hull_pressure(r.sampled_at, pressure),
            Measurement::Attitude {
                pitch,
                pitch_rate,
                heave_accel,
                ..
            } => {
                self.pitch = pitch;
                self.pitch_rate = pitch_rate;
                self.est.accel(t, heave_accel);
                if self.phase == Phase::Inflate {
                    if heave_accel < -self.cfg.tuning.breakout_accel_threshold {
                        self.accel_run += 1;
                    } else {
                        self.accel_run = 0;
                    }
                    if self.accel_run >= self.cfg.tuning.breakout_accel_samples
                        || heave_accel < -self.cfg.tuning.breakout_accel_single
                    {
                        self.breakout(r.sampled_at, Detector::HeaveAcceleration);
                    }
                }
            }
            Measurement::BagStatus {
                pressure,
                fill_fraction,
                relief_open,
            } => {
                self.gas
                    .bag_reading(t, pressure, fill_fraction, relief_open);
            }
            Measurement::GasLine {
                fill_flow,
                dump_flow,
                supply_left,
            } => {
                self.supply_low = supply_left <= 0.0;
                self.gas.flow_reading(t, fill_flow - dump_flow);
            }
            // The backup inclinometer's reading, given as a primary: it has no rate or
            // acceleration, so only through `on_backup_reading`.
            Measurement::WaterTemperature { .. } | Measurement::Inclination { .. } => {}
        }
    }

    fn on_backup_reading(&mut self, r: &Reading) {
        if !is_finite(&r.value) {
            self.rejected += 1;
            return;
        }
        let at = r.sampled_at;
        match r.value {
            Measurement::HullPressure { pressure } if self.is_stale(HULL, at) => {
                self.switch(at, HULL, true);
                self.hull_pressure(at, pressure);
            }
            Measurement::Inclination { pitch, .. } => {
                let t = at.as_secs_f64();
                let previous = self.backup_pitch.replace((t, pitch));
                if self.is_stale(ATTITUDE, at) {
                    self.switch(at, ATTITUDE, true);
                    // The inclinometer gives no rate: the difference of two samples does.
                    self.pitch_rate = match previous {
                        Some((t0, p0)) if t > t0 && t - t0 < 1.0 => (pitch - p0) / (t - t0),
                        _ => 0.0,
                    };
                    self.pitch = pitch;
                }
            }
            _ => {}
        }
    }

    fn using_backup(&self, id: SensorId) -> bool {
        match id {
            SensorId::HullPressure => self.on_backup[HULL],
            SensorId::Attitude => self.on_backup[ATTITUDE],
            _ => false,
        }
    }

    fn alarms(&self) -> Alarms {
        Alarms {
            sensor_stale: (0..WATCHED.len()).any(|i| self.is_stale(i, self.now)),
            design_failed: self.design_failed,
            supply_low: self.supply_low,
            command_limited: self.command_limited,
        }
    }

    fn target_depth(&self) -> Option<f64> {
        Some(self.cfg.target_depth)
    }

    fn request(&mut self, now: SimTime, request: &Request) -> RequestOutcome {
        let valid_depth = |d: f64| d.is_finite() && d >= 0.0;
        match *request {
            Request::Start {
                target_depth,
                initial_flow,
            } => {
                if !valid_depth(target_depth)
                    || initial_flow.is_some_and(|f| !(f.is_finite() && f >= 0.0))
                {
                    return RequestOutcome::Denied("target depth or flow out of range");
                }
                if self.phase != Phase::Inflate {
                    return RequestOutcome::TemporarilyRejected("lift already under way");
                }
                self.cfg.target_depth = target_depth;
                if let Some(f) = initial_flow {
                    self.cfg.initial_flow = f;
                }
                self.events.push((
                    now,
                    ControllerEvent::TargetChanged {
                        depth: target_depth,
                    },
                ));
                RequestOutcome::Accepted
            }
            Request::SetTargetDepth { depth, speed } => {
                if !valid_depth(depth) || speed.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                    return RequestOutcome::Denied("target depth or speed out of range");
                }
                self.now = now;
                self.cfg.target_depth = depth;
                if let Some(v) = speed {
                    self.cfg.tuning.v_ascent = v;
                }
                self.events
                    .push((now, ControllerEvent::TargetChanged { depth }));
                if matches!(self.phase, Phase::Ascend | Phase::Hold) && depth != self.depth_ref {
                    self.phase = Phase::Ascend;
                    self.velocity_ref =
                        self.cfg.tuning.v_ascent * (depth - self.depth_ref).signum();
                    self.redesign();
                }
                RequestOutcome::Accepted
            }
            Request::Hold => {
                if !matches!(self.phase, Phase::Ascend | Phase::Hold) {
                    return RequestOutcome::TemporarilyRejected("no breakout yet");
                }
                self.now = now;
                let z = self.est.depth;
                self.cfg.target_depth = z;
                self.depth_ref = z;
                self.velocity_ref = 0.0;
                self.phase = Phase::Hold;
                self.events
                    .push((now, ControllerEvent::HoldStarted { depth: z }));
                self.redesign();
                RequestOutcome::Accepted
            }
        }
    }

    fn wants_tick(&self) -> bool {
        self.urgent
    }

    fn tick(&mut self, now: SimTime) -> ControlOutput {
        self.now = now;
        self.urgent = false;
        self.command_limited = false;
        let dt = self.last_tick.map_or(0.0, |t| {
            (now.as_nanos().saturating_sub(t.as_nanos())) as f64 * 1e-9
        });
        self.last_tick = Some(now);
        let (v_ascent, redesign_step) = (
            self.cfg.tuning.v_ascent,
            self.cfg.tuning.redesign_depth_step,
        );

        if self.phase == Phase::Ascend {
            let target = self.cfg.target_depth;
            let step = v_ascent * dt;
            if (self.depth_ref - target).abs() <= step {
                self.depth_ref = target;
                self.velocity_ref = 0.0;
                self.phase = Phase::Hold;
                self.events
                    .push((now, ControllerEvent::HoldStarted { depth: target }));
                self.redesign();
            } else {
                self.depth_ref -= step * (self.depth_ref - target).signum();
            }
        }
        if matches!(self.phase, Phase::Ascend | Phase::Hold)
            && self
                .design
                .as_ref()
                .is_none_or(|d| (d.model.depth - self.est.depth).abs() >= redesign_step)
        {
            self.redesign();
        }

        let estimate = self.estimate();
        let m = &self.cfg.model;
        let t = &self.cfg.tuning;
        let (command, law_flow, sigma) = match (self.phase, &self.design, self.gas.volume()) {
            (Phase::Ascend | Phase::Hold, Some(d), Some(v)) => {
                let x = nalgebra::Vector5::new(
                    estimate.heave_velocity - self.velocity_ref,
                    self.pitch_rate,
                    estimate.depth - self.depth_ref,
                    self.pitch - d.model.trim_pitch,
                    v - estimate.neutral_volume,
                );
                let sigma = d.s.dot(&x);
                let f = -(d.k * x)[0] - t.eta / d.s_b * (sigma / t.phi_b).tanh();
                let clamped = if f.is_nan() {
                    0.0
                } else {
                    f.clamp(-m.dump_max, m.fill_max)
                };
                self.command_limited = clamped != f;
                (ValveCommand::from_net_flow(clamped), f, sigma)
            }
            (Phase::Inflate, _, _) => {
                let f = self.cfg.initial_flow.clamp(0.0, m.fill_max);
                (ValveCommand { fill: f, dump: 0.0 }, f, 0.0)
            }
            // No design or no bag reading yet: hold the gas.
            _ => (ValveCommand::CLOSED, 0.0, 0.0),
        };
        ControlOutput {
            time: now,
            command,
            phase: self.phase,
            law_flow,
            estimate,
            depth_ref: if self.phase == Phase::Inflate {
                estimate.depth
            } else {
                self.depth_ref
            },
            velocity_ref: self.velocity_ref,
            sigma,
        }
    }

    fn drain_events(&mut self, out: &mut Vec<(SimTime, ControllerEvent)>) {
        out.append(&mut self.events);
    }
}
