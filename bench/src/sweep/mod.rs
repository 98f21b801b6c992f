//! Monte Carlo sweeps (`bench sweep`): many closed-loop runs of one base scenario with dispersed
//! parameters, their pass rate and what drives failure.
//!
//! - `spec`: the sweep file's schema and the checks it alone allows.
//! - `plan`: each run's draws and scenario file, from the sweep's seed and the run's index;
//!   every run checked against the scenario's validation before anything runs; shards.
//! - `store`: the output folder (manifest, results appended as JSON lines, the runs' scenario
//!   files), resuming and refusing another sweep's folder.
//! - `exec`: the runs on worker threads.
//! - `stats`: Wilson interval, Spearman rank correlation, histogram bins.
//! - `report`: the figures, tables and files of a sweep's results (through `report::render`).

pub mod exec;
pub mod plan;
pub mod report;
pub mod spec;
pub mod stats;
pub mod store;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plant_sim::ConfigError;

pub use plan::{Plan, RunCase, Shard};
pub use report::SweepReport;
pub use store::{Manifest, Record};

/// A sweep that cannot run, or whose output cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A file could not be read or written.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The sweep file is refused: the key and why.
    #[error("{file}: {key}: {reason}", file = file.display())]
    Invalid {
        /// The sweep file.
        file: PathBuf,
        /// The sweep file's key (or the run) at fault.
        key: String,
        /// Why.
        reason: String,
    },
    /// The base scenario is refused.
    #[error("the base scenario: {0}")]
    Base(ConfigError),
    /// A command-line value is refused.
    #[error("{0}")]
    Usage(String),
    /// The output folder holds another sweep.
    #[error(
        "{dir} holds results of another sweep than {file}: {}; give another --out, or remove the folder to start again",
        differences.join("; "),
        dir = dir.display(),
        file = file.display()
    )]
    Changed {
        /// The output folder.
        dir: PathBuf,
        /// The sweep file given.
        file: PathBuf,
        /// What differs.
        differences: Vec<String>,
    },
    /// A results file or manifest cannot be read as one.
    #[error("{path}: {reason}", path = path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A figure could not be drawn.
    #[error("drawing the sweep's figures: {0}")]
    Render(String),
}

/// A sweep ready to run into its folder: checked whole, its shard's scenario files written, the
/// runs already done read back.
pub struct Prepared {
    /// The plan.
    pub plan: Plan,
    /// The folder's manifest.
    pub manifest: Manifest,
    /// The output folder.
    pub out: PathBuf,
    /// Runs in this shard.
    pub in_shard: usize,
    /// This shard's runs with a result already.
    pub done: usize,
    /// This shard's runs still to run.
    pub todo: Vec<RunCase>,
}

/// Checks a sweep (every run's scenario, not only this shard's) and opens its output folder.
pub fn prepare(
    sweep: &Path,
    runs: Option<usize>,
    seed: Option<u64>,
    shard: Shard,
    out: &Path,
) -> Result<Prepared, SweepError> {
    let plan = Plan::load(sweep, seed, runs)?;
    let manifest = Manifest::of(&plan);
    let runs_dir = out.join(store::RUNS);
    let mut mine = Vec::new();
    for i in 0..plan.runs {
        let path = runs_dir.join(plan.run_file_name(i));
        let case = plan.case(i, &path)?;
        if shard.contains(i) {
            mine.push((path, case));
        }
    }
    let done = store::open(out, &manifest)?;
    let in_shard = mine.len();
    let mut todo = Vec::new();
    for (path, case) in mine {
        if std::fs::read_to_string(&path).ok().as_deref() != Some(case.text.as_str()) {
            std::fs::write(&path, &case.text).map_err(|source| SweepError::Io {
                path: path.clone(),
                source,
            })?;
        }
        if !done.contains_key(&case.index) {
            todo.push(case);
        }
    }
    Ok(Prepared {
        plan,
        manifest,
        out: out.to_owned(),
        in_shard,
        done: in_shard - todo.len(),
        todo,
    })
}

impl Prepared {
    /// Runs what is left on `jobs` threads, appending each result as it finishes; `each` sees
    /// every record.
    pub fn run(&self, jobs: usize, mut each: impl FnMut(&Record)) -> Result<(), SweepError> {
        let mut out = store::Appender::open(&self.out)?;
        exec::execute(&self.todo, jobs, |r| {
            out.append(&r)?;
            each(&r);
            Ok(())
        })
    }

    /// The report of every result in the folder (this shard's, or more if the folder holds
    /// more), written into it.
    pub fn report(&self) -> Result<Finished, SweepError> {
        let records = store::read_results(&self.out, self.manifest.runs, false)?;
        finish(
            &self.out,
            &self.manifest,
            records,
            std::slice::from_ref(&self.out),
        )
    }
}

/// A sweep's report, written.
pub struct Finished {
    /// Its figures.
    pub report: SweepReport,
    /// The HTML page.
    pub page: PathBuf,
    /// The records it was made from.
    pub records: BTreeMap<usize, Record>,
}

fn finish(
    out: &Path,
    m: &Manifest,
    records: BTreeMap<usize, Record>,
    sources: &[PathBuf],
) -> Result<Finished, SweepError> {
    let (report, page) = report::write_report(out, m, &records, sources)?;
    Ok(Finished {
        report,
        page,
        records,
    })
}

/// Combines the folders of one sweep's shards into `out`: its manifest, every result (one
/// `results.jsonl`) and the report. Folders of different sweeps are refused.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Finished, SweepError> {
    let Some(first) = dirs.first() else {
        return Err(SweepError::Usage("merge needs at least one folder".into()));
    };
    let m = store::read_manifest(first)?;
    let mut stored = BTreeMap::new();
    for d in dirs {
        let there = store::read_manifest(d)?;
        let diff = m.differences(&there);
        if !diff.is_empty() {
            return Err(SweepError::Changed {
                dir: d.clone(),
                file: first.join(store::MANIFEST),
                differences: diff,
            });
        }
        let path = d.join(store::RESULTS);
        for (_, s) in store::read_lines(d, m.runs, false)? {
            store::insert(&mut stored, s, &path)?;
        }
    }
    // The merged folder is a sweep folder too: resuming into it runs the missing runs.
    store::open(out, &m)?;
    let dest = out.join(store::RESULTS);
    for (_, s) in store::read_lines(out, m.runs, false)? {
        store::insert(&mut stored, s, &dest)?;
    }
    let mut text = String::new();
    for s in stored.values() {
        text.push_str(&s.line);
        text.push('\n');
    }
    let tmp = out.join(format!("{}.partial", store::RESULTS));
    std::fs::write(&tmp, text).map_err(|source| SweepError::Io {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, &dest).map_err(|source| SweepError::Io { path: dest, source })?;
    let records = stored.into_iter().map(|(i, s)| (i, s.record)).collect();
    let mut sources = vec![out.to_owned()];
    sources.extend(dirs.iter().cloned());
    finish(out, &m, records, &sources)
}
