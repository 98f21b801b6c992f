//! A sweep's results: the pass rate with its Wilson interval, failures by criterion, the
//! histograms of the judged figures, which dispersed parameters go with failure (Spearman), the
//! worst runs. Computed from the records alone, whatever order they finished in, so a sweep run
//! whole and one merged from shards give the same report. Drawn with `report::render`, as
//! `bench report` draws.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SweepError;
use super::plan::param_number;
use super::stats;
use super::store::{Manifest, Record};
use crate::judge::{self, Criterion, Summary};
use crate::report::render::{self, Figure, Series, Table};

/// A dispersed parameter's rank correlations with the outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Driver {
    /// The parameter's key.
    pub key: String,
    /// How many runs gave it a number.
    pub n: usize,
    /// Spearman's rho with the verdict (1 pass, 0 fail): positive means larger values pass more.
    pub pass: Option<f64>,
    /// Spearman's rho with each criterion's margin (ascent speed, pitch, hold): positive means
    /// larger values leave more margin.
    pub margins: BTreeMap<Criterion, Option<f64>>,
}

/// Pass rate by value of a parameter whose values are not numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Category {
    /// The parameter's key.
    pub key: String,
    /// Each value: runs, passes.
    pub values: BTreeMap<String, (usize, usize)>,
}

/// The figures of a sweep, as `summary.json` holds them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepReport {
    /// The sweep's name.
    pub name: String,
    /// The sweep's seed.
    pub seed: u64,
    /// Runs the sweep has.
    pub runs: usize,
    /// Runs with a result.
    pub done: usize,
    /// Runs that passed.
    pub passed: usize,
    /// passed / done.
    pub pass_rate: f64,
    /// The 95 % Wilson score interval of the pass rate.
    pub pass_rate_95: (f64, f64),
    /// Failed runs by criterion (a run may fail several).
    pub failures: BTreeMap<Criterion, usize>,
    /// Rank correlations of each numeric parameter, strongest with the verdict first.
    pub drivers: Vec<Driver>,
    /// |rho| above which a correlation differs from none at about the 5 % level.
    pub rho_threshold: f64,
    /// Pass rates by value of the parameters that are not numbers.
    pub categories: Vec<Category>,
    /// The worst runs, worst first: their indexes.
    pub worst: Vec<usize>,
    /// Runs without a result (a shard not merged, an interrupted sweep).
    pub missing: Vec<usize>,
}

/// How bad a run was: its smallest relative margin over the criteria (negative: failed).
pub fn badness(s: &Summary) -> f64 {
    Criterion::ALL
        .iter()
        .map(|c| c.relative_margin(&s.section7()))
        .fold(f64::INFINITY, f64::min)
}

const MARGINS: [Criterion; 3] = [Criterion::AscentSpeed, Criterion::Pitch, Criterion::Hold];

impl SweepReport {
    /// The report of a sweep's records.
    pub fn new(m: &Manifest, records: &BTreeMap<usize, Record>) -> SweepReport {
        let done = records.len();
        let passed = records.values().filter(|r| r.summary.pass).count();
        let mut failures: BTreeMap<Criterion, usize> =
            Criterion::ALL.iter().map(|c| (*c, 0)).collect();
        for r in records.values() {
            for c in Criterion::ALL {
                if c.failed(&r.summary.section7()) {
                    *failures.entry(c).or_default() += 1;
                }
            }
        }
        // Parameters in the order the first record gives them (the sweep file's).
        let keys: Vec<String> = records
            .values()
            .next()
            .map(|r| r.params.iter().map(|p| p.key.clone()).collect())
            .unwrap_or_default();
        fn value<'a>(r: &'a Record, k: &str) -> Option<&'a serde_json::Value> {
            r.params.iter().find(|p| p.key == k).map(|p| &p.value)
        }
        let pass: Vec<f64> = records
            .values()
            .map(|r| if r.summary.pass { 1.0 } else { 0.0 })
            .collect();
        let mut drivers = Vec::new();
        let mut categories = Vec::new();
        for k in &keys {
            let xs: Vec<Option<f64>> = records
                .values()
                .map(|r| value(r, k).and_then(param_number))
                .collect();
            if xs.iter().all(Option::is_some) {
                let x: Vec<f64> = xs.into_iter().flatten().collect();
                let margins = MARGINS
                    .iter()
                    .map(|c| {
                        let y: Vec<f64> = records
                            .values()
                            .map(|r| c.margin(&r.summary.section7()).unwrap_or(f64::NAN))
                            .collect();
                        (*c, stats::spearman(&x, &y))
                    })
                    .collect();
                drivers.push(Driver {
                    key: k.clone(),
                    n: x.len(),
                    pass: stats::spearman(&x, &pass),
                    margins,
                });
            } else {
                let mut values: BTreeMap<String, (usize, usize)> = BTreeMap::new();
                for r in records.values() {
                    let v = value(r, k).map_or("-".into(), |v| match v {
                        serde_json::Value::String(s) => s.clone(),
                        other => other.to_string(),
                    });
                    let e = values.entry(v).or_default();
                    e.0 += 1;
                    e.1 += usize::from(r.summary.pass);
                }
                categories.push(Category {
                    key: k.clone(),
                    values,
                });
            }
        }
        drivers.sort_by(|a, b| {
            let s = |d: &Driver| d.pass.map_or(-1.0, f64::abs);
            s(b).total_cmp(&s(a))
        });
        let mut order: Vec<&Record> = records.values().collect();
        order.sort_by(|a, b| {
            badness(&a.summary)
                .total_cmp(&badness(&b.summary))
                .then(a.index.cmp(&b.index))
        });
        let worst = order.iter().take(m.worst).map(|r| r.index).collect();
        let missing = (0..m.runs).filter(|i| !records.contains_key(i)).collect();
        SweepReport {
            name: m.name.clone(),
            seed: m.seed,
            runs: m.runs,
            done,
            passed,
            pass_rate: if done > 0 {
                passed as f64 / done as f64
            } else {
                0.0
            },
            pass_rate_95: stats::wilson(passed, done, stats::Z95),
            failures,
            drivers,
            rho_threshold: stats::rho_threshold(done),
            categories,
            worst,
            missing,
        }
    }

    /// The report as lines for the terminal.
    pub fn text(&self, records: &BTreeMap<usize, Record>) -> String {
        let mut out = String::new();
        let (lo, hi) = self.pass_rate_95;
        let _ = writeln!(
            out,
            "sweep {}: {} of {} runs passed ({:.1} %, 95 % Wilson interval {:.1} .. {:.1} %)",
            self.name,
            self.passed,
            self.done,
            100.0 * self.pass_rate,
            100.0 * lo,
            100.0 * hi
        );
        if !self.missing.is_empty() {
            let _ = writeln!(
                out,
                "  {} of {} runs have no result yet (resume the sweep, or merge its other shards)",
                self.missing.len(),
                self.runs
            );
        }
        let f: Vec<String> = self
            .failures
            .iter()
            .map(|(c, n)| format!("{} {n}", c.name()))
            .collect();
        let _ = writeln!(out, "  failures by criterion: {}", f.join(", "));
        for d in self.drivers.iter().take(5) {
            let _ = writeln!(
                out,
                "  {:<40} rho with pass {:>6}, with margins: ascent {:>6}, pitch {:>6}, hold {:>6}",
                d.key,
                rho(d.pass),
                rho(d.margins[&Criterion::AscentSpeed]),
                rho(d.margins[&Criterion::Pitch]),
                rho(d.margins[&Criterion::Hold]),
            );
        }
        for i in &self.worst {
            if let Some(r) = records.get(i) {
                let why = if r.summary.pass {
                    "passed, least margin".into()
                } else {
                    r.summary.failures.join("; ")
                };
                let _ = writeln!(out, "  worst: run {i}: {why}");
            }
        }
        out
    }
}

fn rho(r: Option<f64>) -> String {
    r.map_or("-".into(), |v| format!("{v:+.2}"))
}

/// A histogram as a step outline through `report::render`'s line series, with the runs that
/// failed drawn over all runs, and the pass limit where the data comes near it.
fn histogram(
    id: &str,
    title: &str,
    x_label: &str,
    records: &BTreeMap<usize, Record>,
    value: impl Fn(&Summary) -> Option<f64>,
    limit: Option<(f64, String)>,
) -> Figure {
    let all: Vec<f64> = records.values().filter_map(|r| value(&r.summary)).collect();
    let bins = stats::bin_count(all.len());
    let range = all
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(None, |acc: Option<(f64, f64)>, v| {
            Some(acc.map_or((v, v), |(a, b)| (a.min(v), b.max(v))))
        });
    let outline = |label: String, values: &[f64]| {
        let (edges, counts) = stats::histogram(values, bins, range);
        let (mut t, mut y) = (Vec::new(), Vec::new());
        for (i, c) in counts.iter().enumerate() {
            if i == 0 {
                t.push(edges[0]);
                y.push(0.0);
            }
            t.push(edges[i]);
            y.push(*c as f64);
            t.push(edges[i + 1]);
            y.push(*c as f64);
        }
        if let Some(last) = edges.last() {
            t.push(*last);
            y.push(0.0);
        }
        Series::new(label, t, y)
    };
    let failed: Vec<f64> = records
        .values()
        .filter(|r| !r.summary.pass)
        .filter_map(|r| value(&r.summary))
        .collect();
    let mut series = vec![
        outline(format!("all runs ({})", all.len()), &all),
        outline(format!("failed runs ({})", failed.len()), &failed),
    ];
    if let (Some((v, label)), Some((_, hi))) = (limit, range)
        && hi >= 0.5 * v
    {
        let top = series[0].y.iter().copied().fold(0.0, f64::max).max(1.0);
        series.push(Series::new(label, vec![v, v], vec![0.0, top]));
    }
    let missing = records.len() - all.len();
    let title = if missing > 0 {
        format!("{title} ({missing} runs have none)")
    } else {
        title.to_owned()
    };
    Figure {
        id: id.into(),
        title,
        x_label: x_label.into(),
        y_label: "runs".into(),
        invert_y: false,
        series,
        limits: vec![],
        markers: Vec::new(),
    }
}

/// The sweep's four histograms.
pub fn figures(records: &BTreeMap<usize, Record>) -> Vec<Figure> {
    vec![
        histogram(
            "hist-ascent-speed",
            "Peak ascent speed",
            "peak ascent speed (m/s)",
            records,
            |s| Some(s.max_ascent_speed),
            Some((
                judge::MAX_ASCENT_SPEED,
                format!("limit {} m/s", judge::MAX_ASCENT_SPEED),
            )),
        ),
        histogram(
            "hist-pitch",
            "Peak pitch",
            "peak |pitch| (deg)",
            records,
            |s| Some(s.max_pitch_deg),
            Some((
                judge::MAX_PITCH_DEG,
                format!("limit {} deg", judge::MAX_PITCH_DEG),
            )),
        ),
        histogram(
            "hist-time-to-hold",
            "Time to hold (from which the depth stays within 0.5 m of the target)",
            "time to hold (s)",
            records,
            |s| s.hold_from,
            None,
        ),
        histogram(
            "hist-gas-used",
            "Gas used (drawn from the supply)",
            "gas used (Nm3)",
            records,
            |s| Some(s.gas_filled),
            None,
        ),
    ]
}

fn tables(rep: &SweepReport, records: &BTreeMap<usize, Record>, m: &Manifest) -> Vec<Table> {
    let (lo, hi) = rep.pass_rate_95;
    let mut rows = vec![
        vec!["runs".into(), rep.runs.to_string()],
        vec!["runs with a result".into(), rep.done.to_string()],
        vec!["passed".into(), rep.passed.to_string()],
        vec![
            "pass rate (%)".into(),
            format!("{:.1}", 100.0 * rep.pass_rate),
        ],
        vec![
            "95 % Wilson interval (%)".into(),
            format!("{:.1} .. {:.1}", 100.0 * lo, 100.0 * hi),
        ],
    ];
    for (c, n) in &rep.failures {
        rows.push(vec![format!("failed: {}", c.name()), n.to_string()]);
    }
    let mut out = vec![Table {
        caption: "Pass rate and failures by criterion".into(),
        headers: vec!["".into(), "".into()],
        rows,
        notes: vec![
            format!(
                "Pass criteria (MODEL.md section 7): ascent speed below {} m/s, pitch below {} deg, within {} m of the commanded depth over the last {} s, no breach, a breakout. A run may fail several.",
                judge::MAX_ASCENT_SPEED,
                judge::MAX_PITCH_DEG,
                judge::HOLD_TOLERANCE,
                judge::HOLD_WINDOW
            ),
            format!(
                "Sweep seed {}; run i draws from ChaCha8 stream i of it.",
                m.seed
            ),
        ],
    }];
    out.push(Table {
        caption: "Which dispersed parameters drive failure (Spearman rank correlation)".into(),
        headers: [
            "parameter",
            "runs",
            "rho with pass",
            "rho with ascent margin",
            "rho with pitch margin",
            "rho with hold margin",
        ]
        .map(String::from)
        .to_vec(),
        rows: rep
            .drivers
            .iter()
            .map(|d| {
                vec![
                    d.key.clone(),
                    d.n.to_string(),
                    rho(d.pass),
                    rho(d.margins[&Criterion::AscentSpeed]),
                    rho(d.margins[&Criterion::Pitch]),
                    rho(d.margins[&Criterion::Hold]),
                ]
            })
            .collect(),
        notes: vec![
            "Positive: larger values of the parameter pass more often (or leave more margin); '-': undefined (the parameter or the outcome did not vary).".into(),
            format!(
                "|rho| above {:.2} differs from no correlation at about the 5 % level ({} runs).",
                rep.rho_threshold, rep.done
            ),
        ],
    });
    if !rep.categories.is_empty() {
        let mut rows = Vec::new();
        for c in &rep.categories {
            for (v, (n, p)) in &c.values {
                rows.push(vec![
                    c.key.clone(),
                    v.clone(),
                    n.to_string(),
                    p.to_string(),
                    format!("{:.1}", 100.0 * *p as f64 / (*n).max(1) as f64),
                ]);
            }
        }
        out.push(Table {
            caption: "Pass rate by value (parameters that are not numbers)".into(),
            headers: ["parameter", "value", "runs", "passed", "pass rate (%)"]
                .map(String::from)
                .to_vec(),
            rows,
            notes: vec![],
        });
    }
    out.push(Table {
        caption: "The worst runs (written to worst/)".into(),
        headers: [
            "run",
            "scenario file",
            "verdict",
            "peak ascent (m/s)",
            "peak pitch (deg)",
            "hold error (m)",
            "why",
        ]
        .map(String::from)
        .to_vec(),
        rows: rep
            .worst
            .iter()
            .filter_map(|i| records.get(i))
            .enumerate()
            .map(|(k, r)| {
                let s = &r.summary;
                vec![
                    r.index.to_string(),
                    worst_name(m, k, r.index),
                    if s.pass { "PASS".into() } else { "FAIL".into() },
                    format!("{:.3}", s.max_ascent_speed),
                    format!("{:.2}", s.max_pitch_deg),
                    format!("{:.3}", s.hold_window_error),
                    if s.failures.is_empty() {
                        "least margin".into()
                    } else {
                        s.failures.join("; ")
                    },
                ]
            })
            .collect(),
        notes: vec![
            "Worst first: by the smallest margin over the criteria as a share of its limit (a failed criterion below zero). `bench sim worst/FILE` reproduces a run exactly.".into(),
        ],
    });
    out
}

/// The name of the `k`-th worst run's scenario file in `worst/`.
pub fn worst_name(m: &Manifest, k: usize, index: usize) -> String {
    format!("{:02}-{}", k + 1, m.run_file_name(index))
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// One line per run: the parameters and the judged figures.
fn csv(records: &BTreeMap<usize, Record>) -> String {
    let keys: Vec<String> = records
        .values()
        .next()
        .map(|r| r.params.iter().map(|p| p.key.clone()).collect())
        .unwrap_or_default();
    let mut out = String::from("run,seed");
    for k in &keys {
        out.push(',');
        out.push_str(&csv_field(k));
    }
    out.push_str(",pass,max_ascent_speed,max_pitch_deg,hold_window_error,hold_from,gas_filled,breach_time,failures\n");
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| v.to_string());
    for r in records.values() {
        let s = &r.summary;
        let _ = write!(out, "{},{}", r.index, r.seed);
        for k in &keys {
            let v = r
                .params
                .iter()
                .find(|p| &p.key == k)
                .map_or(String::new(), |p| match &p.value {
                    serde_json::Value::String(s) => s.clone(),
                    other => other.to_string(),
                });
            let _ = write!(out, ",{}", csv_field(&v));
        }
        let _ = writeln!(
            out,
            ",{},{},{},{},{},{},{},{}",
            s.pass,
            s.max_ascent_speed,
            s.max_pitch_deg,
            s.hold_window_error,
            opt(s.hold_from),
            s.gas_filled,
            opt(s.breach_time),
            csv_field(&s.failures.join("; "))
        );
    }
    out
}

fn write(path: PathBuf, data: impl AsRef<[u8]>) -> Result<(), SweepError> {
    std::fs::write(&path, data).map_err(|source| SweepError::Io { path, source })
}

/// Writes the report into `dir`: `summary.json`, `runs.csv`, the histograms (SVG), `report.html`
/// and `worst/` (the worst runs' scenario files, copied from `sources`: the first folder whose
/// `runs/` has each). Returns the report and the page's path.
pub fn write_report(
    dir: &Path,
    m: &Manifest,
    records: &BTreeMap<usize, Record>,
    sources: &[PathBuf],
) -> Result<(SweepReport, PathBuf), SweepError> {
    let rep = SweepReport::new(m, records);
    std::fs::create_dir_all(dir).map_err(|source| SweepError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let json = serde_json::to_string_pretty(&rep).expect("a report serialises");
    write(dir.join("summary.json"), json + "\n")?;
    write(dir.join("runs.csv"), csv(records))?;
    let mut rendered = Vec::new();
    for f in figures(records) {
        let svg = render::render_svg(&f).map_err(|e| SweepError::Render(e.to_string()))?;
        write(dir.join(format!("{}.svg", f.id)), &svg)?;
        rendered.push((f, svg));
    }
    let worst_dir = dir.join("worst");
    if worst_dir.exists() {
        std::fs::remove_dir_all(&worst_dir).map_err(|source| SweepError::Io {
            path: worst_dir.clone(),
            source,
        })?;
    }
    std::fs::create_dir_all(&worst_dir).map_err(|source| SweepError::Io {
        path: worst_dir.clone(),
        source,
    })?;
    for (k, i) in rep.worst.iter().enumerate() {
        let name = m.run_file_name(*i);
        let Some(from) = sources
            .iter()
            .map(|s| s.join(super::store::RUNS).join(&name))
            .find(|p| p.exists())
        else {
            return Err(SweepError::Corrupt {
                path: sources.first().cloned().unwrap_or_default(),
                reason: format!("no runs/{name} for worst run {i}"),
            });
        };
        let to = worst_dir.join(worst_name(m, k, *i));
        std::fs::copy(&from, &to).map_err(|source| SweepError::Io { path: to, source })?;
    }
    let intro = vec![
        format!(
            "Sweep {} of {} runs on {} (sweep file {}, seed {}).",
            m.name,
            m.runs,
            m.base_file.display(),
            m.sweep_file.display(),
            m.seed
        ),
        "Each histogram overlays the failed runs on all runs; a pass limit is drawn as a vertical line where the data comes within half of it.".into(),
    ];
    let page = render::render_html(
        &format!("Sweep report: {}", m.name),
        &intro,
        &rendered,
        &tables(&rep, records, m),
    );
    let path = dir.join("report.html");
    write(path.clone(), page)?;
    Ok((rep, path))
}
