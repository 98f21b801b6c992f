//! The closed loop's trajectory held against a reference: `bench sim`'s case1-30 and three fault
//! cases, the true state once per simulated second and every plant event, as the code before the
//! speed work of issue 14 computed them (`tests/fixtures/trajectory/*.txt`, written by this test
//! with `SALVAGE_BLESS_TRAJECTORY=1` at commit 7c83466). A faster step must stay within 1e-9 of
//! it (m, m/s, rad, Nm3), and the events must come at the same instants (to 1 us: a bisected
//! breakout may move by a nanosecond when the rounding changes).

use std::fmt::Write as _;
use std::path::PathBuf;

use bench::judge::Summary;
use bench::sim::{RunOptions, run};
use bench::sink::Sink;
use plant_sim::{Event, ScenarioFile, Truth};

/// The cases: the paper's case and faults on the valves, a sensor and the vessel (that one
/// breaches, purges and sinks: the non-smooth paths of the step).
const CASES: [&str; 4] = [
    "case1-30",
    "faults/fill-valve-stuck-open",
    "faults/hull-pressure-stuck",
    "faults/external-force-breach",
];

/// Largest difference allowed in each state (m, m/s, rad, rad/s, Nm3).
const TOLERANCE: f64 = 1e-9;

/// The truth once per simulated second and every event.
#[derive(Default)]
struct Keep {
    truths: Vec<Truth>,
    events: Vec<Event>,
}

impl Sink for Keep {
    fn truth(&mut self, t: &Truth) {
        if t.time.as_nanos().is_multiple_of(1_000_000_000) {
            self.truths.push(*t);
        }
    }
    fn plant_event(&mut self, e: &Event) {
        self.events.push(*e);
    }
}

fn simulate(case: &str) -> (Keep, Summary) {
    let path = test_support::workspace().join(format!("scenarios/{case}.toml"));
    let file = ScenarioFile::load(&path).expect("scenario");
    let mut keep = Keep::default();
    let summary = run(&file, &RunOptions::default(), &mut keep, |_| {});
    (keep, summary)
}

fn fixture(case: &str) -> PathBuf {
    test_support::workspace().join(format!(
        "tests/fixtures/trajectory/{}.txt",
        case.replace('/', "-")
    ))
}

/// `t depth heave_velocity pitch pitch_rate gas_free` lines, then `event t_ns name` lines.
fn render(keep: &Keep, summary: &Summary) -> String {
    let mut s = String::new();
    for t in &keep.truths {
        writeln!(
            s,
            "{} {:?} {:?} {:?} {:?} {:?}",
            t.time.as_nanos() / 1_000_000_000,
            t.depth,
            t.heave_velocity,
            t.pitch,
            t.pitch_rate,
            t.gas_free
        )
        .unwrap();
    }
    for e in &keep.events {
        writeln!(s, "event {} {}", e.time.as_nanos(), e.kind.name()).unwrap();
    }
    writeln!(s, "pass {}", summary.pass).unwrap();
    s
}

fn parse(text: &str) -> (Vec<[f64; 6]>, Vec<(u64, String)>, bool) {
    let (mut rows, mut events, mut pass) = (Vec::new(), Vec::new(), None);
    for line in text.lines().filter(|l| !l.is_empty()) {
        let w: Vec<&str> = line.split(' ').collect();
        match w[0] {
            "event" => events.push((w[1].parse().unwrap(), w[2].to_string())),
            "pass" => pass = Some(w[1] == "true"),
            _ => {
                let mut r = [0.0; 6];
                for (x, v) in r.iter_mut().zip(&w) {
                    *x = v.parse().unwrap();
                }
                rows.push(r);
            }
        }
    }
    (rows, events, pass.expect("a pass line"))
}

#[test]
fn the_closed_loop_follows_the_reference_trajectory_to_1e_9() {
    let bless = std::env::var_os("SALVAGE_BLESS_TRAJECTORY").is_some();
    for case in CASES {
        let (keep, summary) = simulate(case);
        let path = fixture(case);
        if bless {
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, render(&keep, &summary)).unwrap();
            continue;
        }
        let text =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let (want, want_events, want_pass) = parse(&text);
        let (got, got_events, got_pass) = parse(&render(&keep, &summary));
        assert_eq!(got.len(), want.len(), "{case}: seconds recorded");
        let mut worst = [0.0f64; 6];
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g[0], w[0], "{case}: time");
            for i in 1..6 {
                let d = (g[i] - w[i]).abs();
                assert!(
                    d <= TOLERANCE,
                    "{case} at {} s: column {i} is {} against the reference {} ({d:e} apart)",
                    w[0],
                    g[i],
                    w[i]
                );
                worst[i] = worst[i].max(d);
            }
        }
        eprintln!(
            "{case}: largest differences: depth {:e} m, heave {:e} m/s, pitch {:e} rad, pitch rate {:e} rad/s, gas {:e} Nm3",
            worst[1], worst[2], worst[3], worst[4], worst[5]
        );
        assert_eq!(
            got_events.len(),
            want_events.len(),
            "{case}: events {got_events:?} against {want_events:?}"
        );
        for (g, w) in got_events.iter().zip(&want_events) {
            assert_eq!(g.1, w.1, "{case}: event kinds");
            assert!(
                g.0.abs_diff(w.0) <= 1_000,
                "{case}: {} at {} ns against {} ns",
                g.1,
                g.0,
                w.0
            );
        }
        assert_eq!(got_pass, want_pass, "{case}: verdict");
    }
    assert!(
        !bless,
        "blessed the reference trajectories; unset SALVAGE_BLESS_TRAJECTORY"
    );
}
