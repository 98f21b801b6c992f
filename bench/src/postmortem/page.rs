//! The post-mortem's terminal summary and its HTML page: figures 4 to 8 from the measured
//! signals (with the re-simulation overlaid and the events marked) and the link quality, drawn
//! by [`crate::report::render`]; the summary, verdict, timeline, anomalies, links and
//! re-simulation, identification and controller replay tables.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::identify::{Fitted, Identification};
use super::obs::{Event, Signal};
use super::replay::ControllerReplay;
use super::{PmError, PostMortem};
use crate::report::render::{self, Figure, Marker, Series, Table};
use protocols::valve::ValveCommand;

/// At most this many events are marked on a figure (the timeline table has them all).
pub const MAX_MARKERS: usize = 14;

/// Whether an event is worth a mark on the figures.
fn marked(e: &Event) -> bool {
    matches!(
        e.kind.as_str(),
        "phase"
            | "breakout_detected"
            | "sensor_fallback"
            | "hold_started"
            | "fault_begins"
            | "fault_ends"
            | "link_loss"
            | "gateway_restart"
            | "mode"
            | "armed"
            | "disarmed"
            | "command"
    )
}

fn markers(pm: &PostMortem) -> Vec<Marker> {
    let mut out: Vec<Marker> = Vec::new();
    if let Some((t, _)) = &pm.analysis.breakout.reported {
        out.push(Marker::new(*t, "breakout (board)"));
    }
    if let Some(t) = pm.analysis.breakout.detected() {
        out.push(Marker::new(t, "breakout (detected)"));
    }
    let mut last_kind_t: Vec<(String, f64)> = Vec::new();
    for e in pm.obs.events.iter().filter(|e| marked(e)) {
        if out.len() >= MAX_MARKERS {
            break;
        }
        // One mark per kind and source within a second.
        let key = format!("{}{}", e.kind, e.source);
        if last_kind_t
            .iter()
            .any(|(k, t)| *k == key && (e.t - t).abs() < 1.0)
        {
            continue;
        }
        last_kind_t.push((key, e.t));
        let label: String = e.text.chars().take(28).collect();
        out.push(Marker::new(e.t, label));
    }
    out
}

fn series(label: &str, s: &Signal) -> Series {
    Series::new(label, s.t.clone(), s.y.clone())
}

fn named(s: &Signal, what: &str) -> String {
    if s.source.is_empty() {
        what.to_string()
    } else {
        format!("{what}: {}", s.source)
    }
}

/// The figures of the page.
pub fn figures(pm: &PostMortem) -> Vec<Figure> {
    let o = &pm.obs;
    let marks = markers(pm);
    let re = pm.resim.as_ref();
    let mut depth = vec![series(&named(&o.depth, "measured"), &o.depth)];
    if !o.depth_board.is_empty() {
        depth.push(series(&named(&o.depth_board, "second"), &o.depth_board));
    }
    if let Some(r) = re {
        depth.push(series("predicted (re-simulation)", &r.depth));
    }
    let mut ascent = vec![series(
        &named(&pm.analysis.ascent, "measured"),
        &pm.analysis.ascent,
    )];
    if !o.ascent_board.is_empty() {
        ascent.push(series(&named(&o.ascent_board, "board"), &o.ascent_board));
    }
    if let Some(r) = re {
        ascent.push(series("predicted (re-simulation)", &r.ascent));
    }
    let mut pitch = vec![series(&named(&o.pitch_deg, "measured"), &o.pitch_deg)];
    let mut rate = vec![series(
        &named(&o.pitch_rate_deg, "measured"),
        &o.pitch_rate_deg,
    )];
    if let Some(r) = re {
        pitch.push(series("predicted (re-simulation)", &r.pitch_deg));
        rate.push(series("predicted (re-simulation)", &r.pitch_rate_deg));
    }
    let mut flow = Vec::new();
    if !o.commands.is_empty() {
        flow.push(steps(
            &format!("commanded: {}", o.command_source),
            &o.commands,
            o.span.map(|s| s.1),
        ));
    }
    if let Some(c) = &pm.controller {
        flow.push(steps(
            "replayed: today's controller on the recorded readings",
            &c.commands,
            o.span.map(|s| s.1),
        ));
    }
    if !o.fill_flow.is_empty() {
        let y: Vec<f64> = o
            .fill_flow
            .t
            .iter()
            .zip(&o.fill_flow.y)
            .map(|(t, f)| f - o.dump_flow.at(*t).unwrap_or(0.0))
            .collect();
        flow.push(Series::new(
            "measured: gas line fill - dump",
            o.fill_flow.t.clone(),
            y,
        ));
    }
    let mut links = Vec::new();
    for (name, l) in &o.links {
        let t: Vec<f64> = l.bins.iter().map(|b| b.0).collect();
        links.push(Series::new(
            format!("{name}: frames/s"),
            t.clone(),
            l.bins
                .iter()
                .map(|b| b.1 as f64 / super::obs::QUALITY_BIN)
                .collect(),
        ));
        links.push(Series::new(
            format!(
                "{name}: lost + bad frames per {} s",
                super::obs::QUALITY_BIN
            ),
            t,
            l.bins.iter().map(|b| (b.2 + b.3) as f64).collect(),
        ));
    }
    let mut figures = crate::report::paper_figures(crate::report::PaperSeries {
        depth,
        target_depth: pm.analysis.target.as_ref().map(|(d, _)| *d),
        ascent,
        pitch,
        pitch_rate: rate,
        net_flow: flow,
    });
    for f in &mut figures {
        f.markers = marks.clone();
    }
    figures.push(Figure {
        id: "link-quality".into(),
        title: "Link quality: MAVLink frames per second and frames lost or bad".into(),
        x_label: "time (s)".into(),
        y_label: "frames".into(),
        invert_y: false,
        series: links,
        limits: vec![],
        markers: marks,
    });
    figures
}

/// Valve commands as a step line of their net flow, held to `end`.
fn steps(label: &str, commands: &[(f64, ValveCommand)], end: Option<f64>) -> Series {
    let (mut t, mut y) = (Vec::new(), Vec::new());
    for (i, (ct, c)) in commands.iter().enumerate() {
        if i > 0 {
            t.push(*ct);
            y.push(y[y.len() - 1]);
        }
        t.push(*ct);
        y.push(c.net());
    }
    if let (Some(end), Some(&last)) = (end, y.last()) {
        t.push(end);
        y.push(last);
    }
    Series::new(label, t, y)
}

fn opt(t: Option<f64>) -> String {
    t.map_or("-".into(), |t| format!("{t:.2}"))
}

/// The breakout rows: reported, detected two ways, each with its difference from the report.
fn breakout_rows(pm: &PostMortem) -> Vec<Vec<String>> {
    let b = &pm.analysis.breakout;
    let rep = b.reported.as_ref().map(|r| r.0);
    let diff = |t: Option<f64>| match (t, rep) {
        (Some(t), Some(r)) => format!("{:+.2}", t - r),
        _ => "-".into(),
    };
    let mut rows = vec![
        vec![
            "reported by the board".into(),
            opt(rep),
            "0".into(),
            b.reported
                .as_ref()
                .map_or("no report in the log".into(), |r| r.1.clone()),
        ],
        vec![
            "detected from the depth".into(),
            opt(b.by_depth),
            diff(b.by_depth),
            format!(
                "rise off the resting depth {} m ({})",
                opt(b.rest_depth),
                pm.obs.depth.source
            ),
        ],
        vec![
            "detected from the heave acceleration".into(),
            opt(b.by_accel),
            diff(b.by_accel),
            format!(
                "3 samples beyond {} m/s2 upward ({})",
                super::analysis::BREAKOUT_ACCEL,
                if pm.obs.heave_accel.is_empty() {
                    "none in the log"
                } else {
                    pm.obs.heave_accel.source.as_str()
                }
            ),
        ],
    ];
    if let Some(r) = &pm.resim {
        rows.push(vec![
            "re-simulated plant".into(),
            opt(r.breakout),
            diff(r.breakout),
            "the plant's own release under the recorded commands".into(),
        ]);
    }
    rows
}

/// The tables of the page.
pub fn tables(pm: &PostMortem) -> Vec<Table> {
    let a = &pm.analysis;
    let mut out = vec![Table {
        caption: "Summary".into(),
        headers: vec!["figure".into(), "value".into()],
        rows: a
            .summary
            .iter()
            .map(|(k, v)| vec![k.clone(), v.clone()])
            .collect(),
        notes: vec![format!("Inputs: {}.", pm.obs.inputs.join(", "))],
    }];
    out.push(Table {
        caption: "Verdict (MODEL.md section 7) from the measured signals".into(),
        headers: vec![
            "criterion".into(),
            "measured".into(),
            "holds".into(),
            "signal used".into(),
        ],
        rows: a
            .criteria
            .iter()
            .map(|c| {
                vec![
                    c.name.clone(),
                    c.value.clone(),
                    match c.holds {
                        Some(true) => "yes".into(),
                        Some(false) => "NO".into(),
                        None => "cannot say".into(),
                    },
                    c.signal.clone(),
                ]
            })
            .collect(),
        notes: a.failures.clone(),
    });
    out.push(Table {
        caption: "Breakout: reported and detected".into(),
        headers: vec![
            "how".into(),
            "time (s)".into(),
            "minus the report (s)".into(),
            "evidence".into(),
        ],
        rows: breakout_rows(pm),
        notes: vec![],
    });
    out.push(Table {
        caption: "Timeline".into(),
        headers: vec!["time (s)".into(), "source".into(), "event".into()],
        rows: pm
            .obs
            .events
            .iter()
            .map(|e| vec![format!("{:.3}", e.t), e.source.clone(), e.text.clone()])
            .collect(),
        notes: vec![format!(
            "Times on {}.",
            pm.obs.clock.map_or("-", |c| c.describe())
        )],
    });
    out.push(Table {
        caption: "Anomalies".into(),
        headers: vec![
            "from (s)".into(),
            "to (s)".into(),
            "what".into(),
            "evidence".into(),
        ],
        rows: a
            .anomalies
            .iter()
            .map(|x| {
                vec![
                    format!("{:.2}", x.t0),
                    format!("{:.2}", x.t1),
                    x.kind.clone(),
                    x.evidence.clone(),
                ]
            })
            .collect(),
        notes: if a.anomalies.is_empty() {
            vec!["None found.".into()]
        } else {
            vec![]
        },
    });
    let mut link_rows: Vec<Vec<String>> = pm
        .obs
        .links
        .iter()
        .map(|(n, l)| {
            vec![
                format!("MAVLink {n}"),
                l.frames.to_string(),
                l.seq_lost.to_string(),
                l.crc_errors.to_string(),
                l.heartbeat_gaps
                    .iter()
                    .map(|(t, d)| format!("{t:.1} s for {d:.1} s"))
                    .collect::<Vec<_>>()
                    .join("; "),
            ]
        })
        .collect();
    link_rows.extend(pm.obs.can.iter().map(|((bus, id), c)| {
        let gaps = c.gaps.len();
        vec![
            format!("CAN {bus} 0x{id:03X} {}", c.name),
            c.frames.to_string(),
            c.seq_lost.to_string(),
            "-".into(),
            if gaps == 0 {
                String::new()
            } else {
                let first: Vec<String> = c
                    .gaps
                    .iter()
                    .take(3)
                    .map(|(t, d)| format!("{t:.2} s for {d:.2} s"))
                    .collect();
                format!(
                    "{gaps} silences: {}{}",
                    first.join("; "),
                    if gaps > 3 { "; ..." } else { "" }
                )
            },
        ]
    }));
    out.push(Table {
        caption: "Links".into(),
        headers: vec![
            "link".into(),
            "frames".into(),
            "lost by sequence".into(),
            "bad frames".into(),
            "losses".into(),
        ],
        rows: link_rows,
        notes: vec![format!(
            "A MAVLink link is lost when a source's heartbeat is missing for more than {} s; a CAN id is silent when it misses 10 of its periods (and at least 0.1 s).",
            super::obs::HEARTBEAT_GAP
        )],
    });
    if let Some(r) = &pm.resim {
        out.push(Table {
            caption: "Re-simulation: the model against the log".into(),
            headers: vec![
                "signal".into(),
                "RMS error".into(),
                "max error".into(),
                "samples".into(),
            ],
            rows: r
                .errors
                .iter()
                .map(|e| {
                    vec![
                        e.name.clone(),
                        format!("{:.4}", e.rms),
                        format!("{:.4} at {:.1} s", e.max.0, e.max.1),
                        e.samples.to_string(),
                    ]
                })
                .collect(),
            notes: r.setup.iter().chain(&pm.scenario_note).cloned().collect(),
        });
    }
    if let Some(id) = &pm.identification {
        out.push(identification_table(id));
    }
    if let Some(c) = &pm.controller {
        out.push(replay_table(c));
    }
    out.push(Table {
        caption: "What this log cannot support".into(),
        headers: vec!["analysis left out".into()],
        rows: pm.analysis.cannot.iter().map(|c| vec![c.clone()]).collect(),
        notes: if pm.analysis.cannot.is_empty() {
            vec!["Nothing: every analysis ran.".into()]
        } else {
            vec![]
        },
    });
    out
}

/// One identified parameter's value in words: the value and its standard uncertainty, or
/// that the log does not determine it.
pub fn fitted_value(f: &Fitted) -> String {
    if f.observable {
        format!("{:.6} ± {:.2e}", f.value, f.sigma)
    } else if f.sigma.is_finite() {
        format!(
            "not observable from this log (± {:.2e}; prior kept)",
            f.sigma
        )
    } else {
        "not observable from this log (unconstrained; prior kept)".into()
    }
}

fn identification_table(id: &Identification) -> Table {
    let mut rows: Vec<Vec<String>> = id
        .params
        .iter()
        .map(|f| {
            vec![
                format!("{} ({})", f.param.describe(), f.param.key()),
                format!("{:.6}", f.prior),
                fitted_value(f),
            ]
        })
        .collect();
    for s in &id.signals {
        rows.push(vec![
            format!("RMS residual, {}", s.name),
            format!("{:.5}", s.rms_before),
            format!(
                "{:.5} ({} samples, {} left out in anomalies; noise {:.5})",
                s.rms_after, s.samples, s.excluded, s.noise
            ),
        ]);
    }
    let mut notes = vec![format!(
        "Least squares on the re-simulation of the lift ({:.1} s to {:.1} s: the log to {} s after the depth reached the target) in {} segments (restarted from the measured motion every {} s after the first {} s past the breakout), {} iterations, {} re-simulations. Uncertainties are standard (1 sigma), from the readings' noise carried through the fit and through the measured motion of the {} anchors ({} of them fitted over less than {} s, the motion being no quadratic over that long).",
        id.compared.0,
        id.compared.1,
        super::identify::AFTER_ARRIVAL,
        id.segments,
        super::identify::SEGMENT,
        super::identify::FIRST_SEGMENT,
        id.iterations,
        id.evaluations,
        id.anchors,
        id.narrowed,
        2.0 * super::identify::ANCHOR_HALF_WINDOW
    )];
    for (a, b, c) in &id.correlated {
        notes.push(format!(
            "{} and {} are correlated ({c:+.3}): the log tells their combination better than each.",
            a.describe(),
            b.describe()
        ));
    }
    Table {
        caption: "Identification: the plant's parameters fitted to the log".into(),
        headers: vec!["parameter".into(), "prior".into(), "fitted".into()],
        rows,
        notes,
    }
}

fn replay_table(c: &ControllerReplay) -> Table {
    let mut rows = vec![
        vec!["verdict".into(), c.verdict()],
        vec![
            "fed".into(),
            format!(
                "{} CAN frames, {} surface commands ({:?} timing)",
                c.fed.0, c.fed.1, c.timing
            ),
        ],
        vec![
            "compared with".into(),
            format!(
                "{} ({} frames); the replayed board sent {}",
                c.recorded_source, c.recorded_frames, c.replayed_frames
            ),
        ],
    ];
    for (name, d) in [("fill", &c.fill), ("dump", &c.dump)] {
        rows.push(vec![
            format!("{name} valve, replayed - recorded"),
            format!(
                "RMS {:.5} Nm3/s, max {:.5} at {:.2} s",
                d.rms, d.max.0, d.max.1
            ),
        ]);
    }
    for (e, recorded) in &c.events {
        rows.push(vec![
            format!("event at {:.3} s", e.t),
            format!(
                "{} (recorded: {})",
                e.text,
                recorded.map_or("none of this kind".into(), |r| format!(
                    "{r:.3} s, {:+.3} s",
                    e.t - r
                ))
            ),
        ]);
    }
    let mut notes = c.notes.clone();
    notes.push(format!(
        "Today's board and controller (the scenario's) fed what the recorded board heard, open loop: its commands do not move the recording. The commands diverge where a valve differs by more than {} % of its capacity.",
        super::replay::DIVERGENCE * 100.0
    ));
    Table {
        caption: "Controller replay: would today's controller have commanded the same?".into(),
        headers: vec!["".into(), "".into()],
        rows,
        notes,
    }
}

/// Writes the identification's field case as `fitted.toml` into `dir` (for `bench sim`), when
/// there is one; returns its path.
pub fn write_fitted(pm: &PostMortem, dir: &Path) -> Result<Option<PathBuf>, PmError> {
    let Some(id) = &pm.identification else {
        return Ok(None);
    };
    let body = toml::to_string(&id.scenario).map_err(|e| PmError::Output(e.to_string()))?;
    let mut text = format!(
        "# The field case of {}, with the parameters the post-mortem fitted to it:\n",
        pm.obs.inputs.join(", ")
    );
    for f in &id.params {
        let _ = writeln!(text, "#   {} = {}", f.param.key(), fitted_value(f));
    }
    text.push_str("# Run it with `bench sim fitted.toml`.\n\n");
    text.push_str(&body);
    let path = dir.join("fitted.toml");
    std::fs::write(&path, text).map_err(|e| PmError::io(&path, e))?;
    Ok(Some(path))
}

/// The terminal summary.
pub fn text(pm: &PostMortem) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "post-mortem of {}", pm.obs.inputs.join(", "));
    for d in &pm.obs.damage {
        let _ = writeln!(s, "DAMAGE: {d}");
    }
    for (k, v) in &pm.analysis.summary {
        let _ = writeln!(s, "  {k:40} {v}");
    }
    for c in &pm.analysis.criteria {
        let holds = match c.holds {
            Some(true) => "ok  ",
            Some(false) => "FAIL",
            None => "n/a ",
        };
        let _ = writeln!(s, "  [{holds}] {}: {} ({})", c.name, c.value, c.signal);
    }
    for r in breakout_rows(pm) {
        let _ = writeln!(s, "  breakout {}: {} s (report {} s)", r[0], r[1], r[2]);
    }
    let _ = writeln!(s, "timeline ({} events):", pm.obs.events.len());
    for e in pm.obs.events.iter().take(40) {
        let _ = writeln!(s, "  {:>10.3} s  {:<34} {}", e.t, e.source, e.text);
    }
    if pm.obs.events.len() > 40 {
        let _ = writeln!(s, "  ... {} more on the page", pm.obs.events.len() - 40);
    }
    for x in &pm.analysis.anomalies {
        let _ = writeln!(
            s,
            "ANOMALY {:.2}-{:.2} s {}: {}",
            x.t0, x.t1, x.kind, x.evidence
        );
    }
    if let Some(r) = &pm.resim {
        for e in &r.errors {
            let _ = writeln!(
                s,
                "re-simulation {}: RMS {:.4}, max {:.4} at {:.1} s ({} samples)",
                e.name, e.rms, e.max.0, e.max.1, e.samples
            );
        }
    }
    if let Some(id) = &pm.identification {
        for f in &id.params {
            let _ = writeln!(
                s,
                "identified {}: {} (prior {})",
                f.param.key(),
                fitted_value(f),
                f.prior
            );
        }
    }
    if let Some(c) = &pm.controller {
        let _ = writeln!(s, "controller replay: {}", c.verdict());
    }
    for c in &pm.analysis.cannot {
        let _ = writeln!(s, "not supported: {c}");
    }
    s
}

/// Writes the SVG figures and `postmortem.html` into `dir`; returns the page's path.
pub fn write(pm: &PostMortem, dir: &Path) -> Result<PathBuf, PmError> {
    std::fs::create_dir_all(dir).map_err(|e| PmError::io(dir, e))?;
    let mut rendered = Vec::new();
    for f in figures(pm) {
        let svg = render::render_svg(&f).map_err(|e| PmError::Output(e.to_string()))?;
        let path = dir.join(format!("{}.svg", f.id));
        std::fs::write(&path, &svg).map_err(|e| PmError::io(&path, e))?;
        rendered.push((f, svg));
    }
    let mut intro = vec![
        format!("Post-mortem of {}.", pm.obs.inputs.join(", ")),
        format!(
            "{} messages read; times on {}. Figures 4 to 8 are drawn from the measured signals (and the re-simulation where the log has valve commands), with events marked.",
            pm.obs.messages,
            pm.obs.clock.map_or("-", |c| c.describe())
        ),
    ];
    for d in &pm.obs.damage {
        intro.push(format!("DAMAGE: {d}. Everything before it is analysed."));
    }
    let page = render::render_html("Salvage post-mortem", &intro, &rendered, &tables(pm));
    let path = dir.join("postmortem.html");
    std::fs::write(&path, page).map_err(|e| PmError::io(&path, e))?;
    Ok(path)
}
