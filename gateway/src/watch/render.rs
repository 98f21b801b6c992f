//! The terminal table of `gateway watch`: the [`Watch`]'s model and its alarms as plain text
//! (no terminal codes; the binary's driver clears the screen between redraws).

use super::alarms::{LinkRole, STALE_AFTER_NS, seconds, short, status_stale_after};
use super::model::{Telemetry, Watch};
use std::fmt::Write as _;

impl Watch {
    /// The table at `now_ns`, plain text (no terminal codes), ending in a newline. Control
    /// characters arriving in the data (a board's `STATUSTEXT`, an error text) are shown as `?`,
    /// so nothing received can drive the terminal.
    pub fn render(&self, now_ns: u64) -> String {
        self.render_raw(now_ns)
            .chars()
            .map(|c| if c.is_control() && c != '\n' { '?' } else { c })
            .collect()
    }

    fn render_raw(&self, now_ns: u64) -> String {
        let mut o = String::new();
        let prefix = if self.keys.prefix().is_empty() {
            "(none)".to_owned()
        } else {
            format!("{:?}", self.keys.prefix())
        };
        let _ = writeln!(
            o,
            "gateway watch  {} UTC  key prefix {prefix}  samples {}  rejected {}",
            clock(now_ns),
            self.samples,
            self.rejected
        );
        if let Some(r) = &self.last_rejection {
            let _ = writeln!(o, "  last rejected: {r}");
        }

        let alarms = self.alarms(now_ns);
        let _ = writeln!(o, "\nALARMS ({})", alarms.len());
        if alarms.is_empty() {
            let _ = writeln!(o, "  none");
        } else {
            let rows: Vec<Vec<String>> = alarms
                .iter()
                .map(|a| vec![a.source.clone(), a.what.clone()])
                .collect();
            table(&mut o, "  ", &[], &rows, &[Align::Left, Align::Left]);
        }

        self.render_boards(&mut o, now_ns);
        self.render_gateways(&mut o, now_ns);
        if !self.can.is_empty() {
            let _ = writeln!(o, "\nCAN (latest)");
            let rows: Vec<Vec<String>> = self
                .can
                .iter()
                .map(|((bus, msg), c)| {
                    vec![
                        format!("{bus}/{msg}"),
                        seconds(now_ns.saturating_sub(c.at_ns)),
                        c.signals
                            .iter()
                            .map(|(n, v)| format!("{n}={v}"))
                            .collect::<Vec<_>>()
                            .join(" "),
                    ]
                })
                .collect();
            table(
                &mut o,
                "  ",
                &["message", "age", "signals"],
                &rows,
                &[Align::Left, Align::Right, Align::Left],
            );
        }
        o
    }

    fn render_boards(&self, o: &mut String, now_ns: u64) {
        let _ = writeln!(o, "\nBOARDS");
        if self.boards.is_empty() {
            let _ = writeln!(o, "  none seen on {}", self.keys.mavlink_out());
            return;
        }
        let ids: Vec<&(u8, u8)> = self.boards.keys().collect();
        let mut header = vec!["".to_owned()];
        header.extend(ids.iter().map(|(s, c)| format!("{s}/{c}")));
        let header_refs: Vec<&str> = header.iter().map(String::as_str).collect();
        type Field = fn(&Telemetry) -> String;
        let fields: [(&str, Field); 9] = [
            ("phase", |t| short(&t.phase, "SALVAGE_PHASE_").to_owned()),
            ("depth m", |t| num(t.depth, 2, false)),
            ("ascent speed m/s", |t| num(t.ascent_speed(), 3, true)),
            ("target depth m", |t| num(t.target_depth, 2, false)),
            ("pitch deg", |t| num(t.pitch.to_degrees(), 1, true)),
            ("pitch rate deg/s", |t| {
                num(t.pitch_rate.to_degrees(), 2, true)
            }),
            ("gas volume m3", |t| num(t.gas_volume, 3, false)),
            ("fill valve", |t| num(t.fill_valve, 2, false)),
            ("dump valve", |t| num(t.dump_valve, 2, false)),
        ];
        let mut rows: Vec<Vec<String>> = Vec::new();
        for (label, f) in fields {
            let mut row = vec![label.to_owned()];
            for id in &ids {
                let b = &self.boards[*id];
                row.push(b.telemetry.as_ref().map_or("-".into(), |(_, t)| f(t)));
            }
            rows.push(row);
        }
        let mut row = vec!["alarms".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            row.push(b.telemetry.as_ref().map_or("-".into(), |(_, t)| {
                if t.alarms.is_empty() {
                    "none".into()
                } else {
                    t.alarms
                        .iter()
                        .map(|a| short(a, "SALVAGE_ALARM_"))
                        .collect::<Vec<_>>()
                        .join(" ")
                }
            }));
        }
        rows.push(row);
        let mut row = vec!["telemetry".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            row.push(b.telemetry.as_ref().map_or("never".into(), |(at, _)| {
                format!("{} ago", seconds(now_ns.saturating_sub(*at)))
            }));
        }
        rows.push(row);
        let mut row = vec!["heartbeat".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            row.push(b.heartbeat.as_ref().map_or("never".into(), |(at, state)| {
                format!(
                    "{} {} ago",
                    short(state, "MAV_STATE_"),
                    seconds(now_ns.saturating_sub(*at))
                )
            }));
        }
        rows.push(row);
        let mut row = vec!["last sample".to_owned()];
        for id in &ids {
            let b = &self.boards[*id];
            let age = now_ns.saturating_sub(b.last_ns);
            row.push(format!(
                "{} ago{}",
                seconds(age),
                if age > STALE_AFTER_NS { " STALE" } else { "" }
            ));
        }
        rows.push(row);
        let mut row = vec!["samples".to_owned()];
        for id in &ids {
            row.push(self.boards[*id].samples.to_string());
        }
        rows.push(row);
        let mut align = vec![Align::Left];
        align.extend(ids.iter().map(|_| Align::Right));
        table(o, "  ", &header_refs, &rows, &align);

        for ((s, c), b) in &self.boards {
            if b.texts.is_empty() {
                continue;
            }
            let _ = writeln!(o, "  STATUSTEXT {s}/{c}");
            let rows: Vec<Vec<String>> = b
                .texts
                .iter()
                .map(|t| {
                    vec![
                        clock(t.at_ns),
                        short(&t.severity, "MAV_SEVERITY_").to_owned(),
                        if t.repeats > 1 {
                            format!("{} (x{})", t.text, t.repeats)
                        } else {
                            t.text.clone()
                        },
                    ]
                })
                .collect();
            table(
                o,
                "    ",
                &[],
                &rows,
                &[Align::Left, Align::Left, Align::Left],
            );
        }
    }

    fn render_gateways(&self, o: &mut String, now_ns: u64) {
        let _ = writeln!(o, "\nGATEWAYS");
        if self.gateways.is_empty() {
            let _ = writeln!(o, "  none seen on {}", self.keys.status_any());
            return;
        }
        for (name, g) in &self.gateways {
            let state = match g.alive {
                Some(true) => "alive".to_owned(),
                Some(false) => format!(
                    "GONE {} ago",
                    seconds(now_ns.saturating_sub(g.alive_changed_ns))
                ),
                None => "liveliness unknown".to_owned(),
            };
            let Some(s) = &g.status else {
                let _ = writeln!(o, "  {name}  {state}  no status yet");
                continue;
            };
            let age = now_ns.saturating_sub(g.status_ns);
            let _ = writeln!(
                o,
                "  {name}  {state}  uptime {}  status {} ago{}",
                seconds_u(s.uptime_s),
                seconds(age),
                if age > status_stale_after(g.period_ns) {
                    " STALE"
                } else {
                    ""
                }
            );
            if !s.links.is_empty() {
                let rows: Vec<Vec<String>> = s
                    .links
                    .iter()
                    .map(|(link, l)| {
                        let seq_lost: u64 = l.sources.values().map(|x| x.seq_lost).sum();
                        let refused = l.signing.as_ref().map_or(0, |s| {
                            s.refused_unsigned + s.refused_bad_signature + s.refused_replayed
                        });
                        vec![
                            link.clone(),
                            l.kind.clone(),
                            match (LinkRole::of(&l.kind), l.up, l.open) {
                                (_, true, _) => "up".into(),
                                (LinkRole::Input, false, true) => "DOWN".into(),
                                (LinkRole::Input, false, false) => "DOWN (closed)".into(),
                                (LinkRole::Forward, false, true) => "open, idle".into(),
                                (LinkRole::Forward, false, false) => "NOT CONNECTED".into(),
                                (LinkRole::Internal, false, _) => "idle".into(),
                            },
                            format!("{:.1}", l.rate_hz),
                            l.frames.to_string(),
                            l.bad_crc.to_string(),
                            l.malformed.to_string(),
                            seq_lost.to_string(),
                            refused.to_string(),
                            l.forward_dropped.to_string(),
                            l.last_error.clone().unwrap_or_else(|| "-".into()),
                        ]
                    })
                    .collect();
                table(
                    o,
                    "    ",
                    &[
                        "link",
                        "kind",
                        "state",
                        "Hz",
                        "frames",
                        "bad crc",
                        "malformed",
                        "seq lost",
                        "refused",
                        "fwd drop",
                        "last error",
                    ],
                    &rows,
                    &[
                        Align::Left,
                        Align::Left,
                        Align::Left,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Right,
                        Align::Left,
                    ],
                );
            } else {
                let _ = writeln!(o, "    no links");
            }
            match &s.recorder {
                None => {
                    let _ = writeln!(o, "    recorder: not configured");
                }
                Some(r) => {
                    let _ = writeln!(
                        o,
                        "    recorder: {}  file {} ({})  free {}  queue drops {}  unwritten {}{}",
                        if r.writing { "writing" } else { "NOT WRITING" },
                        r.file.as_deref().unwrap_or("-"),
                        bytes(r.file_bytes),
                        r.free_bytes.map_or("?".into(), bytes),
                        r.queue_drops,
                        r.unwritten,
                        r.error
                            .as_ref()
                            .map_or(String::new(), |e| format!("  ERROR {e}")),
                    );
                }
            }
            let _ = writeln!(
                o,
                "    publisher: {} samples, {} errors{}",
                s.publisher.samples,
                s.publisher.errors,
                s.publisher
                    .last_error
                    .as_ref()
                    .map_or(String::new(), |e| format!(", last: {e}"))
            );
        }
    }
}

/// A number with `decimals`, `-` for NaN, an explicit `+` when `signed`.
fn num(x: f64, decimals: usize, signed: bool) -> String {
    if !x.is_finite() {
        return "-".into();
    }
    // No "-0.00".
    let x = if format!("{x:.decimals$}")
        .trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        0.0
    } else {
        x
    };
    if signed {
        format!("{x:+.decimals$}")
    } else {
        format!("{x:.decimals$}")
    }
}

fn seconds_u(s: f64) -> String {
    if s >= 3600.0 {
        format!(
            "{}h{:02}m",
            (s / 3600.0) as u64,
            ((s % 3600.0) / 60.0) as u64
        )
    } else {
        format!("{s:.1} s")
    }
}

fn bytes(n: u64) -> String {
    const K: f64 = 1024.0;
    let x = n as f64;
    if x >= K * K * K {
        format!("{:.1} GiB", x / (K * K * K))
    } else if x >= K * K {
        format!("{:.1} MiB", x / (K * K))
    } else if x >= K {
        format!("{:.1} KiB", x / K)
    } else {
        format!("{n} B")
    }
}

/// Time of day, UTC, `hh:mm:ss.mmm`.
fn clock(ns: u64) -> String {
    let ms = ns / 1_000_000;
    let s = ms / 1000;
    format!(
        "{:02}:{:02}:{:02}.{:03}",
        (s / 3600) % 24,
        (s / 60) % 60,
        s % 60,
        ms % 1000
    )
}

#[derive(Clone, Copy)]
enum Align {
    Left,
    Right,
}

/// Rows as aligned columns (two spaces apart), an optional header line first.
fn table(o: &mut String, indent: &str, header: &[&str], rows: &[Vec<String>], align: &[Align]) {
    let columns = align.len();
    let mut width = vec![0usize; columns];
    for (i, h) in header.iter().enumerate().take(columns) {
        width[i] = width[i].max(h.chars().count());
    }
    for r in rows {
        for (i, c) in r.iter().enumerate().take(columns) {
            width[i] = width[i].max(c.chars().count());
        }
    }
    let mut line = |cells: &mut dyn Iterator<Item = &str>| {
        let mut l = String::from(indent);
        for (i, c) in cells.enumerate().take(columns) {
            if i > 0 {
                l.push_str("  ");
            }
            let pad = width[i].saturating_sub(c.chars().count());
            match align[i] {
                Align::Left => {
                    l.push_str(c);
                    l.extend(std::iter::repeat_n(' ', pad));
                }
                Align::Right => {
                    l.extend(std::iter::repeat_n(' ', pad));
                    l.push_str(c);
                }
            }
        }
        let _ = writeln!(o, "{}", l.trim_end());
    };
    if !header.is_empty() {
        line(&mut header.iter().copied());
    }
    for r in rows {
        line(&mut r.iter().map(String::as_str));
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{T0, statustext_json as text, telemetry_json};
    use super::*;

    #[test]
    fn a_nan_depth_shows_as_a_dash_and_garbage_is_counted_without_losing_state() {
        let mut w = Watch::new("");
        w.sample("mavlink/out", telemetry_json("", "null").as_bytes(), T0)
            .unwrap();
        assert!(w.telemetry(1, 1).unwrap().depth.is_nan());
        assert!(w.alarms(T0).is_empty());
        assert!(w.sample("mavlink/out", b"{not json", T0).is_err());
        assert!(
            w.sample(
                "mavlink/out",
                telemetry_json("NOT_A_FLAG", "1").as_bytes(),
                T0
            )
            .is_err()
        );
        assert!(w.sample("elsewhere/x", b"{}", T0).is_err());
        assert_eq!(w.counts(), (1, 3));
        assert!(w.telemetry(1, 1).unwrap().depth.is_nan(), "state kept");
        let table = w.render(T0);
        assert!(table.contains("rejected 3"), "{table}");
        assert!(
            table
                .lines()
                .any(|l| l.trim_start().starts_with("depth m") && l.ends_with(" -")),
            "{table}"
        );
    }

    #[test]
    fn repeated_statustexts_show_folded_and_nothing_received_drives_the_terminal() {
        let mut w = Watch::new("");
        for i in 0..3 {
            w.sample("mavlink/out", text("same").as_bytes(), T0 + i)
                .unwrap();
        }
        assert!(w.render(T0).contains("same (x3)"));
        // Nothing received reaches the terminal as a control sequence.
        w.sample("mavlink/out", text("\\u001b[2Jgone\\u0007x").as_bytes(), T0)
            .unwrap();
        let table = w.render(T0);
        assert!(table.contains("?[2Jgone?x"), "{table}");
        assert!(!table.chars().any(|c| c.is_control() && c != '\n'));
    }

    #[test]
    fn numbers_round_without_negative_zero() {
        assert_eq!(num(-0.0001, 2, true), "+0.00");
        assert_eq!(num(0.25, 3, true), "+0.250");
        assert_eq!(num(f64::NAN, 1, false), "-");
        assert_eq!(clock(T0 + 123_456_789), "05:46:40.123");
        assert_eq!(bytes(3 * 1024 * 1024 * 1024), "3.0 GiB");
    }
}
