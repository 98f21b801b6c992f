//! A sweep's output folder: `sweep.json` (what sweep it holds: the sweep file's and the base's
//! text, the seed, the number of runs), `results.jsonl` (one record per finished run, appended as
//! it finishes, in any order) and `runs/` (each run's scenario file).
//!
//! A rerun into the same folder keeps every complete record and runs only the others; a record
//! cut short by an interruption (the last line without its newline) is dropped. A folder holding
//! another sweep is refused, saying what differs.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SweepError;
use super::plan::{Param, Plan};
use crate::judge::Summary;

/// The manifest's format version.
const FORMAT: u32 = 1;
/// The manifest's file name.
pub const MANIFEST: &str = "sweep.json";
/// The results' file name.
pub const RESULTS: &str = "results.jsonl";
/// The folder of the runs' scenario files.
pub const RUNS: &str = "runs";

/// What sweep a folder holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The format version.
    pub format: u32,
    /// The sweep's name.
    pub name: String,
    /// The sweep file, as given.
    pub sweep_file: PathBuf,
    /// Its text.
    pub sweep_text: String,
    /// The base scenario, as found.
    pub base_file: PathBuf,
    /// Its text.
    pub base_text: String,
    /// The sweep's seed.
    pub seed: u64,
    /// How many runs.
    pub runs: usize,
    /// How many worst runs to write out.
    pub worst: usize,
    /// The width of run numbers in file names.
    pub digits: usize,
}

impl Manifest {
    /// A plan's manifest.
    pub fn of(plan: &Plan) -> Manifest {
        Manifest {
            format: FORMAT,
            name: plan.name.clone(),
            sweep_file: plan.sweep_path.clone(),
            sweep_text: plan.sweep_text.clone(),
            base_file: plan.base_path.clone(),
            base_text: plan.base_text.clone(),
            seed: plan.seed,
            runs: plan.runs,
            worst: plan.spec.worst,
            digits: plan.digits(),
        }
    }

    /// What differs from another sweep's manifest (empty: the same sweep).
    pub fn differences(&self, other: &Manifest) -> Vec<String> {
        let mut d = Vec::new();
        if self.sweep_text != other.sweep_text {
            d.push(format!(
                "the sweep file's text differs (it was {})",
                other.sweep_file.display()
            ));
        }
        if self.base_text != other.base_text {
            d.push(format!(
                "the base scenario's text differs (it was {})",
                other.base_file.display()
            ));
        }
        if self.seed != other.seed {
            d.push(format!("the seed is {}, it was {}", self.seed, other.seed));
        }
        if self.runs != other.runs {
            d.push(format!(
                "the number of runs is {}, it was {}",
                self.runs, other.runs
            ));
        }
        if self.format != other.format {
            d.push(format!(
                "the format is {}, it was {}",
                self.format, other.format
            ));
        }
        d
    }

    /// The file name of run `i`'s scenario.
    pub fn run_file_name(&self, i: usize) -> String {
        format!("run-{i:0w$}.toml", w = self.digits)
    }
}

/// One finished run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Its index in the sweep.
    pub index: usize,
    /// Its scenario's seed.
    pub seed: u64,
    /// What was drawn for it.
    pub params: Vec<Param>,
    /// The judge's verdict and figures.
    pub summary: Summary,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.to_owned(),
        source,
    }
}

/// Reads a folder's manifest.
pub fn read_manifest(dir: &Path) -> Result<Manifest, SweepError> {
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path).map_err(io(&path))?;
    serde_json::from_str(&text).map_err(|e| SweepError::Corrupt {
        path,
        reason: e.to_string(),
    })
}

/// Opens (or starts) a folder for a sweep: refuses one holding another sweep; returns the
/// records already there.
pub fn open(dir: &Path, manifest: &Manifest) -> Result<BTreeMap<usize, Record>, SweepError> {
    std::fs::create_dir_all(dir.join(RUNS)).map_err(io(dir))?;
    let path = dir.join(MANIFEST);
    if path.exists() {
        let there = read_manifest(dir)?;
        let diff = manifest.differences(&there);
        if !diff.is_empty() {
            return Err(SweepError::Changed {
                dir: dir.to_owned(),
                file: manifest.sweep_file.clone(),
                differences: diff,
            });
        }
    } else {
        let text = serde_json::to_string_pretty(manifest).expect("a manifest serialises");
        std::fs::write(&path, text + "\n").map_err(io(&path))?;
    }
    read_results(dir, manifest.runs, true)
}

/// A record as read, with its line (merging copies lines, never re-serialises a parsed
/// record: parsing a float is not exact to the bit, its text is).
#[derive(Debug, Clone, PartialEq)]
pub struct Stored {
    /// The record.
    pub record: Record,
    /// Its line, without the newline.
    pub line: String,
}

/// Reads a folder's records. With `repair`, a last line cut short is removed from the file (an
/// interrupted append); without, it is ignored.
pub fn read_results(
    dir: &Path,
    runs: usize,
    repair: bool,
) -> Result<BTreeMap<usize, Record>, SweepError> {
    Ok(read_lines(dir, runs, repair)?
        .into_iter()
        .map(|(i, s)| (i, s.record))
        .collect())
}

/// Reads a folder's records with their lines (see [`read_results`]).
pub fn read_lines(
    dir: &Path,
    runs: usize,
    repair: bool,
) -> Result<BTreeMap<usize, Stored>, SweepError> {
    let path = dir.join(RESULTS);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(BTreeMap::new()),
        Err(e) => return Err(io(&path)(e)),
    };
    let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1);
    if repair && complete < bytes.len() {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .map_err(io(&path))?;
        f.set_len(complete as u64).map_err(io(&path))?;
    }
    let mut out = BTreeMap::new();
    for (n, line) in bytes[..complete].split(|&b| b == b'\n').enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let corrupt = |reason: String| SweepError::Corrupt {
            path: path.clone(),
            reason: format!("line {}: {reason}", n + 1),
        };
        let text = std::str::from_utf8(line)
            .map_err(|e| corrupt(e.to_string()))?
            .trim_end()
            .to_owned();
        let record: Record = serde_json::from_str(&text).map_err(|e| corrupt(e.to_string()))?;
        if record.index >= runs {
            return Err(corrupt(format!(
                "run {} is beyond the sweep's {runs} runs",
                record.index
            )));
        }
        insert(&mut out, Stored { record, line: text }, &path)?;
    }
    Ok(out)
}

/// Adds a record, refusing a second, different record of the same run.
pub fn insert(
    into: &mut BTreeMap<usize, Stored>,
    s: Stored,
    from: &Path,
) -> Result<(), SweepError> {
    let i = s.record.index;
    if let Some(old) = into.get(&i) {
        if old.line != s.line {
            return Err(SweepError::Corrupt {
                path: from.to_owned(),
                reason: format!("run {i} has two different results"),
            });
        }
        return Ok(());
    }
    into.insert(i, s);
    Ok(())
}

/// Appends finished runs to a folder's results, one line each, written whole.
pub struct Appender {
    path: PathBuf,
    file: std::fs::File,
}

impl Appender {
    /// Opens a folder's results for appending.
    pub fn open(dir: &Path) -> Result<Appender, SweepError> {
        let path = dir.join(RESULTS);
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io(&path))?;
        Ok(Appender { path, file })
    }

    /// Appends one record.
    pub fn append(&mut self, r: &Record) -> Result<(), SweepError> {
        let mut line = serde_json::to_vec(r).expect("a record serialises");
        line.push(b'\n');
        self.file.write_all(&line).map_err(io(&self.path))
    }
}
