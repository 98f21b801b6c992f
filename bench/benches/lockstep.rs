//! Lockstep HIL speed: `bench run scenarios/case1-30.toml --lockstep` (plant-sim and the
//! virtual board as processes on the userspace CAN bus), timed on the wall clock. Prints the
//! simulated-to-wall ratio (target: 50 x real time), the per-step round trip and the run's own
//! report lines. One run per invocation (1500 s simulated); `HIL_BENCH_SCENARIO` picks another
//! scenario file.
//!
//! `cargo bench -p bench --bench lockstep` (builds the workspace's binaries in the same profile first).

use std::process::Command;
use std::time::Instant;
use test_support::workspace;

fn main() {
    // `cargo bench` passes --bench; a plain `cargo test --benches` passes nothing and should not
    // spend a minute here.
    if !std::env::args().any(|a| a == "--bench") {
        println!("lockstep: skipped (run with cargo bench)");
        return;
    }
    // The workspace's binaries, built as the bench build is (plant-sim is another package's).
    let bench_exe = test_support::bin_dir().join("bench");

    let scenario =
        std::env::var("HIL_BENCH_SCENARIO").unwrap_or_else(|_| "scenarios/case1-30.toml".into());
    let out = std::env::temp_dir().join(format!("hil-lockstep-bench-{}", std::process::id()));
    let started = Instant::now();
    let res = Command::new(&bench_exe)
        .current_dir(workspace())
        .args(["run", &scenario, "--lockstep", "--out"])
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
        "lockstep {scenario}: whole command {wall:.2} s wall (start-up and log writing included)"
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
