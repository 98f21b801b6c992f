//! The controller's design (MODEL.md section 5): the linear model at a depth, pole placement by
//! Ackermann's formula and the sliding vector.
//!
//! States `x = [w - w_ref, q, z - z_ref, theta - theta_trim, V - V_n]`, input the net free-gas
//! flow `f` (Nm3/s). The model is the Jacobian of the MODEL.md equations at the trim of the given
//! depth and reference heave speed: the restoring moment multiplies theta, `(rho - rho_gas) g x_L`
//! multiplies V, the input column is `p_atm / p_bag` on V, and, beyond the paper, the gas row keeps
//! the Boyle expansion `-V rho g / p_bag` on w and the drag is linearised at the reference speed.
//! `theta_trim` is the pitch at which the hydrostatic and lift moments balance with `V = V_n`
//! (zero when the lift acts on the CG's vertical).

use nalgebra::{Complex, Matrix5, RowVector5, Vector5};
use plant_sim::Model;

/// The linear model at one operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearModel {
    /// State matrix.
    pub a: Matrix5<f64>,
    /// Input column.
    pub b: Vector5<f64>,
    /// Depth of the operating point, m.
    pub depth: f64,
    /// Neutral gas volume there, m3.
    pub neutral_volume: f64,
    /// Trim pitch there, rad.
    pub trim_pitch: f64,
}

/// Why a design could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DesignError {
    /// The controllability matrix is singular at this operating point.
    #[error("the linear model at {depth:.2} m is not controllable from the gas flow")]
    NotControllable {
        /// Depth of the operating point, m.
        depth: f64,
    },
    /// The operating point or the model there is not finite (a NaN estimate, say).
    #[error(
        "no design at depth {depth} m, reference speed {w_ref} m/s: not a finite operating point"
    )]
    NotFinite {
        /// Depth of the operating point, m.
        depth: f64,
        /// Reference heave speed, m/s.
        w_ref: f64,
    },
    /// The closed loop has no usable left null vector.
    #[error("no sliding vector: the closed loop at {depth:.2} m has no zero pole")]
    NoSlidingVector {
        /// Depth of the operating point, m.
        depth: f64,
    },
}

/// A complete design: gain, sliding vector and the poles it placed.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    /// The model it was made for.
    pub model: LinearModel,
    /// State feedback gain `k` (the law's linear part is `-k x`).
    pub k: RowVector5<f64>,
    /// Sliding vector `s`, `|s| = 1`, `s^T B > 0`.
    pub s: Vector5<f64>,
    /// `s^T B`.
    pub s_b: f64,
    /// The requested closed-loop poles.
    pub poles: [Complex<f64>; 5],
}

/// Trim pitch at depth `z` with `V = V_n`: the root of the pitch moment, by Newton's method.
pub fn trim_pitch(m: &Model, z: f64) -> f64 {
    let g = m.submerged_weight(z);
    let b_s = m.structure_buoyancy(z);
    let lift = g; // neutral
    let moment = |th: f64| {
        let (s, c) = th.sin_cos();
        -(m.z_g * m.weight - m.z_b * b_s) * s - (m.x_g * m.weight - m.x_b * b_s) * c
            + (m.z_l * s + m.x_l * c) * lift
    };
    let slope = |th: f64| {
        let (s, c) = th.sin_cos();
        -(m.z_g * m.weight - m.z_b * b_s) * c
            + (m.x_g * m.weight - m.x_b * b_s) * s
            + (m.z_l * c - m.x_l * s) * lift
    };
    let mut th = 0.0;
    for _ in 0..20 {
        let d = slope(th);
        if d == 0.0 || !d.is_finite() {
            break;
        }
        let step = moment(th) / d;
        th -= step;
        if step.abs() < 1e-14 {
            break;
        }
    }
    if th.is_finite() && th.abs() < 1.0 {
        th
    } else {
        0.0
    }
}

/// The linear model at depth `z` and reference heave speed `w_ref` (m/s, positive down).
pub fn linearise(m: &Model, z: f64, w_ref: f64) -> LinearModel {
    let p_bag = m.bag_pressure(z);
    let v_n = m.neutral_volume(z);
    let th = trim_pitch(m, z);
    let (s, c) = th.sin_cos();
    let lpv = m.lift_per_volume(p_bag);
    let lift = lpv * v_n;
    let b_s = m.structure_buoyancy(z);
    let big_g = m.submerged_weight(z);
    // d(lift)/dz at fixed V: the gas gets denser with depth (only while the bags are submerged).
    let dlift_dz = if z + m.z_l > 0.0 {
        -m.rho_gas0 * m.rho * m.g / m.p_atm * m.g * v_n
    } else {
        0.0
    };

    // Heave force and pitch moment partials.
    let zw = -2.0 * m.drag * w_ref.abs() + m.z_w;
    let zq = 2.0 * m.mass * m.z_g * 0.0;
    let zz = (-m.mu - dlift_dz) * c;
    let zth = -(big_g - lift) * s;
    let zv = -lpv * c;
    let mw = 0.0;
    let mq = m.m_q - m.mass * m.z_g * w_ref;
    let mz = m.z_b * m.mu * s + m.x_b * m.mu * c + (m.z_l * s + m.x_l * c) * dlift_dz;
    let mth = -(m.z_g * m.weight - m.z_b * b_s) * c
        + (m.x_g * m.weight - m.x_b * b_s) * s
        + (m.z_l * c - m.x_l * s) * lift;
    let mv = (m.z_l * s + m.x_l * c) * lpv;

    let mi = &m.mass_inverse;
    let row = |j: usize| {
        let (a0, a1) = (mi[j][0], mi[j][1]);
        RowVector5::new(
            a0 * zw + a1 * mw,
            a0 * zq + a1 * mq,
            a0 * zz + a1 * mz,
            a0 * zth + a1 * mth,
            a0 * zv + a1 * mv,
        )
    };
    let mut a = Matrix5::zeros();
    a.set_row(0, &row(0));
    a.set_row(1, &row(1));
    a[(2, 0)] = 1.0;
    a[(3, 1)] = 1.0;
    // V = n p_atm / p_bag: V' = f p_atm / p_bag - V rho g w / p_bag, linearised at
    // (w_ref, V_n): slopes against w, against V (the expansion rate at the reference speed) and
    // against z (the bag pressure in the denominator).
    if z + m.z_l > 0.0 {
        let rho_g = m.rho * m.g;
        a[(4, 0)] = -v_n * rho_g / p_bag;
        a[(4, 4)] = -rho_g * w_ref / p_bag;
        a[(4, 2)] = v_n * rho_g * rho_g * w_ref / (p_bag * p_bag);
    }
    let b = Vector5::new(0.0, 0.0, 0.0, 0.0, m.p_atm / p_bag);
    LinearModel {
        a,
        b,
        depth: z,
        neutral_volume: v_n,
        trim_pitch: th,
    }
}

/// The open loop's pitch pair: the two eigenvalues of largest magnitude.
pub fn pitch_poles(a: &Matrix5<f64>) -> [Complex<f64>; 2] {
    let mut ev: Vec<Complex<f64>> = a.complex_eigenvalues().iter().copied().collect();
    ev.sort_by(|x, y| y.norm().total_cmp(&x.norm()));
    let (p, q) = (ev[0], ev[1]);
    if p.im != 0.0 {
        // A conjugate pair: give it exactly conjugate, so the polynomial is real.
        [
            Complex::new(p.re, p.im.abs()),
            Complex::new(p.re, -p.im.abs()),
        ]
    } else {
        [p, q]
    }
}

/// Ackermann's formula: `k = e_n^T C^-1 phi(A)` for the monic polynomial with the given roots.
pub fn ackermann(
    a: &Matrix5<f64>,
    b: &Vector5<f64>,
    poles: &[Complex<f64>; 5],
) -> Option<RowVector5<f64>> {
    let mut c = Matrix5::zeros();
    let mut col = *b;
    for j in 0..5 {
        c.set_column(j, &col);
        col = a * col;
    }
    // Scale-aware singularity test: the smallest singular value against the largest.
    let sv = c.singular_values();
    let (max, min) = (sv.max(), sv.min());
    if min.is_nan() || min <= max * 1e-13 {
        return None;
    }
    let c_inv = c.try_inverse()?;
    let phi = char_poly_at(a, poles);
    Some(c_inv.row(4) * phi)
}

/// `prod (A - p_i I)` for roots that are real or come in conjugate pairs; real arithmetic.
fn char_poly_at(a: &Matrix5<f64>, poles: &[Complex<f64>; 5]) -> Matrix5<f64> {
    let id = Matrix5::identity();
    let mut out = Matrix5::identity();
    let mut used = [false; 5];
    for i in 0..5 {
        if used[i] {
            continue;
        }
        used[i] = true;
        let p = poles[i];
        if p.im == 0.0 {
            out *= a - id * p.re;
        } else {
            // Find its conjugate and apply A^2 - 2 Re(p) A + |p|^2 I.
            if let Some(j) = (i + 1..5)
                .find(|&j| !used[j] && (poles[j] - p.conj()).norm() < 1e-12 * p.norm().max(1.0))
            {
                used[j] = true;
            }
            out *= a * a - a * (2.0 * p.re) + id * p.norm_sqr();
        }
    }
    out
}

/// The design at depth `z` for reference heave speed `w_ref`, with heave and depth poles.
pub fn design(
    m: &Model,
    z: f64,
    w_ref: f64,
    p_heave: f64,
    p_depth: f64,
) -> Result<Design, DesignError> {
    if !(z.is_finite() && w_ref.is_finite()) {
        return Err(DesignError::NotFinite { depth: z, w_ref });
    }
    let lm = linearise(m, z, w_ref);
    if !lm.a.iter().chain(lm.b.iter()).all(|v| v.is_finite()) {
        return Err(DesignError::NotFinite { depth: z, w_ref });
    }
    let [p1, p2] = pitch_poles(&lm.a);
    let poles = [
        Complex::new(0.0, 0.0),
        Complex::new(p_heave, 0.0),
        Complex::new(p_depth, 0.0),
        p1,
        p2,
    ];
    let k = ackermann(&lm.a, &lm.b, &poles).ok_or(DesignError::NotControllable { depth: z })?;
    let a_cl = lm.a - lm.b * k;
    // The left eigenvector of the zero pole: the left singular vector of the smallest
    // singular value.
    let svd = a_cl.svd(true, false);
    let u = svd.u.ok_or(DesignError::NoSlidingVector { depth: z })?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .ok_or(DesignError::NoSlidingVector { depth: z })?;
    let mut s: Vector5<f64> = u.column(imin).into_owned();
    s /= s.norm();
    let mut s_b = s.dot(&lm.b);
    if s_b < 0.0 {
        s = -s;
        s_b = -s_b;
    }
    if s_b.is_nan()
        || s_b <= 0.0
        || !s.iter().all(|v| v.is_finite())
        || !k.iter().all(|v| v.is_finite())
    {
        return Err(DesignError::NoSlidingVector { depth: z });
    }
    Ok(Design {
        model: lm,
        k,
        s,
        s_b,
        poles,
    })
}
