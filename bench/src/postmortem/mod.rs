//! `bench postmortem`: what happened in a field log, and what the model says of it.
//!
//! * [`read`]: any log (a gateway MCAP recording, a bench recording, a `.tlog` with an optional
//!   candump log) streamed into [`obs::Observations`]: typed, time-ordered signals, events and
//!   link statistics, each with its source.
//! * [`analysis`]: the summary, breakout reported and detected, the MODEL.md section 7 verdict
//!   from the measured signals (through [`crate::judge::section7_failures`], the judge's own
//!   criteria), anomalies, and what the log cannot support.
//! * [`resim`]: plant-sim's plant driven by the recorded valve commands, against the log.
//! * [`identify`]: drag, displacement, pitch damping and the release fitted to the log by least
//!   squares on the re-simulation, with their uncertainties; the suction factor derived.
//! * [`replay`]: the controller replay: today's board and controller fed what the recorded
//!   board heard, its commands against the recorded ones.
//! * [`page`]: the terminal summary and the HTML page (figures drawn by
//!   [`crate::report::render`]).
//!
//! The log alone is used: a bench recording's ground truth (`/plant/truth`, `/plant/events`) is
//! never read.

pub mod analysis;
pub mod identify;
pub mod obs;
pub mod page;
pub mod read;
pub mod replay;
pub mod resim;

use std::path::{Path, PathBuf};

use plant_sim::ScenarioFile;

/// A post-mortem that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PmError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The input is not something the post-mortem reads.
    #[error("{0}")]
    BadInput(String),
    /// An MCAP recording that could not be opened.
    #[error(transparent)]
    Log(#[from] logbook::LogError),
    /// The output could not be made.
    #[error("{0}")]
    Output(String),
}

impl PmError {
    pub(crate) fn io(path: &Path, source: std::io::Error) -> PmError {
        PmError::Io {
            path: path.to_owned(),
            source,
        }
    }
}

/// A finished post-mortem.
#[derive(Debug, Clone)]
pub struct PostMortem {
    /// What the log said.
    pub obs: obs::Observations,
    /// What it means.
    pub analysis: analysis::Analysis,
    /// The model against the log, when the log has valve commands.
    pub resim: Option<resim::Resim>,
    /// Which scenario's parameters were used, in words.
    pub scenario_note: Vec<String>,
    /// The parameters used (the prior of an identification).
    pub scenario: ScenarioFile,
    /// The identification, when asked for and the log allows it.
    pub identification: Option<identify::Identification>,
    /// The controller replay, when the log has the board's CAN readings and its commands.
    pub controller: Option<replay::ControllerReplay>,
}

impl PostMortem {
    /// Fits the plant's uncertain parameters to the log ([`identify::identify`]), from the
    /// parameters the analysis used. Says in [`PostMortem::scenario_note`] why not when the log
    /// cannot be re-simulated.
    pub fn identify(&mut self) {
        self.identification = identify::identify(&self.obs, &self.analysis, &self.scenario);
        if self.identification.is_none() {
            self.scenario_note.push(
                "Identification: not possible (the log has no valve commands or too few depth readings to re-simulate it).".into(),
            );
        }
    }
}

/// Where the parameters come from: `--scenario`, else a bench recording's own scenario, else
/// MODEL.md's defaults.
pub fn choose_scenario(
    given: Option<&ScenarioFile>,
    recorded_toml: Option<&str>,
) -> (ScenarioFile, String, bool) {
    if let Some(f) = given {
        return (
            f.clone(),
            format!("parameters of the scenario given ({})", f.scenario.name),
            true,
        );
    }
    if let Some(text) = recorded_toml
        && let Ok(f) = crate::scenario::parse(text, Path::new("recorded scenario"))
    {
        return (
            f,
            "parameters of the scenario the bench recording carries".into(),
            true,
        );
    }
    (
        ScenarioFile::default(),
        "MODEL.md's default parameters (no --scenario given)".into(),
        false,
    )
}

/// Reads the logs and analyses them. `scenario` gives the parameters (else the recording's own,
/// else the defaults).
pub fn analyse(paths: &[PathBuf], scenario: Option<&ScenarioFile>) -> Result<PostMortem, PmError> {
    // The units of the readings come from the given scenario (or the defaults) before reading;
    // a bench recording's own scenario is taken once read.
    let units_file = scenario.cloned().unwrap_or_default();
    let obs = read::read(paths, read::Units::of(&units_file))?;
    let (file, note, has_target) = choose_scenario(scenario, obs.scenario_toml.as_deref());
    let target = has_target.then(|| {
        (
            file.scenario.target_depth,
            format!("the scenario's target_depth ({})", file.scenario.name),
        )
    });
    let analysis = analysis::analyse(
        &obs,
        target,
        file.vessel.gas.fill_max,
        file.vessel.gas.dump_max,
        file.environment.breach_depth,
    );
    let resim = resim::resimulate(&obs, &file, analysis.breakout.rest_depth, &analysis.ascent);
    let controller = replay::replay(&obs, &file);
    let mut analysis = analysis;
    if controller.is_none() {
        analysis.cannot.push(
            "controller replay: the log has no CAN sensor readings (what the board heard) with the commands it answered".into(),
        );
    }
    Ok(PostMortem {
        obs,
        analysis,
        resim,
        scenario_note: vec![format!("Re-simulated with {note}.")],
        scenario: file,
        identification: None,
        controller,
    })
}
