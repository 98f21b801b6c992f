//! The times of a raw NMEA 0183 capture, which has none of its own: the sentences' own UTC
//! fields pace it. Sans-IO: lines in, log times out.
//!
//! * A timed sentence (`RMC`, `GGA`, `GLL`, `ZDA` of any talker, its checksum right, its
//!   `hhmmss.ss` field filled) is at its time of day; the day is the first date the capture
//!   gives (`RMC`'s `ddmmyy`, `ZDA`'s day, month and year), else the day the caller chooses
//!   (the file's modification date), and it moves on at each midnight the times cross.
//! * Every other line goes with the last timed sentence before it (lines before the first one
//!   with the first): a receiver sends its burst of sentences together, and the replay sends
//!   them together, in their order.
//! * Times never go back: a timed sentence earlier than the one before it (another talker's
//!   clock, a receiver without a fix repeating an old time) is sent at the later time.
//! * A capture without any timed sentence is paced by its bytes at [`UNTIMED_BAUD`], the rate
//!   NMEA 0183 specifies, 10 bits a byte.

/// The line rate an untimed capture is paced at.
pub const UNTIMED_BAUD: u64 = 4800;

const DAY_NS: u64 = 86_400_000_000_000;
/// A time of day earlier than the last by more than this is the next day's.
const HALF_DAY_NS: u64 = DAY_NS / 2;

/// What one line says about the time: its time of day (ns since midnight UTC) and, if it
/// carries one, its date (days since 1970-01-01).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LineTime {
    /// Time of day, ns since midnight UTC.
    pub time_of_day: Option<u64>,
    /// The date, days since 1970-01-01.
    pub day: Option<u64>,
}

/// The time fields of `line` (without its line end).
pub fn line_time(line: &[u8]) -> LineTime {
    let Ok(s) = protocols::nmea::Sentence::parse(line) else {
        return LineTime::default();
    };
    let fields: Vec<&str> = s.fields().collect();
    let field = |i: usize| fields.get(i).copied().unwrap_or("");
    match s.formatter() {
        "RMC" => LineTime {
            time_of_day: time_of_day(field(0)),
            day: ddmmyy(field(8)),
        },
        "GGA" => LineTime {
            time_of_day: time_of_day(field(0)),
            day: None,
        },
        "GLL" => LineTime {
            time_of_day: time_of_day(field(4)),
            day: None,
        },
        "ZDA" => LineTime {
            time_of_day: time_of_day(field(0)),
            day: match (field(1).parse(), field(2).parse(), field(3).parse()) {
                (Ok(d), Ok(m), Ok(y)) => days_from_civil(y, m, d),
                _ => None,
            },
        },
        _ => LineTime::default(),
    }
}

/// `hhmmss` with any decimals, as ns since midnight.
fn time_of_day(f: &str) -> Option<u64> {
    let (whole, frac) = f.split_once('.').unwrap_or((f, ""));
    if whole.len() != 6 || !whole.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    if !frac.bytes().all(|b| b.is_ascii_digit()) || frac.len() > 9 {
        return None;
    }
    let n = |r: std::ops::Range<usize>| whole[r].parse::<u64>().ok();
    let (h, m, s) = (n(0..2)?, n(2..4)?, n(4..6)?);
    // 60: a leap second.
    if h > 23 || m > 59 || s > 60 {
        return None;
    }
    let frac_ns = if frac.is_empty() {
        0
    } else {
        frac.parse::<u64>().ok()? * 10u64.pow(9 - frac.len() as u32)
    };
    Some(((h * 60 + m) * 60 + s) * 1_000_000_000 + frac_ns)
}

/// `ddmmyy` (years 80-99 are 1980-1999, as GPS receivers write them).
fn ddmmyy(f: &str) -> Option<u64> {
    if f.len() != 6 || !f.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let n = |r: std::ops::Range<usize>| f[r].parse::<u32>().ok();
    let (d, m, y) = (n(0..2)?, n(2..4)?, n(4..6)?);
    let year = if y >= 80 { 1900 + y } else { 2000 + y };
    days_from_civil(year, m, d)
}

/// Days since 1970-01-01 of a Gregorian date (`None` for no such date): humantime's RFC 3339
/// parser knows the calendar.
fn days_from_civil(y: u32, m: u32, d: u32) -> Option<u64> {
    if !(1970..=9999).contains(&y) {
        return None;
    }
    let t = humantime::parse_rfc3339(&format!("{y:04}-{m:02}-{d:02}T00:00:00Z")).ok()?;
    Some(t.duration_since(std::time::UNIX_EPOCH).ok()?.as_secs() / 86_400)
}

/// What a first reading of the capture found: enough to place its first line.
#[derive(Debug, Clone, Copy, Default)]
pub struct Survey {
    /// The first timed sentence's time of day.
    first: Option<u64>,
    /// The first date, and the time of day of the sentence that gave it.
    dated: Option<(u64, u64)>,
    /// Midnights crossed before the first date (or in the whole capture, without one).
    midnights: u64,
    last: Option<u64>,
    /// Lines and bytes (line ends counted).
    lines: u64,
    bytes: u64,
    /// Timed sentences.
    timed: u64,
}

impl Survey {
    /// Takes the next line (`len`: its bytes with the line end).
    pub fn line(&mut self, line: &[u8], len: u64) {
        self.lines += 1;
        self.bytes += len;
        let t = line_time(line);
        let Some(tod) = t.time_of_day else {
            return;
        };
        self.timed += 1;
        self.first.get_or_insert(tod);
        if self.last.is_some_and(|l| tod + HALF_DAY_NS < l) && self.dated.is_none() {
            self.midnights += 1;
        }
        self.last = Some(tod);
        if let (Some(day), None) = (t.day, self.dated) {
            self.dated = Some((day, tod));
        }
    }

    /// The timed sentences seen.
    pub fn timed(&self) -> u64 {
        self.timed
    }

    /// The clock that gives each line its time on a second reading; `fallback_day` (days
    /// since 1970-01-01: the file's modification date) when the capture has no date, and
    /// `fallback_end` (ns since the epoch: the file's modification time) where an untimed
    /// capture ends.
    pub fn clock(&self, fallback_day: u64, fallback_end: u64) -> NmeaClock {
        let Some(first) = self.first else {
            let span = self.bytes * 10 * 1_000_000_000 / UNTIMED_BAUD;
            return NmeaClock {
                timed: false,
                day_ns: 0,
                last_tod: 0,
                now: fallback_end.saturating_sub(span),
                bytes: 0,
            };
        };
        // The first line's day: the date's, less the midnights crossed before it; without a
        // date, the modification day, less every midnight of the capture.
        let day = match self.dated {
            Some((day, _)) => day.saturating_sub(self.midnights),
            None => fallback_day.saturating_sub(self.midnights),
        };
        NmeaClock {
            timed: true,
            day_ns: day * DAY_NS,
            last_tod: first,
            now: day * DAY_NS + first,
            bytes: 0,
        }
    }
}

/// Gives each line of the capture its log time (ns since the epoch), in order.
#[derive(Debug, Clone)]
pub struct NmeaClock {
    timed: bool,
    /// Midnight of the day being played.
    day_ns: u64,
    last_tod: u64,
    /// The time of the last line.
    now: u64,
    /// Untimed: the bytes before this line.
    bytes: u64,
}

impl NmeaClock {
    /// Whether the capture's own times pace it (else its bytes at [`UNTIMED_BAUD`]).
    pub fn timed(&self) -> bool {
        self.timed
    }

    /// The time of the next line (`len`: its bytes with the line end).
    pub fn line(&mut self, line: &[u8], len: u64) -> u64 {
        if !self.timed {
            let t = self.now + self.bytes * 10 * 1_000_000_000 / UNTIMED_BAUD;
            self.bytes += len;
            return t;
        }
        if let Some(tod) = line_time(line).time_of_day {
            if tod + HALF_DAY_NS < self.last_tod {
                self.day_ns += DAY_NS;
            }
            self.last_tod = tod;
            self.now = self.now.max(self.day_ns + tod);
        }
        self.now
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn with_checksum(body: &str) -> String {
        format!("${body}*{:02X}", protocols::nmea::checksum(body.as_bytes()))
    }

    fn times(lines: &[String], fallback_day: u64, fallback_end: u64) -> Vec<u64> {
        let mut survey = Survey::default();
        for l in lines {
            survey.line(l.as_bytes(), l.len() as u64 + 2);
        }
        let mut clock = survey.clock(fallback_day, fallback_end);
        lines
            .iter()
            .map(|l| clock.line(l.as_bytes(), l.len() as u64 + 2))
            .collect()
    }

    #[test]
    fn the_time_fields_of_rmc_gga_gll_and_zda() {
        let rmc =
            with_checksum("GPRMC,123519.50,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W");
        let t = line_time(rmc.as_bytes());
        assert_eq!(t.time_of_day, Some((12 * 3600 + 35 * 60 + 19) * S + S / 2));
        // 1994-03-23.
        assert_eq!(t.day, Some(8847));
        let gga = with_checksum("GNGGA,000001,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,");
        assert_eq!(line_time(gga.as_bytes()).time_of_day, Some(S));
        let gll = with_checksum("GPGLL,4916.45,N,12311.12,W,225444.123,A,A");
        assert_eq!(
            line_time(gll.as_bytes()).time_of_day,
            Some((22 * 3600 + 54 * 60 + 44) * S + 123_000_000)
        );
        let zda = with_checksum("GPZDA,201530.00,04,07,2026,00,00");
        let t = line_time(zda.as_bytes());
        assert_eq!(t.time_of_day, Some((20 * 3600 + 15 * 60 + 30) * S));
        assert_eq!(t.day, days_from_civil(2026, 7, 4));
        assert_eq!(days_from_civil(2000, 3, 1), Some(11_017));
        assert_eq!(days_from_civil(2026, 2, 29), None);
        // No fix yet (an empty time), a bad checksum, another sentence: no time.
        let empty = with_checksum("GPRMC,,V,,,,,,,,,,N");
        assert_eq!(line_time(empty.as_bytes()), LineTime::default());
        let mut bad = rmc.clone().into_bytes();
        bad[10] = b'9';
        assert_eq!(line_time(&bad), LineTime::default());
        let xdr = with_checksum("YXXDR,P,101325,P,BARO");
        assert_eq!(line_time(xdr.as_bytes()), LineTime::default());
    }

    #[test]
    fn lines_go_with_the_last_timed_sentence_on_the_first_date_across_midnight() {
        let day = days_from_civil(2026, 7, 4).unwrap();
        let midnight = day * 86_400 * S;
        let lines = vec![
            with_checksum("GPGSV,1,1,00"),
            with_checksum("GPGGA,235959.00,,,,,0,00,,,M,,M,,"),
            with_checksum("GPGSA,A,1,,,,,,,,,,,,,,,"),
            // An older time from another talker: not back in time.
            with_checksum("GLGGA,235958.00,,,,,0,00,,,M,,M,,"),
            with_checksum("GPRMC,000000.50,V,,,,,,,050726,,,N"),
            with_checksum("GPGSA,A,1,,,,,,,,,,,,,,,"),
        ];
        let t = times(&lines, 0, 0);
        // The date (5 July) is after midnight: the capture began on the 4th.
        let before = midnight + 86_399 * S;
        assert_eq!(
            t,
            [
                before,
                before,
                before,
                before,
                midnight + 86_400 * S + S / 2,
                midnight + 86_400 * S + S / 2
            ]
        );
    }

    #[test]
    fn without_a_date_the_fallback_day_and_without_times_the_bytes_at_4800_baud() {
        let lines = vec![
            with_checksum("GPGGA,120000,,,,,0,00,,,M,,M,,"),
            with_checksum("GPGGA,120001.25,,,,,0,00,,,M,,M,,"),
        ];
        assert_eq!(
            times(&lines, 3, 0),
            [
                3 * 86_400 * S + 43_200 * S,
                3 * 86_400 * S + 43_201 * S + S / 4
            ]
        );
        // 48 bytes a line with CRLF: 100 ms each at 4800 baud, ending at the fallback end.
        let lines = vec!["x".repeat(46), "y".repeat(46), "z".repeat(46)];
        let end = 1_000 * S;
        assert_eq!(
            times(&lines, 0, end),
            [end - 3 * S / 10, end - 2 * S / 10, end - S / 10]
        );
    }
}
