//! Depth and heave-speed estimation from the hull pressure and the IMU's heave acceleration: a
//! two-state Kalman filter (depth, heave speed) driven by the measured acceleration and corrected
//! by each pressure reading. Pure: readings in, estimate out.

/// The filter's tuning, from the sensors' noise figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorNoise {
    /// Standard deviation of the depth from one pressure reading, m.
    pub depth: f64,
    /// Standard deviation of one acceleration reading, m/s2.
    pub accel: f64,
}

/// Depth and heave speed with their covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthEstimator {
    noise: EstimatorNoise,
    /// Depth, m.
    pub depth: f64,
    /// Heave speed, m/s, positive down.
    pub speed: f64,
    p: [[f64; 2]; 2],
    last_accel_at: Option<f64>,
    initialised: bool,
}

impl DepthEstimator {
    /// A filter with no reading yet.
    pub fn new(noise: EstimatorNoise) -> Self {
        DepthEstimator {
            noise,
            depth: 0.0,
            speed: 0.0,
            p: [[1e6, 0.0], [0.0, 1.0]],
            last_accel_at: None,
            initialised: false,
        }
    }

    /// Whether a depth reading has arrived.
    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Propagates with an acceleration reading taken at time `t` (s).
    pub fn accel(&mut self, t: f64, a: f64) {
        let Some(t0) = self.last_accel_at.replace(t) else {
            return;
        };
        let dt = t - t0;
        if dt.is_nan() || dt <= 0.0 || dt >= 1.0 || !self.initialised {
            return;
        }
        self.depth += self.speed * dt + 0.5 * a * dt * dt;
        self.speed += a * dt;
        // P = F P F^T + G G^T q, F = [[1, dt], [0, 1]], G = [dt^2 / 2, dt].
        let q = self.noise.accel * self.noise.accel;
        let [[p00, p01], [p10, p11]] = self.p;
        let n00 = p00 + dt * (p01 + p10) + dt * dt * p11;
        let n01 = p01 + dt * p11;
        let n11 = p11;
        let (g0, g1) = (0.5 * dt * dt, dt);
        self.p = [
            [n00 + g0 * g0 * q, n01 + g0 * g1 * q],
            [n01 + g0 * g1 * q, n11 + g1 * g1 * q],
        ];
    }

    /// Corrects with a depth measurement, m.
    pub fn depth_reading(&mut self, z: f64) {
        if !self.initialised {
            self.depth = z;
            self.speed = 0.0;
            let r = self.noise.depth * self.noise.depth;
            self.p = [[r, 0.0], [0.0, 0.01]];
            self.initialised = true;
            return;
        }
        let r = self.noise.depth * self.noise.depth;
        let [[p00, p01], [p10, p11]] = self.p;
        let s = p00 + r;
        let (k0, k1) = (p00 / s, p10 / s);
        let e = z - self.depth;
        self.depth += k0 * e;
        self.speed += k1 * e;
        self.p = [
            [(1.0 - k0) * p00, (1.0 - k0) * p01],
            [p10 - k1 * p00, p11 - k1 * p01],
        ];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracks_a_constant_ascent() {
        let mut f = DepthEstimator::new(EstimatorNoise {
            depth: 0.005,
            accel: 0.02,
        });
        // Rising at 0.1 m/s from 30 m, no acceleration: IMU at 50 Hz, pressure at 20 Hz.
        for k in 0..=5000u32 {
            let t = k as f64 * 0.002;
            if k % 10 == 0 {
                f.accel(t, 0.0);
            }
            if k % 25 == 0 {
                f.depth_reading(30.0 - 0.1 * t);
            }
        }
        assert!((f.depth - 29.0).abs() < 0.01, "{}", f.depth);
        assert!((f.speed + 0.1).abs() < 0.005, "{}", f.speed);
    }
}

/// The gas in the bags, in free-gas Nm3: integrated from the gas line's flow meters between
/// bag readings and corrected by each bag reading (fill fraction times capacity, at the bag
/// pressure), a scalar Kalman filter. The flow meters are smooth but drift; the fill fraction is
/// absolute but noisy; together they give a volume fit for a high-gain law.
#[derive(Debug, Clone, PartialEq)]
pub struct GasEstimator {
    /// Standard deviation of one fill-fraction reading, as free gas at 1 atm per unit fraction
    /// is `capacity * p_bag / p_atm`; this is the fraction's own noise.
    fraction_noise: f64,
    /// Random-walk rate of the flow integration, Nm3/s per sqrt(s).
    flow_noise: f64,
    capacity: f64,
    p_atm: f64,
    n: f64,
    var: f64,
    flow: f64,
    last_flow_at: Option<f64>,
    bag_pressure: Option<f64>,
    initialised: bool,
}

impl GasEstimator {
    /// A filter for bags of `capacity` m3; `fraction_noise` is the fill fraction's standard
    /// deviation, `flow_noise` the flow meters' (Nm3/s).
    pub fn new(capacity: f64, p_atm: f64, fraction_noise: f64, flow_noise: f64) -> Self {
        GasEstimator {
            fraction_noise: fraction_noise.max(1e-6),
            flow_noise: flow_noise.max(1e-5),
            capacity,
            p_atm,
            n: 0.0,
            var: 1e6,
            flow: 0.0,
            last_flow_at: None,
            bag_pressure: None,
            initialised: false,
        }
    }

    fn advance(&mut self, t: f64) {
        if let Some(t0) = self.last_flow_at {
            let dt = t - t0;
            if dt > 0.0 && dt < 10.0 {
                self.n = (self.n + self.flow * dt).max(0.0);
                self.var += self.flow_noise * self.flow_noise * dt;
                self.last_flow_at = Some(t);
            }
        }
    }

    /// Net measured flow (fill minus dump, Nm3/s) read at `t` (s).
    pub fn flow_reading(&mut self, t: f64, net_flow: f64) {
        if self.last_flow_at.is_none() {
            self.last_flow_at = Some(t);
        }
        self.advance(t);
        self.flow = net_flow;
    }

    /// A bag reading at `t`: pressure (Pa), fill fraction and whether the relief is open.
    pub fn bag_reading(&mut self, t: f64, pressure: f64, fill_fraction: f64, relief_open: bool) {
        if pressure.is_nan() || pressure <= 0.0 {
            return;
        }
        self.advance(t);
        self.bag_pressure = Some(pressure);
        let scale = self.capacity * pressure / self.p_atm;
        let meas = fill_fraction * scale;
        let r = (self.fraction_noise * scale).powi(2);
        if !self.initialised || relief_open {
            // The first reading, or the relief spilling (gas the meters do not see): trust it.
            self.n = meas;
            self.var = r;
            self.initialised = true;
            return;
        }
        let k = self.var / (self.var + r);
        self.n += k * (meas - self.n);
        self.var *= 1.0 - k;
    }

    /// The estimated gas volume at the bags' depth, m3, once a bag reading has arrived.
    pub fn volume(&self) -> Option<f64> {
        let p = self.bag_pressure?;
        self.initialised
            .then(|| (self.n * self.p_atm / p).min(self.capacity))
    }

    /// The estimated free gas, Nm3.
    pub fn free_gas(&self) -> f64 {
        self.n
    }
}

#[cfg(test)]
mod gas_tests {
    use super::*;

    #[test]
    fn smooths_the_fill_fraction_and_follows_the_flow() {
        // 0.1 Nm3/s into bags at 3 atm; fill-fraction noise of +-0.001 (as a fixed pattern).
        let (cap, p_atm, p) = (14.4, 101_325.0, 3.0 * 101_325.0);
        let mut g = GasEstimator::new(cap, p_atm, 0.001, 0.002);
        let mut n_true = 1.0;
        let mut worst: f64 = 0.0;
        for k in 0..=600u32 {
            let t = k as f64 * 0.1;
            g.flow_reading(t, 0.1);
            let wiggle = if k % 2 == 0 { 0.001 } else { -0.001 };
            g.bag_reading(t, p, (n_true * p_atm / p) / cap + wiggle, false);
            if k > 100 {
                worst = worst.max((g.free_gas() - n_true).abs());
            }
            n_true += 0.1 * 0.1;
        }
        // The raw reading is off by 0.001 * 14.4 * 3 = 0.043 Nm3; the estimate much less.
        assert!(worst < 0.02, "{worst}");
        let v = g.volume().unwrap();
        assert!((v - (n_true - 0.01) * p_atm / p).abs() < 0.01, "{v}");
    }
}
