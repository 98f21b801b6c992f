//! The sensors of MODEL.md section 6: each samples the true state at its own rate, adds seeded
//! noise and bias, quantises to its resolution and delivers the reading after its latency.
//!
//! Every sensor draws from its own ChaCha8 stream (the run's seed, one stream per sensor), so a
//! run is bit-for-bit repeatable and changing one sensor's settings leaves the others' noise as
//! it was. The serial backup devices (`backup_hull_pressure`, `backup_attitude`) have streams of
//! their own after the CAN sensors' five, and are delivered apart from them.
//!
//! The sensor faults of the run's [`FaultSchedule`] act on each sample taken in their window,
//! after the sensor's own noise (which is drawn whatever the fault, so the stream stays aligned);
//! the faults' random effects draw from streams of their own ([`crate::rng::fault_rng`]).

use std::collections::VecDeque;

use protocols::sensor::{Measurement, Reading};
use protocols::time::SimTime;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::{Channel, Sensors};
use crate::faults::{FaultSchedule, SensorFault, Window};
pub use crate::ids::SensorDevice;
use crate::rng::{fault_rng, sensor_rng};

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

/// A sensor fault of the schedule with its own state.
struct ActiveFault {
    window: Window,
    channel: Option<String>,
    fault: SensorFault,
    rng: ChaCha8Rng,
    /// `stuck`: the value held since the window began.
    frozen: Option<Measurement>,
    /// `slow`: samples owed, `1 / factor` more at each sample; one is sent when a whole one is
    /// owed (so any factor above 1 thins the stream, to `rate / factor` on average).
    credit: f64,
}

struct Sensor {
    device: SensorDevice,
    enabled: bool,
    period_ns: u64,
    latency_ns: u64,
    next_sample: SimTime,
    rng: ChaCha8Rng,
    in_flight: VecDeque<(SimTime, Reading)>,
    faults: Vec<ActiveFault>,
    /// The last value sent on its way, and when it was sampled (for `stuck` and `slow`).
    last_sent: Option<(SimTime, Measurement)>,
}

impl Sensor {
    fn new(
        device: SensorDevice,
        index: u64,
        seed: u64,
        rate: f64,
        latency: f64,
        enabled: bool,
    ) -> Sensor {
        let rng = sensor_rng(seed, index);
        let period_ns = ((1e9 / rate).round() as u64).max(1);
        Sensor {
            device,
            enabled,
            period_ns,
            latency_ns: (latency * 1e9).round() as u64,
            next_sample: SimTime::ZERO,
            rng,
            in_flight: VecDeque::new(),
            faults: Vec::new(),
            last_sent: None,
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

    /// The faults' verdict on the sample `m` taken at `now`: the value to send and its extra
    /// latency, or `None` to send nothing.
    fn apply_faults(&mut self, now: SimTime, mut m: Measurement) -> Option<(Measurement, u64)> {
        let mut drop = false;
        let mut extra_ns = 0u64;
        let last_sent = self.last_sent;
        for f in &mut self.faults {
            if !f.window.contains(now) {
                f.frozen = None;
                f.credit = 0.0;
                continue;
            }
            let since = (now.as_nanos() - f.window.start.as_nanos()) as f64 * 1e-9;
            let ch = f.channel.as_deref();
            let rng = &mut f.rng;
            match f.fault {
                SensorFault::Off => drop = true,
                SensorFault::Stuck => {
                    m = *f.frozen.get_or_insert(last_sent.map_or(m, |l| l.1));
                }
                SensorFault::Garbage { non_finite } => map_channels(&mut m, ch, |x| {
                    if rng.random::<f64>() < non_finite {
                        [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][rng.random_range(0..3usize)]
                    } else {
                        // Another fault before this one may have made the value non-finite
                        // or huge: the span stays finite, so the draw cannot fail.
                        let span = if x.is_finite() {
                            (10.0 * x.abs()).clamp(1000.0, 1e300)
                        } else {
                            1000.0
                        };
                        rng.random_range(-span..span)
                    }
                }),
                SensorFault::Wrong { offset, scale } => {
                    map_channels(&mut m, ch, |x| x * scale + offset)
                }
                SensorFault::Slow { factor } => {
                    f.credit += 1.0 / factor;
                    if f.credit >= 1.0 - 1e-9 {
                        f.credit -= 1.0;
                    } else {
                        drop = true;
                    }
                }
                SensorFault::Delayed { delay } => extra_ns += (delay * 1e9).round() as u64,
                SensorFault::Intermittent {
                    probability,
                    period,
                    duty,
                } => {
                    let off = if period > 0.0 {
                        (since / period).fract() >= duty
                    } else {
                        rng.random::<f64>() < probability
                    };
                    drop |= off;
                }
                SensorFault::Noise { std } => map_channels(&mut m, ch, |x| {
                    x + std * rng.sample::<f64, _>(StandardNormal)
                }),
                SensorFault::Bias { offset } => map_channels(&mut m, ch, |x| x + offset),
                SensorFault::Drift { rate } => map_channels(&mut m, ch, |x| x + rate * since),
            }
        }
        if drop {
            None
        } else {
            self.last_sent = Some((now, m));
            Some((m, extra_ns))
        }
    }
}

/// Applies `f` to the channels of `m` (only `only` when given), in the units of the scenario's
/// `[sensors.*]` sections: angles in degrees, rates in deg/s.
fn map_channels(m: &mut Measurement, only: Option<&str>, mut f: impl FnMut(f64) -> f64) {
    fn on(only: Option<&str>, name: &str, x: &mut f64, f: &mut impl FnMut(f64) -> f64) {
        if only.is_none_or(|c| c == name) {
            *x = f(*x);
        }
    }
    fn deg(only: Option<&str>, name: &str, x: &mut f64, f: &mut impl FnMut(f64) -> f64) {
        if only.is_none_or(|c| c == name) {
            *x = f(x.to_degrees()).to_radians();
        }
    }
    let f = &mut f;
    match m {
        Measurement::HullPressure { pressure } => on(only, "pressure", pressure, f),
        Measurement::Attitude {
            pitch,
            roll,
            pitch_rate,
            heave_accel,
        } => {
            deg(only, "pitch", pitch, f);
            deg(only, "roll", roll, f);
            deg(only, "pitch_rate", pitch_rate, f);
            on(only, "heave_accel", heave_accel, f);
        }
        Measurement::Inclination { pitch, roll } => {
            deg(only, "pitch", pitch, f);
            deg(only, "roll", roll, f);
        }
        Measurement::BagStatus {
            pressure,
            fill_fraction,
            ..
        } => {
            on(only, "pressure", pressure, f);
            on(only, "fill_fraction", fill_fraction, f);
        }
        Measurement::GasLine {
            fill_flow,
            dump_flow,
            supply_left,
        } => {
            on(only, "fill_flow", fill_flow, f);
            on(only, "dump_flow", dump_flow, f);
            on(only, "supply_left", supply_left, f);
        }
        Measurement::WaterTemperature { celsius } => on(only, "celsius", celsius, f),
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
    /// The sensors of a scenario, seeded, without faults.
    pub fn new(cfg: &Sensors, seed: u64) -> SensorSuite {
        Self::with_faults(cfg, seed, &FaultSchedule::default())
    }

    /// The sensors of a scenario, seeded, with the sensor faults of `faults`.
    pub fn with_faults(cfg: &Sensors, seed: u64, faults: &FaultSchedule) -> SensorSuite {
        let sensors = cfg
            .device_timing()
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let mut s = Sensor::new(t.device, i as u64, seed, t.rate, t.latency, t.enabled);
                s.faults = faults
                    .sensor_faults(t.device)
                    .map(|(f, channel, fault)| ActiveFault {
                        window: f.window,
                        channel: channel.map(str::to_owned),
                        fault,
                        rng: fault_rng(seed, f.index),
                        frozen: None,
                        credit: 0.0,
                    })
                    .collect();
                s
            })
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

    /// The earliest time at which a sensor samples or a reading is delivered: before it,
    /// [`SensorSuite::due`] is false and [`SensorSuite::deliver`] gives nothing.
    #[inline]
    pub fn next_instant(&self) -> SimTime {
        self.next_sample.min(self.next_delivery)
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
            let value = match s.device {
                SensorDevice::HullPressure => Measurement::HullPressure {
                    pressure: s.read(&cfg.hull_pressure.pressure, truth.hull_pressure),
                },
                SensorDevice::Attitude => {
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
                SensorDevice::BagStatus => {
                    let b = &cfg.bag_status;
                    Measurement::BagStatus {
                        pressure: s.read(&b.pressure, truth.bag_pressure),
                        fill_fraction: s
                            .read(&b.fill_fraction, truth.fill_fraction)
                            .clamp(0.0, 1.0),
                        relief_open: truth.relief_open,
                    }
                }
                SensorDevice::GasLine => {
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
                SensorDevice::WaterTemperature => Measurement::WaterTemperature {
                    celsius: s.read(&cfg.water_temperature.temperature, truth.water_temperature),
                },
                SensorDevice::BackupHullPressure => Measurement::HullPressure {
                    pressure: s.read(&cfg.backup_hull_pressure.pressure, truth.hull_pressure),
                },
                SensorDevice::BackupAttitude => {
                    let a = &cfg.backup_attitude;
                    Measurement::Inclination {
                        pitch: s.read(&a.pitch, truth.pitch.to_degrees()).to_radians(),
                        roll: s.read(&a.roll, 0.0).to_radians(),
                    }
                }
            };
            let (value, extra_ns) = if s.faults.is_empty() {
                (value, 0)
            } else {
                match s.apply_faults(now, value) {
                    Some(v) => v,
                    None => continue,
                }
            };
            let reading = Reading {
                sampled_at: now,
                value,
            };
            s.in_flight
                .push_back((now.plus_nanos(s.latency_ns + extra_ns), reading));
        }
        self.next_sample = self.earliest_sample();
        self.next_delivery = self.earliest_delivery();
    }

    /// Moves every reading whose latency has elapsed by `now` into `out` (the CAN sensors) and
    /// `backup` (the serial backup devices). A device delivers in the order it sampled.
    #[inline]
    pub fn deliver(&mut self, now: SimTime, out: &mut Vec<Reading>, backup: &mut Vec<Reading>) {
        if now < self.next_delivery {
            return;
        }
        self.deliver_all(now, out, backup);
    }

    #[inline(never)]
    fn deliver_all(&mut self, now: SimTime, out: &mut Vec<Reading>, backup: &mut Vec<Reading>) {
        for s in &mut self.sensors {
            let to = if s.device.is_backup() {
                &mut *backup
            } else {
                &mut *out
            };
            while let Some(&(at, r)) = s.in_flight.front() {
                if at > now {
                    break;
                }
                s.in_flight.pop_front();
                to.push(r);
            }
        }
        self.next_delivery = self.earliest_delivery();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::sensor::SensorId;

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
            suite.deliver(now, &mut out, &mut Vec::new());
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
            suite.deliver(now.plus_nanos(1_000_000_000), &mut out, &mut Vec::new());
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

#[cfg(test)]
mod fault_tests {
    use super::*;
    use crate::faults::FaultSpec;
    use protocols::sensor::SensorId;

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

    /// 0 .. 20 s at 1 kHz; (CAN readings, backup readings).
    fn run_with(specs: &[FaultSpec], seed: u64) -> (Vec<Reading>, Vec<Reading>) {
        let schedule = FaultSchedule::from_specs(specs).unwrap();
        let mut suite = SensorSuite::with_faults(&Sensors::default(), seed, &schedule);
        let (mut out, mut backup) = (Vec::new(), Vec::new());
        for ms in 0..=20_000u64 {
            let now = SimTime::from_nanos(ms * 1_000_000);
            if suite.due(now) {
                suite.sample(now, &truth());
            }
            suite.deliver(now, &mut out, &mut backup);
        }
        (out, backup)
    }

    fn spec(device: SensorDevice, mode: &str) -> FaultSpec {
        FaultSpec {
            start: 5.0,
            end: Some(10.0),
            sensor: Some(device),
            mode: mode.into(),
            ..FaultSpec::default()
        }
    }

    fn pressures(r: &[Reading]) -> Vec<(f64, f64)> {
        r.iter()
            .filter_map(|r| match r.value {
                Measurement::HullPressure { pressure } => {
                    Some((r.sampled_at.as_secs_f64(), pressure))
                }
                _ => None,
            })
            .collect()
    }

    fn within(p: &[(f64, f64)], a: f64, b: f64) -> Vec<(f64, f64)> {
        p.iter().copied().filter(|x| x.0 >= a && x.0 < b).collect()
    }

    #[test]
    fn without_faults_the_streams_are_those_of_the_plain_suite() {
        let mut plain = SensorSuite::new(&Sensors::default(), 9);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for ms in 0..=20_000u64 {
            let now = SimTime::from_nanos(ms * 1_000_000);
            if plain.due(now) {
                plain.sample(now, &truth());
            }
            plain.deliver(now, &mut a, &mut b);
        }
        assert_eq!(run_with(&[], 9), (a, b));
    }

    #[test]
    fn backups_report_at_10_hz_apart_from_the_can_sensors() {
        let (out, backup) = run_with(&[], 1);
        assert!(
            out.iter()
                .all(|r| !matches!(r.value, Measurement::Inclination { .. }))
        );
        let incl = backup
            .iter()
            .filter(|r| matches!(r.value, Measurement::Inclination { .. }))
            .count();
        let hp = pressures(&backup).len();
        // 0 .. 20 s, 10 Hz, 20 ms latency: 200 each (the sample at 20.000 s is in flight).
        assert_eq!((incl, hp), (200, 200));
        let p = pressures(&backup);
        let mean = p.iter().map(|x| x.1).sum::<f64>() / p.len() as f64;
        assert!((mean - 400_000.0).abs() < 20.0, "mean {mean}");
    }

    #[test]
    fn a_fault_changes_only_its_window_and_its_sensor() {
        let mut f = spec(SensorDevice::HullPressure, "noise");
        f.std = Some(500.0);
        let (plain, plain_b) = run_with(&[], 4);
        let (faulty, faulty_b) = run_with(&[f], 4);
        let (p, q) = (pressures(&plain), pressures(&faulty));
        assert_eq!(within(&p, 0.0, 5.0), within(&q, 0.0, 5.0));
        assert_eq!(within(&p, 10.0, 30.0), within(&q, 10.0, 30.0));
        assert_ne!(within(&p, 5.0, 10.0), within(&q, 5.0, 10.0));
        let others = |r: &[Reading]| {
            r.iter()
                .filter(|r| r.value.sensor() != SensorId::HullPressure)
                .copied()
                .collect::<Vec<_>>()
        };
        assert_eq!(others(&plain), others(&faulty));
        assert_eq!(plain_b, faulty_b);
        // The extra noise has about the given spread.
        let w = within(&q, 5.0, 10.0);
        let m = w.iter().map(|x| x.1).sum::<f64>() / w.len() as f64;
        let sd = (w.iter().map(|x| (x.1 - m).powi(2)).sum::<f64>() / w.len() as f64).sqrt();
        assert!(
            (sd - (500.0f64.powi(2) + 50.0f64.powi(2)).sqrt()).abs() < 80.0,
            "sd {sd}"
        );
    }

    #[test]
    fn off_silences_the_window() {
        let (out, _) = run_with(&[spec(SensorDevice::HullPressure, "off")], 2);
        let p = pressures(&out);
        assert!(within(&p, 5.0, 10.0).is_empty());
        assert_eq!(within(&p, 0.0, 5.0).len(), 100);
        assert_eq!(within(&p, 10.0, 15.0).len(), 100);
    }

    #[test]
    fn stuck_repeats_the_last_value_before_the_window() {
        let (out, _) = run_with(&[spec(SensorDevice::HullPressure, "stuck")], 2);
        let p = pressures(&out);
        let last = within(&p, 0.0, 5.0).last().unwrap().1;
        let w = within(&p, 5.0, 10.0);
        assert_eq!(w.len(), 100);
        assert!(w.iter().all(|x| x.1 == last));
        let after = within(&p, 10.0, 15.0);
        assert!(after.iter().any(|x| x.1 != last));
    }

    #[test]
    fn garbage_gives_wild_and_non_finite_values() {
        let mut f = spec(SensorDevice::HullPressure, "garbage");
        f.probability = Some(0.3);
        let (out, _) = run_with(&[f], 2);
        let w = within(&pressures(&out), 5.0, 10.0);
        let nonfinite = w.iter().filter(|x| !x.1.is_finite()).count();
        assert!((15..=45).contains(&nonfinite), "{nonfinite} of {}", w.len());
        // Uniform within ten times the value's magnitude.
        assert!(
            w.iter()
                .filter(|x| x.1.is_finite())
                .all(|x| x.1.abs() <= 4.1e6)
        );
        assert!(
            w.iter()
                .any(|x| x.1.is_finite() && (x.1 - 400_000.0).abs() > 100_000.0)
        );
    }

    #[test]
    fn garbage_after_an_infinite_or_huge_value_does_not_panic() {
        // The first fault makes every value non-finite, the second draws garbage from it.
        let mut all_bad = spec(SensorDevice::HullPressure, "garbage");
        all_bad.probability = Some(1.0);
        let mut finite = spec(SensorDevice::HullPressure, "garbage");
        finite.probability = Some(0.0);
        let (out, _) = run_with(&[all_bad, finite.clone()], 2);
        let w = within(&pressures(&out), 5.0, 10.0);
        assert_eq!(w.len(), 100);
        assert!(w.iter().all(|x| x.1.is_finite() && x.1.abs() <= 1000.0));
        // A scale that overflows to infinity, then garbage: finite values again.
        let mut wrong = spec(SensorDevice::HullPressure, "wrong");
        wrong.scale = Some(1e308);
        let (out, _) = run_with(&[wrong, finite.clone()], 2);
        let w = within(&pressures(&out), 5.0, 10.0);
        assert_eq!(w.len(), 100);
        assert!(w.iter().all(|x| x.1.is_finite()), "{w:?}");
        // Huge but finite: the span is capped, the draw finite.
        let mut huge = spec(SensorDevice::HullPressure, "wrong");
        huge.scale = Some(1e303);
        let (out, _) = run_with(&[huge, finite], 2);
        let w = within(&pressures(&out), 5.0, 10.0);
        assert!(w.iter().all(|x| x.1.is_finite() && x.1.abs() <= 1e300));
    }

    #[test]
    fn wrong_bias_and_drift_offset_the_value() {
        let mean = |w: &[(f64, f64)]| w.iter().map(|x| x.1).sum::<f64>() / w.len() as f64;
        let mut wrong = spec(SensorDevice::HullPressure, "wrong");
        wrong.scale = Some(1.1);
        wrong.offset = Some(-1000.0);
        let (out, _) = run_with(&[wrong], 3);
        let m = mean(&within(&pressures(&out), 5.0, 10.0));
        assert!((m - (440_000.0 - 1000.0)).abs() < 30.0, "wrong: {m}");

        let mut bias = spec(SensorDevice::HullPressure, "bias");
        bias.offset = Some(2000.0);
        let (out, _) = run_with(&[bias], 3);
        let m = mean(&within(&pressures(&out), 5.0, 10.0));
        assert!((m - 402_000.0).abs() < 30.0, "bias: {m}");

        let mut drift = spec(SensorDevice::HullPressure, "drift");
        drift.rate = Some(1000.0); // Pa/s: 5000 Pa by the end of the window
        let (out, _) = run_with(&[drift], 3);
        let p = pressures(&out);
        let early = mean(&within(&p, 5.0, 6.0));
        let late = mean(&within(&p, 9.0, 10.0));
        // Samples every 50 ms: the mean offset over [5, 6) s is 475 Pa, over [9, 10) s 4475 Pa.
        assert!((early - 400_475.0).abs() < 40.0, "drift early {early}");
        assert!((late - 404_475.0).abs() < 40.0, "drift late {late}");
    }

    #[test]
    fn a_channel_fault_leaves_the_other_channels_and_works_in_degrees() {
        let mut f = spec(SensorDevice::Attitude, "bias");
        f.channel = Some("pitch".into());
        f.offset = Some(2.0); // deg
        let (plain, _) = run_with(&[], 5);
        let (faulty, _) = run_with(&[f], 5);
        let att = |r: &[Reading]| {
            r.iter()
                .filter_map(|r| match r.value {
                    Measurement::Attitude {
                        pitch, pitch_rate, ..
                    } if (5.0..10.0).contains(&r.sampled_at.as_secs_f64()) => {
                        Some((pitch, pitch_rate))
                    }
                    _ => None,
                })
                .collect::<Vec<_>>()
        };
        let (a, b) = (att(&plain), att(&faulty));
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.1, y.1);
            assert!((y.0 - x.0 - 2f64.to_radians()).abs() < 1e-12);
        }
    }

    #[test]
    fn slow_divides_the_rate_and_delayed_adds_latency() {
        let mut slow = spec(SensorDevice::HullPressure, "slow");
        slow.factor = Some(4.0);
        let (out, _) = run_with(&[slow], 6);
        assert_eq!(within(&pressures(&out), 5.0, 10.0).len(), 25);
        // A factor below 1.5 thins the stream too: 100 samples in the window, 80 sent.
        let mut slower = spec(SensorDevice::HullPressure, "slow");
        slower.factor = Some(1.25);
        let (out, _) = run_with(&[slower], 6);
        assert_eq!(within(&pressures(&out), 5.0, 10.0).len(), 80);

        let mut delayed = spec(SensorDevice::BackupHullPressure, "delayed");
        delayed.delay = Some(0.5);
        let schedule = FaultSchedule::from_specs(&[delayed]).unwrap();
        let mut suite = SensorSuite::with_faults(&Sensors::default(), 6, &schedule);
        let (mut out, mut backup) = (Vec::new(), Vec::new());
        let mut lag = Vec::new();
        for ms in 0..=20_000u64 {
            let now = SimTime::from_nanos(ms * 1_000_000);
            if suite.due(now) {
                suite.sample(now, &truth());
            }
            backup.clear();
            suite.deliver(now, &mut out, &mut backup);
            for r in &backup {
                if matches!(r.value, Measurement::HullPressure { .. }) {
                    lag.push((
                        r.sampled_at.as_secs_f64(),
                        now.as_secs_f64() - r.sampled_at.as_secs_f64(),
                    ));
                }
            }
        }
        for (t, l) in lag {
            let want = if (5.0..10.0).contains(&t) { 0.52 } else { 0.02 };
            // A reading sampled just after the window waits behind the delayed ones.
            if !(10.0..10.6).contains(&t) {
                assert!((l - want).abs() < 1e-9, "at {t}: {l}");
            }
        }
    }

    #[test]
    fn intermittent_drops_at_random_or_periodically() {
        let mut random = spec(SensorDevice::HullPressure, "intermittent");
        random.probability = Some(0.5);
        let (out, _) = run_with(&[random], 8);
        let n = within(&pressures(&out), 5.0, 10.0).len();
        assert!((30..=70).contains(&n), "{n} of 100 kept");

        let mut periodic = spec(SensorDevice::HullPressure, "intermittent");
        periodic.period = Some(1.0);
        periodic.duty = Some(0.25);
        let (out, _) = run_with(&[periodic], 8);
        let w = within(&pressures(&out), 5.0, 10.0);
        assert_eq!(w.len(), 25);
        assert!(w.iter().all(|x| (x.0 - 5.0).fract() < 0.25));
    }

    #[test]
    fn faults_are_deterministic_per_seed() {
        let mut f = spec(SensorDevice::BackupAttitude, "garbage");
        f.probability = Some(0.1);
        // Garbage holds NaNs, which are never equal: compare the printed readings.
        let text = |seed| format!("{:?}", run_with(std::slice::from_ref(&f), seed));
        let a = text(1);
        assert!(a.contains("NaN") || a.contains("inf"));
        assert_eq!(a, text(1));
        assert_ne!(a, text(2));
    }
}
