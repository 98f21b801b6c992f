//! Lockstep HIL speed: `bench run scenarios/case1-30.toml --lockstep` (plant-sim and the
//! virtual board as processes on the userspace CAN bus), timed on the wall clock, event-driven
//! (the default: a round trip only at the instants something crosses the bus; target 150 x
//! real time) and then, for comparison, per step (`--per-step`, a round trip every 1 ms step).
//! Prints for each the simulated-to-wall ratio, the round trip p50/p99 and the round trips per
//! simulated second (the run's own report lines). `HIL_BENCH_SCENARIO` picks another scenario
//! file; `HIL_BENCH_PER_STEP=0` skips the per-step run (about a minute on a quiet machine).
//!
//! `cargo bench -p bench --bench lockstep` (builds the workspace's binaries in the same profile first).

use std::process::Command;
use std::time::Instant;
use test_support::workspace;

fn main() {
    // `cargo bench` passes --bench; a plain `cargo test --benches` passes nothing and should not
    // spend minutes here.
    if !std::env::args().any(|a| a == "--bench") {
        println!("lockstep: skipped (run with cargo bench)");
        return;
    }
    // The workspace's binaries, built as the bench build is (plant-sim is another package's).
    let bench_exe = test_support::bin_dir().join("bench");
    let scenario =
        std::env::var("HIL_BENCH_SCENARIO").unwrap_or_else(|_| "scenarios/case1-30.toml".into());
    let per_step = std::env::var("HIL_BENCH_PER_STEP").as_deref() != Ok("0");
    let mut modes = vec![("event-driven", vec!["--lockstep"])];
    if per_step {
        modes.push(("per step", vec!["--lockstep", "--per-step"]));
    }
    for (mode, flags) in modes {
        let out = std::env::temp_dir().join(format!("hil-lockstep-bench-{}", std::process::id()));
        let started = Instant::now();
        let res = Command::new(&bench_exe)
            .current_dir(workspace())
            .arg("run")
            .arg(&scenario)
            .args(&flags)
            .arg("--out")
            .arg(&out)
            .output()
            .expect("bench run");
        let wall = started.elapsed().as_secs_f64();
        let stdout = String::from_utf8_lossy(&res.stdout);
        assert!(
            matches!(res.status.code(), Some(0 | 1)),
            "bench run failed: {stdout}\n{}",
            String::from_utf8_lossy(&res.stderr)
        );
        println!(
            "lockstep {mode}, {scenario}: whole command {wall:.2} s wall (start-up and log writing included)"
        );
        for line in stdout.lines() {
            if line.contains("x real time")
                || line.contains("round trip")
                || line.contains("bus:")
                || line.contains("verdict")
            {
                println!("  {line}");
            }
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}
