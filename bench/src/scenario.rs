//! Scenario files as the bench reads them: plant-sim's parsing and validation, then what only
//! the bench knows, the names of its controller's events in `[expect]` (`controller_events`,
//! `board_events`), which must be [`ControllerEvent::NAMES`] (refused in plant-sim's words,
//! [`plant_sim::events::unknown_name`]).

use std::path::Path;

use plant_sim::{ConfigError, ScenarioFile};

use crate::controller::ControllerEvent;

/// Reads, parses and validates a scenario file for the bench.
pub fn load(path: &Path) -> Result<ScenarioFile, ConfigError> {
    checked(ScenarioFile::load(path)?, path)
}

/// Parses and validates scenario text for the bench; `origin` names it in errors.
pub fn parse(text: &str, origin: &Path) -> Result<ScenarioFile, ConfigError> {
    checked(ScenarioFile::parse(text, origin)?, origin)
}

fn checked(file: ScenarioFile, origin: &Path) -> Result<ScenarioFile, ConfigError> {
    if let Some(e) = &file.expect {
        for (key, names) in [
            ("expect.controller_events", &e.controller_events),
            ("expect.board_events", &e.board_events),
        ] {
            if let Some((i, reason)) =
                plant_sim::events::unknown_name(names, &ControllerEvent::NAMES)
            {
                return Err(ConfigError::Invalid {
                    file: origin.to_owned(),
                    key: format!("{key}[{i}]"),
                    reason,
                });
            }
        }
    }
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = "[scenario]\nname = \"t\"\nseabed_depth = 30.0\ntarget_depth = 5.0\n";

    #[test]
    fn the_controllers_event_names_are_checked_with_the_key_that_holds_them() {
        let ok = format!(
            "{BASE}\n[expect]\ncontroller_events = [\"hold_started\"]\nhil_only = true\n\
             board_events = [\"sensor_fallback\"]\n"
        );
        parse(&ok, Path::new("ok.toml")).unwrap();
        let bad = format!(
            "{BASE}\n[expect]\nhil_only = true\nboard_events = [\"sensor_fallback\", \"breakout\"]\n"
        );
        let err = parse(&bad, Path::new("bad.toml")).unwrap_err().to_string();
        assert_eq!(
            err,
            "bad.toml: expect.board_events[1]: unknown event \"breakout\" (one of: \
             breakout_detected, hold_started, redesign, design_failed, sensor_fallback, \
             target_changed)"
        );
        // plant-sim alone takes the file: the names are the bench's business.
        ScenarioFile::parse(&bad, Path::new("bad.toml")).unwrap();
    }
}
