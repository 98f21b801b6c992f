//! Validation, above the schema: what makes a parsed scenario file one the plant can run.
//!
//! [`ScenarioFile::load`] and [`ScenarioFile::parse`] read the TOML into the serde types of
//! [`config`](crate::config), then [`ScenarioFile::validate`] checks every value (ranges, the
//! bags' capacity against the model, the `[expect]` names) and [`FaultSchedule::from_specs`]
//! turns each `[[faults]]` entry into a [`Fault`](crate::faults::Fault). Every refusal names the
//! key and the reason.

mod faults;

use std::path::Path;

use crate::config::{ConfigError, ControllerKind, MAX_DURATION, ScenarioFile};
use crate::events::{self, DeviceEventKind, EventKind};
use crate::faults::{FaultError, FaultSchedule};
use crate::ids::Valve;
use crate::model::Model;

impl ScenarioFile {
    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<ScenarioFile, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates scenario text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<ScenarioFile, ConfigError> {
        let de = toml::de::Deserializer::parse(text).map_err(|e| ConfigError::Parse {
            file: origin.to_owned(),
            key: "(document)".into(),
            reason: with_line(text, e.span(), e.message()),
        })?;
        let file: ScenarioFile = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let inner = e.into_inner();
            ConfigError::Parse {
                file: origin.to_owned(),
                key: if key == "." { "(document)".into() } else { key },
                reason: with_line(text, inner.span(), inner.message()),
            }
        })?;
        file.validate()
            .map_err(|(key, reason)| ConfigError::Invalid {
                file: origin.to_owned(),
                key,
                reason,
            })?;
        Ok(file)
    }

    /// Checks that every value is physically possible; on failure gives the key and the reason.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let mut c = Checks::default();
        let s = &self.scenario;
        c.positive("scenario.seabed_depth", s.seabed_depth);
        c.range(
            "scenario.initial_pitch_deg",
            s.initial_pitch_deg,
            -45.0,
            45.0,
        );
        c.non_negative("scenario.initial_flow", s.initial_flow);
        c.non_negative("scenario.target_depth", s.target_depth);
        c.range("scenario.duration", s.duration, 1e-3, MAX_DURATION);
        c.non_negative("scenario.breakout_time", s.breakout_time);
        c.non_negative("scenario.k_p", s.k_p);
        c.range("scenario.plant_step", s.plant_step, 1e-5, 0.1);
        if s.target_depth >= s.seabed_depth {
            c.fail(
                "scenario.target_depth",
                format!(
                    "{} m is not above the seabed at {} m",
                    s.target_depth, s.seabed_depth
                ),
            );
        }

        let v = &self.vessel;
        c.positive("vessel.mass", v.mass);
        c.positive("vessel.length", v.length);
        c.positive("vessel.beam", v.beam);
        c.positive("vessel.inertia_yy", v.inertia_yy);
        c.positive("vessel.displacement", v.displacement);
        c.finite("vessel.z_wdot", v.z_wdot);
        c.finite("vessel.z_qdot", v.z_qdot);
        c.finite("vessel.m_wdot", v.m_wdot);
        c.finite("vessel.m_qdot", v.m_qdot);
        c.non_negative("vessel.drag_coefficient", v.drag_coefficient);
        if let Some(a) = v.drag_area {
            c.positive("vessel.drag_area", a);
        }
        c.non_positive("vessel.heave_damping", v.heave_damping);
        c.non_positive("vessel.pitch_damping", v.pitch_damping);
        c.finite("vessel.buoyancy_depth_gradient", v.buoyancy_depth_gradient);
        for (k, x) in [
            ("vessel.x_g", v.x_g),
            ("vessel.z_g", v.z_g),
            ("vessel.x_b", v.x_b),
            ("vessel.z_b", v.z_b),
        ] {
            c.finite(k, x);
        }
        c.positive("vessel.bags.capacity", v.bags.capacity);
        c.finite("vessel.bags.x_lift", v.bags.x_lift);
        c.finite("vessel.bags.z_lift", v.bags.z_lift);
        c.non_negative("vessel.gas.fill_max", v.gas.fill_max);
        c.non_negative("vessel.gas.dump_max", v.gas.dump_max);
        c.positive("vessel.gas.valve_time_constant", v.gas.valve_time_constant);
        c.non_negative("vessel.gas.supply", v.gas.supply);

        let e = &self.environment;
        c.positive("environment.water_density", e.water_density);
        c.non_negative("environment.gas_density", e.gas_density);
        c.positive("environment.gravity", e.gravity);
        c.positive("environment.atmospheric_pressure", e.atmospheric_pressure);
        c.range(
            "environment.water_temperature",
            e.water_temperature,
            -5.0,
            40.0,
        );
        c.finite("environment.breach_depth", e.breach_depth);
        c.positive("environment.purge_time_constant", e.purge_time_constant);
        if e.gas_density >= e.water_density {
            c.fail(
                "environment.gas_density",
                "gas must be lighter than water".into(),
            );
        }
        if e.breach_depth >= s.target_depth {
            c.fail(
                "environment.breach_depth",
                format!(
                    "{} m is not above the target depth {} m",
                    e.breach_depth, s.target_depth
                ),
            );
        }

        let sn = &self.sensors;
        for t in sn.device_timing() {
            let k = format!("sensors.{}", t.device.name());
            c.range(&format!("{k}.rate"), t.rate, 0.01, 10_000.0);
            c.range(&format!("{k}.latency"), t.latency, 0.0, 10.0);
        }
        let channels = [
            ("sensors.hull_pressure.pressure", sn.hull_pressure.pressure),
            ("sensors.attitude.pitch", sn.attitude.pitch),
            ("sensors.attitude.roll", sn.attitude.roll),
            ("sensors.attitude.pitch_rate", sn.attitude.pitch_rate),
            ("sensors.attitude.heave_accel", sn.attitude.heave_accel),
            ("sensors.bag_status.pressure", sn.bag_status.pressure),
            (
                "sensors.bag_status.fill_fraction",
                sn.bag_status.fill_fraction,
            ),
            ("sensors.gas_line.flow", sn.gas_line.flow),
            ("sensors.gas_line.supply", sn.gas_line.supply),
            (
                "sensors.water_temperature.temperature",
                sn.water_temperature.temperature,
            ),
            (
                "sensors.backup_hull_pressure.pressure",
                sn.backup_hull_pressure.pressure,
            ),
            ("sensors.backup_attitude.pitch", sn.backup_attitude.pitch),
            ("sensors.backup_attitude.roll", sn.backup_attitude.roll),
        ];
        for (k, ch) in channels {
            c.non_negative(&format!("{k}.noise"), ch.noise);
            c.finite(&format!("{k}.bias"), ch.bias);
            c.non_negative(&format!("{k}.resolution"), ch.resolution);
        }

        let ct = &self.controller;
        c.range("controller.rate", ct.rate, 0.1, 10_000.0);
        c.negative("controller.p_heave", ct.p_heave);
        c.negative("controller.p_depth", ct.p_depth);
        if ct.p_heave == ct.p_depth {
            c.fail(
                "controller.p_depth",
                "must differ from p_heave (Ackermann needs distinct real poles)".into(),
            );
        }
        c.non_negative("controller.eta", ct.eta);
        c.positive("controller.phi_b", ct.phi_b);
        c.positive("controller.v_ascent", ct.v_ascent);
        c.positive("controller.redesign_depth_step", ct.redesign_depth_step);
        c.positive(
            "controller.breakout_accel_threshold",
            ct.breakout_accel_threshold,
        );
        if ct.breakout_accel_samples == 0 {
            c.fail(
                "controller.breakout_accel_samples",
                "must be at least 1".into(),
            );
        }
        c.positive("controller.breakout_rise", ct.breakout_rise);
        c.positive("controller.breakout_accel_single", ct.breakout_accel_single);
        let mut last = f64::NEG_INFINITY;
        for (i, st) in ct.schedule.iter().enumerate() {
            let k = format!("controller.schedule[{i}]");
            c.non_negative(&format!("{k}.t"), st.t);
            c.non_negative(&format!("{k}.fill"), st.fill);
            c.non_negative(&format!("{k}.dump"), st.dump);
            if st.t <= last {
                c.fail(&format!("{k}.t"), "schedule times must increase".into());
            }
            last = st.t;
        }
        if ct.kind == ControllerKind::OpenLoop && ct.schedule.is_empty() {
            c.fail(
                "controller.schedule",
                "an open-loop controller needs at least one step".into(),
            );
        }

        if let Some(e) = &self.expect {
            for (k, v) in [
                ("expect.max_ascent_speed", e.max_ascent_speed),
                ("expect.max_pitch_deg", e.max_pitch_deg),
                ("expect.max_hold_error", e.max_hold_error),
                ("expect.max_final_depth_error", e.max_final_depth_error),
                ("expect.min_final_depth_error", e.min_final_depth_error),
                ("expect.min_fault_dump_command", e.min_fault_dump_command),
            ] {
                if let Some(v) = v {
                    c.non_negative(k, v);
                }
            }
            for (k, names, known) in [
                ("expect.plant_events", &e.plant_events, EventKind::NAMES),
                (
                    "expect.no_plant_events",
                    &e.no_plant_events,
                    EventKind::NAMES,
                ),
                (
                    "expect.device_events",
                    &e.device_events,
                    DeviceEventKind::NAMES,
                ),
            ] {
                if let Some((i, reason)) = events::unknown_name(names, known) {
                    c.fail(&format!("{k}[{i}]"), reason);
                }
            }
            if !e.hil_only {
                for (k, given) in [
                    ("expect.device_events", !e.device_events.is_empty()),
                    ("expect.board_events", !e.board_events.is_empty()),
                    ("expect.failsafe_valves_shut", e.failsafe_valves_shut),
                    ("expect.nmea_all_intact_arrive", e.nmea_all_intact_arrive),
                ] {
                    if given {
                        c.fail(
                            k,
                            "only `bench run` can check this: set expect.hil_only = true".into(),
                        );
                    }
                }
            }
        }
        if c.first.is_none()
            && let Err(e) = self.fault_schedule()
        {
            c.fail(&e.key, e.reason);
        }
        if c.first.is_none() {
            self.check_bag_capacity(&mut c);
        }
        if c.first.is_none() {
            // A valve stuck open passes at most what it can.
            let m = Model::new(self);
            for (i, f) in self.faults.iter().enumerate() {
                let (Some(valve), Some(flow)) = (f.valve, f.flow) else {
                    continue;
                };
                let (name, max) = match valve {
                    Valve::Fill => ("vessel.gas.fill_max", m.fill_max),
                    Valve::Dump => ("vessel.gas.dump_max", m.dump_max),
                };
                if flow > max {
                    c.fail(
                        &format!("faults[{i}].flow"),
                        format!("{flow} Nm3/s is above the valve's capacity ({name} = {max})"),
                    );
                }
            }
        }
        c.first.map_or(Ok(()), Err)
    }

    /// The validated fault schedule of `[[faults]]` (always `Ok` for a loaded file).
    pub fn fault_schedule(&self) -> Result<FaultSchedule, FaultError> {
        FaultSchedule::from_specs(&self.faults)
    }

    /// The bags must be able to hold the vessel neutral at the seabed, or it can never rise.
    fn check_bag_capacity(&self, c: &mut Checks) {
        let m = Model::new(self);
        let neutral = m.neutral_volume(self.scenario.seabed_depth);
        if neutral.is_nan() || neutral <= 0.0 {
            c.fail(
                "vessel.displacement",
                format!(
                    "the structure floats by itself (submerged weight {:.0} N); nothing to raise",
                    m.submerged_weight(self.scenario.seabed_depth)
                ),
            );
        } else if self.vessel.bags.capacity <= neutral {
            c.fail(
                "vessel.bags.capacity",
                format!(
                    "{} m3 is below the neutral gas volume {:.3} m3 at the seabed",
                    self.vessel.bags.capacity, neutral
                ),
            );
        }
    }
}

/// The message on one line, prefixed by the line it points at when the parser gave a span.
fn with_line(text: &str, span: Option<std::ops::Range<usize>>, message: &str) -> String {
    let message = message.split_whitespace().collect::<Vec<_>>().join(" ");
    match span {
        Some(r) if r.start <= text.len() => {
            let line = text[..r.start].bytes().filter(|&b| b == b'\n').count() + 1;
            format!("line {line}: {message}")
        }
        _ => message,
    }
}

#[derive(Default)]
struct Checks {
    first: Option<(String, String)>,
}

impl Checks {
    fn fail(&mut self, key: &str, reason: String) {
        if self.first.is_none() {
            self.first = Some((key.to_owned(), reason));
        }
    }
    fn finite(&mut self, key: &str, x: f64) {
        if !x.is_finite() {
            self.fail(key, format!("must be a finite number (got {x})"));
        }
    }
    fn positive(&mut self, key: &str, x: f64) {
        if !(x.is_finite() && x > 0.0) {
            self.fail(key, format!("must be positive (got {x})"));
        }
    }
    fn negative(&mut self, key: &str, x: f64) {
        if !(x.is_finite() && x < 0.0) {
            self.fail(key, format!("must be negative (got {x})"));
        }
    }
    fn non_negative(&mut self, key: &str, x: f64) {
        if !(x.is_finite() && x >= 0.0) {
            self.fail(key, format!("must not be negative (got {x})"));
        }
    }
    fn non_positive(&mut self, key: &str, x: f64) {
        if !(x.is_finite() && x <= 0.0) {
            self.fail(
                key,
                format!("must not be positive (got {x}); damping opposes motion"),
            );
        }
    }
    fn range(&mut self, key: &str, x: f64, lo: f64, hi: f64) {
        if !(x.is_finite() && x >= lo && x <= hi) {
            self.fail(key, format!("must be between {lo} and {hi} (got {x})"));
        }
    }
}
