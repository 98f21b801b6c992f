//! The equations of MODEL.md sections 1 to 3 as pure functions of a state vector.
//!
//! Nothing here keeps time or has side effects: [`Model::derivative`] is the right-hand side of
//! the equations of motion, [`Model::rk4`] one fixed step of the classical fourth-order
//! Runge-Kutta scheme. The discrete events (breakout, relief, landing, breach) are handled
//! between steps by the plant's state machine, the module above this one.

use crate::config::ScenarioFile;

/// Index of each component of the state vector.
pub mod ix {
    /// Heave velocity w, m/s, positive down.
    pub const W: usize = 0;
    /// Pitch rate q, rad/s, positive bow up.
    pub const Q: usize = 1;
    /// Depth of the CG z, m.
    pub const Z: usize = 2;
    /// Pitch theta, rad.
    pub const THETA: usize = 3;
    /// Gas in the bags as free-gas volume n, Nm3.
    pub const N: usize = 4;
    /// Actual fill-valve flow, Nm3/s.
    pub const FILL: usize = 5;
    /// Actual dump-valve flow, Nm3/s.
    pub const DUMP: usize = 6;
    /// Gas left in the supply, Nm3.
    pub const SUPPLY: usize = 7;
}

/// Length of the state vector.
pub const NX: usize = 8;

/// The state vector `[w, q, z, theta, n, fill, dump, supply]` (see [`ix`]).
pub type StateVector = [f64; NX];

/// Inputs held constant over one integration step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInputs {
    /// Fill set-point, already clamped to the valve's range, Nm3/s.
    pub fill_cmd: f64,
    /// Dump set-point, already clamped to the valve's range, Nm3/s.
    pub dump_cmd: f64,
    /// The vessel is held on the seabed: no motion, only gas.
    pub held: bool,
    /// The bags are purging after a breach.
    pub purging: bool,
    /// External heave force, N, positive down.
    pub ext_heave: f64,
    /// External pitch moment, N m, positive bow up.
    pub ext_pitch: f64,
}

/// Forces at one state, for the log and the events.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Forces {
    /// Absolute gas pressure in the bags, Pa.
    pub bag_pressure: f64,
    /// Gas volume in the bags at depth, m3.
    pub gas_volume: f64,
    /// Gas lift B_a, N.
    pub lift: f64,
    /// Submerged weight G, N.
    pub submerged_weight: f64,
}

/// Every constant the equations need, derived once from a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Gravity, m/s2.
    pub g: f64,
    /// Water density, kg/m3.
    pub rho: f64,
    /// Gas density at atmospheric pressure, kg/m3.
    pub rho_gas0: f64,
    /// Atmospheric pressure, Pa.
    pub p_atm: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Weight W = m g, N.
    pub weight: f64,
    /// Structure buoyancy at zero depth, rho vol g, N.
    pub buoyancy0: f64,
    /// Buoyancy depth gradient mu, N/m.
    pub mu: f64,
    /// CG and CB positions in body axes, m.
    pub x_g: f64,
    /// See `x_g`.
    pub z_g: f64,
    /// See `x_g`.
    pub x_b: f64,
    /// See `x_g`.
    pub z_b: f64,
    /// Bag lift point in body axes, m.
    pub x_l: f64,
    /// See `x_l`.
    pub z_l: f64,
    /// Bag capacity, m3.
    pub v_cap: f64,
    /// Quadratic heave drag factor 0.5 rho C_D A_s, N s2/m2.
    pub drag: f64,
    /// Linear heave damping Z_w, N s/m.
    pub z_w: f64,
    /// Linear pitch damping M_q, N m s.
    pub m_q: f64,
    /// Rigid-body plus added mass matrix `[[m - Z_wd, -m x_G - Z_qd], [-m x_G - M_wd, I_yy - M_qd]]`.
    pub mass_matrix: [[f64; 2]; 2],
    /// Its inverse.
    pub mass_inverse: [[f64; 2]; 2],
    /// Valve limits, Nm3/s, and time constant, s.
    pub fill_max: f64,
    /// See `fill_max`.
    pub dump_max: f64,
    /// See `fill_max`.
    pub tau_valve: f64,
    /// Purge time constant after a breach, s.
    pub tau_purge: f64,
    inv_tau_valve: f64,
    inv_tau_purge: f64,
    inv_p_atm: f64,
    fast: Products,
}

/// Products of constants the fast step would otherwise form on every stage.
#[derive(Debug, Clone, PartialEq)]
struct Products {
    /// rho g, Pa/m (and N/m3).
    rho_g: f64,
    /// rho_g0 g / p_atm: the gas's own weight per cubic metre per pascal.
    lift_p: f64,
    /// m z_G.
    mzg: f64,
    /// z_G W.
    zg_w: f64,
    /// x_G W.
    xg_w: f64,
}

impl Model {
    /// The model of a scenario's vessel and environment.
    pub fn new(file: &ScenarioFile) -> Model {
        let v = &file.vessel;
        let e = &file.environment;
        let rho = e.water_density;
        let l = v.length;
        let z_wd = 0.5 * rho * l.powi(3) * v.z_wdot;
        let z_qd = 0.5 * rho * l.powi(4) * v.z_qdot;
        let m_wd = 0.5 * rho * l.powi(4) * v.m_wdot;
        let m_qd = 0.5 * rho * l.powi(5) * v.m_qdot;
        let mm = [
            [v.mass - z_wd, -v.mass * v.x_g - z_qd],
            [-v.mass * v.x_g - m_wd, v.inertia_yy - m_qd],
        ];
        let det = mm[0][0] * mm[1][1] - mm[0][1] * mm[1][0];
        let inv = [
            [mm[1][1] / det, -mm[0][1] / det],
            [-mm[1][0] / det, mm[0][0] / det],
        ];
        Model {
            g: e.gravity,
            rho,
            rho_gas0: e.gas_density,
            p_atm: e.atmospheric_pressure,
            mass: v.mass,
            weight: v.mass * e.gravity,
            buoyancy0: rho * v.displacement * e.gravity,
            mu: v.buoyancy_depth_gradient,
            x_g: v.x_g,
            z_g: v.z_g,
            x_b: v.x_b,
            z_b: v.z_b,
            x_l: v.bags.x_lift,
            z_l: v.bags.z_lift,
            v_cap: v.bags.capacity,
            drag: 0.5 * rho * v.drag_coefficient * v.drag_area(),
            z_w: v.heave_damping,
            m_q: v.pitch_damping,
            mass_matrix: mm,
            mass_inverse: inv,
            fill_max: v.gas.fill_max,
            dump_max: v.gas.dump_max,
            tau_valve: v.gas.valve_time_constant,
            tau_purge: e.purge_time_constant,
            inv_tau_valve: 1.0 / v.gas.valve_time_constant,
            inv_tau_purge: 1.0 / e.purge_time_constant,
            inv_p_atm: 1.0 / e.atmospheric_pressure,
            fast: Products {
                rho_g: rho * e.gravity,
                lift_p: e.gas_density * e.gravity / e.atmospheric_pressure,
                mzg: v.mass * v.z_g,
                zg_w: v.z_g * v.mass * e.gravity,
                xg_w: v.x_g * v.mass * e.gravity,
            },
        }
    }

    /// Absolute gas pressure in the bags with the CG at depth `z`, Pa.
    #[inline]
    pub fn bag_pressure(&self, z: f64) -> f64 {
        self.p_atm + self.rho * self.g * (z + self.z_l).max(0.0)
    }

    /// Structure buoyancy B_s at depth `z`, N.
    #[inline]
    pub fn structure_buoyancy(&self, z: f64) -> f64 {
        self.buoyancy0 + self.mu * z
    }

    /// Submerged weight G = W - B_s at depth `z`, N.
    #[inline]
    pub fn submerged_weight(&self, z: f64) -> f64 {
        self.weight - self.structure_buoyancy(z)
    }

    /// Lift per cubic metre of bag gas, (rho - rho_gas) g, at bag pressure `p_bag`, N/m3.
    #[inline]
    pub fn lift_per_volume(&self, p_bag: f64) -> f64 {
        (self.rho - self.rho_gas0 * p_bag * self.inv_p_atm) * self.g
    }

    /// Gas volume at depth of `n` Nm3 at bag pressure `p_bag`, limited by the capacity, m3.
    #[inline]
    pub fn gas_volume(&self, n: f64, p_bag: f64) -> f64 {
        (n * self.p_atm / p_bag).min(self.v_cap)
    }

    /// The neutral gas volume V_n = G / ((rho - rho_gas) g) with the CG at depth `z`, m3.
    pub fn neutral_volume(&self, z: f64) -> f64 {
        self.submerged_weight(z) / self.lift_per_volume(self.bag_pressure(z))
    }

    /// Free gas the bags can hold before the relief valves open, at depth `z`, Nm3.
    pub fn capacity_free_gas(&self, z: f64) -> f64 {
        self.v_cap * self.bag_pressure(z) / self.p_atm
    }

    /// Pressure, volume, lift and submerged weight at a state.
    pub fn forces(&self, x: &StateVector) -> Forces {
        let p_bag = self.bag_pressure(x[ix::Z]);
        let v = self.gas_volume(x[ix::N], p_bag);
        Forces {
            bag_pressure: p_bag,
            gas_volume: v,
            lift: self.lift_per_volume(p_bag) * v,
            submerged_weight: self.submerged_weight(x[ix::Z]),
        }
    }

    /// The right-hand side of the equations of motion (MODEL.md section 2).
    #[inline]
    pub fn derivative(&self, x: &StateVector, u: &StepInputs) -> StateVector {
        self.derivative_trig(x, u, x[ix::THETA].sin_cos())
    }

    /// [`Model::derivative`] given `(sin theta, cos theta)` of the state's pitch.
    #[inline(always)]
    fn derivative_trig(&self, x: &StateVector, u: &StepInputs, (s, c): (f64, f64)) -> StateVector {
        let [w, q, z, _theta, n, fill, dump, supply] = *x;

        // Gas (eq. 15 in free-gas units) with valve lags; the line stops when the supply is
        // spent, the dump valve passes nothing once the bags are empty.
        let fill_eff = if supply > 0.0 { fill } else { 0.0 };
        let dump_eff = if n > 0.0 { dump } else { 0.0 };
        // Breached bags are open to the air: they vent with the purge time constant, and what
        // the fill line still delivers goes straight through them.
        let dn = if u.purging {
            -n * self.inv_tau_purge
        } else {
            fill_eff - dump_eff
        };
        let dfill = (u.fill_cmd - fill) * self.inv_tau_valve;
        let ddump = (u.dump_cmd - dump) * self.inv_tau_valve;
        let dsupply = -fill_eff;

        if u.held {
            return [0.0, 0.0, 0.0, 0.0, dn, dfill, ddump, dsupply];
        }

        // Boyle (eq. 14) and gas lift (eq. 16).
        let p_bag = self.bag_pressure(z);
        let lift = self.lift_per_volume(p_bag) * self.gas_volume(n, p_bag);
        let b_s = self.structure_buoyancy(z);
        let big_g = self.weight - b_s;

        // Hydrostatics (eqs. 5, 6), gas lift in body axes, hydrodynamics (eqs. 7-13).
        let z_force = self.mass * self.z_g * q * q + (big_g - lift) * c - self.drag * w * w.abs()
            + self.z_w * w
            + u.ext_heave;
        let m_force = -self.mass * self.z_g * w * q
            - (self.z_g * self.weight - self.z_b * b_s) * s
            - (self.x_g * self.weight - self.x_b * b_s) * c
            + (self.z_l * s + self.x_l * c) * lift
            + self.m_q * q
            + u.ext_pitch;

        let mi = &self.mass_inverse;
        let dw = mi[0][0] * z_force + mi[0][1] * m_force;
        let dq = mi[1][0] * z_force + mi[1][1] * m_force;
        [dw, dq, w, q, dn, dfill, ddump, dsupply]
    }

    /// One classical RK4 step of length `h` from `x` with inputs held constant.
    ///
    /// The pitch's sine and cosine are evaluated once per step; each stage's pitch differs from
    /// it by `d` = a few hundredths of a milliradian, and its sine and cosine follow by the
    /// angle-addition formula with the series of `sin d` and `cos d`, exact to round-off for
    /// `|d| < 0.01` (the first term left out is `d^7/5040 < 2e-18`). Larger stage increments
    /// fall back to `sin_cos`.
    #[inline]
    pub fn rk4(&self, x: &StateVector, u: &StepInputs, h: f64) -> StateVector {
        let theta = x[ix::THETA];
        let base = theta.sin_cos();
        let trig = |xs: &StateVector| rotate(base, xs[ix::THETA] - theta);
        let k1 = self.derivative_trig(x, u, base);
        let x2 = axpy(x, 0.5 * h, &k1);
        let k2 = self.derivative_trig(&x2, u, trig(&x2));
        let x3 = axpy(x, 0.5 * h, &k2);
        let k3 = self.derivative_trig(&x3, u, trig(&x3));
        let x4 = axpy(x, h, &k3);
        let k4 = self.derivative_trig(&x4, u, trig(&x4));
        let mut out = *x;
        let h6 = h / 6.0;
        for i in 0..NX {
            out[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        }
        out
    }
}

impl Model {
    /// Heave and pitch accelerations `(w', q')` of a free vessel (MODEL.md section 2) at heave
    /// velocity `w`, pitch rate `q`, depth `z`, gas `n` and pitch sine and cosine `(s, c)`: the
    /// motion half of [`Model::derivative`].
    ///
    /// The same sums, regrouped for latency: the mass inverse is applied to each group of terms
    /// separately, so the lift (at the end of the long chain depth -> pressure -> division ->
    /// volume) enters the result through one multiply and one add, and the drag through a
    /// short chain of its own. Regrouping changes only the rounding.
    #[inline(always)]
    fn accel(
        &self,
        u: &StepInputs,
        w: f64,
        q: f64,
        z: f64,
        n: f64,
        (s, c): (f64, f64),
    ) -> (f64, f64) {
        let k = &self.fast;
        // `max` and `min` written as comparisons compile to one `maxsd`/`minsd`; f64::max's NaN
        // handling costs three more instructions on the critical path. They agree for every
        // non-NaN operand, and a NaN state is garbage either way.
        let depth = z + self.z_l;
        let depth = if depth > 0.0 { depth } else { 0.0 };
        let p_bag = self.p_atm + k.rho_g * depth;
        let v = n * self.p_atm / p_bag;
        let v = if v < self.v_cap { v } else { self.v_cap };
        let lift = (k.rho_g - k.lift_p * p_bag) * v;

        // Hydrostatics and external loads, which depend on the pitch (and on z through mu).
        let b_s = self.structure_buoyancy(z);
        let z_static = (self.weight - b_s) * c + u.ext_heave;
        let m_static = u.ext_pitch - (k.zg_w - self.z_b * b_s) * s - (k.xg_w - self.x_b * b_s) * c;
        // What one newton of lift does to each: -cos(theta) in heave, the lever in pitch.
        let lever = self.z_l * s + self.x_l * c;
        // Velocity-dependent terms.
        let z_vel = self.z_w * w - self.drag * (w * w.abs()) + k.mzg * q * q;
        let m_vel = self.m_q * q - k.mzg * w * q;

        let mi = &self.mass_inverse;
        let dw = (mi[0][0] * z_static + mi[0][1] * m_static)
            + (mi[0][0] * z_vel + mi[0][1] * m_vel)
            + lift * (mi[0][1] * lever - mi[0][0] * c);
        let dq = (mi[1][0] * z_static + mi[1][1] * m_static)
            + (mi[1][0] * z_vel + mi[1][1] * m_vel)
            + lift * (mi[1][1] * lever - mi[1][0] * c);
        (dw, dq)
    }

    /// The constants of [`Model::smooth_step`] for steps of length `h`.
    pub fn step_constants(&self, h: f64) -> StepConstants {
        // 1 - e^-x by expm1, exact to round-off even for the small x of a 1 ms step.
        let x = h * self.inv_tau_valve;
        StepConstants {
            h,
            half: 0.5 * h,
            sixth: h / 6.0,
            decay: (-x).exp(),
            area_half: -(-0.5 * x).exp_m1() * self.tau_valve,
            area: -(-x).exp_m1() * self.tau_valve,
        }
    }

    /// Whether [`Model::smooth_step`] applies from `x` with inputs `u` over a step of `h`: no
    /// purge, and neither the supply nor the bags can run empty inside the step, so the fill and
    /// dump lines pass the valves' flows throughout (or carry nothing throughout). NaN anywhere
    /// makes it false.
    #[inline]
    pub fn gas_is_smooth(&self, x: &StateVector, u: &StepInputs, h: f64) -> bool {
        let (fill, dump) = (x[ix::FILL], x[ix::DUMP]);
        let fill_max = if fill > u.fill_cmd { fill } else { u.fill_cmd };
        let dump_max = if dump > u.dump_cmd { dump } else { u.dump_cmd };
        // A valve's flow stays between its value and its set-point, so over the step a line
        // moves at most h times the larger of the two.
        let fill_ok = fill_max == 0.0 || x[ix::SUPPLY] > h * fill_max;
        let dump_ok = dump_max == 0.0 || x[ix::N] > h * dump_max;
        !u.purging && fill >= 0.0 && dump >= 0.0 && fill_ok && dump_ok
    }

    /// One step when [`Model::gas_is_smooth`]: the gas exactly, the motion (unless `u.held`) by
    /// RK4, given the sine and cosine `base` of the state's pitch.
    ///
    /// Each valve is a first-order lag toward a set-point held over the step, so
    /// `f(t) = f_cmd + (f0 - f_cmd) e^(-t/tau)`, and its integrals into `n` and out of the
    /// supply are exact in closed form. That takes the four gas states out of the RK4 stages
    /// (they never depended on the motion); the motion's stages see `n` at the stage times,
    /// exactly. Against RK4 on the lags this differs by RK4's own truncation,
    /// `(h/tau)^5/120 = 3e-14` of a valve's distance to its set-point per step.
    ///
    /// Returns the new state and the pitch increment, so the caller can carry the pitch's sine
    /// and cosine on with [`rotate`].
    #[inline(always)]
    pub fn smooth_step(
        &self,
        x: &StateVector,
        u: &StepInputs,
        k: &StepConstants,
        base: (f64, f64),
    ) -> (StateVector, f64) {
        let [w, q, z, theta, n, fill, dump, supply] = *x;
        let (h, hh) = (k.h, k.half);

        let dev_fill = fill - u.fill_cmd;
        let dev_dump = dump - u.dump_cmd;
        let net_cmd = u.fill_cmd - u.dump_cmd;
        let net_dev = dev_fill - dev_dump;
        let n_half = n + (net_cmd * hh + net_dev * k.area_half);
        let n_end = n + (net_cmd * h + net_dev * k.area);
        let with_gas = |w, q, z, theta| {
            [
                w,
                q,
                z,
                theta,
                n_end,
                u.fill_cmd + dev_fill * k.decay,
                u.dump_cmd + dev_dump * k.decay,
                supply - (u.fill_cmd * h + dev_fill * k.area),
            ]
        };
        if u.held {
            return (with_gas(w, q, z, theta), 0.0);
        }

        let (dw1, dq1) = self.accel(u, w, q, z, n, base);
        let (w2, q2, z2) = (w + hh * dw1, q + hh * dq1, z + hh * w);
        let (dw2, dq2) = self.accel(u, w2, q2, z2, n_half, rotate(base, hh * q));
        let (w3, q3, z3) = (w + hh * dw2, q + hh * dq2, z + hh * w2);
        let (dw3, dq3) = self.accel(u, w3, q3, z3, n_half, rotate(base, hh * q2));
        let (w4, q4, z4) = (w + h * dw3, q + h * dq3, z + h * w3);
        let (dw4, dq4) = self.accel(u, w4, q4, z4, n_end, rotate(base, h * q3));

        let sum = |a: f64, b: f64, c: f64, d: f64| k.sixth * (a + 2.0 * (b + c) + d);
        let dtheta = sum(q, q2, q3, q4);
        let out = with_gas(
            w + sum(dw1, dw2, dw3, dw4),
            q + sum(dq1, dq2, dq3, dq4),
            z + sum(w, w2, w3, w4),
            theta + dtheta,
        );
        (out, dtheta)
    }
}

/// Constants of [`Model::smooth_step`] for one step length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepConstants {
    /// The step, s.
    pub h: f64,
    half: f64,
    sixth: f64,
    /// `e^(-h/tau)`: what is left of a valve's distance to its set-point after the step.
    decay: f64,
    /// `tau (1 - e^(-h/(2 tau)))`: the integral of a unit distance over half the step, s.
    area_half: f64,
    /// `tau (1 - e^(-h/tau))`: the same over the whole step, s.
    area: f64,
}

/// `(sin(a + d), cos(a + d))` from `(sin a, cos a)` for a small `d`.
#[inline(always)]
pub fn rotate((s, c): (f64, f64), d: f64) -> (f64, f64) {
    if d.abs() >= 0.01 {
        let (sd, cd) = d.sin_cos();
        return (s * cd + c * sd, c * cd - s * sd);
    }
    // Multiplications by the reciprocals, not divisions: a division is 13 cycles on the
    // critical path and these terms are already below 1e-5 of the result, so rounding the
    // constants changes nothing.
    const SIXTH: f64 = 1.0 / 6.0;
    const TWENTIETH: f64 = 1.0 / 20.0;
    const TWELFTH: f64 = 1.0 / 12.0;
    const THIRTIETH: f64 = 1.0 / 30.0;
    let d2 = d * d;
    let sd = d * (1.0 - d2 * SIXTH * (1.0 - d2 * TWENTIETH));
    let cd = 1.0 - d2 * 0.5 * (1.0 - d2 * TWELFTH * (1.0 - d2 * THIRTIETH));
    (s * cd + c * sd, c * cd - s * sd)
}

#[inline(always)]
fn axpy(x: &StateVector, a: f64, k: &StateVector) -> StateVector {
    let mut out = *x;
    for i in 0..NX {
        out[i] += a * k[i];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Model {
        Model::new(&ScenarioFile::default())
    }

    #[test]
    fn defaults_give_the_papers_breakout_lift_at_30_m() {
        // MODEL.md: 15 Nm3 at 30 m is 3.78 m3, the 1.3 G breakout lift of the paper (the paper
        // takes the bags at the CG's depth; here the bags sit z_L above it).
        let m = model();
        let p30 = m.p_atm + m.rho * m.g * 30.0;
        let v = 15.0 * m.p_atm / p30;
        assert!((v - 3.78).abs() < 0.01, "{v}");
        let lift = m.lift_per_volume(p30) * v;
        let ratio = lift / m.submerged_weight(30.0);
        assert!((ratio - 1.3).abs() < 0.005, "{ratio}");

        // The plant follows MODEL.md section 1's own formula, bags at z + z_L = 28.5 m: the same
        // 15 Nm3 is 3.92 m3 there and lifts 1.347 G (a time-mode release at 100 s sees 1.344 G: the
        // fill valve's 0.2 s lag leaves 14.97 Nm3 in).
        let f = m.forces(&[0.0, 0.0, 30.0, 0.0, 15.0, 0.0, 0.0, 0.0]);
        assert!((f.gas_volume - 3.918).abs() < 0.001, "{}", f.gas_volume);
        assert!(
            (f.lift / f.submerged_weight - 1.3466).abs() < 0.0005,
            "{}",
            f.lift / f.submerged_weight
        );
    }

    #[test]
    fn stage_trigonometry_matches_sin_cos() {
        for &a in &[0.0, 0.05, -0.3, 1.2] {
            for &d in &[0.0, 1e-7, -3e-5, 0.004, -0.0099, 0.02] {
                let (s, c) = rotate(f64::sin_cos(a), d);
                let (es, ec) = (a + d).sin_cos();
                assert!((s - es).abs() < 4e-16 && (c - ec).abs() < 4e-16, "{a} {d}");
            }
        }
    }

    #[test]
    fn held_vessel_only_moves_gas() {
        let m = model();
        let x = [0.0, 0.0, 30.0, 0.0, 1.0, 0.1, 0.0, 60.0];
        let u = StepInputs {
            fill_cmd: 0.2,
            dump_cmd: 0.0,
            held: true,
            purging: false,
            ext_heave: 0.0,
            ext_pitch: 0.0,
        };
        let d = m.derivative(&x, &u);
        assert_eq!(&d[..4], &[0.0; 4]);
        assert_eq!(d[ix::N], 0.1);
        assert!((d[ix::FILL] - 0.5).abs() < 1e-12);
        assert_eq!(d[ix::SUPPLY], -0.1);
    }
}
