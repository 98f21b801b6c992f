//! `Plant::advance` takes the steps `Plant::step` takes, bit for bit: the same state after every
//! step, the same readings and events at the same instants, whatever instants the caller stops
//! at; through breakout, fault windows, a breach with its purge and a landing.

use plant_sim::model::StateVector;
use plant_sim::{Plant, PlantInputs, ScenarioFile};
use protocols::sensor::Reading;
use protocols::time::SimTime;
use protocols::valve::ValveCommand;

const MS: u64 = 1_000_000;

/// The valve command from `t` on: fill to breakout and beyond, hold, then over-fill (the vessel
/// rises, breaches and purges), then dump; changes on whole milliseconds.
fn command(t: SimTime) -> PlantInputs {
    let s = t.as_nanos() / MS;
    let (fill, dump) = match s {
        0..100_000 => (0.15, 0.0),
        100_000..140_000 => (0.0, 0.02),
        140_000..200_000 => (0.3, 0.0),
        _ => (0.0, 0.5),
    };
    PlantInputs {
        valve: ValveCommand { fill, dump },
        ..PlantInputs::default()
    }
}

/// The next instant the command changes after `t`.
fn next_change(t: SimTime) -> SimTime {
    let ms = t.as_nanos() / MS;
    let next = [100_000, 140_000, 200_000]
        .into_iter()
        .find(|&c| c > ms)
        .unwrap_or(u64::MAX / MS);
    SimTime::from_nanos(next * MS)
}

/// What a run showed: the state after every step, and the readings and events with the time
/// of the step that produced them (as text: a garbled reading may hold NaN).
#[derive(Default)]
struct Seen {
    states: Vec<(SimTime, StateVector)>,
    outputs: Vec<(SimTime, String)>,
}

impl Seen {
    fn output(&mut self, t: SimTime, readings: &[Reading], backups: &[Reading], events: &str) {
        if !readings.is_empty() || !backups.is_empty() || events != "[]" {
            self.outputs
                .push((t, format!("{readings:?} {backups:?} {events}")));
        }
    }
}

fn scenario() -> ScenarioFile {
    // A vessel pushed up hard for a while, with a sensor fault and a fill valve stuck open in
    // windows of their own.
    let text = "[scenario]\nname = \"advance\"\nseabed_depth = 30.0\ninitial_flow = 0.15\n\
        target_depth = 5.0\nduration = 400.0\nbreakout_mode = \"time\"\nbreakout_time = 100.0\n\
        seed = 3\n\n\
        [[faults]]\nstart = 150.0\nend = 170.0\nvalve = \"fill\"\nmode = \"stuck_open\"\n\n\
        [[faults]]\nstart = 120.0\nend = 180.0\nsensor = \"hull_pressure\"\nmode = \"garbage\"\n\
        probability = 0.2\n\n\
        [[faults]]\nstart = 190.0\nend = 195.0\nforce = \"vessel\"\nmode = \"external\"\n\
        heave = -5000.0\npitch = 2000.0\n";
    ScenarioFile::parse(text, std::path::Path::new("advance.toml")).expect("scenario")
}

fn by_steps(file: &ScenarioFile) -> Seen {
    let mut plant = Plant::new(file);
    let end = SimTime::from_secs_f64(file.scenario.duration);
    let mut seen = Seen::default();
    while plant.time() < end {
        let inputs = command(plant.time());
        let out = plant.step(&inputs);
        seen.states.push((out.time, *out.state));
        let events = format!("{:?}", out.events);
        let (t, r, b) = (
            out.time,
            out.readings.to_vec(),
            out.backup_readings.to_vec(),
        );
        seen.output(t, &r, &b, &events);
    }
    seen
}

/// The same run through `advance`, stopping at the command's changes and at the instants
/// `stops` picks.
fn by_advance(file: &ScenarioFile, mut stops: impl FnMut(SimTime) -> SimTime) -> Seen {
    let mut plant = Plant::new(file);
    let end = SimTime::from_secs_f64(file.scenario.duration);
    let mut seen = Seen::default();
    while plant.time() < end {
        let now = plant.time();
        let inputs = command(now);
        let until = next_change(now).min(stops(now)).min(end);
        let states = &mut seen.states;
        let out = plant.advance(&inputs, until, |t, x| states.push((t, *x)));
        assert!(
            out.time <= until.max(now.plus_nanos(MS)),
            "went past {until}"
        );
        let events = format!("{:?}", out.events);
        let (t, r, b) = (
            out.time,
            out.readings.to_vec(),
            out.backup_readings.to_vec(),
        );
        seen.output(t, &r, &b, &events);
    }
    seen
}

fn assert_same(a: &Seen, b: &Seen, label: &str) {
    assert_eq!(a.states.len(), b.states.len(), "{label}: steps");
    for ((ta, xa), (tb, xb)) in a.states.iter().zip(&b.states) {
        assert_eq!(ta, tb, "{label}: step times");
        let bits = |x: &StateVector| x.map(f64::to_bits);
        assert_eq!(bits(xa), bits(xb), "{label}: state at {ta}");
    }
    assert_eq!(a.outputs, b.outputs, "{label}: readings and events");
}

#[test]
fn advance_takes_the_steps_of_step_bit_for_bit() {
    let file = scenario();
    let steps = by_steps(&file);
    // The run goes through what the free loop must hand back: breakout, a breach, a landing.
    let text = format!("{:?}", steps.outputs);
    for kind in ["Breakout", "Breached", "Landed"] {
        assert!(text.contains(kind), "no {kind} in the run");
    }
    // Stopping only where the plant stops by itself, at every control tick, and at odd instants.
    let never = |_| SimTime(u64::MAX);
    assert_same(&steps, &by_advance(&file, never), "no stops");
    let tick = |t: SimTime| SimTime::from_nanos((t.as_nanos() / (20 * MS) + 1) * 20 * MS);
    assert_same(&steps, &by_advance(&file, tick), "50 Hz");
    let odd = |t: SimTime| t.plus_nanos(37 * MS);
    assert_same(&steps, &by_advance(&file, odd), "every 37 ms");
}
