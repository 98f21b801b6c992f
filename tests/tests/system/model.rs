//! The plant's equations (MODEL.md sections 1 and 2): the right-hand side against an
//! independent transcription of the document, equilibrium at the trim, Boyle's law, the bag
//! capacity, and the order of the RK4 integrator.

use crate::common;

use common::*;
use plant_sim::model::{StateVector, ix};
use plant_sim::{EventKind, Model, Plant};

/// A vessel with every optional term of MODEL.md switched on (CG off the origin, a buoyancy
/// gradient, linear heave damping, an explicit drag area), so that a term the defaults zero out
/// cannot hide.
fn everything_on() -> plant_sim::ScenarioFile {
    let mut f = defaults();
    f.vessel.x_g = 0.04;
    f.vessel.z_g = 0.03;
    f.vessel.x_b = -0.02;
    f.vessel.z_b = -0.15;
    f.vessel.buoyancy_depth_gradient = 40.0;
    f.vessel.heave_damping = -250.0;
    f.vessel.drag_area = Some(15.0);
    f.vessel.bags.x_lift = -0.2;
    f.vessel.bags.z_lift = -1.2;
    f
}

#[test]
fn derivative_matches_the_equations_of_model_md() {
    for file in [defaults(), everything_on()] {
        let m = Model::new(&file);
        let states: [StateVector; 5] = [
            // Rising at the seabed depth, bow up, filling.
            [-0.12, 0.03, 30.0, 0.05, 9.0, 0.1, 0.0, 40.0],
            // Sinking, bow down, dumping.
            [0.3, -0.2, 12.0, -0.2, 4.0, 0.0, 1.5, 10.0],
            // Bags above the surface (z + z_L < 0): bag pressure is atmospheric.
            [-0.5, 0.1, 0.8, 0.1, 2.0, 0.0, 0.0, 60.0],
            // Past capacity: the volume is clamped to V_cap.
            [0.05, 0.0, 20.0, 0.01, 80.0, 0.2, 0.0, 20.0],
            // Deep and steep.
            [0.0, 0.5, 50.0, 0.6, 12.0, 0.3, 0.3, 1.0],
        ];
        for x in &states {
            let u = free_inputs(0.25, 0.5);
            let got = m.derivative(x, &u);
            let want = model_md_derivative(&file, x, &u);
            for i in 0..8 {
                let tol = 1e-12 * want[i].abs().max(1e-3);
                assert!(
                    (got[i] - want[i]).abs() <= tol,
                    "component {i} at {x:?}: derivative {} but MODEL.md gives {}",
                    got[i],
                    want[i]
                );
            }
        }
    }
}

#[test]
fn external_push_enters_the_heave_and_pitch_equations() {
    let file = everything_on();
    let m = Model::new(&file);
    let x = [0.1, 0.02, 25.0, 0.03, 8.0, 0.0, 0.0, 60.0];
    let mut u = free_inputs(0.0, 0.0);
    u.ext_heave = 500.0;
    u.ext_pitch = -300.0;
    let got = m.derivative(&x, &u);
    let want = model_md_derivative(&file, &x, &u);
    assert!(max_abs_diff(&got, &want) < 1e-12, "{got:?} vs {want:?}");
    let quiet = m.derivative(&x, &free_inputs(0.0, 0.0));
    assert!(
        got[ix::W] > quiet[ix::W],
        "a downward push accelerates downward"
    );
}

#[test]
fn held_vessel_does_not_move_but_its_gas_does() {
    let m = Model::new(&defaults());
    let x = [0.0, 0.0, 30.0, 0.0, 5.0, 0.2, 0.0, 30.0];
    let mut u = free_inputs(0.2, 0.0);
    u.held = true;
    let d = m.derivative(&x, &u);
    assert_eq!(&d[..4], &[0.0; 4]);
    assert_eq!(d[ix::N], 0.2);
    assert_eq!(d[ix::SUPPLY], -0.2);
}

#[test]
fn gas_stops_when_the_supply_is_spent_and_dump_stops_when_bags_are_empty() {
    let m = Model::new(&defaults());
    let u = free_inputs(0.3, 0.0);
    let spent = [0.0, 0.0, 20.0, 0.0, 3.0, 0.3, 0.0, 0.0];
    let d = m.derivative(&spent, &u);
    assert_eq!(d[ix::N], 0.0, "no supply, no fill");
    assert_eq!(d[ix::SUPPLY], 0.0);
    let empty = [0.0, 0.0, 20.0, 0.0, 0.0, 0.0, 1.0, 60.0];
    let d = m.derivative(&empty, &free_inputs(0.0, 1.0));
    assert_eq!(
        d[ix::N],
        0.0,
        "empty bags pass nothing through the dump valve"
    );
}

#[test]
fn neutral_vessel_at_the_trim_has_zero_acceleration() {
    let m = Model::new(&defaults());
    for z in [5.0, 20.0, 30.0, 50.0] {
        let x = trim_state(&m, z, 0.0);
        let d = m.derivative(&x, &free_inputs(0.0, 0.0));
        // Forces of order 3e4 N, accelerations to round-off of them.
        assert!(d[ix::W].abs() < 1e-12, "z {z}: w' = {}", d[ix::W]);
        assert!(d[ix::Q].abs() < 1e-12, "z {z}: q' = {}", d[ix::Q]);
        let f = m.forces(&x);
        assert!(
            (f.lift / f.submerged_weight - 1.0).abs() < 1e-13,
            "z {z}: V_n gives lift = G"
        );
        // The trim is not level: the bags pull at x_L = 0.1 m ahead of the CG.
        assert!(x[ix::THETA] > 0.001, "z {z}: trim {}", x[ix::THETA]);
    }
}

#[test]
fn neutrally_buoyant_free_vessel_stays_put_for_60_s() {
    let file = defaults();
    let mut plant = Plant::new(&file);
    let m = plant.model().clone();
    let z0 = 20.0;
    let x0 = trim_state(&m, z0, 0.0);
    plant.set_state(x0, false);
    let mut max_dz: f64 = 0.0;
    let mut max_dtheta: f64 = 0.0;
    let mut events = Vec::new();
    for _ in 0..60_000 {
        let out = plant.step(&valves(0.0, 0.0));
        events.extend_from_slice(out.events);
        max_dz = max_dz.max((out.state[ix::Z] - z0).abs());
        max_dtheta = max_dtheta.max((out.state[ix::THETA] - x0[ix::THETA]).abs());
    }
    assert!(plant.time().as_secs_f64() >= 60.0);
    assert!(events.is_empty(), "no event expected: {events:?}");
    assert!(max_dz < 1e-3, "depth moved {max_dz} m");
    assert!(
        max_dtheta < 1e-6,
        "pitch moved {max_dtheta} rad from the trim"
    );
    let t = plant.truth();
    assert!(t.heave_velocity.abs() < 1e-4 && t.pitch_rate.abs() < 1e-6);
    assert!((t.gas_free - x0[ix::N]).abs() < 1e-12, "no gas lost");
}

#[test]
fn pitch_disturbance_settles_back_at_the_trim() {
    // MODEL.md: the linear pitch damping M_q keeps the pitch mode from ringing for ever. The
    // pitch mode (about 3.3 rad/s, decay 0.32 1/s) settles long before the slow depth
    // instability of fixed gas (next test) has moved the vessel.
    let file = defaults();
    let mut plant = Plant::new(&file);
    let m = plant.model().clone();
    let z0 = 20.0;
    let mut x0 = trim_state(&m, z0, 0.0);
    let trim = x0[ix::THETA];
    x0[ix::THETA] += 2f64.to_radians();
    plant.set_state(x0, false);
    run_for(&mut plant, &valves(0.0, 0.0), 2.0);
    let early = (plant.truth().pitch - trim).abs();
    assert!(
        early > 1e-3,
        "the mode is lightly damped: still {early} rad off after 2 s"
    );
    run_for(&mut plant, &valves(0.0, 0.0), 13.0);
    let t = plant.truth();
    assert!(
        (t.pitch - trim).abs() < 2e-4,
        "pitch {} rad, trim {trim} rad",
        t.pitch
    );
    assert!(t.pitch_rate.abs() < 2e-3, "pitch rate {}", t.pitch_rate);
    assert!((t.depth - z0).abs() < 0.05, "depth {}", t.depth);
}

#[test]
fn neutral_depth_is_unstable_with_fixed_gas() {
    // Boyle: pushed down, the gas shrinks and the vessel sinks further (to the seabed); pushed
    // up, it expands and the vessel rises. A sign error in the Boyle or lift terms would make
    // this equilibrium stable.
    for (dz, sinks) in [(0.01, true), (-0.01, false)] {
        let mut plant = Plant::new(&defaults());
        let m = plant.model().clone();
        let mut x0 = trim_state(&m, 20.0, 0.0);
        x0[ix::Z] += dz;
        plant.set_state(x0, false);
        let events = run_for(&mut plant, &valves(0.0, 0.0), 20.0);
        let t = plant.truth();
        if sinks {
            assert!(
                t.depth > 20.3,
                "pushed down 1 cm, at {} m after 20 s",
                t.depth
            );
            assert!(t.heave_velocity > 0.0);
        } else {
            assert!(
                t.depth < 19.7,
                "pushed up 1 cm, at {} m after 20 s",
                t.depth
            );
            assert!(t.heave_velocity < 0.0);
        }
        assert!(events.is_empty(), "{events:?}");
    }
}

#[test]
fn boyle_volume_times_pressure_is_constant_at_fixed_gas() {
    let m = Model::new(&defaults());
    let n = 5.0;
    let pv = n * m.p_atm;
    for z in [2.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0] {
        let f = m.forces(&state(0.0, 0.0, z, 0.0, n));
        // The bags sit z_L = -1.5 m above the CG.
        let p = m.p_atm + m.rho * m.g * (z - 1.5);
        assert!((f.bag_pressure - p).abs() < 1e-9 * p, "z {z}");
        assert!(
            (f.gas_volume * f.bag_pressure - pv).abs() < 1e-12 * pv,
            "z {z}: V p = {} vs n p_atm = {pv}",
            f.gas_volume * f.bag_pressure
        );
        let lift = (m.rho - m.rho_gas0 * p / m.p_atm) * m.g * f.gas_volume;
        assert!((f.lift - lift).abs() < 1e-9 * lift, "z {z}: eq. 16");
    }
    // Above the surface the bags are at atmospheric pressure and hold n at its free volume.
    let f = m.forces(&state(0.0, 0.0, 1.0, 0.0, n));
    assert_eq!(f.bag_pressure, m.p_atm);
    assert!((f.gas_volume - n).abs() < 1e-12);
    // Past capacity the volume is V_cap.
    let f = m.forces(&state(0.0, 0.0, 10.0, 0.0, 1000.0));
    assert_eq!(f.gas_volume, m.v_cap);
}

#[test]
fn model_md_section_1_figures_15_nm3_at_30_m() {
    // 0.15 Nm3/s for 100 s = 15 Nm3 is 3.78 m3 at 30 m, the 1.3 G breakout lift.
    let m = Model::new(&defaults());
    let p30 = m.p_atm + m.rho * m.g * 30.0;
    let v = 15.0 * m.p_atm / p30;
    assert!((v - 3.78).abs() < 0.01, "{v}");
    let ratio = m.lift_per_volume(p30) * v / m.submerged_weight(30.0);
    assert!((ratio - 1.3).abs() < 0.005, "{ratio}");
}

#[test]
fn boyle_holds_along_a_free_ascent() {
    // A light free vessel rises from 30 m to 10 m with its valves shut: n stays, V p_bag stays.
    let mut plant = Plant::new(&defaults());
    let m = plant.model().clone();
    let n = free_gas_for_volume(&m, 30.0, 1.15 * m.neutral_volume(30.0));
    plant.set_state(state(0.0, 0.0, 30.0, 0.0, n), false);
    let pv = n * m.p_atm;
    let mut checked = Vec::new();
    let reached = step_until(&mut plant, &valves(0.0, 0.0), 400_000, |s| {
        let t = &s.after;
        assert!(
            (t.gas_volume * t.bag_pressure - pv).abs() < 1e-9 * pv,
            "at {} m: V p = {}",
            t.depth,
            t.gas_volume * t.bag_pressure
        );
        assert!(s.events.is_empty(), "{:?}", s.events);
        if checked.last().is_none_or(|&d: &f64| d - t.depth > 2.0) {
            checked.push(t.depth);
        }
        t.depth <= 10.0
    });
    assert!(reached.is_some(), "never rose to 10 m");
    assert!(checked.len() >= 8, "checked at {checked:?}");
    let t = plant.truth();
    assert_eq!(t.gas_free, n);
    // The gas expanded on the way up.
    assert!(t.gas_volume > 1.15 * m.neutral_volume(30.0) * 1.5);
}

#[test]
fn relief_valve_keeps_the_volume_at_capacity_on_a_free_ascent() {
    // Bags full at 20 m, rising freely: the expanding gas spills, V stays at V_cap.
    let mut plant = Plant::new(&defaults());
    let m = plant.model().clone();
    let n0 = m.capacity_free_gas(20.0) * (1.0 - 1e-9);
    plant.set_state(state(0.0, 0.0, 20.0, 0.0, n0), false);
    let mut opened = None;
    step_until(&mut plant, &valves(0.0, 0.0), 200_000, |s| {
        assert!(s.after.gas_volume <= m.v_cap * (1.0 + 1e-12));
        if s.events.iter().any(|e| e.kind == EventKind::ReliefOpened) {
            opened.get_or_insert(s.after.depth);
        }
        s.after.depth <= 12.0
    })
    .expect("rose to 12 m");
    assert!(
        opened.is_some_and(|z| z > 19.9),
        "relief opened at {opened:?}"
    );
    let t = plant.truth();
    assert!(t.relief_open);
    assert!((t.gas_volume - m.v_cap).abs() < 1e-9 * m.v_cap);
    let cap = m.capacity_free_gas(t.depth);
    assert!((t.gas_free - cap).abs() < 1e-9 * cap);
    // Gas is conserved: what is not in the bags was spilled.
    assert!(
        (t.gas_spilled - (n0 - t.gas_free)).abs() < 1e-9,
        "spilled {} of {}",
        t.gas_spilled,
        n0 - t.gas_free
    );
}

/// `steps` RK4 steps of length `h`, asserting the stretch stays smooth (rising, below
/// capacity, bags submerged, gas in supply and bags).
fn integrate(m: &Model, x0: &StateVector, h: f64, steps: usize) -> StateVector {
    let u = free_inputs(0.2, 0.0);
    let mut x = *x0;
    for _ in 0..steps {
        x = m.rk4(&x, &u, h);
        assert!(
            x[ix::W] < 0.0,
            "w crossed zero: the drag w|w| is not smooth there"
        );
        assert!(m.forces(&x).gas_volume < m.v_cap);
        assert!(x[ix::Z] + m.z_l > 0.0);
        assert!(x[ix::N] > 0.0 && x[ix::SUPPLY] > 0.0);
    }
    x
}

#[test]
fn rk4_converges_at_fourth_order_on_a_smooth_stretch() {
    let file = everything_on();
    let m = Model::new(&file);
    // Rising, pitching, filling, with the valve lag moving.
    let mut x0 = trim_state(&m, 20.0, -0.2);
    x0[ix::Q] = 0.05;
    x0[ix::THETA] += 0.03;
    x0[ix::N] *= 1.3;
    x0[ix::FILL] = 0.05;
    let span = 2.0;
    let reference = integrate(&m, &x0, span / 16_000.0, 16_000);
    let err = |steps: usize| {
        let x = integrate(&m, &x0, span / steps as f64, steps);
        max_abs_diff(&x, &reference)
    };
    let (e1, e2, e4) = (err(40), err(80), err(160));
    let (r1, r2) = (e1 / e2, e2 / e4);
    assert!(e4 > 1e-13, "errors {e1:e} {e2:e} {e4:e} lost in round-off");
    assert!(
        (12.0..20.0).contains(&r1) && (12.0..20.0).contains(&r2),
        "error ratios {r1:.2} {r2:.2} (errors {e1:e} {e2:e} {e4:e}); fourth order gives 16"
    );
    // And the integrator agrees with the independent right-hand side: one tiny step is an Euler
    // step of MODEL.md to second order.
    let h = 1e-6;
    let one = m.rk4(&x0, &free_inputs(0.2, 0.0), h);
    let d = model_md_derivative(&file, &x0, &free_inputs(0.2, 0.0));
    for i in 0..8 {
        let euler = x0[i] + h * d[i];
        assert!(
            (one[i] - euler).abs() < 1e-10 * (1.0 + x0[i].abs()),
            "component {i}"
        );
    }
}

#[test]
fn plant_steps_agree_with_rk4_of_the_model() {
    // The plant may integrate by a faster path (exact valve lags, carried pitch trigonometry);
    // it must stay on the trajectory of `Model::rk4` with the same step.
    let file = everything_on();
    let mut plant = Plant::new(&file);
    let m = plant.model().clone();
    let h = plant.step_nanos() as f64 * 1e-9;
    let mut x = trim_state(&m, 20.0, -0.1);
    x[ix::THETA] += 0.05;
    x[ix::N] *= 1.1;
    x[ix::FILL] = 0.05;
    plant.set_state(x, false);
    let mut worst: f64 = 0.0;
    for k in 0..6000 {
        // Fill, then dump, then shut: both valve lags move.
        let (fill, dump) = match k {
            0..2000 => (0.2, 0.0),
            2000..4000 => (0.0, 0.8),
            _ => (0.0, 0.0),
        };
        let out = plant.step(&valves(fill, dump));
        assert!(out.events.is_empty(), "{:?}", out.events);
        x = m.rk4(&x, &free_inputs(fill, dump), h);
        worst = worst.max(max_abs_diff(out.state, &x));
    }
    assert!(worst < 1e-9, "plant and Model::rk4 differ by {worst:e}");
    // The stretch moved: it is not a trivial agreement.
    assert!((plant.truth().depth - 20.0).abs() > 0.1);
}
