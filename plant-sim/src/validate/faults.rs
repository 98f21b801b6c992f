//! Each `[[faults]]` entry checked and turned into a [`Fault`]: one target, a mode of that
//! target, only the mode's parameters, each in its range.

use protocols::time::SimTime;

use crate::config::FaultSpec;
use crate::faults::{
    ExternalForce, Fault, FaultError, FaultKind, FaultSchedule, LinkFault, SensorFault, ValveFault,
    Window, channels,
};
use crate::ids::Link;

impl FaultSchedule {
    /// Validates the `[[faults]]` entries of a scenario.
    pub fn from_specs(specs: &[FaultSpec]) -> Result<FaultSchedule, FaultError> {
        let faults = specs
            .iter()
            .enumerate()
            .map(|(i, s)| validate(i, s))
            .collect::<Result<_, _>>()?;
        Ok(FaultSchedule::from_faults(faults))
    }
}

/// Every sensor mode name, for error messages.
const SENSOR_MODES: &str =
    "off, stuck, garbage, wrong, slow, delayed, intermittent, noise, bias, drift";

/// Validates entry `i`.
fn validate(i: usize, s: &FaultSpec) -> Result<Fault, FaultError> {
    let key = |k: &str| format!("faults[{i}].{k}");
    let err = |k: &str, reason: String| FaultError {
        key: key(k),
        reason,
    };
    if !(s.start.is_finite() && s.start >= 0.0) {
        return Err(err(
            "start",
            format!("must be a time of at least 0 s (got {})", s.start),
        ));
    }
    if let Some(e) = s.end
        && !(e.is_finite() && e > s.start)
    {
        return Err(err(
            "end",
            format!("must be after start = {} s (got {e})", s.start),
        ));
    }
    let targets = [
        ("sensor", s.sensor.is_some()),
        ("link", s.link.is_some()),
        ("valve", s.valve.is_some()),
        ("force", s.force.is_some()),
    ];
    let named: Vec<&str> = targets.iter().filter(|t| t.1).map(|t| t.0).collect();
    match named.len() {
        0 => {
            return Err(err(
                "sensor",
                "the entry names no target: give exactly one of sensor, link, valve, force".into(),
            ));
        }
        1 => {}
        _ => {
            return Err(err(
                named[1],
                format!(
                    "only one target per entry (also given: {}); list another [[faults]] entry",
                    named[0]
                ),
            ));
        }
    }

    // Which parameters the mode takes; any other given is refused.
    let given: [(&str, bool); 13] = [
        ("channel", s.channel.is_some()),
        ("offset", s.offset.is_some()),
        ("scale", s.scale.is_some()),
        ("factor", s.factor.is_some()),
        ("delay", s.delay.is_some()),
        ("probability", s.probability.is_some()),
        ("period", s.period.is_some()),
        ("duty", s.duty.is_some()),
        ("std", s.std.is_some()),
        ("rate", s.rate.is_some()),
        ("ids", s.ids.is_some()),
        ("flow", s.flow.is_some()),
        ("heave", s.heave.is_some()),
    ];
    let given_pitch = s.pitch.is_some();
    let only = |allowed: &[&str]| -> Result<(), FaultError> {
        for (k, g) in given {
            if g && !allowed.contains(&k) {
                return Err(err(
                    k,
                    format!("not a parameter of mode `{}` of this target", s.mode),
                ));
            }
        }
        if given_pitch && !allowed.contains(&"pitch") {
            return Err(err(
                "pitch",
                format!("not a parameter of mode `{}` of this target", s.mode),
            ));
        }
        Ok(())
    };
    let need = |k: &str, v: Option<f64>| -> Result<f64, FaultError> {
        v.ok_or_else(|| err(k, format!("mode `{}` needs `{k}`", s.mode)))
    };
    let finite = |k: &str, v: f64| -> Result<f64, FaultError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(err(k, format!("must be a finite number (got {v})")))
        }
    };
    let positive = |k: &str, v: f64| -> Result<f64, FaultError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(err(k, format!("must be positive (got {v})")))
        }
    };
    let probability = |k: &str, v: f64| -> Result<f64, FaultError> {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(err(k, format!("must be a probability, 0 to 1 (got {v})")))
        }
    };
    let mode_err = |modes: &str| {
        err(
            "mode",
            format!("unknown mode `{}` for this target; one of: {modes}", s.mode),
        )
    };

    let kind = if let Some(device) = s.sensor {
        if let Some(c) = &s.channel
            && !channels(device).contains(&c.as_str())
        {
            return Err(err(
                "channel",
                format!(
                    "`{c}` is not a channel of {}; one of: {}",
                    device.name(),
                    channels(device).join(", ")
                ),
            ));
        }
        let with_channel = |mut a: Vec<&'static str>| {
            a.push("channel");
            a
        };
        let fault = match s.mode.as_str() {
            "off" => {
                only(&[])?;
                SensorFault::Off
            }
            "stuck" => {
                only(&[])?;
                SensorFault::Stuck
            }
            "slow" => {
                only(&["factor"])?;
                let factor = need("factor", s.factor)?;
                if !(factor.is_finite() && factor > 1.0) {
                    return Err(err(
                        "factor",
                        format!("must be greater than 1 (got {factor})"),
                    ));
                }
                SensorFault::Slow { factor }
            }
            "delayed" => {
                only(&["delay"])?;
                let delay = positive("delay", need("delay", s.delay)?)?;
                if delay > 60.0 {
                    return Err(err("delay", format!("must be at most 60 s (got {delay})")));
                }
                SensorFault::Delayed { delay }
            }
            "intermittent" => {
                only(&["probability", "period", "duty"])?;
                match (s.probability, s.period) {
                    (Some(p), None) => {
                        if s.duty.is_some() {
                            return Err(err(
                                "duty",
                                "goes with `period`, not `probability`".into(),
                            ));
                        }
                        SensorFault::Intermittent {
                            probability: probability("probability", p)?,
                            period: 0.0,
                            duty: 1.0,
                        }
                    }
                    (None, Some(period)) => {
                        let duty = probability("duty", s.duty.unwrap_or(0.5))?;
                        SensorFault::Intermittent {
                            probability: 0.0,
                            period: positive("period", period)?,
                            duty,
                        }
                    }
                    (Some(_), Some(_)) => {
                        return Err(err(
                            "period",
                            "give either `probability` or `period`, not both".into(),
                        ));
                    }
                    (None, None) => {
                        return Err(err(
                            "probability",
                            "mode `intermittent` needs `probability` or `period`".into(),
                        ));
                    }
                }
            }
            "garbage" => {
                only(&with_channel(vec!["probability"]))?;
                SensorFault::Garbage {
                    non_finite: probability("probability", s.probability.unwrap_or(0.2))?,
                }
            }
            "wrong" => {
                only(&with_channel(vec!["offset", "scale"]))?;
                if s.offset.is_none() && s.scale.is_none() {
                    return Err(err(
                        "offset",
                        "mode `wrong` needs `offset` or `scale` (or both)".into(),
                    ));
                }
                SensorFault::Wrong {
                    offset: finite("offset", s.offset.unwrap_or(0.0))?,
                    scale: finite("scale", s.scale.unwrap_or(1.0))?,
                }
            }
            "noise" => {
                only(&with_channel(vec!["std"]))?;
                SensorFault::Noise {
                    std: positive("std", need("std", s.std)?)?,
                }
            }
            "bias" => {
                only(&with_channel(vec!["offset"]))?;
                SensorFault::Bias {
                    offset: finite("offset", need("offset", s.offset)?)?,
                }
            }
            "drift" => {
                only(&with_channel(vec!["rate"]))?;
                SensorFault::Drift {
                    rate: finite("rate", need("rate", s.rate)?)?,
                }
            }
            _ => return Err(mode_err(SENSOR_MODES)),
        };
        FaultKind::Sensor {
            device,
            channel: s.channel.clone(),
            fault,
        }
    } else if let Some(link) = s.link {
        let fault = match (link, s.mode.as_str()) {
            (Link::Can, "frame_loss") => {
                only(&["probability", "ids"])?;
                let ids = s.ids.clone().unwrap_or_default();
                if let Some(bad) = ids.iter().find(|&&id| id > 0x1FFF_FFFF) {
                    return Err(err(
                        "ids",
                        format!("{bad:#x} is not a CAN id (29 bits at most)"),
                    ));
                }
                LinkFault::FrameLoss {
                    probability: probability("probability", need("probability", s.probability)?)?,
                    ids,
                }
            }
            (Link::Can, "bus_off") => {
                only(&[])?;
                LinkFault::BusOff
            }
            (Link::Can, "error_frames") => {
                only(&["rate"])?;
                LinkFault::ErrorFrames {
                    rate: positive("rate", need("rate", s.rate)?)?,
                }
            }
            (Link::Nmea | Link::Mavlink, "byte_loss") => {
                only(&["probability"])?;
                LinkFault::ByteLoss {
                    probability: probability("probability", need("probability", s.probability)?)?,
                }
            }
            (Link::Nmea | Link::Mavlink, "corruption") => {
                only(&["probability"])?;
                LinkFault::Corruption {
                    probability: probability("probability", need("probability", s.probability)?)?,
                }
            }
            (Link::Can, _) => return Err(mode_err("frame_loss, bus_off, error_frames")),
            _ => return Err(mode_err("byte_loss, corruption")),
        };
        FaultKind::Link { link, fault }
    } else if let Some(valve) = s.valve {
        let fault = match s.mode.as_str() {
            "stuck_open" => {
                only(&["flow"])?;
                ValveFault::StuckOpen {
                    flow: s
                        .flow
                        .map(|f| {
                            if f.is_finite() && f >= 0.0 {
                                Ok(f)
                            } else {
                                Err(err("flow", format!("must not be negative (got {f})")))
                            }
                        })
                        .transpose()?,
                }
            }
            "stuck_shut" => {
                only(&[])?;
                ValveFault::StuckShut
            }
            _ => return Err(mode_err("stuck_open, stuck_shut")),
        };
        FaultKind::Valve { valve, fault }
    } else {
        match s.mode.as_str() {
            "external" => {
                only(&["heave", "pitch"])?;
                if s.heave.is_none() && s.pitch.is_none() {
                    return Err(err(
                        "heave",
                        "mode `external` needs `heave` or `pitch` (or both)".into(),
                    ));
                }
                FaultKind::Force(ExternalForce {
                    heave: finite("heave", s.heave.unwrap_or(0.0))?,
                    pitch: finite("pitch", s.pitch.unwrap_or(0.0))?,
                })
            }
            _ => return Err(mode_err("external")),
        }
    };
    Ok(Fault {
        index: i,
        window: Window {
            start: SimTime::from_secs_f64(s.start),
            end: s.end.map(SimTime::from_secs_f64),
        },
        kind,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::{SensorDevice, Valve};
    use serde::Deserialize;

    fn parse(text: &str) -> Result<FaultSchedule, FaultError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Doc {
            faults: Vec<FaultSpec>,
        }
        let d: Doc = toml::from_str(text).map_err(|e| FaultError {
            key: "(document)".into(),
            reason: e.to_string(),
        })?;
        FaultSchedule::from_specs(&d.faults)
    }

    #[test]
    fn every_target_parses_and_answers_queries() {
        let s = parse(
            r#"
            [[faults]]
            start = 10.0
            end = 20.0
            sensor = "attitude"
            channel = "pitch"
            mode = "bias"
            offset = 2.0
            [[faults]]
            start = 5.0
            link = "can"
            mode = "frame_loss"
            probability = 0.5
            ids = [0x100]
            [[faults]]
            start = 1.0
            end = 2.0
            valve = "fill"
            mode = "stuck_open"
            [[faults]]
            start = 1.5
            end = 3.0
            force = "vessel"
            mode = "external"
            heave = -1000.0
            [[faults]]
            start = 1.0
            force = "vessel"
            mode = "external"
            pitch = 50.0
            "#,
        )
        .unwrap();
        assert_eq!(s.faults().len(), 5);
        let t = SimTime::from_secs_f64;
        assert_eq!(s.active(t(1.7)).count(), 3);
        assert_eq!(
            s.valve_fault(Valve::Fill, t(1.0)),
            Some(ValveFault::StuckOpen { flow: None })
        );
        assert_eq!(s.valve_fault(Valve::Fill, t(2.0)), None);
        assert_eq!(s.valve_fault(Valve::Dump, t(1.5)), None);
        assert_eq!(
            s.external_force(t(2.0)),
            ExternalForce {
                heave: -1000.0,
                pitch: 50.0
            }
        );
        assert_eq!(s.external_force(t(3.0)).heave, 0.0);
        let l = s.link_faults(Link::Can);
        assert_eq!(l.len(), 1);
        assert_eq!(l[0].index, 1);
        assert!(l[0].window.contains(t(1e6)));
        assert!(!l[0].window.contains(t(4.9)));
        assert!(s.link_faults(Link::Nmea).is_empty());
        assert_eq!(s.active_link_faults(Link::Can, t(6.0)).count(), 1);
        let (f, ch, m) = s.sensor_faults(SensorDevice::Attitude).next().unwrap();
        assert_eq!(
            (f.index, ch, m),
            (0, Some("pitch"), SensorFault::Bias { offset: 2.0 })
        );
        assert_eq!(s.next_change_after(t(0.0)), Some(t(1.0)));
        assert_eq!(s.next_change_after(t(1.0)), Some(t(1.5)));
        assert_eq!(s.next_change_after(t(3.0)), None);
        assert_eq!(
            s.faults()[0].to_string(),
            "faults[0] 10.000 s .. 20.000 s: sensor attitude.pitch bias offset=2"
        );
    }

    #[test]
    fn refusals_name_the_key() {
        let cases = [
            (
                "start = -1.0\nsensor = \"attitude\"\nmode = \"off\"",
                "faults[0].start",
            ),
            (
                "start = 5.0\nend = 5.0\nsensor = \"attitude\"\nmode = \"off\"",
                "faults[0].end",
            ),
            ("start = 1.0\nmode = \"off\"", "faults[0].sensor"),
            (
                "start = 1.0\nsensor = \"attitude\"\nvalve = \"fill\"\nmode = \"off\"",
                "faults[0].valve",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"melted\"",
                "faults[0].mode",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"drift\"",
                "faults[0].rate",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"off\"\nrate = 1.0",
                "faults[0].rate",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"slow\"\nfactor = 0.5",
                "faults[0].factor",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"bias\"\noffset = 1.0\nchannel = \"celsius\"",
                "faults[0].channel",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"stuck\"\nchannel = \"pitch\"",
                "faults[0].channel",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"intermittent\"",
                "faults[0].probability",
            ),
            (
                "start = 1.0\nsensor = \"attitude\"\nmode = \"intermittent\"\nprobability = 1.5",
                "faults[0].probability",
            ),
            (
                "start = 1.0\nlink = \"nmea\"\nmode = \"bus_off\"",
                "faults[0].mode",
            ),
            (
                "start = 1.0\nlink = \"can\"\nmode = \"frame_loss\"",
                "faults[0].probability",
            ),
            (
                "start = 1.0\nvalve = \"dump\"\nmode = \"stuck_open\"\nflow = -1.0",
                "faults[0].flow",
            ),
            (
                "start = 1.0\nforce = \"vessel\"\nmode = \"external\"",
                "faults[0].heave",
            ),
            (
                "start = 1.0\nforce = \"vessel\"\nmode = \"external\"\nheave = 1.0\nstd = 1.0",
                "faults[0].std",
            ),
        ];
        for (body, key) in cases {
            let e = parse(&format!("[[faults]]\n{body}\n")).unwrap_err();
            assert_eq!(e.key, key, "{body}: {e}");
            assert!(!e.reason.is_empty());
        }
    }
}
