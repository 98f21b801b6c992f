//! The reference controller's design (MODEL.md section 5): the linear model against a
//! numerical Jacobian of the plant, the closed-loop poles, and the sliding vector.

use crate::common;

use bench::controller::design::{Design, LinearModel, design, linearise, trim_pitch};
use common::*;
use nalgebra::{Complex, Matrix5, Vector5};
use plant_sim::model::{StateVector, ix};
use plant_sim::{Model, ScenarioFile};

const DEPTHS: [f64; 4] = [5.0, 20.0, 30.0, 50.0];
const W_REFS: [f64; 2] = [0.0, -0.05];

/// A vessel with the optional terms of MODEL.md switched on (CG off the origin, a buoyancy
/// gradient, linear heave damping).
fn everything_on() -> ScenarioFile {
    let mut f = defaults();
    f.vessel.x_g = 0.04;
    f.vessel.z_g = 0.03;
    f.vessel.x_b = -0.02;
    f.vessel.z_b = -0.15;
    f.vessel.buoyancy_depth_gradient = 40.0;
    f.vessel.heave_damping = -250.0;
    f
}

/// The plant state for design state `[w, q, z, theta, V]` with net flow `f` (positive on the
/// fill valve, negative on the dump valve), and the inputs that go with it.
fn plant_state(m: &Model, xd: &[f64; 5], f: f64) -> StateVector {
    let [w, q, z, theta, v] = *xd;
    let mut x = state(w, q, z, theta, free_gas_for_volume(m, z, v));
    x[ix::FILL] = f.max(0.0);
    x[ix::DUMP] = (-f).max(0.0);
    x
}

/// The design-coordinate right-hand side `d/dt [w, q, z, theta, V]` computed from the plant's
/// `Model::derivative`; `V' = dV/dn n' + dV/dz z'` with the partials of the plant's
/// `gas_volume(n, bag_pressure(z))` taken numerically, so the Boyle term is the plant's, not a
/// formula of this test.
fn design_rhs(m: &Model, xd: &[f64; 5], f: f64) -> [f64; 5] {
    let x = plant_state(m, xd, f);
    let u = free_inputs(x[ix::FILL], x[ix::DUMP]);
    let d = m.derivative(&x, &u);
    let vol = |n: f64, z: f64| m.gas_volume(n, m.bag_pressure(z));
    let (n, z) = (x[ix::N], x[ix::Z]);
    let (hn, hz) = (1e-4 * n, 1e-4);
    let dv_dn = (vol(n + hn, z) - vol(n - hn, z)) / (2.0 * hn);
    let dv_dz = (vol(n, z + hz) - vol(n, z - hz)) / (2.0 * hz);
    let dv = dv_dn * d[ix::N] + dv_dz * d[ix::Z];
    [d[ix::W], d[ix::Q], d[ix::Z], d[ix::THETA], dv]
}

/// Central difference of `g` at step `h`, Richardson-extrapolated from `h` and `h/2` so that
/// the kink of the drag `w|w|` at `w = 0` (a first-order error of a plain central difference)
/// cancels; smooth terms stay second-order.
fn derivative5(g: impl Fn(f64) -> [f64; 5], h: f64) -> [f64; 5] {
    let central = |h: f64| {
        let (p, m) = (g(h), g(-h));
        std::array::from_fn::<f64, 5, _>(|i| (p[i] - m[i]) / (2.0 * h))
    };
    let (d1, d2) = (central(h), central(h / 2.0));
    std::array::from_fn(|i| 2.0 * d2[i] - d1[i])
}

/// Numerical Jacobian of [`design_rhs`] at the trim of depth `z` and heave speed `w_ref`:
/// `(A, B)`.
fn numerical_jacobian(m: &Model, z: f64, w_ref: f64) -> (Matrix5<f64>, Vector5<f64>) {
    let x0 = [w_ref, 0.0, z, trim_pitch(m, z), m.neutral_volume(z)];
    let scale = [0.01, 0.01, 1.0, 0.01, 1.0];
    let mut a = Matrix5::zeros();
    for j in 0..5 {
        let col = derivative5(
            |d| {
                let mut x = x0;
                x[j] += d;
                design_rhs(m, &x, 0.0)
            },
            1e-5 * scale[j],
        );
        for i in 0..5 {
            a[(i, j)] = col[i];
        }
    }
    let col = derivative5(|f| design_rhs(m, &x0, f), 1e-6);
    (a, Vector5::from(col))
}

/// Entry-by-entry comparison; each entry may differ by 1e-5 of itself plus 1e-7 of its row's
/// largest entry (central differences with relative steps of 1e-5 are good to about 1e-8).
fn model_mismatches(
    label: &str,
    lm: &LinearModel,
    a: &Matrix5<f64>,
    b: &Vector5<f64>,
) -> Vec<String> {
    let mut bad = Vec::new();
    for i in 0..5 {
        let row_max = (0..5).map(|j| a[(i, j)].abs()).fold(b[i].abs(), f64::max);
        // The gas row's numerical slopes are differences of differences (dV/dt itself comes
        // from central differences of V(n, z)), good to about 1e-4 of an entry, not 1e-5.
        let rel = if i == 4 { 1e-4 } else { 1e-5 };
        for j in 0..5 {
            let tol = rel * a[(i, j)].abs() + 1e-7 * row_max + 1e-14;
            if (lm.a[(i, j)] - a[(i, j)]).abs() > tol {
                bad.push(format!(
                    "{label}: A[{i}][{j}] analytic {:e} numerical {:e}",
                    lm.a[(i, j)],
                    a[(i, j)]
                ));
            }
        }
        let tol = 1e-5 * b[i].abs() + 1e-7 * row_max + 1e-14;
        if (lm.b[i] - b[i]).abs() > tol {
            bad.push(format!(
                "{label}: B[{i}] analytic {:e} numerical {:e}",
                lm.b[i], b[i]
            ));
        }
    }
    bad
}

fn check_linearisation(w_ref: f64) {
    let mut bad = Vec::new();
    for (name, file) in [("defaults", defaults()), ("everything on", everything_on())] {
        let m = Model::new(&file);
        for z in DEPTHS {
            let lm = linearise(&m, z, w_ref);
            assert_eq!(lm.depth, z);
            assert!((lm.neutral_volume - m.neutral_volume(z)).abs() < 1e-12);
            let (a, b) = numerical_jacobian(&m, z, w_ref);
            let label = format!("{name}, z {z} m, w_ref {w_ref}");
            bad.extend(model_mismatches(&label, &lm, &a, &b));
        }
    }
    assert!(bad.is_empty(), "\n{}", bad.join("\n"));
}

#[test]
fn linear_model_is_the_jacobian_of_the_plant_at_rest() {
    check_linearisation(0.0);
}

#[test]
fn linear_model_is_the_jacobian_of_the_plant_while_ascending() {
    check_linearisation(-0.05);
}

#[test]
fn trim_pitch_balances_the_pitch_moment() {
    for file in [defaults(), everything_on()] {
        let m = Model::new(&file);
        for z in DEPTHS {
            let x = trim_state(&m, z, 0.0);
            let d = m.derivative(&x, &free_inputs(0.0, 0.0));
            assert!(d[ix::Q].abs() < 1e-12, "z {z}: q' = {}", d[ix::Q]);
            assert!(x[ix::THETA].abs() < 0.2, "a small trim: {}", x[ix::THETA]);
        }
    }
}

/// Pairs each requested pole with the nearest unused eigenvalue; the largest distance, relative
/// to the pole's size (at least 1).
fn worst_pole_mismatch(requested: &[Complex<f64>; 5], eig: &[Complex<f64>]) -> f64 {
    assert_eq!(eig.len(), 5);
    let mut used = [false; 5];
    let mut worst: f64 = 0.0;
    for p in requested {
        let (j, d) = (0..5)
            .filter(|&j| !used[j])
            .map(|j| (j, (eig[j] - p).norm()))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("an unused eigenvalue");
        used[j] = true;
        worst = worst.max(d / p.norm().max(1.0));
    }
    worst
}

fn check_design(file: &ScenarioFile, d: &Design, z: f64, w_ref: f64) {
    let label = format!("z {z} m, w_ref {w_ref}");
    let c = &file.controller;
    let lm = &d.model;
    // The requested poles: zero, heave, depth, and the open loop's pitch pair left in place.
    assert_eq!(d.poles[0], Complex::new(0.0, 0.0), "{label}");
    assert_eq!(d.poles[1], Complex::new(c.p_heave, 0.0), "{label}");
    assert_eq!(d.poles[2], Complex::new(c.p_depth, 0.0), "{label}");
    let open: Vec<Complex<f64>> = lm.a.complex_eigenvalues().iter().copied().collect();
    for p in &d.poles[3..] {
        let nearest = open.iter().map(|e| (e - p).norm()).fold(f64::MAX, f64::min);
        assert!(
            nearest < 1e-9 * p.norm().max(1.0),
            "{label}: pitch pole {p} is not an open-loop eigenvalue {open:?}"
        );
        assert!(
            p.norm() > 1.0,
            "{label}: the pitch pair is the fast mode: {p}"
        );
        assert!(p.re < 0.0, "{label}: M_q damps the pitch mode: {p}");
    }
    // The closed loop has exactly those poles.
    let a_cl = lm.a - lm.b * d.k;
    let eig: Vec<Complex<f64>> = a_cl.complex_eigenvalues().iter().copied().collect();
    let worst = worst_pole_mismatch(&d.poles, &eig);
    assert!(
        worst < 1e-6,
        "{label}: closed-loop eigenvalues {eig:?} vs requested {:?} (worst {worst:e})",
        d.poles
    );
    // s is the left null vector of the closed loop, unit length, s^T B > 0.
    let resid = (d.s.transpose() * a_cl).norm();
    assert!(
        resid < 1e-10 * a_cl.norm(),
        "{label}: |s^T (A - B k)| = {resid:e}, |A - B k| = {:e}",
        a_cl.norm()
    );
    assert!(
        (d.s.norm() - 1.0).abs() < 1e-12,
        "{label}: |s| = {}",
        d.s.norm()
    );
    assert!(d.s.dot(&lm.b) > 0.0, "{label}: s^T B = {}", d.s.dot(&lm.b));
    assert!((d.s_b - d.s.dot(&lm.b)).abs() < 1e-15, "{label}: s_b");
}

#[test]
fn closed_loop_places_the_requested_poles_and_s_is_the_left_null_vector() {
    for file in [defaults(), everything_on()] {
        let m = Model::new(&file);
        let c = &file.controller;
        for z in DEPTHS {
            for w_ref in W_REFS {
                let d = design(&m, z, w_ref, c.p_heave, c.p_depth)
                    .unwrap_or_else(|e| panic!("z {z}, w_ref {w_ref}: {e}"));
                assert_eq!(d.model, linearise(&m, z, w_ref));
                check_design(&file, &d, z, w_ref);
            }
        }
    }
}

#[test]
fn other_heave_and_depth_poles_are_placed_too() {
    let file = defaults();
    let m = Model::new(&file);
    for (ph, pd) in [(-0.05, -0.3), (-0.4, -0.15), (-1.0, -0.5)] {
        let mut f = file.clone();
        f.controller.p_heave = ph;
        f.controller.p_depth = pd;
        let d = design(&m, 30.0, -0.05, ph, pd).expect("design");
        check_design(&f, &d, 30.0, -0.05);
    }
}

#[test]
fn design_input_column_is_free_gas_at_bag_pressure() {
    let m = Model::new(&defaults());
    for z in DEPTHS {
        let lm = linearise(&m, z, 0.0);
        let p_bag = m.p_atm + m.rho * m.g * (z - 1.5);
        let b = Vector5::new(0.0, 0.0, 0.0, 0.0, m.p_atm / p_bag);
        assert!((lm.b - b).norm() < 1e-15, "z {z}: {:?}", lm.b);
        // Kinematics rows.
        assert_eq!(
            lm.a.row(2),
            nalgebra::RowVector5::new(1.0, 0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!(
            lm.a.row(3),
            nalgebra::RowVector5::new(0.0, 1.0, 0.0, 0.0, 0.0)
        );
        // More gas lifts: V' -> w' < 0 (z down).
        assert!(lm.a[(0, 4)] < 0.0);
    }
}

#[test]
fn design_refuses_a_non_finite_depth_instead_of_hanging() {
    let file = defaults();
    let m = Model::new(&file);
    let c = &file.controller;
    for z in [f64::NAN, f64::INFINITY] {
        assert!(
            design(&m, z, 0.0, c.p_heave, c.p_depth).is_err(),
            "a design at depth {z} must be refused"
        );
    }
}
