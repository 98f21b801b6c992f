//! The `bench` binary end to end: exit codes, the MCAP log and the report it writes.

use std::path::PathBuf;
use std::process::Command;

use logbook::LogFile;

pub(crate) fn bench() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_bench"));
    c.current_dir(workspace());
    c
}

use test_support::workspace;

pub(crate) fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bench-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn sim_passes_logs_everything_and_reports() {
    let out = temp("sim");
    let st = bench()
        .args(["sim", "scenarios/case2-30.toml", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert_eq!(
        st.status.code(),
        Some(0),
        "{stdout}\n{}",
        String::from_utf8_lossy(&st.stderr)
    );
    assert!(stdout.contains("max ascent speed"), "{stdout}");
    assert!(
        stdout.contains("[0.080]"),
        "paper figure beside ours: {stdout}"
    );

    let log = LogFile::open(&out.join("case2-30.mcap")).unwrap();
    let msgs = log.messages().unwrap();
    for topic in [
        "/plant/truth",
        "/plant/events",
        "/controller/output",
        "/controller/events",
        "/log",
        "/sensors/hull_pressure",
        "/sensors/attitude",
        "/sensors/bag_status",
        "/sensors/gas_line",
        "/sensors/water_temperature",
    ] {
        assert!(msgs.iter().any(|m| m.topic == topic), "no {topic}");
    }
    // 700 s at 20 Hz of truth plus the initial state; 50 Hz of control plus the first tick,
    // and one tick off the grid when the board sees breakout.
    assert_eq!(
        msgs.iter().filter(|m| m.topic == "/plant/truth").count(),
        14_001
    );
    assert_eq!(
        msgs.iter()
            .filter(|m| m.topic == "/controller/output")
            .count(),
        35_002
    );
    let schemas = log.schemas().unwrap();
    assert_eq!(schemas["/log"].name, "foxglove.Log");
    assert!(schemas.values().all(|s| s.encoding == "jsonschema"));
    let meta = log.metadata().unwrap();
    assert_eq!(meta["summary"]["pass"], "true");
    assert!(meta["scenario"]["toml"].contains("seabed_depth = 30.0"));

    for f in [
        "report.html",
        "fig4-depth.svg",
        "fig5-ascent-speed.svg",
        "fig6-pitch.svg",
        "fig7-pitch-rate.svg",
        "fig8-gas-flow.svg",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }

    // The report from the log alone says the same.
    let rep = out.join("again");
    let st = bench()
        .arg("report")
        .arg(out.join("case2-30.mcap"))
        .arg("--out")
        .arg(&rep)
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(0));
    let html = std::fs::read_to_string(rep.join("report.html")).unwrap();
    assert!(
        html.contains("case2-30") && html.contains("<svg"),
        "report page"
    );
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn a_failing_run_exits_1() {
    let out = temp("fail");
    let st = bench()
        .args(["sim", "scenarios/what-if/open-loop-30.toml", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&st.stdout).contains("breached the surface"));
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn bad_input_exits_2_naming_file_key_and_reason() {
    let dir = temp("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("heavy.toml");
    std::fs::write(&f, "[vessel]\nmass = -1.0\n").unwrap();
    let st = bench()
        .arg("sim")
        .arg(&f)
        .arg("--out")
        .arg(dir.join("o"))
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(2));
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(
        err.contains("heavy.toml")
            && err.contains("vessel.mass")
            && err.contains("must be positive"),
        "{err}"
    );

    let st = bench().arg("report").arg(&f).output().unwrap();
    assert_eq!(st.status.code(), Some(2), "a TOML file is not a log");
    std::fs::remove_dir_all(&dir).ok();
}
