//! The run report: the paper's figures 4 to 8 (depth, ascent speed, pitch, pitch rate and gas
//! flow against time) with several runs overlaid, and the summary tables with the paper's figures
//! beside ours. Everything is built from what a run logged, so `bench report` on old MCAP files
//! gives the same page as the run that wrote them.

pub mod render;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use logbook::{LogError, LogFile};
use plant_sim::Truth;

use crate::judge::{self, Summary};
use crate::record::topics;
use render::{Figure, Limit, Series, Table};

/// A report that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The log could not be read.
    #[error(transparent)]
    Log(#[from] LogError),
    /// The log is readable but lacks what the report needs.
    #[error("{path}: {reason}")]
    Incomplete {
        /// The log.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// A figure could not be drawn.
    #[error(transparent)]
    Render(#[from] render::RenderError),
    /// The output could not be written.
    #[error("{path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// One run's curves and verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct RunTrace {
    /// Run name (the scenario's).
    pub name: String,
    /// Time, s.
    pub t: Vec<f64>,
    /// Depth, m.
    pub depth: Vec<f64>,
    /// Ascent speed, m/s.
    pub ascent: Vec<f64>,
    /// Pitch, deg.
    pub pitch_deg: Vec<f64>,
    /// Pitch rate, deg/s.
    pub pitch_rate_deg: Vec<f64>,
    /// Net valve flow (fill minus dump), Nm3/s.
    pub net_flow: Vec<f64>,
    /// The judge's verdict, when the log has it.
    pub summary: Option<Summary>,
}

impl RunTrace {
    /// From the ground-truth samples of a run.
    pub fn from_truth(name: &str, truth: &[Truth], summary: Option<Summary>) -> RunTrace {
        let col = |f: fn(&Truth) -> f64| truth.iter().map(f).collect::<Vec<_>>();
        RunTrace {
            name: name.into(),
            t: col(|s| s.time.as_secs_f64()),
            depth: col(|s| s.depth),
            ascent: col(|s| s.ascent_speed),
            pitch_deg: col(|s| s.pitch.to_degrees()),
            pitch_rate_deg: col(|s| s.pitch_rate.to_degrees()),
            net_flow: col(|s| s.fill_flow - s.dump_flow),
            summary,
        }
    }

    /// From a run's MCAP log.
    pub fn from_log(path: &Path) -> Result<RunTrace, ReportError> {
        let log = LogFile::open(path)?;
        let truth: Vec<Truth> = log
            .decode::<Truth>(topics::TRUTH)?
            .into_iter()
            .map(|(_, t)| t)
            .collect();
        if truth.is_empty() {
            return Err(ReportError::Incomplete {
                path: path.into(),
                reason: format!("no messages on {}: not a bench run log", topics::TRUTH),
            });
        }
        let meta = log.metadata()?;
        let summary = meta
            .get(topics::META_SUMMARY)
            .and_then(|m| m.get("json"))
            .and_then(|j| serde_json::from_str::<Summary>(j).ok());
        let name = meta
            .get(topics::META_SCENARIO)
            .and_then(|m| m.get("name").cloned())
            .or_else(|| path.file_stem().map(|s| s.to_string_lossy().into_owned()))
            .unwrap_or_default();
        Ok(RunTrace::from_truth(&name, &truth, summary))
    }
}

/// What figures 4 to 8 plot, however it was obtained: the runs' ground truth (`bench report`)
/// or a log's measured and predicted signals (the post-mortem).
pub struct PaperSeries {
    /// Figure 4, m.
    pub depth: Vec<Series>,
    /// The commanded depth drawn on figure 4, m.
    pub target_depth: Option<f64>,
    /// Figure 5, m/s.
    pub ascent: Vec<Series>,
    /// Figure 6, deg.
    pub pitch: Vec<Series>,
    /// Figure 7, deg/s.
    pub pitch_rate: Vec<Series>,
    /// Figure 8, Nm3/s.
    pub net_flow: Vec<Series>,
}

/// The paper's figures 4 to 8: ids, titles, axes and limits, defined once.
pub fn paper_figures(s: PaperSeries) -> Vec<Figure> {
    let fig =
        |id: &str, title: &str, y: &str, invert: bool, s: Vec<Series>, limits: Vec<Limit>| Figure {
            id: id.into(),
            title: title.into(),
            x_label: "time (s)".into(),
            y_label: y.into(),
            invert_y: invert,
            series: s,
            limits,
            markers: Vec::new(),
        };
    let target_limits = s
        .target_depth
        .map(|d| vec![Limit::new(d, format!("commanded depth {d} m"))])
        .unwrap_or_default();
    vec![
        fig(
            "fig4-depth",
            "Figure 4: depth",
            "depth (m)",
            true,
            s.depth,
            target_limits,
        ),
        fig(
            "fig5-ascent-speed",
            "Figure 5: ascent speed",
            "ascent speed (m/s)",
            false,
            s.ascent,
            vec![Limit::new(
                judge::MAX_ASCENT_SPEED,
                format!("limit {} m/s", judge::MAX_ASCENT_SPEED),
            )],
        ),
        fig(
            "fig6-pitch",
            "Figure 6: pitch",
            "pitch (deg)",
            false,
            s.pitch,
            vec![Limit::new(
                judge::MAX_PITCH_DEG,
                format!("limit {} deg", judge::MAX_PITCH_DEG),
            )],
        ),
        fig(
            "fig7-pitch-rate",
            "Figure 7: pitch rate",
            "pitch rate (deg/s)",
            false,
            s.pitch_rate,
            vec![],
        ),
        fig(
            "fig8-gas-flow",
            "Figure 8: gas flow (fill minus dump)",
            "net gas flow (Nm3/s)",
            false,
            s.net_flow,
            vec![],
        ),
    ]
}

/// The paper's figures 4 to 8 for a set of runs.
pub fn figures(runs: &[RunTrace]) -> Vec<Figure> {
    let series = |f: fn(&RunTrace) -> &Vec<f64>| -> Vec<Series> {
        runs.iter()
            .map(|r| Series::new(r.name.clone(), r.t.clone(), f(r).clone()))
            .collect()
    };
    paper_figures(PaperSeries {
        depth: series(|r| &r.depth),
        target_depth: runs
            .iter()
            .find_map(|r| r.summary.as_ref())
            .map(|s| s.target_depth),
        ascent: series(|r| &r.ascent),
        pitch: series(|r| &r.pitch_deg),
        pitch_rate: series(|r| &r.pitch_rate_deg),
        net_flow: series(|r| &r.net_flow),
    })
}

fn num(x: f64, digits: usize) -> String {
    format!("{x:.digits$}")
}

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or("-".into(), |v| num(v, digits))
}

/// The rows of the summary table: a label and, per run, our figure and the paper's.
fn rows(s: &Summary) -> Vec<(&'static str, String, String)> {
    let r = s.reference.clone().unwrap_or_default();
    vec![
        (
            "max ascent speed (m/s)",
            num(s.max_ascent_speed, 3),
            opt(r.max_ascent_speed, 3),
        ),
        (
            "max pitch (deg)",
            num(s.max_pitch_deg, 2),
            opt(r.max_pitch_deg, 1),
        ),
        (
            "breakout (s)",
            opt(s.breakout_time, 2),
            opt(r.breakout_time, 0),
        ),
        (
            "lift at breakout (G)",
            opt(s.breakout_lift_ratio, 3),
            "-".into(),
        ),
        (
            "breakout seen by controller (s)",
            opt(s.detection_time, 2),
            "-".into(),
        ),
        (
            "first within 0.5 m of target (s)",
            opt(s.arrival_time, 1),
            opt(r.arrival_time, 0),
        ),
        (
            "held within 0.5 m from (s)",
            opt(s.hold_from, 1),
            "-".into(),
        ),
        (
            "final depth error (m)",
            num(s.final_depth_error, 3),
            "-".into(),
        ),
        (
            "gas drawn from supply (Nm3)",
            num(s.gas_filled, 2),
            "-".into(),
        ),
        (
            "gas spilled by relief (Nm3)",
            num(s.gas_spilled, 2),
            "-".into(),
        ),
        (
            "net flow 10 s after breakout (Nm3/s) *",
            opt(s.post_breakout_flow, 3),
            opt(r.post_breakout_flow, 3),
        ),
        (
            "verdict",
            if s.pass { "PASS".into() } else { "FAIL".into() },
            "-".into(),
        ),
    ]
}

/// What the flow row compares, said under every table that shows it.
const FLOW_NOTE: &str = "ours: mean net commanded flow over the 10 s after the controller saw breakout, negative when dumping; the paper's 'post-breakout flow' states neither its sign nor its window, so the two are not like for like.";

/// One plain sentence on each run's peak ascent speed: when, in which phase, how far from the
/// limit.
pub fn peak_note(s: &Summary) -> String {
    let margin = judge::MAX_ASCENT_SPEED - s.max_ascent_speed;
    let when = match s.breakout_time {
        Some(b) if s.max_ascent_time >= b => {
            format!("{:.2} s after breakout", s.max_ascent_time - b)
        }
        _ => "before breakout".into(),
    };
    let phase = s
        .max_ascent_phase
        .map_or("unknown".into(), |p| format!("{p:?}").to_lowercase());
    let lift = s.breakout_lift_ratio.map_or(String::new(), |l| {
        format!(", released with {l:.3} G of lift")
    });
    let verdict = if margin > 0.0 {
        format!(
            "{margin:.3} m/s under the {} m/s limit",
            judge::MAX_ASCENT_SPEED
        )
    } else {
        format!(
            "{:.3} m/s over the {} m/s limit",
            -margin,
            judge::MAX_ASCENT_SPEED
        )
    };
    let paper = s
        .reference
        .as_ref()
        .and_then(|r| r.max_ascent_speed)
        .map_or(String::new(), |p| format!("; the paper reports {p} m/s"));
    format!(
        "{}: peak ascent {:.3} m/s at {:.2} s, {when} (controller phase {phase}{lift}; breakout seen at {}): {verdict}{paper}.",
        s.name,
        s.max_ascent_speed,
        s.max_ascent_time,
        opt(s.detection_time, 2),
    )
}

/// The summary as a text table for the terminal: one column per run, ours then the paper's.
pub fn summary_text(summaries: &[Summary]) -> String {
    let mut out = String::new();
    let label_w = 42;
    let col_w = 22;
    let _ = write!(out, "{:label_w$}", "");
    for s in summaries {
        let _ = write!(out, "{:>col_w$}", format!("{} [paper]", s.name));
    }
    out.push('\n');
    let all: Vec<_> = summaries.iter().map(rows).collect();
    if let Some(first) = all.first() {
        for (i, (label, _, _)) in first.iter().enumerate() {
            let _ = write!(out, "{label:label_w$}");
            for r in &all {
                let (_, ours, paper) = &r[i];
                let cell = if paper == "-" {
                    ours.clone()
                } else {
                    format!("{ours} [{paper}]")
                };
                let _ = write!(out, "{cell:>col_w$}");
            }
            out.push('\n');
        }
    }
    let _ = writeln!(out, "* {FLOW_NOTE}");
    for s in summaries {
        out.push_str(&peak_note(s));
        out.push('\n');
        for f in &s.failures {
            let _ = writeln!(out, "{}: FAIL: {f}", s.name);
        }
        for f in &s.faults {
            let _ = writeln!(out, "{}: FAULT {}", s.name, f.line());
        }
    }
    out
}

/// The faults table: each injected fault of each run, its window and mode, and what followed
/// over the window and the [`judge::FAULT_AFTERMATH`] after it. `None` when no run had faults.
pub fn fault_table(summaries: &[Summary]) -> Option<Table> {
    let mut rows = Vec::new();
    for s in summaries {
        for f in &s.faults {
            let window = format!(
                "{:.1} .. {}",
                f.start,
                f.end.map_or("end".into(), |e| format!("{e:.1}"))
            );
            let (depths, peaks, events) = if f.reached {
                let events = f
                    .events
                    .iter()
                    .map(|e| format!("{:.1} s {}: {}", e.time, e.source, e.text))
                    .collect::<Vec<_>>();
                (
                    format!(
                        "{:.2} -> {:.2} -> {:.2} (range {:.2} .. {:.2})",
                        f.depth_at_start,
                        f.depth_at_end,
                        f.depth_after,
                        f.depth_range.0,
                        f.depth_range.1
                    ),
                    format!(
                        "{:.3} m/s, {:.2} deg; fill {:.3} / dump {:.3} Nm3/s",
                        f.max_ascent_speed, f.max_pitch_deg, f.max_command.0, f.max_command.1
                    ),
                    if events.is_empty() {
                        "none".into()
                    } else {
                        events.join("; ")
                    },
                )
            } else {
                (
                    "-".into(),
                    "-".into(),
                    "not reached: the run ended first".into(),
                )
            };
            rows.push(vec![
                s.name.clone(),
                format!("faults[{}]", f.index),
                window,
                f.target.clone(),
                f.mode.clone(),
                depths,
                peaks,
                events,
                if s.pass { "PASS".into() } else { "FAIL".into() },
            ]);
        }
    }
    if rows.is_empty() {
        return None;
    }
    Some(Table {
        caption: "Injected faults and what followed".into(),
        headers: [
            "run",
            "fault",
            "window (s)",
            "target",
            "mode",
            "depth at start -> end -> after (m)",
            "peak ascent, pitch; largest commands",
            "events",
            "run verdict",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        notes: vec![
            format!(
                "Each fault is watched over its window and the {} s after it: the depths are at the window's start, its end and the end of the watch; the peaks and events are over the watch (the controller's redesigns left out).",
                judge::FAULT_AFTERMATH
            ),
            "Link faults (target `link`) act only where a link exists, in the HIL bench (`bench run`); `bench sim` lists them but has no link to disturb.".into(),
        ],
    })
}

/// The tables of the HTML page.
pub fn tables(summaries: &[Summary]) -> Vec<Table> {
    let mut headers = vec!["figure".to_string()];
    for s in summaries {
        headers.push(format!("{} (ours)", s.name));
        headers.push(format!("{} (paper)", s.name));
    }
    let all: Vec<_> = summaries.iter().map(rows).collect();
    let mut table_rows = Vec::new();
    if let Some(first) = all.first() {
        for (i, (label, _, _)) in first.iter().enumerate() {
            let mut row = vec![label.to_string()];
            for r in &all {
                row.push(r[i].1.clone());
                row.push(r[i].2.clone());
            }
            table_rows.push(row);
        }
    }
    let mut notes: Vec<String> = summaries.iter().map(peak_note).collect();
    for s in summaries {
        notes.extend(s.failures.iter().map(|f| format!("{}: FAIL: {f}", s.name)));
    }
    notes.push(format!(
        "Pass criteria (MODEL.md section 7): ascent speed below {} m/s, pitch below {} deg, within {} m of the commanded depth over the last {} s, no breach.",
        judge::MAX_ASCENT_SPEED,
        judge::MAX_PITCH_DEG,
        judge::HOLD_TOLERANCE,
        judge::HOLD_WINDOW
    ));
    notes.push(format!("* {FLOW_NOTE}"));
    let mut out = vec![Table {
        caption: "Summary: our figures beside the paper's".into(),
        headers,
        rows: table_rows,
        notes,
    }];
    out.extend(fault_table(summaries));
    out
}

/// Writes the SVG figures and `report.html` into `dir`; returns the page's path.
pub fn write_report(dir: &Path, runs: &[RunTrace]) -> Result<PathBuf, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Write {
        path: dir.into(),
        source,
    })?;
    let mut rendered = Vec::new();
    for f in figures(runs) {
        let svg = render::render_svg(&f)?;
        let path = dir.join(format!("{}.svg", f.id));
        std::fs::write(&path, &svg).map_err(|source| ReportError::Write { path, source })?;
        rendered.push((f, svg));
    }
    let summaries: Vec<Summary> = runs.iter().filter_map(|r| r.summary.clone()).collect();
    let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
    let intro = vec![
        format!("Runs: {}.", names.join(", ")),
        "Sliding-mode depth control of a sunken pontoon raised by lift bags (MODEL.md). Figures 4 to 8 follow the paper's; several runs are overlaid as the paper overlays its three depths.".into(),
    ];
    let page = render::render_html(
        "Salvage bench report",
        &intro,
        &rendered,
        &tables(&summaries),
    );
    let path = dir.join("report.html");
    std::fs::write(&path, page).map_err(|source| ReportError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}
