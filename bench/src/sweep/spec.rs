//! The sweep file: its schema (serde, every table `deny_unknown_fields`) and the checks that need
//! only the file itself (distribution parameters, the key syntax). Whether a key is a scenario
//! key and whether every drawn value is one the plant accepts is checked by `plan`, against the
//! base scenario.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SweepError;

/// A whole sweep file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// A name for the report [default: the file's stem].
    #[serde(default)]
    pub name: Option<String>,
    /// The base scenario, relative to the sweep file.
    pub base: PathBuf,
    /// The sweep's seed: every run's draws and its scenario seed derive from it and the run's
    /// index [default 1; `--seed` overrides].
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How many runs [default 100; `--runs` overrides].
    #[serde(default = "default_runs")]
    pub runs: usize,
    /// How many of the worst runs are written out as scenario files [default 5].
    #[serde(default = "default_worst")]
    pub worst: usize,
    /// Values set in every run (dotted scenario keys), before the dispersions.
    #[serde(default)]
    pub set: BTreeMap<String, toml::Value>,
    /// Dispersed scenario keys, drawn in this order.
    #[serde(default)]
    pub dispersions: Vec<Dispersion>,
    /// Faults added to the base's `[[faults]]`, with a dispersed onset and duration.
    #[serde(default)]
    pub faults: Vec<SweptFault>,
}

fn default_seed() -> u64 {
    1
}
fn default_runs() -> usize {
    100
}
fn default_worst() -> usize {
    5
}

/// One dispersed scenario key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dispersion {
    /// A dotted path into the scenario file (`vessel.mass`, `sensors.hull_pressure.pressure.noise`,
    /// `faults.0.start`: an array is indexed by a number).
    pub key: String,
    /// How its value is drawn.
    pub dist: Dist,
}

/// A distribution of values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Dist {
    /// Uniform on `[min, max)`.
    Uniform {
        /// Lower bound.
        min: f64,
        /// Upper bound.
        max: f64,
    },
    /// Normal (Gaussian).
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation (0 gives the mean).
        std: f64,
    },
    /// Log-normal: `median * exp(sigma * N(0, 1))`, so always positive.
    LogNormal {
        /// The median (the value at sigma = 0), positive.
        median: f64,
        /// Standard deviation of the logarithm.
        sigma: f64,
    },
    /// One of the values (any TOML values: numbers, strings, booleans), with optional weights.
    Choice {
        /// The values.
        values: Vec<toml::Value>,
        /// Their relative weights [default: equal].
        #[serde(default)]
        weights: Option<Vec<f64>>,
    },
}

/// A fault added to every run (or to a share of them), its window drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweptFault {
    /// The share of runs that get it [default 1].
    #[serde(default = "default_probability")]
    pub probability: f64,
    /// When it starts, s.
    pub onset: Dist,
    /// How long it lasts, s [default: to the end of the run].
    #[serde(default)]
    pub duration: Option<Dist>,
    /// The fault as a scenario's `[[faults]]` entry writes it, without `start` and `end`
    /// (`valve = "fill"`, `mode = "stuck_open"`, ...).
    pub fault: toml::Table,
}

fn default_probability() -> f64 {
    1.0
}

impl Dist {
    /// The distribution's name as the file writes it.
    pub fn kind(&self) -> &'static str {
        match self {
            Dist::Uniform { .. } => "uniform",
            Dist::Normal { .. } => "normal",
            Dist::LogNormal { .. } => "log_normal",
            Dist::Choice { .. } => "choice",
        }
    }

    /// Whether every value it gives is a number.
    pub fn numeric(&self) -> bool {
        match self {
            Dist::Choice { values, .. } => values.iter().all(|v| number(v).is_some()),
            _ => true,
        }
    }

    /// Its parameters, checked; the reason when they are impossible.
    fn check(&self) -> Result<(), String> {
        let finite = |name: &str, x: f64| {
            if x.is_finite() {
                Ok(())
            } else {
                Err(format!("{name} must be a finite number (got {x})"))
            }
        };
        match self {
            Dist::Uniform { min, max } => {
                finite("min", *min)?;
                finite("max", *max)?;
                if min >= max {
                    return Err(format!("min ({min}) must be below max ({max})"));
                }
            }
            Dist::Normal { mean, std } => {
                finite("mean", *mean)?;
                finite("std", *std)?;
                if *std < 0.0 {
                    return Err(format!("std must not be negative (got {std})"));
                }
            }
            Dist::LogNormal { median, sigma } => {
                finite("median", *median)?;
                finite("sigma", *sigma)?;
                if *median <= 0.0 {
                    return Err(format!("median must be positive (got {median})"));
                }
                if *sigma < 0.0 {
                    return Err(format!("sigma must not be negative (got {sigma})"));
                }
            }
            Dist::Choice { values, weights } => {
                if values.is_empty() {
                    return Err("values must not be empty".into());
                }
                if let Some(w) = weights {
                    if w.len() != values.len() {
                        return Err(format!(
                            "weights has {} entries for {} values",
                            w.len(),
                            values.len()
                        ));
                    }
                    if w.iter().any(|x| !x.is_finite() || *x < 0.0) {
                        return Err("weights must be finite and not negative".into());
                    }
                    if w.iter().sum::<f64>() <= 0.0 {
                        return Err("weights must not all be zero".into());
                    }
                }
            }
        }
        Ok(())
    }
}

/// A TOML value as a number, when it is one.
pub fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(x) => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// A scenario key split into its parts; `faults.0.start` and `faults[0].start` are the same key.
pub fn key_parts(key: &str) -> Result<Vec<String>, String> {
    let normal = key.replace('[', ".").replace(']', "");
    let parts: Vec<String> = normal.split('.').map(str::to_owned).collect();
    if key.trim().is_empty() || parts.iter().any(|p| p.is_empty()) {
        return Err(format!(
            "`{key}` is not a dotted key (e.g. vessel.mass, faults.0.start)"
        ));
    }
    Ok(parts)
}

/// A key in the form plant-sim's errors write it (`faults[0].start`).
pub fn canonical_key(key: &str) -> String {
    match key_parts(key) {
        Ok(parts) => {
            let mut out = String::new();
            for p in parts {
                if p.parse::<usize>().is_ok() {
                    out.push_str(&format!("[{p}]"));
                } else {
                    if !out.is_empty() {
                        out.push('.');
                    }
                    out.push_str(&p);
                }
            }
            out
        }
        Err(_) => key.to_owned(),
    }
}

impl SweepFile {
    /// Parses a sweep file's text and checks what it alone can tell; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<SweepFile, SweepError> {
        let bad = |key: String, reason: String| SweepError::Invalid {
            file: origin.to_owned(),
            key,
            reason,
        };
        let de = toml::de::Deserializer::parse(text)
            .map_err(|e| bad("(document)".into(), e.message().to_owned()))?;
        let file: SweepFile = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let inner = e.into_inner();
            bad(
                if key == "." { "(document)".into() } else { key },
                inner.message().to_owned(),
            )
        })?;
        if file.runs == 0 {
            return Err(bad("runs".into(), "must be at least 1".into()));
        }
        for key in file.set.keys() {
            key_parts(key).map_err(|r| bad(format!("set.\"{key}\""), r))?;
        }
        for (i, d) in file.dispersions.iter().enumerate() {
            key_parts(&d.key).map_err(|r| bad(format!("dispersions[{i}].key"), r))?;
            d.dist
                .check()
                .map_err(|r| bad(format!("dispersions[{i}].dist ({})", d.key), r))?;
            if let Some(j) = file.dispersions[..i]
                .iter()
                .position(|o| canonical_key(&o.key) == canonical_key(&d.key))
            {
                return Err(bad(
                    format!("dispersions[{i}].key"),
                    format!("`{}` is dispersed already by dispersions[{j}]", d.key),
                ));
            }
        }
        for (i, f) in file.faults.iter().enumerate() {
            if !(0.0..=1.0).contains(&f.probability) {
                return Err(bad(
                    format!("faults[{i}].probability"),
                    format!("must be between 0 and 1 (got {})", f.probability),
                ));
            }
            for (name, d) in [("onset", Some(&f.onset)), ("duration", f.duration.as_ref())] {
                if let Some(d) = d {
                    d.check()
                        .map_err(|r| bad(format!("faults[{i}].{name}"), r))?;
                    if !d.numeric() {
                        return Err(bad(
                            format!("faults[{i}].{name}"),
                            "must give numbers (seconds)".into(),
                        ));
                    }
                }
            }
            for k in ["start", "end"] {
                if f.fault.contains_key(k) {
                    return Err(bad(
                        format!("faults[{i}].fault.{k}"),
                        "the window is drawn from onset and duration; leave it out".into(),
                    ));
                }
            }
        }
        Ok(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SweepFile, String> {
        SweepFile::parse(text, Path::new("s.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn a_full_file_parses_with_integers_for_floats() {
        let f = parse(
            "base = \"b.toml\"\nruns = 3\n[set]\n\"scenario.duration\" = 200\n\
             [[dispersions]]\nkey = \"vessel.mass\"\ndist = { kind = \"normal\", mean = 9320, std = 100 }\n\
             [[dispersions]]\nkey = \"scenario.breakout_mode\"\ndist = { kind = \"choice\", values = [\"force\", \"time\"] }\n\
             [[faults]]\nprobability = 0.5\nonset = { kind = \"uniform\", min = 10, max = 20 }\n\
             fault = { valve = \"fill\", mode = \"stuck_open\" }\n",
        )
        .unwrap();
        assert_eq!(f.runs, 3);
        assert_eq!(f.seed, 1);
        assert_eq!(
            f.dispersions[0].dist,
            Dist::Normal {
                mean: 9320.0,
                std: 100.0
            }
        );
        assert!(!f.dispersions[1].dist.numeric());
        assert_eq!(f.faults[0].duration, None);
    }

    #[test]
    fn unknown_keys_and_bad_parameters_are_refused_by_key() {
        let e = parse("base = \"b.toml\"\nrunz = 3\n").unwrap_err();
        assert!(e.starts_with("s.toml: ") && e.contains("runz"), "{e}");
        let e = parse(
            "base = \"b\"\n[[dispersions]]\nkey = \"vessel.mass\"\ndist = { kind = \"normal\", mean = 1, sd = 2 }\n",
        )
        .unwrap_err();
        assert!(e.contains("dispersions[0]") && e.contains("sd"), "{e}");
        let e = parse(
            "base = \"b\"\n[[dispersions]]\nkey = \"vessel.mass\"\ndist = { kind = \"uniform\", min = 2, max = 1 }\n",
        )
        .unwrap_err();
        assert_eq!(
            e,
            "s.toml: dispersions[0].dist (vessel.mass): min (2) must be below max (1)"
        );
        let e = parse(
            "base = \"b\"\n[[dispersions]]\nkey = \"vessel.mass\"\ndist = { kind = \"gamma\" }\n",
        )
        .unwrap_err();
        assert!(
            e.contains("dispersions[0].dist") && e.contains("gamma"),
            "{e}"
        );
        let e = parse(
            "base = \"b\"\n[[faults]]\nonset = { kind = \"uniform\", min = 1, max = 2 }\nfault = { start = 3.0 }\n",
        )
        .unwrap_err();
        assert!(e.contains("faults[0].fault.start"), "{e}");
        let e = parse(
            "base = \"b\"\n[[dispersions]]\nkey = \"a.b\"\ndist = { kind = \"normal\", mean = 1, std = 1 }\n\
             [[dispersions]]\nkey = \"a[b]\"\ndist = { kind = \"normal\", mean = 1, std = 1 }\n",
        )
        .unwrap_err();
        assert!(e.contains("dispersed already"), "{e}");
    }

    #[test]
    fn keys_are_written_as_plant_sim_writes_them() {
        assert_eq!(canonical_key("faults.0.start"), "faults[0].start");
        assert_eq!(canonical_key("faults[0].start"), "faults[0].start");
        assert_eq!(canonical_key("vessel.mass"), "vessel.mass");
        assert!(key_parts("vessel..mass").is_err());
        assert!(key_parts("").is_err());
    }
}
