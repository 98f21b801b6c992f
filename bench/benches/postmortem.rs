//! The post-mortem of a one-hour field log: `bench run` of the field case
//! (`tests/fixtures/hil/field-30.toml`, lengthened to `PM_BENCH_SECONDS`, 3600 by default)
//! through the gateway in lockstep makes the log (once: kept in `target/tmp/postmortem-bench/`
//! and reused while the scenario is the same), then `bench postmortem` on the gateway's MCAP in
//! a fresh process, timed on the wall clock: without and with `--identify`. Prints the log's
//! size, both times (targets: 10 s and 30 s on the 2-core machine) and the post-mortem's own
//! lines on the identification and the controller replay.
//!
//! `cargo bench -p bench --bench postmortem` (builds the workspace's binaries in the same profile
//! first). Making the log takes minutes (a lockstep HIL run of an hour of plant time).

use std::path::Path;
use std::process::Command;
use std::time::Instant;
use test_support::workspace;

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        println!("postmortem: skipped (run with cargo bench)");
        return;
    }
    let seconds: f64 = std::env::var("PM_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3600.0);
    let bench_exe = test_support::bin_dir().join("bench");
    let root = workspace();
    let base = std::fs::read_to_string(root.join("tests/fixtures/hil/field-30.toml"))
        .expect("the field case");
    let mut scenario: toml::Table = base.parse().expect("the field case is TOML");
    scenario["scenario"]
        .as_table_mut()
        .expect("[scenario]")
        .insert("duration".into(), toml::Value::Float(seconds));
    let text = toml::to_string(&scenario).expect("TOML");

    let dir = root.join(format!("target/tmp/postmortem-bench/{seconds}"));
    let file = dir.join("field.toml");
    let log = dir.join("run/gateway");
    if std::fs::read_to_string(&file).ok().as_deref() != Some(text.as_str()) || !log.exists() {
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("the bench's folder");
        std::fs::write(&file, &text).expect("the scenario");
        let started = Instant::now();
        let res = Command::new(&bench_exe)
            .current_dir(&root)
            .arg("run")
            .arg(&file)
            .args(["--gateway", "--lockstep", "--out"])
            .arg(dir.join("run"))
            .output()
            .expect("bench run");
        assert!(
            matches!(res.status.code(), Some(0 | 1)),
            "bench run failed: {}\n{}",
            String::from_utf8_lossy(&res.stdout),
            String::from_utf8_lossy(&res.stderr)
        );
        println!(
            "postmortem: made the {seconds} s field log in {:.0} s (bench run --gateway --lockstep)",
            started.elapsed().as_secs_f64()
        );
    }
    println!(
        "postmortem: {seconds} s field log, the gateway's MCAP: {:.0} MB",
        size(&log) as f64 / 1e6
    );
    for identify in [false, true] {
        let out = dir.join(if identify { "pm-identify" } else { "pm" });
        let _ = std::fs::remove_dir_all(&out);
        let mut cmd = Command::new(&bench_exe);
        cmd.current_dir(&root)
            .arg("postmortem")
            .arg(&log)
            .arg("--scenario")
            .arg(&file)
            .arg("--out")
            .arg(&out);
        if identify {
            cmd.arg("--identify");
        }
        let started = Instant::now();
        let res = cmd.output().expect("bench postmortem");
        let wall = started.elapsed().as_secs_f64();
        let stdout = String::from_utf8_lossy(&res.stdout);
        assert!(
            res.status.success(),
            "bench postmortem failed: {stdout}\n{}",
            String::from_utf8_lossy(&res.stderr)
        );
        println!(
            "postmortem{}: {wall:.2} s wall, a fresh process (target {} s)",
            if identify { " --identify" } else { "" },
            if identify { 30 } else { 10 }
        );
        for line in stdout.lines() {
            if line.starts_with("identified")
                || line.starts_with("controller replay")
                || line.starts_with("post-mortem of")
            {
                println!("  {line}");
            }
        }
    }
}

/// Bytes of the files in `dir`.
fn size(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok()?.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}
