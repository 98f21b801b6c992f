//! How fast the bench simulates: case1-30 (30 m seabed, 0.15 Nm3/s, breakout at 100 s in mode
//! `time`) for 1500 s at the 1 ms plant step and 50 Hz control.
//!
//! Each benchmark's throughput is 1500 elements per iteration, one element per simulated second,
//! so criterion's `elem/s` reads as simulated seconds per wall second (x real time).
//!
//! - `closed_loop`: `bench::sim::run`, plant, sensors, controller and judge together.
//! - `plant_only`: the plant alone, replaying the valve commands the closed loop gave, at the
//!   same instants, so it follows the same trajectory without the controller's or judge's cost.
//!
//! After criterion, a few runs are timed with `Instant` and one line per benchmark is printed.
//!
//! Run with `cargo bench -p bench --bench closed_loop`.

use std::hint::black_box;
use std::path::Path;
use std::time::{Duration, Instant};

use bench::controller::ControlOutput;
use bench::sim::RunOptions;
use bench::sink::{Discard, Sink};
use criterion::{Criterion, Throughput};
use plant_sim::{Plant, PlantInputs, ScenarioFile};
use protocols::time::SimTime;
use protocols::valve::ValveCommand;

/// Simulated seconds per run.
const DURATION: f64 = 1500.0;

/// case1-30, from `scenarios/case1-30.toml` at the workspace root.
fn scenario() -> ScenarioFile {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/case1-30.toml");
    let mut f = ScenarioFile::load(&path).expect("scenarios/case1-30.toml");
    f.scenario.duration = DURATION;
    f
}

/// Keeps the valve commands of a closed-loop run with their times.
#[derive(Default)]
struct Commands(Vec<(SimTime, ValveCommand)>);

impl Sink for Commands {
    fn control(&mut self, output: &ControlOutput) {
        self.0.push((output.time, output.command));
    }
}

fn closed_loop(file: &ScenarioFile) -> bench::judge::Summary {
    bench::sim::run(file, &RunOptions::default(), &mut Discard, |_| {})
}

/// The plant alone for the run's duration, each command applied from the first step after its
/// time, as `bench::sim::run` applies it. Returns the final depth.
fn plant_only(file: &ScenarioFile, commands: &[(SimTime, ValveCommand)]) -> f64 {
    let mut plant = Plant::new(file);
    let end = SimTime::from_secs_f64(file.scenario.duration);
    let mut inputs = PlantInputs::default();
    let mut next = commands.iter().peekable();
    while plant.time() < end {
        while let Some(&&(t, c)) = next.peek() {
            if t > plant.time() {
                break;
            }
            inputs.valve = c;
            next.next();
        }
        let out = plant.step(&inputs);
        black_box(out.readings.len());
    }
    plant.state()[plant_sim::model::ix::Z]
}

/// The CPU time this thread has run, from Linux's `/proc/thread-self/schedstat` (its first
/// field, nanoseconds on a CPU); `None` elsewhere.
fn thread_cpu() -> Option<Duration> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = text.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

/// Median and best wall time of `runs` calls of `f` (the best is the steadier figure on a
/// shared machine), and the median CPU time of a call (what the run costs whatever else
/// shares the machine).
fn time_runs(runs: usize, mut f: impl FnMut()) -> (Duration, Duration, Option<Duration>) {
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for _ in 0..runs {
        let (start, cpu0) = (Instant::now(), thread_cpu());
        f();
        wall.push(start.elapsed());
        if let (Some(a), Some(b)) = (cpu0, thread_cpu()) {
            cpu.push(b - a);
        }
    }
    wall.sort();
    cpu.sort();
    (wall[runs / 2], wall[0], cpu.get(cpu.len() / 2).copied())
}

fn report(label: &str, runs: usize, (median, best, cpu): (Duration, Duration, Option<Duration>)) {
    let ms = median.as_secs_f64() * 1e3;
    let x = DURATION / median.as_secs_f64();
    let best_ms = best.as_secs_f64() * 1e3;
    let cpu = cpu.map_or(String::new(), |c| {
        format!(
            "; CPU {:.1} ms a run = {:.0} x real time",
            c.as_secs_f64() * 1e3,
            DURATION / c.as_secs_f64()
        )
    });
    println!(
        "{label}: {DURATION:.0} s simulated in {ms:.1} ms (median of {runs}; best {best_ms:.1} ms) = {x:.0} x real time{cpu}"
    );
}

fn main() {
    let file = scenario();
    let mut commands = Commands::default();
    let summary = bench::sim::run(&file, &RunOptions::default(), &mut commands, |_| {});
    let commands = commands.0;
    // The replay must follow the closed loop's trajectory, or the split means nothing.
    let replayed = plant_only(&file, &commands);
    assert_eq!(
        replayed.to_bits(),
        summary.final_depth.to_bits(),
        "plant-only replay diverged from the closed loop"
    );

    let mut c = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4))
        .configure_from_args();
    {
        let mut g = c.benchmark_group("simulated_s_per_wall_s");
        g.throughput(Throughput::Elements(DURATION as u64));
        g.bench_function("case1-30 closed_loop", |b| {
            b.iter(|| closed_loop(black_box(&file)))
        });
        g.bench_function("case1-30 plant_only", |b| {
            b.iter(|| plant_only(black_box(&file), black_box(&commands)))
        });
        g.finish();
    }
    c.final_summary();

    // Criterion's own `--test` mode (as `cargo test --benches` runs it) only checks that the
    // benchmarks run; skip the timing then.
    if std::env::args().any(|a| a == "--test" || a == "--list") {
        return;
    }
    let runs = 10;
    let t = time_runs(runs, || {
        black_box(closed_loop(black_box(&file)));
    });
    report("case1-30", runs, t);
    let t = time_runs(runs, || {
        black_box(plant_only(black_box(&file), black_box(&commands)));
    });
    report("case1-30 plant only", runs, t);
    println!(
        "case1-30 summary: max ascent {:.17e} m/s, max pitch {:.17e} deg, final depth {:.17e} m, gas filled {:.17e} Nm3, pass {}",
        summary.max_ascent_speed,
        summary.max_pitch_deg,
        summary.final_depth,
        summary.gas_filled,
        summary.pass
    );
}
