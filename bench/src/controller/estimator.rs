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
        if !(dt > 0.0 && dt < 1.0) || !self.initialised {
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

    /// Holds the vessel still at `z` (known to rest on the seabed): the speed is zero.
    pub fn at_rest(&mut self) {
        self.speed = 0.0;
        self.p[1][1] = self.p[1][1].min(1e-6);
        self.p[0][1] = 0.0;
        self.p[1][0] = 0.0;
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
