//! Helpers shared by the integration tests: operating points, a stepping loop and an
//! independent transcription of the MODEL.md equations.
//!
//! Each test binary uses only part of this module.
#![allow(dead_code)]

use plant_sim::model::{NX, StateVector, StepInputs, ix};
use plant_sim::{Event, Model, Plant, PlantInputs, ScenarioFile, Truth};
use protocols::valve::ValveCommand;

/// The default scenario (every MODEL.md section 4 default).
pub fn defaults() -> ScenarioFile {
    ScenarioFile::default()
}

/// Inputs for a free vessel with both valves set to the given set-points.
pub fn free_inputs(fill_cmd: f64, dump_cmd: f64) -> StepInputs {
    StepInputs {
        fill_cmd,
        dump_cmd,
        held: false,
        purging: false,
        ext_heave: 0.0,
        ext_pitch: 0.0,
    }
}

/// Free gas (Nm3) that has volume `v` (m3) in the bags with the CG at depth `z`.
pub fn free_gas_for_volume(m: &Model, z: f64, v: f64) -> f64 {
    v * m.bag_pressure(z) / m.p_atm
}

/// A plant state with the given motion, gas and the default supply, valves shut.
pub fn state(w: f64, q: f64, z: f64, theta: f64, n: f64) -> StateVector {
    let mut x = [0.0; NX];
    x[ix::W] = w;
    x[ix::Q] = q;
    x[ix::Z] = z;
    x[ix::THETA] = theta;
    x[ix::N] = n;
    x[ix::SUPPLY] = 60.0;
    x
}

/// The trim state at depth `z`: heave speed `w`, no pitch rate, the trim pitch and the neutral
/// gas volume.
pub fn trim_state(m: &Model, z: f64, w: f64) -> StateVector {
    let theta = bench::controller::design::trim_pitch(m, z);
    let n = free_gas_for_volume(m, z, m.neutral_volume(z));
    state(w, 0.0, z, theta, n)
}

/// Valve command as plant inputs.
pub fn valves(fill: f64, dump: f64) -> PlantInputs {
    PlantInputs {
        valve: ValveCommand { fill, dump },
        ..PlantInputs::default()
    }
}

/// One plant step as plain data.
#[derive(Debug, Clone)]
pub struct Step {
    /// The truth before the step.
    pub before: Truth,
    /// The truth after it.
    pub after: Truth,
    /// The state vector after it.
    pub state: StateVector,
    /// The plant's events during it.
    pub events: Vec<Event>,
}

/// Steps `plant` with constant `inputs` until `stop` says so or `max_steps` have run; returns
/// the step on which `stop` fired, if any.
pub fn step_until(
    plant: &mut Plant,
    inputs: &PlantInputs,
    max_steps: u64,
    mut stop: impl FnMut(&Step) -> bool,
) -> Option<Step> {
    for _ in 0..max_steps {
        let before = plant.truth();
        let out = plant.step(inputs);
        let state = *out.state;
        let events = out.events.to_vec();
        let step = Step {
            before,
            after: plant.truth(),
            state,
            events,
        };
        if stop(&step) {
            return Some(step);
        }
    }
    None
}

/// Steps `plant` for `seconds` with constant `inputs`, collecting every event.
pub fn run_for(plant: &mut Plant, inputs: &PlantInputs, seconds: f64) -> Vec<Event> {
    let steps = (seconds * 1e9 / plant.step_nanos() as f64).round() as u64;
    let mut events = Vec::new();
    for _ in 0..steps {
        events.extend_from_slice(plant.step(inputs).events);
    }
    events
}

/// The right-hand side of MODEL.md section 2, transcribed from the document and computed from
/// the scenario's raw parameters (not from [`Model`]'s derived constants), for a free vessel
/// with gas in the supply and the bags.
pub fn model_md_derivative(f: &ScenarioFile, x: &StateVector, u: &StepInputs) -> StateVector {
    let v = &f.vessel;
    let e = &f.environment;
    let (rho, g, p_atm) = (e.water_density, e.gravity, e.atmospheric_pressure);
    let [w, q, z, theta, n, fill, dump, _supply] = *x;
    let l = v.length;
    let m = v.mass;

    let big_w = m * g;
    let b_s = rho * v.displacement * g + v.buoyancy_depth_gradient * z;
    let big_g = big_w - b_s;
    let p_bag = p_atm + rho * g * (z + v.bags.z_lift).max(0.0);
    let vol = (n * p_atm / p_bag).min(v.bags.capacity);
    let rho_gas = e.gas_density * p_bag / p_atm;
    let b_a = (rho - rho_gas) * g * vol;

    let (s, c) = (theta.sin(), theta.cos());
    let z_hs = big_g * c;
    let m_hs = -(v.z_g * big_w - v.z_b * b_s) * s - (v.x_g * big_w - v.x_b * b_s) * c;
    let z_gas = -b_a * c;
    let m_gas = (v.bags.z_lift * s + v.bags.x_lift * c) * b_a;

    let z_wd = 0.5 * rho * l.powi(3) * v.z_wdot;
    let z_qd = 0.5 * rho * l.powi(4) * v.z_qdot;
    let m_wd = 0.5 * rho * l.powi(4) * v.m_wdot;
    let m_qd = 0.5 * rho * l.powi(5) * v.m_qdot;
    let a_s = v.drag_area.unwrap_or(v.length * v.beam);

    let rhs_z = m * v.z_g * q * q + z_hs + z_gas
        - 0.5 * rho * v.drag_coefficient * a_s * w * w.abs()
        + v.heave_damping * w
        + u.ext_heave;
    let rhs_m = -m * v.z_g * w * q + m_hs + m_gas + v.pitch_damping * q + u.ext_pitch;
    let mm = nalgebra::Matrix2::new(
        m - z_wd,
        -m * v.x_g - z_qd,
        -m * v.x_g - m_wd,
        v.inertia_yy - m_qd,
    );
    let acc = mm
        .lu()
        .solve(&nalgebra::Vector2::new(rhs_z, rhs_m))
        .expect("mass matrix is regular");

    let tau = v.gas.valve_time_constant;
    [
        acc[0],
        acc[1],
        w,
        q,
        fill - dump,
        (u.fill_cmd - fill) / tau,
        (u.dump_cmd - dump) / tau,
        -fill,
    ]
}

/// Largest absolute difference between two state vectors.
pub fn max_abs_diff(a: &StateVector, b: &StateVector) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}
