//! The sensors of MODEL.md section 6: each samples the true state at its own rate, adds seeded
//! noise and bias, quantises to its resolution and delivers the reading after its latency.
//!
//! Every sensor draws from its own ChaCha8 stream (the run's seed, one stream per sensor), so a
//! run is bit-for-bit repeatable and changing one sensor's settings leaves the others' noise as
//! it was.

use std::collections::VecDeque;

use protocols::sensor::{Measurement, Reading, SensorId};
use protocols::time::SimTime;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::{Channel, Sensors};

/// The true quantities the sensors measure at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurand {
    /// Absolute water pressure at the CG, Pa.
    pub hull_pressure: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate: f64,
    /// Heave acceleration, m/s2, positive down.
    pub heave_accel: f64,
    /// Absolute bag gas pressure, Pa.
    pub bag_pressure: f64,
    /// Gas volume over capacity.
    pub fill_fraction: f64,
    /// Relief valves spilling.
    pub relief_open: bool,
    /// Actual fill flow, Nm3/s.
    pub fill_flow: f64,
    /// Actual dump flow, Nm3/s.
    pub dump_flow: f64,
    /// Supply left, Nm3.
    pub supply_left: f64,
    /// Water temperature, deg C.
    pub water_temperature: f64,
}

struct Sensor {
    id: SensorId,
    enabled: bool,
    period_ns: u64,
    latency_ns: u64,
    next_sample: SimTime,
    rng: ChaCha8Rng,
    in_flight: VecDeque<(SimTime, Reading)>,
}

impl Sensor {
    fn new(id: SensorId, index: u64, seed: u64, rate: f64, latency: f64, enabled: bool) -> Sensor {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(index);
        let period_ns = ((1e9 / rate).round() as u64).max(1);
        Sensor {
            id,
            enabled,
            period_ns,
            latency_ns: (latency * 1e9).round() as u64,
            next_sample: SimTime::ZERO,
            rng,
            in_flight: VecDeque::new(),
        }
    }

    fn read(&mut self, ch: &Channel, truth: f64) -> f64 {
        let noise = if ch.noise > 0.0 {
            ch.noise * self.rng.sample::<f64, _>(StandardNormal)
        } else {
            0.0
        };
        quantise(truth + ch.bias + noise, ch.resolution)
    }
}

fn quantise(x: f64, step: f64) -> f64 {
    if step > 0.0 {
        (x / step).round() * step
    } else {
        x
    }
}

/// Later than any time a run reaches.
const NEVER: SimTime = SimTime(u64::MAX);

/// All the vessel's sensors.
pub struct SensorSuite {
    cfg: Sensors,
    sensors: Vec<Sensor>,
    /// The earliest `next_sample` of an enabled sensor, so `due` is one comparison per step.
    next_sample: SimTime,
    /// The earliest delivery time in flight, so `deliver` returns at once between readings.
    next_delivery: SimTime,
}

impl SensorSuite {
    /// The sensors of a scenario, seeded.
    pub fn new(cfg: &Sensors, seed: u64) -> SensorSuite {
        let sensors = cfg
            .timing()
            .iter()
            .enumerate()
            .map(|(i, t)| Sensor::new(t.id, i as u64, seed, t.rate, t.latency, t.enabled))
            .collect();
        let mut suite = SensorSuite {
            cfg: cfg.clone(),
            sensors,
            next_sample: SimTime::ZERO,
            next_delivery: NEVER,
        };
        suite.next_sample = suite.earliest_sample();
        suite
    }

    fn earliest_sample(&self) -> SimTime {
        self.sensors
            .iter()
            .filter(|s| s.enabled)
            .map(|s| s.next_sample)
            .min()
            .unwrap_or(NEVER)
    }

    fn earliest_delivery(&self) -> SimTime {
        self.sensors
            .iter()
            .filter_map(|s| s.in_flight.front().map(|f| f.0))
            .min()
            .unwrap_or(NEVER)
    }

    /// Whether any sensor samples at `now`; the plant computes the measurand only then.
    #[inline]
    pub fn due(&self, now: SimTime) -> bool {
        self.next_sample <= now
    }

    /// Samples every sensor that is due at `now` from `truth`.
    pub fn sample(&mut self, now: SimTime, truth: &Measurand) {
        let cfg = &self.cfg;
        for s in &mut self.sensors {
            if !s.enabled || s.next_sample > now {
                continue;
            }
            // Catch up whole periods so a long step never bursts readings.
            while s.next_sample <= now {
                s.next_sample = s.next_sample.plus_nanos(s.period_ns);
            }
            let value = match s.id {
                SensorId::HullPressure => Measurement::HullPressure {
                    pressure: s.read(&cfg.hull_pressure.pressure, truth.hull_pressure),
                },
                SensorId::Attitude => {
                    let a = &cfg.attitude;
                    Measurement::Attitude {
                        pitch: s.read(&a.pitch, truth.pitch.to_degrees()).to_radians(),
                        roll: s.read(&a.roll, 0.0).to_radians(),
                        pitch_rate: s
                            .read(&a.pitch_rate, truth.pitch_rate.to_degrees())
                            .to_radians(),
                        heave_accel: s.read(&a.heave_accel, truth.heave_accel),
                    }
                }
                SensorId::BagStatus => {
                    let b = &cfg.bag_status;
                    Measurement::BagStatus {
                        pressure: s.read(&b.pressure, truth.bag_pressure),
                        fill_fraction: s
                            .read(&b.fill_fraction, truth.fill_fraction)
                            .clamp(0.0, 1.0),
                        relief_open: truth.relief_open,
                    }
                }
                SensorId::GasLine => {
                    let gl = &cfg.gas_line;
                    let rel = |s: &mut Sensor, x: f64| {
                        let ch = Channel {
                            noise: gl.flow.noise * x.abs(),
                            ..gl.flow
                        };
                        s.read(&ch, x).max(0.0)
                    };
                    Measurement::GasLine {
                        fill_flow: rel(s, truth.fill_flow),
                        dump_flow: rel(s, truth.dump_flow),
                        supply_left: s.read(&gl.supply, truth.supply_left).max(0.0),
                    }
                }
                SensorId::WaterTemperature => Measurement::WaterTemperature {
                    celsius: s.read(&cfg.water_temperature.temperature, truth.water_temperature),
                },
            };
            let reading = Reading {
                sampled_at: now,
                value,
            };
            s.in_flight
                .push_back((now.plus_nanos(s.latency_ns), reading));
        }
        self.next_sample = self.earliest_sample();
        self.next_delivery = self.earliest_delivery();
    }

    /// Moves every reading whose latency has elapsed by `now` into `out`.
    #[inline]
    pub fn deliver(&mut self, now: SimTime, out: &mut Vec<Reading>) {
        if now < self.next_delivery {
            return;
        }
        self.deliver_all(now, out);
    }

    #[inline(never)]
    fn deliver_all(&mut self, now: SimTime, out: &mut Vec<Reading>) {
        for s in &mut self.sensors {
            while let Some(&(at, r)) = s.in_flight.front() {
                if at > now {
                    break;
                }
                s.in_flight.pop_front();
                out.push(r);
            }
        }
        self.next_delivery = self.earliest_delivery();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> Measurand {
        Measurand {
            hull_pressure: 400_000.0,
            pitch: 0.01,
            pitch_rate: 0.0,
            heave_accel: 0.0,
            bag_pressure: 390_000.0,
            fill_fraction: 0.2,
            relief_open: false,
            fill_flow: 0.15,
            dump_flow: 0.0,
            supply_left: 50.0,
            water_temperature: 10.0,
        }
    }

    fn run(seed: u64, cfg: &Sensors) -> Vec<Reading> {
        let mut suite = SensorSuite::new(cfg, seed);
        let mut out = Vec::new();
        for ms in 0..=2000u64 {
            let now = SimTime::from_nanos(ms * 1_000_000);
            if suite.due(now) {
                suite.sample(now, &truth());
            }
            suite.deliver(now, &mut out);
        }
        out
    }

    #[test]
    fn each_sensor_reports_at_its_rate_after_its_latency() {
        let cfg = Sensors::default();
        let out = run(7, &cfg);
        let count = |id| out.iter().filter(|r| r.value.sensor() == id).count();
        // 0 .. 2 s inclusive, each delivered by 2 s: 20 Hz with 5 ms latency gives 40 (the 41st
        // sample, at 2.000 s, is still in flight).
        assert_eq!(count(SensorId::HullPressure), 40);
        assert_eq!(count(SensorId::Attitude), 100);
        assert_eq!(count(SensorId::BagStatus), 20);
        assert_eq!(count(SensorId::GasLine), 20);
        assert_eq!(count(SensorId::WaterTemperature), 2);
    }

    #[test]
    fn same_seed_same_noise_other_seed_other_noise() {
        let cfg = Sensors::default();
        assert_eq!(run(3, &cfg), run(3, &cfg));
        assert_ne!(run(3, &cfg), run(4, &cfg));
    }

    #[test]
    fn noise_has_the_configured_spread_and_readings_are_quantised() {
        let cfg = Sensors::default();
        let mut suite = SensorSuite::new(&cfg, 11);
        let mut out = Vec::new();
        for k in 0..20_000u64 {
            let now = SimTime::from_nanos(k * 50_000_000);
            suite.sample(now, &truth());
            suite.deliver(now.plus_nanos(1_000_000_000), &mut out);
        }
        let p: Vec<f64> = out
            .iter()
            .filter_map(|r| match r.value {
                Measurement::HullPressure { pressure } => Some(pressure),
                _ => None,
            })
            .collect();
        let mean = p.iter().sum::<f64>() / p.len() as f64;
        let sd = (p.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / p.len() as f64).sqrt();
        assert!((mean - 400_000.0).abs() < 2.0, "mean {mean}");
        assert!((sd - 50.0).abs() < 2.0, "sd {sd}");
        assert!(
            p.iter().all(|x| (x - x.round()).abs() < 1e-6),
            "1 Pa resolution"
        );
    }

    #[test]
    fn a_disabled_sensor_is_silent() {
        let mut cfg = Sensors::default();
        cfg.bag_status.enabled = false;
        let out = run(1, &cfg);
        assert!(out.iter().all(|r| r.value.sensor() != SensorId::BagStatus));
        assert!(
            out.iter()
                .any(|r| r.value.sensor() == SensorId::HullPressure)
        );
    }
}
