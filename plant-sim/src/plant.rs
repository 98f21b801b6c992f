//! The plant as a deterministic state machine: [`Plant::step`] advances the physics by one fixed
//! step, handles the discrete events explicitly and returns what the sensors delivered.
//!
//! The plant has no clock of its own and does no I/O: whoever drives it (the in-process loop of
//! `bench sim`, a real-time loop, a lockstep loop over CAN) decides when each step happens. Its
//! time is the number of steps taken times the step length, in whole nanoseconds.

use protocols::sensor::Reading;
use protocols::time::SimTime;
use protocols::valve::ValveCommand;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::config::{BreakoutMode, ScenarioFile};
pub use crate::events::{Event, EventKind};
use crate::faults::{FaultSchedule, ValveFault};
use crate::ids::Valve;
use crate::model::{Forces, Model, NX, StateVector, StepConstants, StepInputs, ix, rotate};
use crate::sensors::{Measurand, SensorSuite};

/// What the plant is given for one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantInputs {
    /// The controller's latest valve command (held until the next one).
    pub valve: ValveCommand,
    /// External heave force, N, positive down (a fault or a test's push).
    pub external_heave: f64,
    /// External pitch moment, N m, positive bow up.
    pub external_pitch: f64,
}

/// The whole true state, derived quantities included: what the bench logs as ground truth.
#[derive(Debug, Clone, Copy, PartialEq, JsonSchema, Serialize, Deserialize)]
pub struct Truth {
    /// Time of the state.
    pub time: SimTime,
    /// Depth of the CG, m.
    pub depth: f64,
    /// Heave velocity, m/s, positive down.
    pub heave_velocity: f64,
    /// Ascent speed (minus the heave velocity), m/s.
    pub ascent_speed: f64,
    /// Heave acceleration, m/s2, positive down.
    pub heave_accel: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate: f64,
    /// Gas in the bags, free-gas Nm3.
    pub gas_free: f64,
    /// Gas volume at depth, m3.
    pub gas_volume: f64,
    /// Neutral gas volume at this depth, m3.
    pub neutral_volume: f64,
    /// Bag gas pressure, Pa.
    pub bag_pressure: f64,
    /// Gas lift, N.
    pub lift: f64,
    /// Submerged weight, N.
    pub submerged_weight: f64,
    /// Actual fill flow, Nm3/s.
    pub fill_flow: f64,
    /// Actual dump flow, Nm3/s.
    pub dump_flow: f64,
    /// Supply left, Nm3.
    pub supply_left: f64,
    /// Gas drawn from the supply so far, Nm3.
    pub gas_filled: f64,
    /// Gas spilled by the relief valves so far, Nm3.
    pub gas_spilled: f64,
    /// Held on the seabed.
    pub on_seabed: bool,
    /// Relief valves spilling.
    pub relief_open: bool,
    /// Has breached the surface.
    pub breached: bool,
}

/// What one step produced.
#[derive(Debug)]
pub struct StepOutput<'a> {
    /// Time at the end of the step.
    pub time: SimTime,
    /// The state vector at the end of the step (see [`crate::model::ix`]).
    pub state: &'a StateVector,
    /// Readings of the CAN sensors whose latency elapsed during this step, in sensor order.
    pub readings: &'a [Reading],
    /// Readings of the serial backup devices (`backup_hull_pressure`, `backup_attitude`) whose
    /// latency elapsed during this step.
    pub backup_readings: &'a [Reading],
    /// Events during this step, in time order.
    pub events: &'a [Event],
}

/// Steps between exact evaluations of the pitch's sine and cosine; in between they are carried
/// by [`rotate`] through each step's pitch increment. Each rotation is exact to a few ulp
/// (its series is exact to round-off below 0.01 rad, and the stored pitch's own rounding adds
/// at most half an ulp of it), so the carried values stay within
/// `TRIG_RESYNC * 4e-16 = 2.6e-14` of `sin_cos(theta)` for |theta| < 1 rad.
const TRIG_RESYNC: u32 = 64;

/// The pontoon, its bags, valves and sensors.
pub struct Plant {
    model: Model,
    consts: StepConstants,
    /// `(sin, cos)` of the pitch, valid while `trig_age < TRIG_RESYNC`.
    trig: (f64, f64),
    trig_age: u32,
    mode: BreakoutMode,
    k_p: f64,
    breakout_time: SimTime,
    seabed: f64,
    theta0: f64,
    breach_depth: f64,
    water_temperature: f64,
    step_ns: u64,
    h: f64,
    steps: u64,
    x: StateVector,
    held: bool,
    suction: bool,
    breached: bool,
    relief_open: bool,
    supply_empty: bool,
    supply0: f64,
    spilled: f64,
    inputs: PlantInputs,
    sensors: SensorSuite,
    readings: Vec<Reading>,
    backup_readings: Vec<Reading>,
    events: Vec<Event>,
    faults: FaultSchedule,
    /// The valve and force faults in effect, re-read from `faults` at each window boundary.
    active: ActiveFaults,
    /// The CPU has AVX2: [`Plant::advance`] runs in code compiled for it.
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
}

/// The plant-side faults in effect over a step.
#[derive(Debug, Clone, Copy, Default)]
struct ActiveFaults {
    /// The fill valve's forced set-point, Nm3/s.
    fill: Option<f64>,
    /// The dump valve's forced set-point, Nm3/s.
    dump: Option<f64>,
    /// External heave force, N, positive down.
    heave: f64,
    /// External pitch moment, N m.
    pitch: f64,
    /// When to re-read them (a window boundary).
    next_change: SimTime,
}

impl Plant {
    /// A plant at rest on the seabed with empty bags, as the scenario describes, with its
    /// `[[faults]]`.
    ///
    /// # Panics
    /// If the fault schedule is invalid; [`ScenarioFile::load`] and [`ScenarioFile::parse`]
    /// refuse such files, so only a hand-built `ScenarioFile` can get here
    /// (check it with [`ScenarioFile::validate`]).
    pub fn new(file: &ScenarioFile) -> Plant {
        let faults = match file.fault_schedule() {
            Ok(f) => f,
            Err(e) => panic!("invalid fault schedule: {e}"),
        };
        Self::with_faults(file, faults)
    }

    /// A plant for `file` with the fault schedule `faults` in place of the file's.
    pub fn with_faults(file: &ScenarioFile, faults: FaultSchedule) -> Plant {
        let s = &file.scenario;
        let step_ns = ((s.plant_step * 1e9).round() as u64).max(1);
        let mut x = [0.0; NX];
        x[ix::Z] = s.seabed_depth;
        x[ix::THETA] = s.initial_pitch_deg.to_radians();
        x[ix::SUPPLY] = file.vessel.gas.supply;
        let model = Model::new(file);
        let h = step_ns as f64 * 1e-9;
        Plant {
            consts: model.step_constants(h),
            trig: (0.0, 1.0),
            trig_age: TRIG_RESYNC,
            model,
            mode: s.breakout_mode,
            k_p: s.k_p,
            breakout_time: SimTime::from_secs_f64(s.breakout_time),
            seabed: s.seabed_depth,
            theta0: s.initial_pitch_deg.to_radians(),
            breach_depth: file.environment.breach_depth,
            water_temperature: file.environment.water_temperature,
            step_ns,
            h,
            steps: 0,
            x,
            held: true,
            suction: true,
            breached: false,
            relief_open: false,
            supply_empty: file.vessel.gas.supply <= 0.0,
            supply0: file.vessel.gas.supply,
            spilled: 0.0,
            inputs: PlantInputs::default(),
            sensors: SensorSuite::with_faults(&file.sensors, s.seed, &faults),
            readings: Vec::with_capacity(8),
            backup_readings: Vec::with_capacity(2),
            events: Vec::with_capacity(4),
            active: ActiveFaults {
                next_change: if faults.is_empty() {
                    SimTime(u64::MAX)
                } else {
                    SimTime::ZERO
                },
                ..ActiveFaults::default()
            },
            faults,
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2"),
        }
    }

    /// The run's fault schedule.
    pub fn faults(&self) -> &FaultSchedule {
        &self.faults
    }

    /// Re-reads the valve and force faults in effect from `t` on.
    #[cold]
    fn update_faults(&mut self, t: SimTime) {
        let valve = |v: Valve, max: f64| {
            self.faults.valve_fault(v, t).map(|f| match f {
                ValveFault::StuckOpen { flow } => flow.unwrap_or(max),
                ValveFault::StuckShut => 0.0,
            })
        };
        let force = self.faults.external_force(t);
        self.active = ActiveFaults {
            fill: valve(Valve::Fill, self.model.fill_max),
            dump: valve(Valve::Dump, self.model.dump_max),
            heave: force.heave,
            pitch: force.pitch,
            next_change: self
                .faults
                .next_change_after(t)
                .unwrap_or(SimTime(u64::MAX)),
        };
    }

    /// The model constants.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Time now.
    pub fn time(&self) -> SimTime {
        SimTime::from_nanos(self.steps * self.step_ns)
    }

    /// The integration step, ns.
    pub fn step_nanos(&self) -> u64 {
        self.step_ns
    }

    /// The state vector now.
    pub fn state(&self) -> &StateVector {
        &self.x
    }

    /// Whether the vessel rests on the seabed.
    pub fn on_seabed(&self) -> bool {
        self.held
    }

    /// Whether the vessel has breached the surface.
    pub fn breached(&self) -> bool {
        self.breached
    }

    /// Replaces the state (for tests and what-if starts from a given condition). The vessel is
    /// then free of the seabed unless `held`.
    pub fn set_state(&mut self, x: StateVector, held: bool) {
        self.x = x;
        self.trig_age = TRIG_RESYNC;
        self.held = held;
        self.suction = held && self.suction;
    }

    #[inline]
    fn step_inputs(&self, held: bool) -> StepInputs {
        let clamp = |v: f64, max: f64| if v.is_nan() { 0.0 } else { v.clamp(0.0, max) };
        let a = &self.active;
        StepInputs {
            fill_cmd: a
                .fill
                .unwrap_or_else(|| clamp(self.inputs.valve.fill, self.model.fill_max)),
            dump_cmd: a
                .dump
                .unwrap_or_else(|| clamp(self.inputs.valve.dump, self.model.dump_max)),
            held,
            purging: self.breached,
            ext_heave: self.inputs.external_heave + a.heave,
            ext_pitch: self.inputs.external_pitch + a.pitch,
        }
    }

    /// Whether a held vessel is released at time `t` in state `x`.
    fn releases(&self, t: SimTime, x: &StateVector) -> bool {
        let f = self.model.forces(x);
        if !self.suction {
            return f.lift > f.submerged_weight;
        }
        match self.mode {
            BreakoutMode::Force => f.lift >= (1.0 + self.k_p) * f.submerged_weight,
            BreakoutMode::Time => t >= self.breakout_time && f.lift > f.submerged_weight,
        }
    }

    /// Advances the plant by one step with `inputs` held over it.
    pub fn step(&mut self, inputs: &PlantInputs) -> StepOutput<'_> {
        self.inputs = *inputs;
        self.readings.clear();
        self.backup_readings.clear();
        self.events.clear();
        let t1 = self.motion_step();
        self.sense(t1);
        self.output(t1)
    }

    /// Steps with `inputs` held over every step, exactly as repeated [`Plant::step`] calls
    /// would, until a step delivers a reading or raises an event, or the plant's time reaches
    /// `until` (at least one step is taken). `each` is given the time and the state after every
    /// step, as a loop of [`Plant::step`] calls would see them (the judge's view). Returns what
    /// the last step produced.
    ///
    /// The steps before the next sensor instant (a sample or a delivery) run in a loop of
    /// their own while the vessel is free and its gas smooth: the state stays in locals, the
    /// inputs are clamped once, the sensors are not asked; each step computes what
    /// [`Plant::step`] computes, bit for bit.
    pub fn advance<F: FnMut(SimTime, &StateVector)>(
        &mut self,
        inputs: &PlantInputs,
        until: SimTime,
        mut each: F,
    ) -> StepOutput<'_> {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the CPU has AVX2 (detected at run time when the plant was made).
            unsafe { self.advance_avx2(inputs, until, &mut each) };
            return self.output(self.time());
        }
        self.advance_here(inputs, until, &mut each);
        self.output(self.time())
    }

    /// [`Plant::advance`] compiled for AVX2: the same operations in the same order (no
    /// contraction into fused multiply-adds), so the same bits on every x86-64 CPU, in
    /// three-operand instructions with twice the registers (the baseline build spent about
    /// half of the step's instructions on register copies and spills).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn advance_avx2<F: FnMut(SimTime, &StateVector)>(
        &mut self,
        inputs: &PlantInputs,
        until: SimTime,
        each: &mut F,
    ) {
        self.advance_here(inputs, until, each);
    }

    #[inline(always)]
    fn advance_here<F: FnMut(SimTime, &StateVector)>(
        &mut self,
        inputs: &PlantInputs,
        until: SimTime,
        each: &mut F,
    ) {
        self.inputs = *inputs;
        self.readings.clear();
        self.backup_readings.clear();
        self.events.clear();
        loop {
            // The first step end at which the sensors have something to do, or the caller.
            let sense_at = until.min(self.sensors.next_instant());
            if !self.held && !self.breached {
                self.free_steps(sense_at, each);
                if !self.events.is_empty() {
                    // No sensor is due before `sense_at`: the step that raised the event
                    // produced nothing else.
                    return;
                }
            }
            let t1 = self.motion_step();
            each(t1, &self.x);
            self.sense(t1);
            let quiet = self.readings.is_empty()
                && self.backup_readings.is_empty()
                && self.events.is_empty();
            if !quiet || t1 >= until {
                return;
            }
        }
    }

    /// Free steps of smooth gas that end before `sense_at`, with the faults in effect now and
    /// `self.inputs`: the free branch of [`Plant::motion_step`] in a loop, the state and the
    /// pitch's sine and cosine in locals. Stops after a step that raised an event, and before
    /// a step that reaches `sense_at`, crosses a fault window's edge or is not smooth (those
    /// go through [`Plant::motion_step`]).
    #[inline(always)]
    fn free_steps<F: FnMut(SimTime, &StateVector)>(&mut self, sense_at: SimTime, each: &mut F) {
        let h = self.h;
        let step_ns = self.step_ns;
        // A step may start before the next fault change and must end before `sense_at`.
        let Some(end) = sense_at.as_nanos().checked_sub(step_ns) else {
            return;
        };
        let limit = end.min(self.active.next_change.as_nanos());
        let mut t0 = self.time();
        if t0.as_nanos() >= limit {
            return;
        }
        let u = self.step_inputs(false);
        let mut x = self.x;
        let mut trig = self.trig;
        let mut age = self.trig_age;
        while t0.as_nanos() < limit && self.model.gas_is_smooth(&x, &u, h) {
            let t1 = t0.plus_nanos(step_ns);
            if age >= TRIG_RESYNC {
                trig = x[ix::THETA].sin_cos();
                age = 0;
            }
            let (next, dtheta) = self.model.smooth_step(&x, &u, &self.consts, trig);
            x = next;
            trig = rotate(trig, dtheta);
            age += 1;
            if self.seabed_and_surface(t1, &mut x) {
                age = TRIG_RESYNC;
            }
            self.steps += 1;
            self.after_step(t1, &mut x, &u);
            each(t1, &x);
            t0 = t1;
            if !self.events.is_empty() {
                break;
            }
        }
        self.x = x;
        self.trig = trig;
        self.trig_age = age;
    }

    /// After a free step ending at `t1` in state `x`: landing on the seabed (moving down at or
    /// below it) and the breach of the surface, once. Whether it landed.
    #[inline(always)]
    fn seabed_and_surface(&mut self, t1: SimTime, x: &mut StateVector) -> bool {
        let landed = x[ix::Z] >= self.seabed && x[ix::W] > 0.0;
        if landed {
            self.land(t1, x);
        }
        if !self.breached && x[ix::Z] <= self.breach_depth {
            self.breached = true;
            self.events.push(Event {
                time: t1,
                kind: EventKind::Breached,
            });
        }
        landed
    }

    /// The physics of one step from `self.x` with `self.inputs`: faults re-read at a window's
    /// edge, the integration, breakout, landing, breach and the limits. Returns the time at
    /// the end of the step.
    #[inline(always)]
    fn motion_step(&mut self) -> SimTime {
        let t0 = self.time();
        if t0 >= self.active.next_change {
            self.update_faults(t0);
        }
        let t1 = t0.plus_nanos(self.step_ns);
        let h = self.h;
        // The state stays in locals for the whole step and is stored once: going through
        // `self.x` between the integration and the limits cost store-forwarding stalls.
        let u = self.step_inputs(self.held);
        let mut x = self.x;

        if self.held {
            x = self.held_step(t0, t1, &u);
        } else {
            if self.model.gas_is_smooth(&x, &u, h) {
                if self.trig_age >= TRIG_RESYNC {
                    self.trig = x[ix::THETA].sin_cos();
                    self.trig_age = 0;
                }
                let (next, dtheta) = self.model.smooth_step(&x, &u, &self.consts, self.trig);
                x = next;
                self.trig = rotate(self.trig, dtheta);
                self.trig_age += 1;
            } else {
                x = self.model.rk4(&x, &u, h);
                self.trig_age = TRIG_RESYNC;
            }
            self.seabed_and_surface(t1, &mut x);
        }
        self.steps += 1;
        // The set-points do not depend on `held`, the only input that may have changed.
        self.after_step(t1, &mut x, &u);
        self.x = x;
        t1
    }

    /// The sensors at the end of a step at `t1`: those due sample the state, the readings
    /// whose latency elapsed are delivered.
    #[inline(always)]
    fn sense(&mut self, t1: SimTime) {
        if self.sensors.due(t1) {
            let m = self.measurand();
            self.sensors.sample(t1, &m);
        }
        self.sensors
            .deliver(t1, &mut self.readings, &mut self.backup_readings);
    }

    /// What the last [`Plant::step`] or [`Plant::advance`] produced (its last step's
    /// readings and events, the state now).
    pub fn last_output(&self) -> StepOutput<'_> {
        self.output(self.time())
    }

    fn output(&self, t1: SimTime) -> StepOutput<'_> {
        StepOutput {
            time: t1,
            state: &self.x,
            readings: &self.readings,
            backup_readings: &self.backup_readings,
            events: &self.events,
        }
    }

    /// One step from `self.x` of a held vessel, from `t0` to `t1`: the gas moves and, if the
    /// vessel is released inside the step, the rest of the step is free. Returns the new state.
    #[inline(never)]
    fn held_step(&mut self, t0: SimTime, t1: SimTime, u: &StepInputs) -> StateVector {
        let h = self.h;
        let end = if self.model.gas_is_smooth(&self.x, u, h) {
            // Held: only the gas moves, and the pitch's sine and cosine are not needed.
            self.model
                .smooth_step(&self.x, u, &self.consts, (0.0, 1.0))
                .0
        } else {
            self.model.rk4(&self.x, u, h)
        };
        if !self.releases(t1, &end) {
            return end;
        }
        // Find the release instant inside the step by bisection on the step fraction, then
        // integrate the rest of the step free.
        let (mut lo, mut hi) = (0u64, self.step_ns);
        if self.releases(t0, &self.x) {
            hi = 0;
        }
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            let xm = self.model.rk4(&self.x, u, mid as f64 * 1e-9);
            if self.releases(t0.plus_nanos(mid), &xm) {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let at = hi as f64 * 1e-9;
        let xr = if hi == 0 {
            self.x
        } else {
            self.model.rk4(&self.x, u, at)
        };
        let f = self.model.forces(&xr);
        self.events.push(Event {
            time: t0.plus_nanos(hi),
            kind: EventKind::Breakout {
                lift_ratio: f.lift / f.submerged_weight,
                suction: self.suction,
            },
        });
        self.held = false;
        self.suction = false;
        self.trig_age = TRIG_RESYNC;
        let rest = h - at;
        if rest > 0.0 {
            self.model.rk4(&xr, &self.step_inputs(false), rest)
        } else {
            xr
        }
    }

    /// The vessel touched the seabed at `t` in state `x`: it settles flat and is held.
    #[cold]
    fn land(&mut self, t: SimTime, x: &mut StateVector) {
        let speed = x[ix::W];
        x[ix::Z] = self.seabed;
        x[ix::W] = 0.0;
        x[ix::Q] = 0.0;
        x[ix::THETA] = self.theta0;
        self.trig_age = TRIG_RESYNC;
        self.held = true;
        self.events.push(Event {
            time: t,
            kind: EventKind::Landed { speed },
        });
    }

    /// Limits that hold between steps: no negative gas or flow, the relief valves' spill.
    #[inline(always)]
    fn after_step(&mut self, t: SimTime, x: &mut StateVector, u: &StepInputs) {
        // Purged bags empty exponentially; below a nanolitre they are empty.
        if x[ix::N] < 1e-12 {
            x[ix::N] = 0.0;
        }
        // A valve's lag decays toward its set-point for ever; once within 1e-12 Nm3/s it is
        // there (and the flow never decays into subnormal floats, which are 100 times slower).
        for (i, cmd) in [(ix::FILL, u.fill_cmd), (ix::DUMP, u.dump_cmd)] {
            if (x[i] - cmd).abs() < 1e-12 {
                x[i] = cmd;
            }
            x[i] = x[i].max(0.0);
        }
        if x[ix::SUPPLY] <= 0.0 {
            x[ix::SUPPLY] = 0.0;
            if !self.supply_empty {
                self.supply_empty = true;
                self.events.push(Event {
                    time: t,
                    kind: EventKind::SupplyExhausted,
                });
            }
        }
        let cap = self.model.capacity_free_gas(x[ix::Z]);
        let open = x[ix::N] > cap;
        if open {
            self.spilled += x[ix::N] - cap;
            x[ix::N] = cap;
        }
        if open != self.relief_open {
            self.relief_open = open;
            let kind = if open {
                EventKind::ReliefOpened
            } else {
                EventKind::ReliefClosed
            };
            self.events.push(Event { time: t, kind });
        }
    }

    /// Heave acceleration now, m/s2 (zero while held).
    fn heave_accel(&self) -> f64 {
        if self.held {
            0.0
        } else {
            self.model.derivative(&self.x, &self.step_inputs(false))[ix::W]
        }
    }

    fn measurand(&self) -> Measurand {
        let f = self.model.forces(&self.x);
        Measurand {
            hull_pressure: self.model.p_atm
                + self.model.rho * self.model.g * self.x[ix::Z].max(0.0),
            pitch: self.x[ix::THETA],
            pitch_rate: self.x[ix::Q],
            heave_accel: self.heave_accel(),
            bag_pressure: f.bag_pressure,
            fill_fraction: f.gas_volume / self.model.v_cap,
            relief_open: self.relief_open,
            fill_flow: if self.supply_empty {
                0.0
            } else {
                self.x[ix::FILL]
            },
            dump_flow: if self.x[ix::N] > 0.0 {
                self.x[ix::DUMP]
            } else {
                0.0
            },
            supply_left: self.x[ix::SUPPLY],
            water_temperature: self.water_temperature,
        }
    }

    /// Forces at the current state.
    pub fn forces(&self) -> Forces {
        self.model.forces(&self.x)
    }

    /// The whole true state now, with derived quantities.
    pub fn truth(&self) -> Truth {
        let x = &self.x;
        let f = self.model.forces(x);
        Truth {
            time: self.time(),
            depth: x[ix::Z],
            heave_velocity: x[ix::W],
            ascent_speed: -x[ix::W],
            heave_accel: self.heave_accel(),
            pitch: x[ix::THETA],
            pitch_rate: x[ix::Q],
            gas_free: x[ix::N],
            gas_volume: f.gas_volume,
            neutral_volume: self.model.neutral_volume(x[ix::Z]),
            bag_pressure: f.bag_pressure,
            lift: f.lift,
            submerged_weight: f.submerged_weight,
            fill_flow: x[ix::FILL],
            dump_flow: x[ix::DUMP],
            supply_left: x[ix::SUPPLY],
            gas_filled: self.supply0 - x[ix::SUPPLY],
            gas_spilled: self.spilled,
            on_seabed: self.held,
            relief_open: self.relief_open,
            breached: self.breached,
        }
    }
}
