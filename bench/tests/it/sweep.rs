//! `bench sweep` end to end on `sweeps/short.toml` (20 runs of a 200 s shallow lift): the same
//! results whatever the threads and the shards, the worst run reproduced by `bench sim`, a
//! resumed sweep, and bad input refused before anything runs.

use std::path::{Path, PathBuf};
use std::process::Output;

use bench::judge::{Criterion, Summary};
use bench::sweep::Record;
use logbook::LogFile;
use test_support::workspace;

use crate::cli::{bench, temp};

const SWEEP: &str = "sweeps/short.toml";
const RUNS: usize = 20;

fn sweep(args: &[&str], out: &Path) -> Output {
    let o = bench()
        .arg("sweep")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.code().is_some(),
        "killed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn ok(o: &Output) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}\n{stderr}",
        String::from_utf8_lossy(&o.stdout)
    );
    stderr
}

/// The folder's results, one line each, by run index (the order they finished in is not kept).
fn lines(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("results.jsonl")).unwrap();
    let mut v: Vec<(usize, String)> = text
        .lines()
        .map(|l| {
            let r: Record = serde_json::from_str(l).unwrap();
            (r.index, l.to_owned())
        })
        .collect();
    v.sort();
    v.into_iter().map(|(_, l)| l).collect()
}

fn records(dir: &Path) -> Vec<Record> {
    lines(dir)
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// Every file of the report, by name (the SVGs, the tables, the worst runs).
fn report_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for name in [
        "summary.json",
        "runs.csv",
        "report.html",
        "hist-ascent-speed.svg",
        "hist-pitch.svg",
        "hist-time-to-hold.svg",
        "hist-gas-used.svg",
    ] {
        out.push((name.to_owned(), std::fs::read(dir.join(name)).unwrap()));
    }
    let mut worst: Vec<PathBuf> = std::fs::read_dir(dir.join("worst"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    worst.sort();
    for p in worst {
        let name = format!("worst/{}", p.file_name().unwrap().to_string_lossy());
        out.push((name, std::fs::read(p).unwrap()));
    }
    out
}

/// The HTML page names its output folder nowhere, so two folders' pages compare byte for byte.
fn assert_same_report(a: &Path, b: &Path) {
    let (fa, fb) = (report_files(a), report_files(b));
    assert_eq!(
        fa.iter().map(|f| &f.0).collect::<Vec<_>>(),
        fb.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(x == y, "{name} differs between {a:?} and {b:?}");
    }
}

#[test]
fn a_sweep_gives_the_same_results_on_any_threads_and_from_merged_shards() {
    let one = temp("sweep-jobs1");
    let two = temp("sweep-jobs2");
    ok(&sweep(&[SWEEP, "--jobs", "1"], &one));
    let stderr = ok(&sweep(&[SWEEP, "--jobs", "2"], &two));
    assert!(
        stderr.contains("20 runs, 0 done already, 20 to run on 2 threads"),
        "{stderr}"
    );
    let base = lines(&one);
    assert_eq!(base.len(), RUNS);
    assert_eq!(lines(&two), base, "--jobs 1 and --jobs 2 differ");
    assert_same_report(&one, &two);

    let s0 = temp("sweep-shard0");
    let s1 = temp("sweep-shard1");
    let merged = temp("sweep-merged");
    let stderr = ok(&sweep(&[SWEEP, "--shard", "0/2", "--jobs", "1"], &s0));
    assert!(stderr.contains("10 runs in shard 0/2 (of 20)"), "{stderr}");
    ok(&sweep(&[SWEEP, "--shard", "1/2"], &s1));
    let r0 = records(&s0);
    assert!(r0.iter().all(|r| r.index % 2 == 0) && r0.len() == 10);
    let o = bench()
        .args(["sweep", "merge"])
        .arg(&s0)
        .arg(&s1)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    ok(&o);
    assert_eq!(
        lines(&merged),
        base,
        "merged shards differ from the whole sweep"
    );
    assert_same_report(&one, &merged);

    // The results mean something: runs differ, some pass and some fail, and the verdict is the
    // judge's criteria.
    let rs = records(&one);
    let passed = rs.iter().filter(|r| r.summary.pass).count();
    assert!(passed > 0 && passed < RUNS, "{passed} of {RUNS} passed");
    for r in &rs {
        let failed = Criterion::ALL
            .iter()
            .any(|c| c.failed(&r.summary.section7()));
        assert_eq!(r.summary.pass, !failed, "run {}", r.index);
    }
    let seeds: std::collections::BTreeSet<u64> = rs.iter().map(|r| r.seed).collect();
    assert_eq!(seeds.len(), RUNS);
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["done"], RUNS);
    assert_eq!(summary["passed"], passed);
    let (lo, hi) = (
        summary["pass_rate_95"][0].as_f64().unwrap(),
        summary["pass_rate_95"][1].as_f64().unwrap(),
    );
    let rate = passed as f64 / RUNS as f64;
    assert!(lo < rate && rate < hi, "{lo} {rate} {hi}");
    let drivers = summary["drivers"].as_array().unwrap();
    // The numeric dispersions and the fault's coin, onset and duration; the breakout mode (a
    // string) is a category.
    assert_eq!(drivers.len(), 7, "{drivers:?}");
    assert_eq!(summary["categories"][0]["key"], "scenario.breakout_mode");
    assert_eq!(summary["worst"].as_array().unwrap().len(), 3);
}

#[test]
fn the_worst_run_written_out_reproduces_in_bench_sim() {
    let dir = temp("sweep-worst");
    ok(&sweep(&[SWEEP], &dir));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    let worst = summary["worst"][0].as_u64().unwrap() as usize;
    let file = dir.join(format!("worst/01-run-{worst:05}.toml"));
    assert!(file.exists(), "{file:?}");
    let line = lines(&dir).into_iter().nth(worst).unwrap();
    let record: Record = serde_json::from_str(&line).unwrap();
    assert_eq!(record.index, worst);

    let sim = temp("sweep-worst-sim");
    let o = bench()
        .arg("sim")
        .arg(&file)
        .arg("--out")
        .arg(&sim)
        .output()
        .unwrap();
    let expected = if record.summary.pass { 0 } else { 1 };
    assert_eq!(
        o.status.code(),
        Some(expected),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let log = LogFile::open(&sim.join(format!("{}.mcap", record.summary.name))).unwrap();
    let meta = log.metadata().unwrap();
    let sim_json = &meta["summary"]["json"];
    // The summary is the last field of a record: its text is the verdict's serialisation, so
    // equal text is every figure equal to the bit.
    let at = line.find("\"summary\":").unwrap() + "\"summary\":".len();
    assert_eq!(&line[at..line.len() - 1], sim_json.as_str());
    let back: Summary = serde_json::from_str(sim_json).unwrap();
    assert_eq!(back, record.summary);
}

#[test]
fn an_interrupted_sweep_resumes_and_a_changed_one_is_refused() {
    let whole = temp("sweep-whole");
    ok(&sweep(&[SWEEP], &whole));
    let dir = temp("sweep-resume");
    ok(&sweep(&[SWEEP], &dir));
    // As an interruption leaves it: 7 records whole and the 8th cut in the middle of its line.
    let text = std::fs::read_to_string(dir.join("results.jsonl")).unwrap();
    let kept: Vec<&str> = text.lines().take(8).collect();
    let cut = format!(
        "{}\n{}",
        kept[..7].join("\n"),
        &kept[7][..kept[7].len() / 2]
    );
    std::fs::write(dir.join("results.jsonl"), cut).unwrap();
    let stderr = ok(&sweep(&[SWEEP], &dir));
    assert!(
        stderr.contains("20 runs, 7 done already, 13 to run"),
        "{stderr}"
    );
    assert_eq!(lines(&dir), lines(&whole));
    assert_same_report(&whole, &dir);
    // Done: a rerun runs nothing.
    let stderr = ok(&sweep(&[SWEEP], &dir));
    assert!(stderr.contains("20 done already, 0 to run"), "{stderr}");

    // Another seed, or another sweep file, into the same folder: refused, nothing touched.
    let before = std::fs::read(dir.join("results.jsonl")).unwrap();
    let o = sweep(&[SWEEP, "--seed", "8"], &dir);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("holds results of another sweep")
            && stderr.contains("the seed is 8, it was 7"),
        "{stderr}"
    );
    let changed = temp("sweep-changed");
    std::fs::create_dir_all(&changed).unwrap();
    let text = std::fs::read_to_string(workspace().join(SWEEP))
        .unwrap()
        .replace(
            "base = \"../scenarios/short-12.toml\"",
            &format!(
                "base = \"{}\"",
                workspace().join("scenarios/short-12.toml").display()
            ),
        )
        .replace("std = 300.0", "std = 301.0");
    let file = changed.join("short.toml");
    std::fs::write(&file, text).unwrap();
    let o = sweep(&[file.to_str().unwrap()], &dir);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("the sweep file's text differs"), "{stderr}");
    assert_eq!(std::fs::read(dir.join("results.jsonl")).unwrap(), before);
}

#[test]
fn bad_input_exits_2_naming_the_file_and_the_key() {
    let dir = temp("sweep-bad");
    std::fs::create_dir_all(&dir).unwrap();
    let base = workspace().join("scenarios/short-12.toml");
    let write = |name: &str, body: &str| {
        let p = dir.join(name);
        std::fs::write(
            &p,
            format!("base = \"{}\"\nruns = 20\n{body}", base.display()),
        )
        .unwrap();
        p
    };
    let cases = [
        (
            write(
                "unknown-key.toml",
                "[[dispersions]]\nkey = \"vessel.mas\"\ndist = { kind = \"uniform\", min = 1.0, max = 2.0 }\n",
            ),
            vec!["unknown-key.toml: dispersions[0].key: `vessel.mas` is not a scenario key"],
        ),
        (
            write(
                "negative-mass.toml",
                "[[dispersions]]\nkey = \"vessel.mass\"\ndist = { kind = \"normal\", mean = 100.0, std = 5000.0 }\n",
            ),
            vec![
                "negative-mass.toml: dispersions[0] (vessel.mass, normal): run ",
                "which the scenario refuses: vessel.mass: must be positive",
            ],
        ),
        (
            write("typo.toml", "seeds = 3\n"),
            vec!["typo.toml: seeds: unknown field `seeds`"],
        ),
        (
            write(
                "fault-window.toml",
                "[[faults]]\nonset = { kind = \"uniform\", min = -20.0, max = -10.0 }\nfault = { valve = \"fill\", mode = \"stuck_shut\" }\n",
            ),
            vec![
                "fault-window.toml: faults[0]: run 0's fault (its scenario's faults[0]) is refused: faults[0].start",
            ],
        ),
    ];
    for (file, wanted) in cases {
        let out = dir.join("out");
        let o = sweep(&[file.to_str().unwrap()], &out);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{file:?}: {stderr}");
        for w in wanted {
            assert!(stderr.contains(w), "{file:?}: wanted {w:?} in {stderr}");
        }
        assert!(!out.exists(), "{file:?}: a refused sweep wrote {out:?}");
    }
    let out = dir.join("out");
    for (shard, wanted) in [
        (
            "2/2",
            "--shard 2/2: shard 2 is out of range: shards are numbered 0 to 1",
        ),
        ("1/0", "--shard 1/0: the shard count must be at least 1"),
    ] {
        let o = sweep(&[SWEEP, "--shard", shard], &out);
        assert_eq!(o.status.code(), Some(2));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(wanted), "{stderr}");
    }
    assert!(!out.exists());
}
