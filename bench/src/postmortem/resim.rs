//! The model against the sea: plant-sim's plant driven by the recorded valve commands, from the
//! recorded initial state (the resting depth and pitch the log starts with), with a scenario's
//! parameters; its depth, ascent speed and pitch against the measured ones.

use plant_sim::model::ix;
use plant_sim::{Plant, PlantInputs, ScenarioFile};

use super::obs::{Observations, Signal};

/// A scenario's seabed within this of the log's resting depth is the log's initial depth, m.
pub const SEABED_AGREES: f64 = 0.05;

/// The predicted signals are kept at this period, s.
pub const KEEP_PERIOD: f64 = 0.05;

/// One compared signal.
#[derive(Debug, Clone, PartialEq)]
pub struct Error {
    /// What was compared.
    pub name: String,
    /// Root mean square of measured minus predicted.
    pub rms: f64,
    /// Largest |measured - predicted| and when.
    pub max: (f64, f64),
    /// Samples compared.
    pub samples: usize,
}

/// The measured motion at an instant, which a re-simulation in segments starts each segment
/// from (the gas, the valves and the supply carry on from the segment before).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    /// When, s.
    pub t: f64,
    /// Depth, m.
    pub depth: f64,
    /// Heave velocity, m/s, positive down.
    pub heave_velocity: f64,
    /// Pitch, rad.
    pub pitch: f64,
    /// Pitch rate, rad/s.
    pub pitch_rate: f64,
}

/// A re-simulation.
#[derive(Debug, Clone, Default)]
pub struct Resim {
    /// Predicted depth, m.
    pub depth: Signal,
    /// Predicted ascent speed, m/s.
    pub ascent: Signal,
    /// Predicted pitch, deg.
    pub pitch_deg: Signal,
    /// Predicted pitch rate, deg/s.
    pub pitch_rate_deg: Signal,
    /// The plant's own breakout time, s.
    pub breakout: Option<f64>,
    /// The gas lift over the submerged weight when the vessel was released.
    pub release_lift_ratio: Option<f64>,
    /// The errors against the measured signals.
    pub errors: Vec<Error>,
    /// How it was set up, in words.
    pub setup: Vec<String>,
}

fn mean_over(s: &Signal, from: f64, to: f64) -> Option<f64> {
    let v: Vec<f64> =
        s.t.iter()
            .zip(&s.y)
            .filter(|(t, _)| **t >= from && **t <= to)
            .map(|(_, y)| *y)
            .collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Measured minus predicted over the measured samples inside the prediction's span.
pub fn compare(name: &str, measured: &Signal, predicted: &Signal) -> Option<Error> {
    let (&p0, &p1) = (predicted.t.first()?, predicted.t.last()?);
    let (mut sum, mut n, mut max) = (0.0, 0usize, (0.0f64, 0.0));
    for (&t, &y) in measured.t.iter().zip(&measured.y) {
        if t < p0 || t > p1 {
            continue;
        }
        let Some(p) = predicted.at(t) else { continue };
        let e = y - p;
        if !e.is_finite() {
            continue;
        }
        sum += e * e;
        n += 1;
        if e.abs() > max.0 {
            max = (e.abs(), t);
        }
    }
    (n > 0).then(|| Error {
        name: name.into(),
        rms: (sum / n as f64).sqrt(),
        max,
        samples: n,
    })
}

/// Re-simulates the log with `file`'s parameters; `None` when the log has no valve commands or
/// no depth to start from. `rest` is the resting depth the log starts at (the seabed), when it
/// starts at rest; `measured_ascent` is compared with the predicted ascent speed.
pub fn resimulate(
    obs: &Observations,
    file: &ScenarioFile,
    rest: Option<f64>,
    measured_ascent: &Signal,
) -> Option<Resim> {
    let seg = Segmented {
        until: f64::INFINITY,
        anchors: &[],
    };
    resimulate_until(obs, file, rest, measured_ascent, seg)
}

/// How a re-simulation departs from the plain one.
#[derive(Debug, Clone, Copy)]
pub struct Segmented<'a> {
    /// It ends here (s on the log's clock) instead of at the log's end.
    pub until: f64,
    /// At each of these (in time order) where the vessel is free, its motion is set to the
    /// measured one.
    pub anchors: &'a [Anchor],
}

/// The instants a re-simulation of `obs` with `file` steps at: from the log's start (or 0),
/// every plant step. An anchor is set at the end of a step, so one placed off these instants
/// would start its segment from the measured motion of a moment before.
pub fn grid(obs: &Observations, file: &ScenarioFile) -> Option<(f64, f64)> {
    let step_ns = ((file.scenario.plant_step * 1e9).round() as u64).max(1);
    Some((obs.span?.0.max(0.0), step_ns as f64 * 1e-9))
}

/// [`resimulate`] with the departures of `seg`.
pub fn resimulate_until(
    obs: &Observations,
    file: &ScenarioFile,
    rest: Option<f64>,
    measured_ascent: &Signal,
    seg: Segmented,
) -> Option<Resim> {
    let (until, anchors) = (seg.until, seg.anchors);
    if obs.commands.is_empty() || obs.depth.is_empty() {
        return None;
    }
    let end = obs.span?.1.min(until);
    let (t0, h) = grid(obs, file)?;
    let mut f = file.clone();
    let mut setup = Vec::new();
    // The recorded initial state: the resting depth and pitch the log starts with. A scenario
    // whose seabed the log confirms (within a few centimetres) is the better record of it: the
    // readings' noise, amplified by the gas's expansion (the open loop is unstable in depth),
    // would otherwise part the prediction from the log within a minute.
    let measured = rest.unwrap_or(obs.depth.y[0]);
    let confirmed = rest.is_some() && (file.scenario.seabed_depth - measured).abs() < SEABED_AGREES;
    if !confirmed {
        f.scenario.seabed_depth = measured;
        if let Some(p) = mean_over(
            &obs.pitch_deg,
            obs.pitch_deg.t.first().copied().unwrap_or(0.0),
            t0 + 1.0,
        ) {
            f.scenario.initial_pitch_deg = p;
        }
    }
    f.faults.clear();
    setup.push(format!(
        "from rest at {:.3} m, pitch {:.2} deg ({}); valve commands from {}; the scenario's faults left out (the recording already holds their effect on the commands)",
        f.scenario.seabed_depth,
        f.scenario.initial_pitch_deg,
        if confirmed {
            format!("the scenario's seabed, which the log's resting depth {measured:.3} m confirms")
        } else if rest.is_some() {
            "the log's resting depth and first pitch".to_string()
        } else {
            "not at rest when the log starts: its first depth".to_string()
        },
        obs.command_source
    ));
    let mut plant = Plant::with_faults(&f, plant_sim::FaultSchedule::default());
    debug_assert_eq!(plant.step_nanos() as f64 * 1e-9, h);
    let mut out = Resim {
        setup,
        ..Resim::default()
    };
    let keep = |out: &mut Resim, t: f64, p: &Plant| {
        let tr = p.truth();
        out.depth.push("re-simulation", t, tr.depth);
        out.ascent.push("re-simulation", t, tr.ascent_speed);
        out.pitch_deg
            .push("re-simulation", t, tr.pitch.to_degrees());
        out.pitch_rate_deg
            .push("re-simulation", t, tr.pitch_rate.to_degrees());
    };
    keep(&mut out, t0, &plant);
    let mut next_keep = t0 + KEEP_PERIOD;
    let mut inputs = PlantInputs::default();
    let steps = ((end - t0) / h).floor() as u64;
    let mut anchors = anchors.iter().filter(|a| a.t > t0).peekable();
    for k in 0..steps {
        let t = t0 + k as f64 * h;
        inputs.valve = obs.command_at(t + 1e-9).unwrap_or_default();
        let o = plant.step(&inputs);
        if out.breakout.is_none() {
            for e in o.events {
                if let plant_sim::EventKind::Breakout { lift_ratio, .. } = e.kind {
                    out.breakout = Some(t + h);
                    out.release_lift_ratio = Some(lift_ratio);
                }
            }
        }
        let now = t + h;
        if let Some(a) = anchors.next_if(|a| now + 1e-9 >= a.t) {
            // Kept before and after, at the same instant, so nothing interpolates across it.
            keep(&mut out, now, &plant);
            if !plant.on_seabed() {
                let mut x = *plant.state();
                x[ix::Z] = a.depth;
                x[ix::W] = a.heave_velocity;
                x[ix::THETA] = a.pitch;
                x[ix::Q] = a.pitch_rate;
                plant.set_state(x, false);
            }
            keep(&mut out, now, &plant);
            while now + 1e-9 >= next_keep {
                next_keep += KEEP_PERIOD;
            }
        } else if now + 1e-9 >= next_keep {
            keep(&mut out, now, &plant);
            next_keep += KEEP_PERIOD;
        }
    }
    out.errors
        .extend(compare("depth (m)", &obs.depth, &out.depth));
    out.errors
        .extend(compare("ascent speed (m/s)", measured_ascent, &out.ascent));
    out.errors
        .extend(compare("pitch (deg)", &obs.pitch_deg, &out.pitch_deg));
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compare_gives_rms_and_max_over_the_overlap() {
        let mut m = Signal::default();
        let mut p = Signal::default();
        for i in 0..=10 {
            let t = i as f64;
            p.push("p", t, t);
            m.push("m", t, t + if i == 4 { 2.0 } else { 0.0 });
        }
        m.push("m", 20.0, 100.0);
        let e = compare("x", &m, &p).unwrap();
        assert_eq!(e.samples, 11);
        assert!((e.rms - (4.0f64 / 11.0).sqrt()).abs() < 1e-12);
        assert_eq!(e.max, (2.0, 4.0));
    }
}
