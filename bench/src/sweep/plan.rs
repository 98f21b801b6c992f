//! A sweep's runs: each run's seed, its draws and its scenario file, built from the sweep file
//! and the base scenario, and checked (the scenario keys, then every run's scenario through the
//! bench's scenario validation) before anything runs.
//!
//! Run `i` draws from ChaCha8 stream `i` of the sweep's seed, so its scenario depends only on the
//! sweep file, the base, the seed and `i`: not on `--jobs`, `--shard` or which runs are done.

use std::path::{Path, PathBuf};

use plant_sim::{ConfigError, ScenarioFile};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::weighted::WeightedIndex;
use rand_distr::{Distribution, LogNormal, Normal, Uniform};
use serde::{Deserialize, Serialize};

use super::SweepError;
use super::spec::{Dist, SweepFile, canonical_key, key_parts, number};
use crate::scenario;

/// One drawn parameter of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Param {
    /// The scenario key (`vessel.mass`), or `sweep.faults[i].onset` / `.duration` / `.present`
    /// for a swept fault.
    pub key: String,
    /// The value drawn (a number, a string or a boolean).
    pub value: serde_json::Value,
}

/// A parameter as a number for rank statistics: numbers as they are, booleans as 0 and 1.
pub fn param_number(v: &serde_json::Value) -> Option<f64> {
    match v {
        serde_json::Value::Number(n) => n.as_f64(),
        serde_json::Value::Bool(b) => Some(if *b { 1.0 } else { 0.0 }),
        _ => None,
    }
}

/// One run, ready to simulate.
#[derive(Debug, Clone)]
pub struct RunCase {
    /// Its index in the sweep, from 0.
    pub index: usize,
    /// Its scenario's seed.
    pub seed: u64,
    /// What was drawn for it, in the sweep file's order.
    pub params: Vec<Param>,
    /// Its scenario file's text, as written to `runs/`.
    pub text: String,
    /// That text parsed and validated, as `bench sim` reads it.
    pub file: ScenarioFile,
}

/// A slice of a sweep: runs whose index modulo `count` is `index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, from 0.
    pub index: usize,
    /// How many shards.
    pub count: usize,
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `I/N` (0 <= I < N).
    pub fn parse(text: &str) -> Result<Shard, SweepError> {
        let bad = |reason: String| SweepError::Usage(format!("--shard {text}: {reason}"));
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| bad("expected I/N, e.g. 0/4".into()))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| bad(format!("`{i}` is not a shard number")))?;
        let count: usize = n
            .trim()
            .parse()
            .map_err(|_| bad(format!("`{n}` is not a shard count")))?;
        if count == 0 {
            return Err(bad("the shard count must be at least 1".into()));
        }
        if index >= count {
            return Err(bad(format!(
                "shard {index} is out of range: shards are numbered 0 to {}",
                count - 1
            )));
        }
        Ok(Shard { index, count })
    }

    /// Whether run `i` is in this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

/// How a dispersed key's values are written: as the scenario types it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    /// An integer key (`scenario.seed`, `controller.breakout_accel_samples`): draws rounded.
    Integer,
    /// A float key: integer choices written as floats.
    Float,
    /// Anything else, or a key with no default (written as drawn).
    AsDrawn,
}

/// A sweep, checked, ready to give its runs.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The sweep file.
    pub sweep_path: PathBuf,
    /// Its text.
    pub sweep_text: String,
    /// The base scenario.
    pub base_path: PathBuf,
    /// Its text.
    pub base_text: String,
    /// The sweep file parsed.
    pub spec: SweepFile,
    /// The report's name.
    pub name: String,
    /// The sweep's seed.
    pub seed: u64,
    /// How many runs.
    pub runs: usize,
    base: toml::Table,
    slots: Vec<Slot>,
    base_faults: usize,
}

fn value_of(table: &toml::Table, parts: &[String]) -> Option<toml::Value> {
    let mut cur = toml::Value::Table(table.clone());
    for p in parts {
        cur = match cur {
            toml::Value::Table(mut t) => t.remove(p)?,
            toml::Value::Array(mut a) => {
                let i: usize = p.parse().ok()?;
                if i >= a.len() {
                    return None;
                }
                a.swap_remove(i)
            }
            _ => return None,
        };
    }
    Some(cur)
}

/// Sets a dotted key in a scenario's TOML, making the tables on the way.
fn set_value(table: &mut toml::Table, parts: &[String], value: toml::Value) -> Result<(), String> {
    let mut root = toml::Value::Table(std::mem::take(table));
    let result = set_in(&mut root, parts, 0, value);
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    result
}

fn set_in(
    node: &mut toml::Value,
    parts: &[String],
    depth: usize,
    value: toml::Value,
) -> Result<(), String> {
    let p = &parts[depth];
    let last = depth + 1 == parts.len();
    let child = match node {
        toml::Value::Table(t) => {
            if last {
                t.insert(p.clone(), value);
                return Ok(());
            }
            if !t.contains_key(p)
                && let Ok(i) = parts[depth + 1].parse::<usize>()
            {
                // An index into an array the scenario does not have.
                return Err(format!(
                    "{} has 0 entries, so index {i} is out of range",
                    parts[..=depth].join(".")
                ));
            }
            t.entry(p.clone())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        }
        toml::Value::Array(a) => {
            let i = index(p, a.len(), &parts[..depth])?;
            if last {
                a[i] = value;
                return Ok(());
            }
            &mut a[i]
        }
        _ => {
            return Err(format!(
                "{} is a value, not a table",
                parts[..depth].join(".")
            ));
        }
    };
    set_in(child, parts, depth + 1, value)
}

fn index(p: &str, len: usize, array: &[String]) -> Result<usize, String> {
    let name = array.join(".");
    let i: usize = p
        .parse()
        .map_err(|_| format!("{name} is an array: index it with a number"))?;
    if i >= len {
        return Err(format!(
            "{name} has {len} entries, so index {i} is out of range"
        ));
    }
    Ok(i)
}

/// Draws one value.
fn draw(d: &Dist, rng: &mut ChaCha8Rng) -> toml::Value {
    match d {
        Dist::Uniform { min, max } => {
            // Checked: min < max, both finite.
            let u = Uniform::new(*min, *max).expect("checked uniform bounds");
            toml::Value::Float(u.sample(rng))
        }
        Dist::Normal { mean, std } => {
            let n = Normal::new(*mean, *std).expect("checked normal parameters");
            toml::Value::Float(n.sample(rng))
        }
        Dist::LogNormal { median, sigma } => {
            let n = LogNormal::new(median.ln(), *sigma).expect("checked log-normal parameters");
            toml::Value::Float(n.sample(rng))
        }
        Dist::Choice { values, weights } => {
            let i = match weights {
                Some(w) => WeightedIndex::new(w).expect("checked weights").sample(rng),
                None => rng.random_range(0..values.len()),
            };
            values[i].clone()
        }
    }
}

fn to_json(v: &toml::Value) -> serde_json::Value {
    match v {
        toml::Value::Float(x) => serde_json::Number::from_f64(*x)
            .map_or(serde_json::Value::Null, serde_json::Value::Number),
        toml::Value::Integer(i) => serde_json::Value::from(*i),
        toml::Value::Boolean(b) => serde_json::Value::Bool(*b),
        toml::Value::String(s) => serde_json::Value::String(s.clone()),
        other => serde_json::Value::String(other.to_string()),
    }
}

fn fit(slot: Slot, v: toml::Value) -> toml::Value {
    match (slot, &v) {
        (Slot::Integer, toml::Value::Float(x)) if x.is_finite() => {
            toml::Value::Integer(x.round() as i64)
        }
        (Slot::Float, toml::Value::Integer(i)) => toml::Value::Float(*i as f64),
        _ => v,
    }
}

impl Plan {
    /// Reads the sweep file and its base and checks the keys; `seed` and `runs` override the
    /// file's.
    pub fn load(path: &Path, seed: Option<u64>, runs: Option<usize>) -> Result<Plan, SweepError> {
        let sweep_text = std::fs::read_to_string(path).map_err(|source| SweepError::Io {
            path: path.to_owned(),
            source,
        })?;
        let spec = SweepFile::parse(&sweep_text, path)?;
        let base_path = path.parent().unwrap_or(Path::new(".")).join(&spec.base);
        let base_text =
            std::fs::read_to_string(&base_path).map_err(|source| SweepError::Invalid {
                file: path.to_owned(),
                key: "base".into(),
                reason: format!("cannot read {}: {source}", base_path.display()),
            })?;
        Plan::from_texts(path, sweep_text, spec, base_path, base_text, seed, runs)
    }

    fn from_texts(
        sweep_path: &Path,
        sweep_text: String,
        spec: SweepFile,
        base_path: PathBuf,
        base_text: String,
        seed: Option<u64>,
        runs: Option<usize>,
    ) -> Result<Plan, SweepError> {
        let bad = |key: String, reason: String| SweepError::Invalid {
            file: sweep_path.to_owned(),
            key,
            reason,
        };
        // The base must be a scenario the bench runs as it is.
        let base_file = scenario::parse(&base_text, &base_path).map_err(SweepError::Base)?;
        let base: toml::Table = toml::from_str(&base_text).map_err(|e| {
            bad(
                "base".into(),
                format!("{}: {}", base_path.display(), e.message()),
            )
        })?;
        // Every key with its default, to know each key's type.
        let full = toml::Table::try_from(&base_file)
            .map_err(|e| bad("base".into(), format!("cannot write the base back: {e}")))?;
        let runs = runs.unwrap_or(spec.runs);
        if runs == 0 {
            return Err(SweepError::Usage("--runs must be at least 1".into()));
        }
        let name = spec.name.clone().unwrap_or_else(|| {
            sweep_path
                .file_stem()
                .map_or("sweep".into(), |s| s.to_string_lossy().into_owned())
        });
        let mut plan = Plan {
            sweep_path: sweep_path.to_owned(),
            sweep_text,
            base_path,
            base_text,
            seed: seed.unwrap_or(spec.seed),
            runs,
            name,
            base_faults: base_file.faults.len(),
            base,
            slots: Vec::new(),
            spec,
        };
        for (key, v) in &plan.spec.set {
            let k = format!("set.\"{key}\"");
            plan.check_key(&full, key, v.clone())
                .map_err(|r| bad(k.clone(), r))?;
        }
        for i in 0..plan.spec.dispersions.len() {
            let d = &plan.spec.dispersions[i];
            let probe = draw(&d.dist, &mut ChaCha8Rng::seed_from_u64(0));
            let slot = plan
                .check_key(&full, &d.key, probe)
                .map_err(|r| bad(format!("dispersions[{i}].key"), r))?;
            plan.slots.push(slot);
        }
        Ok(plan)
    }

    /// Whether `key` is a scenario key and how its values are written: known from the base's
    /// full form (every default), else tried in the base and left to the scenario's parser
    /// (keys without a default, such as `vessel.drag_area`).
    fn check_key(&self, full: &toml::Table, key: &str, probe: toml::Value) -> Result<Slot, String> {
        let parts = key_parts(key)?;
        match value_of(full, &parts) {
            Some(toml::Value::Table(_)) => Err(format!(
                "`{key}` is a table of the scenario, not a value: name one of its keys"
            )),
            Some(toml::Value::Integer(_)) => Ok(Slot::Integer),
            Some(toml::Value::Float(_)) => Ok(Slot::Float),
            Some(_) => Ok(Slot::AsDrawn),
            None => {
                let mut t = self.base.clone();
                set_value(&mut t, &parts, probe).map_err(|r| format!("`{key}`: {r}"))?;
                let text = toml::to_string(&t).map_err(|e| e.to_string())?;
                // The line numbers are the probe's text's, not a file the user has: left out.
                let plain = |r: String| match r.split_once(": ") {
                    Some((l, rest)) if l.starts_with("line ") => rest.to_owned(),
                    _ => r,
                };
                match scenario::parse(&text, &self.base_path).map_err(|e| match e {
                    ConfigError::Parse { file, key, reason } => ConfigError::Parse {
                        file,
                        key,
                        reason: plain(reason),
                    },
                    other => other,
                }) {
                    Err(ConfigError::Parse { reason, .. }) if reason.contains("unknown field") => {
                        Err(format!("`{key}` is not a scenario key: {reason}"))
                    }
                    Err(ConfigError::Parse {
                        key: at, reason, ..
                    }) => Err(format!(
                        "`{key}` cannot be set in the scenario: {at}: {reason}"
                    )),
                    _ => Ok(Slot::AsDrawn),
                }
            }
        }
    }

    /// The width of run numbers in file names.
    pub fn digits(&self) -> usize {
        (self.runs.saturating_sub(1)).to_string().len().max(5)
    }

    /// The file name of run `i`'s scenario.
    pub fn run_file_name(&self, i: usize) -> String {
        format!("run-{i:0w$}.toml", w = self.digits())
    }

    /// Builds run `i`: draws, scenario text and its validation. `origin` names the scenario
    /// file in errors and in the text's header.
    pub fn case(&self, i: usize, origin: &Path) -> Result<RunCase, SweepError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(i as u64);
        // TOML integers are signed 64-bit: the scenario seed keeps 63 bits.
        let seed = rng.next_u64() >> 1;
        let mut t = self.base.clone();
        let fixed = |t: &mut toml::Table, k: &str, v: toml::Value| {
            let parts = key_parts(k).expect("a fixed key");
            set_value(t, &parts, v).expect("scenario.* keys are tables' keys");
        };
        fixed(&mut t, "scenario.seed", toml::Value::Integer(seed as i64));
        fixed(
            &mut t,
            "scenario.name",
            toml::Value::String(format!("{}-{i:0w$}", self.name, w = self.digits())),
        );
        let bad = |key: String, reason: String| SweepError::Invalid {
            file: self.sweep_path.clone(),
            key,
            reason,
        };
        for (key, v) in &self.spec.set {
            let parts = key_parts(key).expect("checked at parse");
            set_value(&mut t, &parts, v.clone()).map_err(|r| bad(format!("set.\"{key}\""), r))?;
        }
        let mut params = Vec::new();
        for (d, slot) in self.spec.dispersions.iter().zip(&self.slots) {
            let v = fit(*slot, draw(&d.dist, &mut rng));
            let parts = key_parts(&d.key).expect("checked at parse");
            params.push(Param {
                key: canonical_key(&d.key),
                value: to_json(&v),
            });
            set_value(&mut t, &parts, v).map_err(|r| bad(format!("dispersions ({})", d.key), r))?;
        }
        let mut added = Vec::new();
        for (k, f) in self.spec.faults.iter().enumerate() {
            // Every draw is made whether the fault is present or not, so the draws after it do
            // not depend on the coin.
            let present = rng.random::<f64>() < f.probability;
            let onset = number(&draw(&f.onset, &mut rng)).expect("checked numeric");
            let duration = f
                .duration
                .as_ref()
                .map(|d| number(&draw(d, &mut rng)).expect("checked numeric"));
            if f.probability < 1.0 {
                params.push(Param {
                    key: format!("sweep.faults[{k}].present"),
                    value: serde_json::Value::Bool(present),
                });
            }
            params.push(Param {
                key: format!("sweep.faults[{k}].onset"),
                value: to_json(&toml::Value::Float(onset)),
            });
            if let Some(d) = duration {
                params.push(Param {
                    key: format!("sweep.faults[{k}].duration"),
                    value: to_json(&toml::Value::Float(d)),
                });
            }
            if present {
                let mut entry = f.fault.clone();
                entry.insert("start".into(), toml::Value::Float(onset));
                if let Some(d) = duration {
                    entry.insert("end".into(), toml::Value::Float(onset + d));
                }
                added.push((k, entry));
            }
        }
        if !added.is_empty() {
            let faults = t
                .entry("faults")
                .or_insert_with(|| toml::Value::Array(Vec::new()));
            if let toml::Value::Array(a) = faults {
                a.extend(added.iter().map(|(_, e)| toml::Value::Table(e.clone())));
            }
        }
        let body = toml::to_string(&t).map_err(|e| bad(format!("run {i}"), e.to_string()))?;
        let text = format!(
            "# Run {i} of sweep `{}` (seed {}), drawn from {} on {}.\n\
             # `bench sim` on this file reproduces the run exactly.\n\n{body}",
            self.name,
            self.seed,
            self.sweep_path.display(),
            self.base_path.display(),
        );
        let file = scenario::parse(&text, origin).map_err(|e| self.blame(i, &params, &added, e))?;
        Ok(RunCase {
            index: i,
            seed,
            params,
            text,
            file,
        })
    }

    /// A run's scenario refused: named by the sweep file's key that made the value.
    fn blame(
        &self,
        i: usize,
        params: &[Param],
        added: &[(usize, toml::Table)],
        e: ConfigError,
    ) -> SweepError {
        let (key, reason) = match &e {
            ConfigError::Parse { key, reason, .. } | ConfigError::Invalid { key, reason, .. } => {
                (key.clone(), reason.clone())
            }
            ConfigError::Io { .. } => (String::new(), e.to_string()),
        };
        let file = self.sweep_path.clone();
        if let Some((d, p)) = self
            .spec
            .dispersions
            .iter()
            .enumerate()
            .zip(params)
            .find(|(_, p)| p.key == key)
        {
            return SweepError::Invalid {
                file,
                key: format!("dispersions[{}] ({key}, {})", d.0, d.1.dist.kind()),
                reason: format!(
                    "run {i} drew {}, which the scenario refuses: {key}: {reason}",
                    p.value
                ),
            };
        }
        if self.spec.set.keys().any(|k| canonical_key(k) == key) {
            return SweepError::Invalid {
                file,
                key: format!("set.\"{key}\""),
                reason: format!("the scenario refuses it: {reason}"),
            };
        }
        for (n, (k, _)) in added.iter().enumerate() {
            let at = format!("faults[{}]", self.base_faults + n);
            if key.starts_with(&at) {
                return SweepError::Invalid {
                    file,
                    key: format!("faults[{k}]"),
                    reason: format!(
                        "run {i}'s fault (its scenario's {at}) is refused: {key}: {reason}"
                    ),
                };
            }
        }
        SweepError::Invalid {
            file,
            key: format!("run {i}"),
            reason: format!("its scenario is refused: {e}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str =
        "[scenario]\nname = \"b\"\nseabed_depth = 12.0\ntarget_depth = 8.0\nduration = 50.0\n";

    fn plan(sweep: &str) -> Result<Plan, SweepError> {
        let spec = SweepFile::parse(sweep, Path::new("s.toml"))?;
        Plan::from_texts(
            Path::new("s.toml"),
            sweep.into(),
            spec,
            PathBuf::from("b.toml"),
            BASE.into(),
            None,
            None,
        )
    }

    fn case(p: &Plan, i: usize) -> Result<RunCase, SweepError> {
        p.case(i, Path::new("run.toml"))
    }

    #[test]
    fn a_run_depends_only_on_the_seed_and_its_index() {
        let s = "base = \"b.toml\"\nruns = 10\n[[dispersions]]\nkey = \"vessel.mass\"\n\
                 dist = { kind = \"normal\", mean = 9320, std = 50 }\n\
                 [[dispersions]]\nkey = \"controller.breakout_accel_samples\"\n\
                 dist = { kind = \"uniform\", min = 1, max = 5 }\n";
        let p = plan(s).unwrap();
        let a = case(&p, 3).unwrap();
        let b = case(&p, 3).unwrap();
        let c = case(&p, 4).unwrap();
        assert_eq!(a.text, b.text);
        assert_ne!(a.seed, c.seed);
        assert_ne!(a.params, c.params);
        // The drawn value is the scenario's, to the bit, through the TOML text.
        let mass = param_number(&a.params[0].value).unwrap();
        assert_eq!(a.file.vessel.mass.to_bits(), mass.to_bits());
        assert_eq!(a.file.scenario.seed, a.seed);
        // An integer key gets a whole number.
        let samples = &a.params[1].value;
        assert!(samples.is_i64(), "{samples}");
        assert_eq!(
            a.file.controller.breakout_accel_samples as i64,
            samples.as_i64().unwrap()
        );
        // The seed and the runs count of another sweep give other runs, except what the index
        // alone decides.
        let other = Plan {
            seed: 2,
            ..p.clone()
        };
        assert_ne!(case(&other, 3).unwrap().seed, a.seed);
    }

    #[test]
    fn unknown_keys_tables_and_bad_indexes_are_refused_before_any_run() {
        let d = |key: &str| {
            format!(
                "base = \"b.toml\"\n[[dispersions]]\nkey = \"{key}\"\n\
                 dist = {{ kind = \"uniform\", min = 1, max = 2 }}\n"
            )
        };
        let e = plan(&d("vessel.mas")).unwrap_err().to_string();
        assert!(
            e.starts_with("s.toml: dispersions[0].key: `vessel.mas` is not a scenario key"),
            "{e}"
        );
        let e = plan(&d("vessel.bags")).unwrap_err().to_string();
        assert!(e.contains("is a table"), "{e}");
        let e = plan(&d("faults.0.start")).unwrap_err().to_string();
        assert!(
            e.contains("faults has 0 entries") || e.contains("not a scenario key"),
            "{e}"
        );
        // A key without a default is a key all the same.
        plan(&d("vessel.drag_area")).unwrap();
    }

    #[test]
    fn an_impossible_draw_names_the_dispersion_and_the_key() {
        let s = "base = \"b.toml\"\n[[dispersions]]\nkey = \"vessel.mass\"\n\
                 dist = { kind = \"normal\", mean = 10, std = 100 }\n";
        let p = plan(s).unwrap();
        let e = (0..50)
            .find_map(|i| case(&p, i).err())
            .expect("some draw is negative")
            .to_string();
        assert!(
            e.starts_with("s.toml: dispersions[0] (vessel.mass, normal): run "),
            "{e}"
        );
        assert!(e.contains("vessel.mass: must be positive"), "{e}");
    }

    #[test]
    fn swept_faults_get_their_drawn_window() {
        let s = "base = \"b.toml\"\n[[faults]]\nprobability = 0.5\n\
                 onset = { kind = \"uniform\", min = 10, max = 20 }\n\
                 duration = { kind = \"log_normal\", median = 5, sigma = 0.1 }\n\
                 fault = { valve = \"fill\", mode = \"stuck_shut\" }\n";
        let p = plan(s).unwrap();
        let (mut with, mut without) = (0, 0);
        for i in 0..40 {
            let c = case(&p, i).unwrap();
            let present = c.params[0].value.as_bool().unwrap();
            let onset = param_number(&c.params[1].value).unwrap();
            let duration = param_number(&c.params[2].value).unwrap();
            assert!((10.0..20.0).contains(&onset) && duration > 0.0);
            if present {
                with += 1;
                let f = &c.file.faults[0];
                assert_eq!(f.start, onset);
                assert_eq!(f.end, Some(onset + duration));
            } else {
                without += 1;
                assert!(c.file.faults.is_empty());
            }
        }
        assert!(with > 5 && without > 5, "{with} with, {without} without");
    }

    #[test]
    fn shards_split_every_run_once() {
        assert_eq!(Shard::parse("1/3").unwrap(), Shard { index: 1, count: 3 });
        for bad in ["3/3", "0/0", "x/2", "1"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let shards: Vec<Shard> = (0..3).map(|i| Shard { index: i, count: 3 }).collect();
        for i in 0..20 {
            assert_eq!(shards.iter().filter(|s| s.contains(i)).count(), 1);
        }
    }
}
