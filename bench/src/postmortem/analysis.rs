//! What the observations say: the summary figures, breakout as the board reported it and as
//! the depth and acceleration readings show it, the MODEL.md section 7 verdict from the measured
//! signals (with the signal each criterion used), the anomalies with their evidence, and what
//! the log cannot support.

use super::obs::{Observations, Signal};
use crate::judge::{self, HOLD_TOLERANCE, HOLD_WINDOW, MAX_ASCENT_SPEED, MAX_PITCH_DEG, Section7};

/// Half-width of the window the ascent speed is fitted over (least-squares slope of depth), s.
pub const ASCENT_HALF_WINDOW: f64 = 0.25;
/// Rise above the resting depth that says the vessel has left the seabed, m.
pub const BREAKOUT_RISE: f64 = 0.05;
/// Upward heave acceleration that says the vessel has been released, m/s2 (the IMU's noise is
/// 0.02 m/s2 by default; the release of 1.3 G at 30 m gives about 0.8 m/s2).
pub const BREAKOUT_ACCEL: f64 = 0.1;
/// Primary and second depth further apart than this disagree, m.
pub const DISAGREE: f64 = 0.5;
/// A sensor silent longer than this is stale, s.
pub const STALE: f64 = 1.0;
/// A sensor repeating one value this long is stuck, s.
pub const STUCK: f64 = 2.0;
/// A valve command at its capacity this long is saturated, s.
pub const SATURATED: f64 = 0.5;
/// The anomaly of primary and second depth apart.
pub const DEPTH_DISAGREE: &str = "depth sources disagree";

/// The anomaly of sensor `name` (`depth`, `attitude`, ...) repeating one value.
pub fn stuck_kind(name: &str) -> String {
    format!("stuck {name} sensor")
}

/// Supply below this fraction of its first reading is running low.
pub const SUPPLY_LOW: f64 = 0.1;

/// Breakout three ways.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Breakout {
    /// As the board reported it: time and the report (its first phase change out of inflate, or
    /// its breakout `STATUSTEXT`).
    pub reported: Option<(f64, String)>,
    /// From the depth readings: the start of the rise off the resting depth.
    pub by_depth: Option<f64>,
    /// From the heave acceleration: the first of consecutive upward samples.
    pub by_accel: Option<f64>,
    /// The resting depth, m.
    pub rest_depth: Option<f64>,
}

impl Breakout {
    /// The independent detection (acceleration, else depth).
    pub fn detected(&self) -> Option<f64> {
        self.by_accel.or(self.by_depth)
    }
}

/// One criterion of the verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Criterion {
    /// What it asks.
    pub name: String,
    /// What the log shows.
    pub value: String,
    /// Whether it holds (`None`: the log cannot say).
    pub holds: Option<bool>,
    /// The signal it used.
    pub signal: String,
}

/// An anomaly and its evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct Anomaly {
    /// From, s.
    pub t0: f64,
    /// To, s.
    pub t1: f64,
    /// What.
    pub kind: String,
    /// The evidence.
    pub evidence: String,
}

/// The analysis of one log.
#[derive(Debug, Clone, Default)]
pub struct Analysis {
    /// Ascent speed from the primary depth, m/s.
    pub ascent: Signal,
    /// The commanded depth and where it came from.
    pub target: Option<(f64, String)>,
    /// Breakout.
    pub breakout: Breakout,
    /// When the depth first came within [`HOLD_TOLERANCE`] of the target after the breakout, s.
    pub arrival: Option<f64>,
    /// The section 7 criteria.
    pub criteria: Vec<Criterion>,
    /// The verdict: `Some(pass)` when every criterion could be judged.
    pub pass: Option<bool>,
    /// The judge's failure sentences.
    pub failures: Vec<String>,
    /// Summary rows: label, value.
    pub summary: Vec<(String, String)>,
    /// Anomalies.
    pub anomalies: Vec<Anomaly>,
    /// Analyses this log cannot support, and why.
    pub cannot: Vec<String>,
}

/// The least-squares slope of `s` over ±`half` s around each sample (at least 3 samples
/// spanning at least `half`), as a new signal.
pub fn slope(s: &Signal, half: f64, source: &str) -> Signal {
    let mut out = Signal::default();
    let n = s.len();
    let (mut lo, mut hi) = (0usize, 0usize);
    for i in 0..n {
        let t = s.t[i];
        while s.t[lo] < t - half {
            lo += 1;
        }
        while hi < n && s.t[hi] <= t + half {
            hi += 1;
        }
        let k = hi - lo;
        if k < 3 || s.t[hi - 1] - s.t[lo] < half {
            continue;
        }
        let tm = s.t[lo..hi].iter().sum::<f64>() / k as f64;
        let ym = s.y[lo..hi].iter().sum::<f64>() / k as f64;
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for j in lo..hi {
            let dt = s.t[j] - tm;
            sxy += dt * (s.y[j] - ym);
            sxx += dt * dt;
        }
        if sxx > 0.0 {
            out.push(source, t, sxy / sxx);
        }
    }
    out
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Breakout from the depth readings: the vessel at rest over the log's first seconds, then the
/// first rise of more than [`BREAKOUT_RISE`] held for 3 samples; its start is the intercept of
/// a fit of `sqrt(rest - depth)` against time over the first 0.15 m of the rise (constant
/// acceleration from rest gives a straight line there).
pub fn breakout_from_depth(depth: &Signal) -> (Option<f64>, Option<f64>) {
    let n = depth.len();
    if n < 10 {
        return (None, None);
    }
    let t0 = depth.t[0];
    let mut first: Vec<f64> = depth
        .t
        .iter()
        .zip(&depth.y)
        .take_while(|(t, _)| **t <= t0 + 5.0)
        .map(|(_, y)| *y)
        .collect();
    if first.len() < 5 {
        return (None, None);
    }
    let rest = median(&mut first);
    let spread = first.iter().map(|y| (y - rest).abs()).fold(0.0, f64::max);
    if spread > BREAKOUT_RISE {
        // Not at rest when the log starts.
        return (None, None);
    }
    let Some(i) =
        (0..n.saturating_sub(3)).find(|&i| (i..i + 3).all(|j| depth.y[j] < rest - BREAKOUT_RISE))
    else {
        return (Some(rest), None);
    };
    // Back to the last sample at rest.
    let mut j = i;
    while j > 0 && depth.y[j - 1] < rest - 0.005 {
        j -= 1;
    }
    let (mut ts, mut ys) = (Vec::new(), Vec::new());
    for k in j.saturating_sub(1)..n {
        let rise = rest - depth.y[k];
        if rise > 0.15 {
            break;
        }
        if rise > 0.01 {
            ts.push(depth.t[k]);
            ys.push(rise.sqrt());
        }
    }
    let fallback = depth.t[j.saturating_sub(1)];
    if ts.len() < 3 {
        return (Some(rest), Some(fallback));
    }
    let m = ts.len() as f64;
    let (tm, ym) = (ts.iter().sum::<f64>() / m, ys.iter().sum::<f64>() / m);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (t, y) in ts.iter().zip(&ys) {
        sxy += (t - tm) * (y - ym);
        sxx += (t - tm) * (t - tm);
    }
    if sxx <= 0.0 || sxy <= 0.0 {
        return (Some(rest), Some(fallback));
    }
    let b = sxy / sxx;
    let t_start = tm - ym / b;
    // The intercept can only be between the last sample at rest and the first risen one.
    let lo = depth.t[j.saturating_sub(1)] - 0.5;
    (Some(rest), Some(t_start.clamp(lo, ts[0])))
}

/// Breakout from the heave acceleration: the first of 3 consecutive samples more than
/// [`BREAKOUT_ACCEL`] upward (negative: positive is down) after the log's first second.
pub fn breakout_from_accel(accel: &Signal) -> Option<f64> {
    let n = accel.len();
    let start = accel.t.first()? + 1.0;
    (0..n.saturating_sub(3))
        .find(|&i| accel.t[i] >= start && (i..i + 3).all(|j| accel.y[j] < -BREAKOUT_ACCEL))
        .map(|i| accel.t[i])
}

/// Intervals where `pred` holds for a signal's samples, merged when closer than `join` s.
fn intervals(s: &Signal, join: f64, pred: impl Fn(f64, f64) -> bool) -> Vec<(f64, f64, f64)> {
    let mut out: Vec<(f64, f64, f64)> = Vec::new();
    for (&t, &y) in s.t.iter().zip(&s.y) {
        if !pred(t, y) {
            continue;
        }
        match out.last_mut() {
            Some(last) if t - last.1 <= join => {
                last.1 = t;
                if y.abs() > last.2.abs() {
                    last.2 = y;
                }
            }
            _ => out.push((t, t, y)),
        }
    }
    out
}

/// Silences of a signal longer than `min` (and 20 of its typical intervals), the end included.
fn silences(s: &Signal, end: f64, min: f64) -> Vec<(f64, f64)> {
    if s.len() < 2 {
        return Vec::new();
    }
    let mut dts: Vec<f64> = s.t.windows(2).map(|w| w[1] - w[0]).take(1000).collect();
    let typical = median(&mut dts).max(1e-3);
    let limit = min.max(20.0 * typical);
    let mut out: Vec<(f64, f64)> =
        s.t.windows(2)
            .filter(|w| w[1] - w[0] > limit)
            .map(|w| (w[0], w[1]))
            .collect();
    if let Some(&last) = s.t.last()
        && end - last > limit
    {
        out.push((last, end));
    }
    out
}

/// Runs of one repeated value lasting at least `min` s.
fn stuck_runs(s: &Signal, min: f64) -> Vec<(f64, f64, f64)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        let mut j = i;
        while j + 1 < s.len() && s.y[j + 1] == s.y[i] {
            j += 1;
        }
        if j - i >= 10 && s.t[j] - s.t[i] >= min {
            out.push((s.t[i], s.t[j], s.y[i]));
        }
        i = j + 1;
    }
    out
}

/// The depth the verdict and the summary use: the primary readings, and the second source's
/// (the board's telemetry) over the primary's silences longer than [`STALE`], so a primary
/// sensor that went off leaves no hole (its source says so).
pub fn depth_used(obs: &Observations, end: f64) -> Signal {
    let gaps = silences(&obs.depth, end, STALE);
    if gaps.is_empty() || obs.depth_board.is_empty() {
        return obs.depth.clone();
    }
    let mut pts: Vec<(f64, f64)> = obs
        .depth
        .t
        .iter()
        .copied()
        .zip(obs.depth.y.iter().copied())
        .collect();
    for &(t0, t1) in &gaps {
        pts.extend(
            obs.depth_board
                .t
                .iter()
                .zip(&obs.depth_board.y)
                .filter(|(t, _)| **t > t0 && **t <= t1)
                .map(|(t, y)| (*t, *y)),
        );
    }
    pts.sort_by(|x, y| x.0.total_cmp(&y.0));
    let spans: Vec<String> = gaps
        .iter()
        .map(|(a, b)| format!("{a:.1}-{b:.1} s"))
        .collect();
    Signal {
        source: format!(
            "{}, with {} where it was silent ({})",
            obs.depth.source,
            obs.depth_board.source,
            spans.join(", ")
        ),
        t: pts.iter().map(|p| p.0).collect(),
        y: pts.iter().map(|p| p.1).collect(),
    }
}

/// Analyses observations. `target` is the commanded depth when the log does not carry one (the
/// scenario's), `fill_max`/`dump_max` the valve capacities (saturation).
pub fn analyse(
    obs: &Observations,
    fallback_target: Option<(f64, String)>,
    fill_max: f64,
    dump_max: f64,
    breach_depth: f64,
) -> Analysis {
    let mut a = Analysis::default();
    let (start, end) = obs.span.unwrap_or((0.0, 0.0));
    let depth = depth_used(obs, end);
    a.ascent = slope(
        &depth,
        ASCENT_HALF_WINDOW,
        &format!(
            "minus the slope of {} over ±{ASCENT_HALF_WINDOW} s",
            if depth.source.is_empty() {
                "depth"
            } else {
                depth.source.as_str()
            }
        ),
    );
    for y in &mut a.ascent.y {
        *y = -*y;
    }
    a.target = obs
        .target_depth
        .y
        .last()
        .map(|&d| (d, obs.target_depth.source.clone()))
        .or(fallback_target);

    // Breakout three ways.
    let (rest, by_depth) = breakout_from_depth(&obs.depth);
    a.breakout.rest_depth = rest;
    a.breakout.by_depth = by_depth;
    a.breakout.by_accel = breakout_from_accel(&obs.heave_accel);
    a.breakout.reported = obs
        .events
        .iter()
        .find(|e| {
            e.kind == "breakout_detected"
                || (e.kind == "phase"
                    && e.text.starts_with("phase inflate -> ")
                    && !e.text.ends_with("abort"))
        })
        .map(|e| (e.t, format!("{}: {}", e.source, e.text)));

    // The verdict from the measured signals.
    let have_depth = !depth.is_empty();
    let peak_ascent = a.ascent.peak(false);
    let peak_pitch = obs.pitch_deg.peak(true);
    let hold_error = match (&a.target, have_depth) {
        (Some((target, _)), true) => {
            let from = end - HOLD_WINDOW;
            // No reading in the window: the criterion cannot be judged (not a zero error).
            depth
                .t
                .iter()
                .zip(&depth.y)
                .filter(|(t, _)| **t >= from)
                .map(|(_, y)| (y - target).abs())
                .reduce(f64::max)
        }
        _ => None,
    };
    let breach = depth
        .t
        .iter()
        .zip(&depth.y)
        .find(|(_, y)| **y <= breach_depth)
        .map(|(t, _)| *t);
    let broke_out = a.breakout.by_depth.is_some() || a.breakout.reported.is_some();
    let ascent_src = a.ascent.source.clone();
    a.criteria.push(Criterion {
        name: format!("ascent speed below {MAX_ASCENT_SPEED} m/s"),
        value: peak_ascent.map_or("-".into(), |(v, t)| format!("peak {v:.3} m/s at {t:.1} s")),
        holds: peak_ascent.map(|(v, _)| v < MAX_ASCENT_SPEED),
        signal: if peak_ascent.is_some() {
            ascent_src
        } else {
            "none: no depth readings".into()
        },
    });
    a.criteria.push(Criterion {
        name: format!("pitch below {MAX_PITCH_DEG} deg"),
        value: peak_pitch.map_or("-".into(), |(v, t)| {
            format!("peak |pitch| {v:.2} deg at {t:.1} s")
        }),
        holds: peak_pitch.map(|(v, _)| v < MAX_PITCH_DEG),
        signal: if obs.pitch_deg.is_empty() {
            "none: no pitch readings".into()
        } else {
            obs.pitch_deg.source.clone()
        },
    });
    a.criteria.push(Criterion {
        name: format!(
            "within {HOLD_TOLERANCE} m of the commanded depth over the last {HOLD_WINDOW} s"
        ),
        value: match (hold_error, &a.target) {
            (Some(e), Some((t, _))) => format!("largest error {e:.3} m from {t:.2} m"),
            _ => "-".into(),
        },
        holds: hold_error.map(|e| e <= HOLD_TOLERANCE),
        signal: match (&a.target, have_depth) {
            (Some((_, src)), true) => format!("{} against the target from {src}", depth.source),
            (None, _) => "none: the log gives no commanded depth (give --scenario)".into(),
            (_, false) => "none: no depth readings".into(),
        },
    });
    a.criteria.push(Criterion {
        name: "never breaches the surface".into(),
        value: breach.map_or(
            if have_depth {
                format!(
                    "shallowest {:.2} m",
                    depth.y.iter().copied().fold(f64::INFINITY, f64::min)
                )
            } else {
                "-".into()
            },
            |t| format!("depth at or above {breach_depth} m at {t:.1} s"),
        ),
        holds: have_depth.then_some(breach.is_none()),
        signal: if have_depth {
            depth.source.clone()
        } else {
            "none: no depth readings".into()
        },
    });
    a.criteria.push(Criterion {
        name: "breaks out of the seabed".into(),
        value: match (a.breakout.by_depth, &a.breakout.reported) {
            (Some(t), _) => format!("left the seabed at {t:.2} s"),
            (None, Some((t, _))) => format!("the board reported it at {t:.2} s"),
            _ => "no breakout seen".into(),
        },
        holds: (have_depth || a.breakout.reported.is_some()).then_some(broke_out),
        signal: "the depth readings' rise off the resting depth, else the board's report".into(),
    });
    if a.criteria.iter().all(|c| c.holds.is_some()) {
        let (pa, pat) = peak_ascent.unwrap_or((0.0, 0.0));
        let (pp, ppt) = peak_pitch.unwrap_or((0.0, 0.0));
        a.failures = judge::section7_failures(&Section7 {
            max_ascent_speed: pa,
            max_ascent_time: pat,
            max_pitch_deg: pp,
            max_pitch_time: ppt,
            hold_window_error: hold_error.unwrap_or(0.0),
            target_depth: a.target.as_ref().map_or(0.0, |t| t.0),
            breach_time: breach,
            broke_out,
        });
        a.pass = Some(a.failures.is_empty());
    }

    // Summary rows.
    let mut summary = Vec::new();
    let mut row = |k: &str, v: String| summary.push((k.to_string(), v));
    row(
        "start (UTC)",
        obs.utc_zero_ns
            .map_or("- (a bench run: simulated time from 0)".into(), |ns| {
                humantime::format_rfc3339_millis(
                    std::time::UNIX_EPOCH + std::time::Duration::from_nanos(ns),
                )
                .to_string()
            }),
    );
    row("duration (s)", format!("{:.1}", end - start));
    row(
        "clock",
        obs.clock.map_or("-".into(), |c| c.describe().into()),
    );
    if have_depth {
        let deepest = depth.peak(false).map_or(0.0, |p| p.0);
        row("deepest depth (m)", format!("{deepest:.2}"));
        row(
            "final depth (m)",
            format!("{:.2}", depth.y[depth.len() - 1]),
        );
    }
    if let Some((v, t)) = peak_ascent {
        row("peak ascent speed (m/s)", format!("{v:.3} at {t:.1} s"));
    }
    if let Some((v, t)) = peak_pitch {
        row("peak |pitch| (deg)", format!("{v:.2} at {t:.1} s"));
    }
    let from = a
        .breakout
        .by_depth
        .or(a.breakout.reported.as_ref().map(|r| r.0));
    if let (Some(b), Some((target, _))) = (from, &a.target) {
        let arrival = depth
            .t
            .iter()
            .zip(&depth.y)
            .find(|(t, y)| **t >= b && (**y - target).abs() <= HOLD_TOLERANCE)
            .map(|(t, _)| *t);
        a.arrival = arrival;
        row(
            "breakout to within 0.5 m of target (s)",
            arrival.map_or("never".into(), |t| format!("{:.1} (at {t:.1} s)", t - b)),
        );
    }
    if let (Some(&first), Some(&last)) = (obs.supply_left.y.first(), obs.supply_left.y.last()) {
        row(
            "gas drawn (Nm3)",
            format!("{:.2} (supply gauge {first:.2} -> {last:.2})", first - last),
        );
    } else if !obs.fill_flow.is_empty() {
        let drawn: f64 = obs
            .fill_flow
            .t
            .windows(2)
            .zip(&obs.fill_flow.y)
            .map(|(w, f)| (w[1] - w[0]) * f)
            .sum();
        row(
            "gas drawn (Nm3)",
            format!("{drawn:.2} (fill flow integrated)"),
        );
    }
    if let (Some(&f0), Some(&f1)) = (obs.bag_fill.y.first(), obs.bag_fill.y.last()) {
        row("bag fill fraction", format!("{f0:.3} -> {f1:.3}"));
    }
    row(
        "verdict (MODEL.md section 7, measured)",
        match a.pass {
            Some(true) => "PASS".into(),
            Some(false) => format!("FAIL: {}", a.failures.join("; ")),
            None => "not judged: the log cannot support every criterion".into(),
        },
    );
    a.summary = summary;

    // Anomalies.
    for (t0, t1, v) in intervals(&a.ascent, 1.0, |_, y| y >= MAX_ASCENT_SPEED) {
        a.anomalies.push(Anomaly {
            t0,
            t1,
            kind: "over the ascent limit".into(),
            evidence: format!(
                "ascent speed up to {v:.3} m/s (limit {MAX_ASCENT_SPEED}; {})",
                a.ascent.source
            ),
        });
    }
    for (t0, t1, v) in intervals(&obs.pitch_deg, 1.0, |_, y| y.abs() >= MAX_PITCH_DEG) {
        a.anomalies.push(Anomaly {
            t0,
            t1,
            kind: "over the pitch limit".into(),
            evidence: format!(
                "pitch up to {v:.2} deg (limit {MAX_PITCH_DEG}; {})",
                obs.pitch_deg.source
            ),
        });
    }
    if !obs.depth_board.is_empty() && have_depth {
        let mut diff = Signal::default();
        for (&t, &y) in obs.depth.t.iter().zip(&obs.depth.y) {
            if let Some(b) = obs.depth_board.at(t)
                && t >= obs.depth_board.t[0]
                && t <= obs.depth_board.t[obs.depth_board.len() - 1]
            {
                diff.push("", t, y - b);
            }
        }
        for (t0, t1, v) in intervals(&diff, 1.0, |_, d| d.abs() > DISAGREE) {
            if t1 - t0 >= 0.5 {
                a.anomalies.push(Anomaly {
                    t0,
                    t1,
                    kind: DEPTH_DISAGREE.into(),
                    evidence: format!(
                        "{} and {} differ by up to {v:.2} m (more than {DISAGREE} m)",
                        obs.depth.source, obs.depth_board.source
                    ),
                });
            }
        }
    }
    for (name, s) in [
        ("depth", &obs.depth),
        ("attitude", &obs.pitch_deg),
        ("bag status", &obs.bag_fill),
        ("gas line", &obs.supply_left),
    ] {
        for (t0, t1) in silences(s, end, STALE) {
            a.anomalies.push(Anomaly {
                t0,
                t1,
                kind: format!("stale {name} sensor"),
                evidence: format!("no reading from {} for {:.1} s", s.source, t1 - t0),
            });
        }
        for (t0, t1, v) in stuck_runs(s, STUCK) {
            a.anomalies.push(Anomaly {
                t0,
                t1,
                kind: stuck_kind(name),
                evidence: format!("{} repeated {v} for {:.1} s", s.source, t1 - t0),
            });
        }
    }
    let mut sat: Option<(f64, &str)> = None;
    let close = |a: &mut Analysis, t0: f64, t1: f64, which: &str| {
        if t1 - t0 < SATURATED {
            return;
        }
        a.anomalies.push(Anomaly {
            t0,
            t1,
            kind: "valve command saturated".into(),
            evidence: format!(
                "{which} commanded at its capacity for {:.1} s ({})",
                t1 - t0,
                obs.command_source
            ),
        });
    };
    for &(t, c) in &obs.commands {
        let now = if c.fill >= fill_max * 0.999 {
            Some("fill")
        } else if c.dump >= dump_max * 0.999 {
            Some("dump")
        } else {
            None
        };
        match (sat, now) {
            (Some((_, w)), Some(n)) if w == n => {}
            (Some((t0, w)), _) => {
                close(&mut a, t0, t, w);
                sat = now.map(|n| (t, n));
            }
            (None, Some(n)) => sat = Some((t, n)),
            (None, None) => {}
        }
    }
    if let Some((t0, w)) = sat {
        close(&mut a, t0, end, w);
    }
    if let Some(&first) = obs.supply_left.y.first()
        && let Some(i) = obs
            .supply_left
            .y
            .iter()
            .position(|&s| s < SUPPLY_LOW * first)
    {
        a.anomalies.push(Anomaly {
            t0: obs.supply_left.t[i],
            t1: end,
            kind: "supply running low".into(),
            evidence: format!(
                "{} fell below {:.0} % of its first reading ({first:.2} Nm3): {:.2} Nm3",
                obs.supply_left.source,
                SUPPLY_LOW * 100.0,
                obs.supply_left.y[i]
            ),
        });
    }
    a.anomalies.sort_by(|x, y| x.t0.total_cmp(&y.t0));

    // What the log cannot support.
    let no_target = a.target.is_none();
    let no_report = a.breakout.reported.is_none();
    let mut left_out = Vec::new();
    let mut cannot = |c: bool, s: &str| {
        if c {
            left_out.push(s.to_string());
        }
    };
    cannot(
        !have_depth,
        "no depth readings: no depth figure, no breakout from depth, no hold or breach criterion, no ascent speed",
    );
    cannot(
        obs.pitch_deg.is_empty(),
        "no pitch readings: no pitch figures and no pitch criterion",
    );
    cannot(
        obs.heave_accel.is_empty(),
        "no heave acceleration: breakout is not detected from acceleration (the depth readings only)",
    );
    cannot(
        no_target,
        "no commanded depth in the log: no hold criterion and no time to target (give --scenario)",
    );
    cannot(
        no_report,
        "no board report of breakout (no salvage phases or breakout text): breakout only as detected",
    );
    cannot(
        have_depth && rest.is_none(),
        "the log does not start at rest on the seabed: no breakout from depth",
    );
    cannot(
        obs.commands.is_empty(),
        "no valve commands (CAN ValveCommand or salvage telemetry): no re-simulation, no commanded flow in figure 8",
    );
    cannot(
        obs.supply_left.is_empty() && obs.fill_flow.is_empty(),
        "no gas line readings: gas drawn unknown",
    );
    cannot(
        obs.can.is_empty(),
        "no CAN bus in the log: no CAN gaps per id",
    );
    a.cannot = left_out;
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signal(f: impl Fn(f64) -> f64, t_end: f64, dt: f64) -> Signal {
        let mut s = Signal::default();
        let mut t = 0.0;
        while t <= t_end {
            s.push("test", t, f(t));
            t += dt;
        }
        s
    }

    #[test]
    fn the_slope_of_a_line_is_its_rate() {
        let s = signal(|t| 30.0 - 0.2 * t, 10.0, 0.05);
        let d = slope(&s, 0.25, "x");
        assert!(d.len() > 150);
        assert!(
            d.y.iter().all(|v| (v + 0.2).abs() < 1e-9),
            "{:?}",
            &d.y[..5]
        );
    }

    #[test]
    fn breakout_is_found_from_a_constant_acceleration_rise() {
        // At rest at 30 m until 10.3 s, then rising at 0.8 m/s2; 20 Hz samples.
        let z = |t: f64| {
            if t < 10.3 {
                30.0
            } else {
                30.0 - 0.4 * (t - 10.3).powi(2)
            }
        };
        let (rest, t) = breakout_from_depth(&signal(z, 20.0, 0.05));
        assert_eq!(rest, Some(30.0));
        let t = t.unwrap();
        assert!((t - 10.3).abs() < 0.02, "{t}");
        let acc = signal(|t| if t < 10.3 { 0.0 } else { -0.8 }, 20.0, 0.02);
        let ta = breakout_from_accel(&acc).unwrap();
        assert!((ta - 10.3).abs() < 0.03, "{ta}");
        // A log that starts moving has no resting depth to detect from.
        let (rest, t) = breakout_from_depth(&signal(|t| 30.0 - 0.3 * t, 20.0, 0.05));
        assert_eq!((rest, t), (None, None));
    }

    #[test]
    fn silences_and_stuck_runs_are_found() {
        let mut s = signal(|t| t.sin(), 10.0, 0.1);
        let mut late = signal(|_| 1.5, 20.0, 0.1);
        late.t.retain(|t| *t > 15.0);
        late.y.truncate(late.t.len());
        s.t.extend(late.t);
        s.y.extend(late.y);
        let gaps = silences(&s, 30.0, 1.0);
        assert_eq!(gaps.len(), 2, "{gaps:?}");
        assert!((gaps[0].0 - 10.0).abs() < 0.11 && (gaps[0].1 - 15.0).abs() < 0.11);
        assert!((gaps[1].1 - 30.0).abs() < 1e-9);
        let stuck = stuck_runs(&s, 2.0);
        assert_eq!(stuck.len(), 1);
        assert_eq!(stuck[0].2, 1.5);
    }
}
