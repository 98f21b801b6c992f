//! Paper-style figures and a self-contained HTML report page.
//!
//! This module knows nothing about the simulation: it takes plain curves,
//! horizontal limit lines and tables, and turns them into text (SVG drawn
//! with the `plotters` SVG backend, and one HTML page).
//!
//! Behaviour on awkward input, so callers know what to expect:
//!
//! * A point whose `t` or `y` is NaN, infinite or larger in magnitude than
//!   [`MAX_ABS_VALUE`] is skipped and the curve is broken there (a gap is
//!   drawn instead of a line bridging the missing data).
//! * A series whose `t` and `y` have different lengths is a caller bug and
//!   gives [`RenderError::LengthMismatch`].
//! * An isolated point (a one-point series, or a point between two gaps)
//!   is drawn as a small dot, since a line through one point is invisible.
//! * A series with no usable point still gets a legend entry, suffixed
//!   with "(no data)".
//! * A figure with no usable point at all is **not** an error: it renders a
//!   valid plot with default axes (0 to 1, or the limit values on y if any)
//!   and a "no data" note in the middle, so one failed run does not stop a
//!   whole report from being written.
//! * Limits with a non-finite value are left out.
//! * Long series are reduced for drawing with [`decimate`], which keeps the
//!   first, last, smallest and largest sample of each pixel column, so peaks
//!   survive and an SVG stays small whatever the number of samples.

use std::collections::HashSet;
use std::fmt::Write as _;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Size in pixels used by [`render_svg`].
pub const DEFAULT_SIZE: (u32, u32) = (960, 560);

/// Smallest figure size [`render_svg_sized`] accepts; below this the axes,
/// labels and legend no longer fit.
pub const MIN_SIZE: (u32, u32) = (320, 200);

/// Values larger in magnitude than this are treated like non-finite ones.
/// Keeping a wide safety margin below `f64::MAX` means spans and margins
/// computed from the data can never overflow to infinity.
pub const MAX_ABS_VALUE: f64 = 1e300;

/// One run's curve: `y[i]` is the value at time (or abscissa) `t[i]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    pub label: String,
    pub t: Vec<f64>,
    pub y: Vec<f64>,
}

impl Series {
    pub fn new(label: impl Into<String>, t: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            t,
            y,
        }
    }
}

/// A horizontal dashed line across the whole plot, e.g. a speed limit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Limit {
    pub value: f64,
    pub label: String,
}

impl Limit {
    pub fn new(value: f64, label: impl Into<String>) -> Self {
        Self {
            value,
            label: label.into(),
        }
    }
}

/// A figure: several series overlaid (each its own colour, with a legend)
/// plus optional limit lines.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Figure {
    /// File stem, e.g. `fig4-depth`; also used as the HTML anchor.
    pub id: String,
    /// Drawn above the plot and used as the HTML caption.
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Draw the y axis increasing downwards (depth plots).
    pub invert_y: bool,
    pub series: Vec<Series>,
    pub limits: Vec<Limit>,
    /// Vertical marks at given abscissae (events on a time axis), each labelled.
    pub markers: Vec<Marker>,
}

/// A vertical dotted line across the plot at `x`, labelled at its top (an event).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Marker {
    pub x: f64,
    pub label: String,
}

impl Marker {
    pub fn new(x: f64, label: impl Into<String>) -> Self {
        Self {
            x,
            label: label.into(),
        }
    }
}

/// A table for the HTML page.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    pub caption: String,
    pub headers: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Footnotes shown under the table.
    pub notes: Vec<String>,
}

/// Why a figure could not be rendered.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "figure `{figure}`: series `{label}` has {t_len} abscissa values but {y_len} data values"
    )]
    LengthMismatch {
        figure: String,
        label: String,
        t_len: usize,
        y_len: usize,
    },
    #[error(
        "figure `{figure}`: size {width}x{height} px is below the minimum of {min_width}x{min_height} px"
    )]
    TooSmall {
        figure: String,
        width: u32,
        height: u32,
        min_width: u32,
        min_height: u32,
    },
    #[error("figure `{figure}`: plotting backend failed: {message}")]
    Backend { figure: String, message: String },
}

/// Line colours for series, chosen to stay distinguishable for the common
/// forms of colour blindness and when printed in grey.
const SERIES_PALETTE: [RGBColor; 8] = [
    RGBColor(0, 92, 171),   // blue
    RGBColor(214, 96, 0),   // orange
    RGBColor(0, 140, 100),  // green
    RGBColor(190, 50, 140), // magenta
    RGBColor(80, 170, 220), // light blue
    RGBColor(150, 110, 0),  // ochre
    RGBColor(60, 60, 60),   // dark grey
    RGBColor(230, 170, 0),  // yellow
];

/// Dashed limit lines use darker, more muted tones than the data.
const LIMIT_PALETTE: [RGBColor; 3] = [
    RGBColor(178, 24, 24),   // dark red
    RGBColor(100, 100, 100), // grey
    RGBColor(110, 60, 160),  // purple
];

const GRID_MAJOR: RGBColor = RGBColor(205, 205, 205);
const GRID_MINOR: RGBColor = RGBColor(238, 238, 238);
const FONT: &str = "sans-serif";
/// Requested number of labelled ticks; plotters may use fewer.
const X_TICKS: usize = 10;
const Y_TICKS: usize = 8;

/// Render a figure as SVG text at [`DEFAULT_SIZE`].
pub fn render_svg(fig: &Figure) -> Result<String, RenderError> {
    render_svg_sized(fig, DEFAULT_SIZE)
}

/// Render a figure as SVG text at a given size in pixels.
pub fn render_svg_sized(fig: &Figure, size: (u32, u32)) -> Result<String, RenderError> {
    if size.0 < MIN_SIZE.0 || size.1 < MIN_SIZE.1 {
        return Err(RenderError::TooSmall {
            figure: fig.id.clone(),
            width: size.0,
            height: size.1,
            min_width: MIN_SIZE.0,
            min_height: MIN_SIZE.1,
        });
    }
    for s in &fig.series {
        if s.t.len() != s.y.len() {
            return Err(RenderError::LengthMismatch {
                figure: fig.id.clone(),
                label: s.label.clone(),
                t_len: s.t.len(),
                y_len: s.y.len(),
            });
        }
    }

    let runs: Vec<Vec<Vec<(f64, f64)>>> = fig.series.iter().map(usable_runs).collect();
    let ranges = axis_ranges(fig, &runs);

    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        let backend_err = |e: &dyn std::fmt::Display| RenderError::Backend {
            figure: fig.id.clone(),
            message: e.to_string(),
        };
        draw_figure(&root, fig, &runs, &ranges).map_err(|e| backend_err(&e))?;
        root.present().map_err(|e| backend_err(&e))?;
    }
    Ok(buf)
}

/// Axis ranges chosen for a figure, before any inversion.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisRanges {
    x: (f64, f64),
    y: (f64, f64),
    has_data: bool,
}

fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_ABS_VALUE
}

/// Split a series into runs of consecutive usable points.
fn usable_runs(s: &Series) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut current = Vec::new();
    for (&t, &y) in s.t.iter().zip(&s.y) {
        if usable(t) && usable(y) {
            current.push((t, y));
        } else if !current.is_empty() {
            runs.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        runs.push(current);
    }
    runs
}

fn extent(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// Widen `[lo, hi]` by `frac` of its span on each side; give a degenerate
/// (constant) range a visible height around its value.
fn padded(lo: f64, hi: f64, frac: f64) -> (f64, f64) {
    // Below this, differences are noise for any physical quantity, and the
    // tick computation in plotters starts to lose precision.
    const TINY: f64 = 1e-100;
    let magnitude = lo.abs().max(hi.abs());
    let span = hi - lo;
    if span <= magnitude * 1e-9 || span < TINY {
        let centre = lo / 2.0 + hi / 2.0;
        let half = if magnitude > TINY {
            magnitude * 0.1
        } else {
            1.0
        };
        (centre - half, centre + half)
    } else {
        (lo - span * frac, hi + span * frac)
    }
}

fn axis_ranges(fig: &Figure, runs: &[Vec<Vec<(f64, f64)>>]) -> AxisRanges {
    let points = || runs.iter().flatten().flatten();
    let x = extent(points().map(|p| p.0));
    let limit_values = fig.limits.iter().map(|l| l.value).filter(|v| usable(*v));
    let y = extent(points().map(|p| p.1).chain(limit_values));
    AxisRanges {
        x: x.map_or((0.0, 1.0), |(lo, hi)| padded(lo, hi, 0.02)),
        y: y.map_or((0.0, 1.0), |(lo, hi)| padded(lo, hi, 0.06)),
        has_data: x.is_some(),
    }
}

/// Reduce `points` for drawing on `columns` pixel columns spanning
/// `x_min..x_max`.
///
/// Consecutive points that fall in the same column are replaced by at most
/// four of them, in their original order: the first, the smallest, the
/// largest and the last. Every local extreme therefore survives, in
/// particular the global minimum and maximum, and the line still joins
/// correctly to the neighbouring columns. Input that is short enough to
/// draw as it is (at most two points per column) is returned unchanged.
///
/// Points are expected in increasing `x`; unsorted input is still handled
/// correctly but is reduced less.
pub fn decimate(points: &[(f64, f64)], x_min: f64, x_max: f64, columns: usize) -> Vec<(f64, f64)> {
    if columns == 0 || points.len() <= 2 * columns {
        return points.to_vec();
    }
    let span = x_max - x_min;
    let last_column = (columns - 1) as f64;
    let column_of = |x: f64| -> usize {
        if span > 0.0 && span.is_finite() {
            ((x - x_min) / span * columns as f64)
                .floor()
                .clamp(0.0, last_column) as usize
        } else {
            0
        }
    };

    let mut out = Vec::with_capacity(4 * columns + 4);
    let mut flush = |first: usize, min: usize, max: usize, last: usize| {
        let mut picks = [first, min, max, last];
        picks.sort_unstable();
        let mut previous = None;
        for i in picks {
            if previous != Some(i) {
                out.push(points[i]);
                previous = Some(i);
            }
        }
    };

    let mut column = column_of(points[0].0);
    let (mut first, mut min, mut max) = (0, 0, 0);
    for (i, &(x, y)) in points.iter().enumerate().skip(1) {
        let c = column_of(x);
        if c != column {
            flush(first, min, max, i - 1);
            column = c;
            (first, min, max) = (i, i, i);
        } else {
            if y < points[min].1 {
                min = i;
            }
            if y > points[max].1 {
                max = i;
            }
        }
    }
    flush(first, min, max, points.len() - 1);
    out
}

/// Text handed to plotters: control characters (newlines included, which
/// the legend would otherwise split on) become spaces so the SVG stays a
/// well-formed single-line label.
fn plain(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    fig: &Figure,
    runs: &[Vec<Vec<(f64, f64)>>],
    ranges: &AxisRanges,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;

    let (x0, x1) = ranges.x;
    let (y0, y1) = ranges.y;
    // plotters maps a reversed range the other way round, and computes
    // its ticks from the sorted ends, so inverting is just swapping.
    let y_range = if fig.invert_y { y1..y0 } else { y0..y1 };

    let x_ticks = TickFormat::new(ranges.x, X_TICKS);
    let y_ticks = TickFormat::new(ranges.y, Y_TICKS);
    // Room for the widest y tick label (about 8.5 px a character at 14 px)
    // plus the tick marks and the rotated axis description.
    let y_label_area = (y_ticks.widest as f64 * 8.5).round() as u32 + 48;
    let x_format = |v: &f64| x_ticks.format(*v);
    let y_format = |v: &f64| y_ticks.format(*v);

    let mut chart = ChartBuilder::on(root)
        .caption(plain(&fig.title), (FONT, 22))
        .margin(12)
        .margin_right(28)
        .x_label_area_size(52)
        .y_label_area_size(y_label_area)
        .build_cartesian_2d(x0..x1, y_range)?;

    chart
        .configure_mesh()
        .x_desc(plain(&fig.x_label))
        .y_desc(plain(&fig.y_label))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .axis_style(BLACK.stroke_width(1))
        .bold_line_style(GRID_MAJOR.stroke_width(1))
        .light_line_style(GRID_MINOR.stroke_width(1))
        .max_light_lines(4)
        .x_labels(X_TICKS)
        .y_labels(Y_TICKS)
        .x_label_formatter(&x_format)
        .y_label_formatter(&y_format)
        .draw()?;

    let (pixels_x, _) = chart.plotting_area().get_pixel_range();
    let columns = usize::try_from(pixels_x.end - pixels_x.start)
        .unwrap_or(1)
        .max(1);

    // Pixel positions of everything drawn, to place the legend where it
    // hides the least.
    let mut drawn: Vec<(i32, i32)> = Vec::new();
    // Legend label lengths, to size the legend box for that placement.
    let mut legend_labels: Vec<usize> = Vec::new();

    for (index, (series, series_runs)) in fig.series.iter().zip(runs).enumerate() {
        let style = SERIES_PALETTE[index % SERIES_PALETTE.len()].stroke_width(2);
        let label = if series_runs.is_empty() {
            format!("{} (no data)", plain(&series.label))
        } else {
            plain(&series.label)
        };
        let legend = move |(x, y): (i32, i32)| PathElement::new([(x, y), (x + 22, y)], style);
        legend_labels.push(label.chars().count());

        if series_runs.is_empty() {
            chart
                .draw_series(LineSeries::new(std::iter::empty::<(f64, f64)>(), style))?
                .label(label)
                .legend(legend);
            continue;
        }
        let mut label = Some(label);
        for run in series_runs {
            let points = decimate(run, x0, x1, columns);
            drawn.extend(points.iter().map(|p| chart.backend_coord(p)));
            let line = if points.len() == 1 {
                LineSeries::new(points, style.filled()).point_size(3)
            } else {
                LineSeries::new(points, style)
            };
            let annotation = chart.draw_series(line)?;
            if let Some(label) = label.take() {
                annotation.label(label).legend(legend);
            }
        }
    }

    let usable_limits = fig.limits.iter().filter(|l| usable(l.value));
    for (index, limit) in usable_limits.enumerate() {
        let style = LIMIT_PALETTE[index % LIMIT_PALETTE.len()].stroke_width(2);
        let label = plain(&limit.label);
        legend_labels.push(label.chars().count());
        let left = chart.backend_coord(&(x0, limit.value));
        let right = chart.backend_coord(&(x1, limit.value));
        drawn.extend((left.0..=right.0).step_by(4).map(|x| (x, left.1)));
        chart
            .draw_series(DashedLineSeries::new(
                [(x0, limit.value), (x1, limit.value)],
                10,
                6,
                style,
            ))?
            .label(label)
            .legend(move |(x, y)| DashedPathElement::new([(x, y), (x + 22, y)], 7, 4, style));
    }

    // Event marks: a thin dotted line each, labels staggered down the top of the plot so that
    // neighbours do not print over each other. Marks outside the axis are left out.
    let mark_style = RGBColor(90, 90, 90).stroke_width(1);
    let usable_markers = fig
        .markers
        .iter()
        .filter(|m| usable(m.x) && m.x >= x0.min(x1) && m.x <= x0.max(x1));
    let (y_top, y_bottom) = if fig.invert_y { (y0, y1) } else { (y1, y0) };
    for (index, marker) in usable_markers.enumerate() {
        chart.draw_series(DashedLineSeries::new(
            [(marker.x, y_bottom), (marker.x, y_top)],
            2,
            3,
            mark_style,
        ))?;
        let (px, py) = chart.backend_coord(&(marker.x, y_top));
        let style = TextStyle::from((FONT, 11).into_font()).color(&RGBColor(60, 60, 60));
        root.draw(&Text::new(
            plain(&marker.label),
            (px + 3, py + 2 + (index % 5) as i32 * 13),
            style,
        ))?;
    }

    if !ranges.has_data {
        let centre = (x0 / 2.0 + x1 / 2.0, y0 / 2.0 + y1 / 2.0);
        let style = TextStyle::from((FONT, 20).into_font())
            .color(&RGBColor(120, 120, 120))
            .pos(Pos::new(HPos::Center, VPos::Center));
        chart
            .plotting_area()
            .draw(&Text::new("no data", centre, style))?;
    }

    if !legend_labels.is_empty() {
        let (px, py) = chart.plotting_area().get_pixel_range();
        let position = quietest_corner(
            &drawn,
            (px.start, px.end),
            (py.start, py.end),
            &legend_labels,
        );
        chart
            .configure_series_labels()
            .position(position)
            .margin(10)
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.88))
            .border_style(RGBColor(150, 150, 150))
            .draw()?;
    }
    Ok(())
}

/// Tick label formatting matched to the tick spacing plotters will use, so
/// labels carry just the decimals the spacing needs ("0.2", "50", "1.5e7")
/// rather than a fixed number of them.
struct TickFormat {
    decimals: usize,
    scientific: bool,
    /// Length in characters of the longest tick label.
    widest: usize,
}

impl TickFormat {
    fn new(range: (f64, f64), ticks: usize) -> Self {
        let ticks_at = RangedCoordf64::from(range.0..range.1).key_points(ticks);
        let step = ticks_at
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .filter(|d| *d > 0.0)
            .fold(f64::INFINITY, f64::min);
        let magnitude = range.0.abs().max(range.1.abs());
        let scientific = !(1e-4..1e7).contains(&magnitude);
        let decimals = if !step.is_finite() {
            1
        } else if scientific {
            // Significant digits beyond the leading one that still change
            // from one tick to the next.
            (magnitude.log10().floor() - step.log10().floor()).clamp(0.0, 6.0) as usize
        } else {
            // Ticks step by 1, 2 or 5 times a power of ten, so the digits
            // of the step's leading place are enough; the small slack
            // absorbs rounding in steps such as 0.1.
            (-step.log10() - 1e-6).ceil().clamp(0.0, 12.0) as usize
        };
        let mut format = Self {
            decimals,
            scientific,
            widest: 0,
        };
        format.widest = ticks_at
            .iter()
            .map(|v| format.format(*v).chars().count())
            .max()
            .unwrap_or(3);
        format
    }

    fn format(&self, value: f64) -> String {
        // Adding 0.0 turns -0.0 into 0.0, so no "-0" label appears.
        let value = value + 0.0;
        if self.scientific && value != 0.0 {
            format!("{:.*e}", self.decimals, value)
        } else {
            let text = format!("{:.*}", self.decimals, value);
            match text.strip_prefix('-') {
                Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_owned(),
                _ => text,
            }
        }
    }
}

/// Pick the corner of the plotting area where a legend of the given label
/// lengths would cover the fewest drawn points. Ties go to the upper
/// right, then upper left, lower right, lower left.
fn quietest_corner(
    drawn: &[(i32, i32)],
    x: (i32, i32),
    y: (i32, i32),
    label_lengths: &[usize],
) -> SeriesLabelPosition {
    // Rough legend box for 14 px sans-serif text: about 8 px per character
    // plus the sample line, 20 px per row, and the legend margin.
    let longest = label_lengths.iter().copied().max().unwrap_or(0);
    let width = i32::try_from(longest.saturating_mul(8))
        .unwrap_or(i32::MAX / 2)
        .saturating_add(60);
    let height = i32::try_from(label_lengths.len().saturating_mul(20))
        .unwrap_or(i32::MAX / 2)
        .saturating_add(24);

    let corners = [
        (
            SeriesLabelPosition::UpperRight,
            x.1 - width,
            x.1,
            y.0,
            y.0 + height,
        ),
        (
            SeriesLabelPosition::UpperLeft,
            x.0,
            x.0 + width,
            y.0,
            y.0 + height,
        ),
        (
            SeriesLabelPosition::LowerRight,
            x.1 - width,
            x.1,
            y.1 - height,
            y.1,
        ),
        (
            SeriesLabelPosition::LowerLeft,
            x.0,
            x.0 + width,
            y.1 - height,
            y.1,
        ),
    ];
    let mut best = None;
    for (position, left, right, top, bottom) in corners {
        let covered = drawn
            .iter()
            .filter(|(px, py)| (left..=right).contains(px) && (top..=bottom).contains(py))
            .count();
        if best.as_ref().is_none_or(|(_, fewest)| covered < *fewest) {
            best = Some((position, covered));
        }
    }
    best.map_or(SeriesLabelPosition::UpperRight, |(position, _)| position)
}

/// Escape text for use in HTML element content and in quoted attributes.
pub fn escape_html(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            other => out.push(other),
        }
    }
    out
}

/// A value usable as an HTML `id`: letters, digits, `-` and `_` kept, every
/// other character replaced by `-`.
fn html_id(s: &str) -> String {
    s.trim()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '-'
            }
        })
        .collect()
}

/// Give every anchor a distinct id, falling back to `fallback` when the
/// requested one is empty.
fn unique_id(used: &mut HashSet<String>, wanted: &str, fallback: String) -> String {
    let base = match html_id(wanted) {
        id if id.is_empty() => fallback,
        id => id,
    };
    let mut id = base.clone();
    let mut n = 2;
    while !used.insert(id.clone()) {
        id = format!("{base}-{n}");
        n += 1;
    }
    id
}

/// The markup to inline for a figure's SVG text.
///
/// SVG text (as made by [`render_svg`]) is inlined as it is, minus any XML
/// declaration or doctype, which have no place inside an HTML page. Any
/// other text (for instance an error message passed instead of a figure)
/// is shown escaped, and empty text says the figure was not rendered.
fn figure_body(svg: &str) -> String {
    let mut body = svg.trim_start();
    loop {
        let prolog = body.starts_with("<?xml") || body.starts_with("<!DOCTYPE");
        match (prolog, body.find('>')) {
            (true, Some(end)) => body = body[end + 1..].trim_start(),
            _ => break,
        }
    }
    let body = body.trim_end();
    if body.starts_with("<svg") {
        body.to_owned()
    } else if body.is_empty() {
        "<p class=\"missing\">(figure not rendered)</p>".to_owned()
    } else {
        format!("<pre class=\"missing\">{}</pre>", escape_html(body))
    }
}

fn looks_numeric(cell: &str) -> bool {
    let cell = cell.trim();
    !cell.is_empty() && cell.parse::<f64>().is_ok()
}

const CSS: &str = "
body { margin: 0; background: #f4f5f7; color: #1d2329;
  font: 16px/1.5 system-ui, -apple-system, 'Segoe UI', Roboto, 'Helvetica Neue', Arial, sans-serif; }
main { max-width: 1040px; margin: 0 auto; padding: 24px 28px 64px; background: #fff;
  box-shadow: 0 0 0 1px #e1e4e8; min-height: 100vh; box-sizing: border-box; }
h1 { font-size: 1.8em; margin: 0.4em 0 0.6em; border-bottom: 2px solid #1d2329; padding-bottom: 0.2em; }
h2 { font-size: 1.3em; margin: 1.8em 0 0.6em; border-bottom: 1px solid #d0d4d9; padding-bottom: 0.15em; }
p { margin: 0.5em 0; }
nav ul { margin: 0.3em 0; padding-left: 1.4em; }
a { color: #0b5cab; text-decoration: none; }
a:hover { text-decoration: underline; }
figure { margin: 1.4em 0; padding: 0; }
figure svg { display: block; max-width: 100%; height: auto; margin: 0 auto; border: 1px solid #e1e4e8; }
figcaption { margin-top: 0.4em; font-size: 0.95em; color: #444; text-align: center; }
.missing { padding: 1em; background: #fff4f4; border: 1px solid #e6b8b8; color: #7a1f1f;
  white-space: pre-wrap; font-size: 0.9em; }
.table-block { margin: 1.4em 0; overflow-x: auto; }
table { border-collapse: collapse; font-size: 0.92em; min-width: 50%; }
caption { caption-side: top; text-align: left; font-weight: 600; padding: 0 0 0.4em; }
th, td { padding: 0.35em 0.8em; border-bottom: 1px solid #dde1e5; text-align: left; vertical-align: top; }
thead th { border-bottom: 2px solid #1d2329; background: #f7f8fa; }
tbody tr:nth-child(even) { background: #fafbfc; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
ul.notes { margin: 0.5em 0 0; padding-left: 1.2em; font-size: 0.88em; color: #50575e; }
";

/// Render one self-contained HTML page: title, introduction paragraphs,
/// figures (their SVG text inlined, captioned with the figure title) and
/// tables. Every caller string is HTML-escaped except the SVG text, which
/// is inlined as markup (see the module notes); the page loads nothing
/// from outside.
pub fn render_html(
    title: &str,
    intro: &[String],
    figures: &[(Figure, String)],
    tables: &[Table],
) -> String {
    let mut used_ids = HashSet::new();
    let figure_ids: Vec<String> = figures
        .iter()
        .enumerate()
        .map(|(i, (fig, _))| unique_id(&mut used_ids, &fig.id, format!("figure-{}", i + 1)))
        .collect();
    let table_ids: Vec<String> = (1..=tables.len())
        .map(|i| unique_id(&mut used_ids, "", format!("table-{i}")))
        .collect();

    let mut page = String::new();
    // Writing into a String cannot fail, so the fmt::Results are ignored.
    let _ = write!(
        page,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<main>\n<h1>{}</h1>\n",
        escape_html(title),
        escape_html(title),
    );
    for paragraph in intro {
        let _ = writeln!(page, "<p>{}</p>", escape_html(paragraph));
    }

    if figures.len() + tables.len() > 1 {
        page.push_str("<nav>\n<h2>Contents</h2>\n<ul>\n");
        for ((fig, _), id) in figures.iter().zip(&figure_ids) {
            let _ = writeln!(
                page,
                "<li><a href=\"#{id}\">{}</a></li>",
                escape_html(&fig.title)
            );
        }
        for (table, id) in tables.iter().zip(&table_ids) {
            let _ = writeln!(
                page,
                "<li><a href=\"#{id}\">{}</a></li>",
                escape_html(&table.caption)
            );
        }
        page.push_str("</ul>\n</nav>\n");
    }

    if !figures.is_empty() {
        page.push_str("<section class=\"figures\">\n<h2>Figures</h2>\n");
        for ((fig, svg), id) in figures.iter().zip(&figure_ids) {
            let _ = write!(
                page,
                "<figure id=\"{id}\">\n{}\n<figcaption>{}</figcaption>\n</figure>\n",
                figure_body(svg),
                escape_html(&fig.title),
            );
        }
        page.push_str("</section>\n");
    }

    if !tables.is_empty() {
        page.push_str("<section class=\"tables\">\n<h2>Tables</h2>\n");
        for (table, id) in tables.iter().zip(&table_ids) {
            write_table(&mut page, table, id);
        }
        page.push_str("</section>\n");
    }

    page.push_str("</main>\n</body>\n</html>\n");
    page
}

/// Append one table. Short rows (and a short header) are padded with
/// empty cells so the table stays rectangular; numeric cells are
/// right-aligned.
fn write_table(page: &mut String, table: &Table, id: &str) {
    let columns = table
        .rows
        .iter()
        .map(Vec::len)
        .chain([table.headers.len()])
        .max()
        .unwrap_or(0);

    let _ = write!(
        page,
        "<div class=\"table-block\" id=\"{id}\">\n<table>\n<caption>{}</caption>\n",
        escape_html(&table.caption)
    );
    if !table.headers.is_empty() {
        page.push_str("<thead>\n<tr>");
        for i in 0..columns {
            let header = table.headers.get(i).map_or("", String::as_str);
            let _ = write!(page, "<th scope=\"col\">{}</th>", escape_html(header));
        }
        page.push_str("</tr>\n</thead>\n");
    }
    page.push_str("<tbody>\n");
    for row in &table.rows {
        page.push_str("<tr>");
        for i in 0..columns {
            let cell = row.get(i).map_or("", String::as_str);
            let class = if looks_numeric(cell) {
                " class=\"num\""
            } else {
                ""
            };
            let _ = write!(page, "<td{class}>{}</td>", escape_html(cell));
        }
        page.push_str("</tr>\n");
    }
    page.push_str("</tbody>\n</table>\n");
    if !table.notes.is_empty() {
        page.push_str("<ul class=\"notes\">\n");
        for note in &table.notes {
            let _ = writeln!(page, "<li>{}</li>", escape_html(note));
        }
        page.push_str("</ul>\n");
    }
    page.push_str("</div>\n");
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(n: usize, dt: f64) -> Vec<f64> {
        (0..n).map(|i| i as f64 * dt).collect()
    }

    fn two_run_figure() -> Figure {
        let t = ramp(200, 0.5);
        Figure {
            id: "fig-test".into(),
            title: "Figure 9: speed against time".into(),
            x_label: "time (s)".into(),
            y_label: "speed (m/s)".into(),
            invert_y: false,
            markers: Vec::new(),
            series: vec![
                Series::new(
                    "run A",
                    t.clone(),
                    t.iter().map(|x| (x * 0.1).sin()).collect(),
                ),
                Series::new(
                    "run B",
                    t.clone(),
                    t.iter().map(|x| (x * 0.1).cos()).collect(),
                ),
            ],
            limits: vec![Limit::new(0.6, "0.6 m/s limit")],
        }
    }

    #[test]
    fn svg_contains_title_labels_and_limit() {
        let svg = render_svg(&two_run_figure()).unwrap();
        assert!(svg.starts_with("<svg"));
        assert!(svg.trim_end().ends_with("</svg>"));
        for text in [
            "Figure 9: speed against time",
            "run A",
            "run B",
            "0.6 m/s limit",
        ] {
            assert!(svg.contains(text), "missing {text:?}");
        }
        assert!(svg.contains("time (s)") && svg.contains("speed (m/s)"));
    }

    #[test]
    fn decimation_keeps_global_extremes() {
        let n = 100_000;
        let t = ramp(n, 0.001);
        let mut y: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1000) as f64 * 1e-3).collect();
        y[33_333] = 50.0;
        y[77_777] = -40.0;
        let points: Vec<(f64, f64)> = t.iter().copied().zip(y.iter().copied()).collect();

        let reduced = decimate(&points, 0.0, t[n - 1], 800);
        assert!(reduced.len() <= 4 * 800, "{} points kept", reduced.len());
        assert!(reduced.contains(&points[33_333]));
        assert!(reduced.contains(&points[77_777]));
        assert_eq!(reduced.first(), points.first());
        assert_eq!(reduced.last(), points.last());
        assert!(reduced.windows(2).all(|w| w[0].0 < w[1].0), "order kept");
    }

    #[test]
    fn decimation_leaves_short_input_alone() {
        let points = vec![(0.0, 1.0), (1.0, 3.0), (2.0, 2.0)];
        assert_eq!(decimate(&points, 0.0, 2.0, 800), points);
        assert_eq!(decimate(&points, 0.0, 2.0, 0), points);
    }

    #[test]
    fn long_series_give_a_small_svg() {
        let n = 100_000;
        let t = ramp(n, 0.01);
        let series = (0..4)
            .map(|k| {
                let y = t
                    .iter()
                    .map(|x| (x * (1.0 + k as f64)).sin() + 0.3 * (x * 37.0).sin())
                    .collect();
                Series::new(format!("run {k}"), t.clone(), y)
            })
            .collect();
        let fig = Figure {
            id: "long".into(),
            title: "long".into(),
            series,
            ..Figure::default()
        };
        let svg = render_svg(&fig).unwrap();
        assert!(svg.len() < 300_000, "SVG is {} bytes", svg.len());
    }

    #[test]
    fn markers_are_drawn_with_their_labels_and_off_axis_ones_left_out() {
        let mut fig = two_run_figure();
        fig.markers = vec![
            Marker::new(fig.series[0].t[3], "breakout <board>"),
            Marker::new(1e9, "far away"),
        ];
        let svg = render_svg(&fig).unwrap();
        assert!(svg.contains("breakout &lt;board&gt;"));
        assert!(!svg.contains("far away"));
    }

    #[test]
    fn svg_text_is_escaped() {
        let mut fig = two_run_figure();
        fig.series[0].label = "<script>alert(1)</script>".into();
        fig.title = "a & b \"quoted\"".into();
        let svg = render_svg(&fig).unwrap();
        assert!(!svg.contains("<script"));
        assert!(svg.contains("&lt;script&gt;alert(1)&lt;/script&gt;"));
        assert!(svg.contains("a &amp; b &quot;quoted&quot;"));
    }

    #[test]
    fn non_finite_points_are_skipped_without_panic() {
        let fig = Figure {
            id: "nan".into(),
            title: "nan".into(),
            series: vec![
                Series::new(
                    "holes",
                    vec![0.0, 1.0, f64::NAN, 3.0, 4.0, 5.0, 6.0],
                    vec![1.0, f64::INFINITY, 2.0, 3.0, f64::NAN, 4.0, -f64::INFINITY],
                ),
                Series::new("all nan", vec![f64::NAN; 3], vec![f64::NAN; 3]),
            ],
            limits: vec![Limit::new(f64::NAN, "bad limit")],
            ..Figure::default()
        };
        let runs = usable_runs(&fig.series[0]);
        assert_eq!(
            runs,
            vec![vec![(0.0, 1.0)], vec![(3.0, 3.0)], vec![(5.0, 4.0)]]
        );
        let svg = render_svg(&fig).unwrap();
        assert!(svg.contains("all nan (no data)"));
        assert!(!svg.contains("bad limit"));
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
    }

    /// Documented choice: an empty figure is a valid plot, not an error.
    #[test]
    fn empty_figure_is_a_valid_plot_marked_no_data() {
        let fig = Figure {
            id: "empty".into(),
            title: "nothing here".into(),
            ..Figure::default()
        };
        let svg = render_svg(&fig).unwrap();
        assert!(svg.contains("nothing here"));
        assert!(svg.contains("no data"));

        let fig = Figure {
            series: vec![Series::new("empty run", vec![], vec![])],
            limits: vec![Limit::new(0.6, "limit")],
            ..fig
        };
        let svg = render_svg(&fig).unwrap();
        assert!(svg.contains("empty run (no data)") && svg.contains("limit"));
    }

    #[test]
    fn degenerate_and_extreme_data_do_not_panic() {
        let cases: Vec<(Vec<f64>, Vec<f64>)> = vec![
            (vec![2.0], vec![5.0]),
            (vec![0.0, 1.0, 2.0], vec![0.6, 0.6, 0.6]),
            (vec![0.0, 1.0], vec![0.0, 0.0]),
            (vec![3.0, 3.0, 3.0], vec![1.0, 2.0, 3.0]),
            (vec![0.0, 1.0], vec![-1e300, 1e300]),
            (vec![0.0, 1.0], vec![1e-310, 2e-310]),
            (vec![0.0, 1.0], vec![1e9, 1e9 + 1e-3]),
            (vec![5.0, 1.0, 3.0, 2.0], vec![1.0, 4.0, 2.0, 3.0]),
        ];
        for (t, y) in cases {
            for invert_y in [false, true] {
                let fig = Figure {
                    id: "edge".into(),
                    title: "edge".into(),
                    invert_y,
                    series: vec![Series::new("s", t.clone(), y.clone())],
                    ..Figure::default()
                };
                let svg = render_svg(&fig).unwrap_or_else(|e| panic!("{t:?} {y:?}: {e}"));
                assert!(svg.contains("edge"));
            }
        }
    }

    #[test]
    fn ranges_cover_data_and_limits_with_margin() {
        let fig = two_run_figure();
        let runs: Vec<_> = fig.series.iter().map(usable_runs).collect();
        let r = axis_ranges(&fig, &runs);
        assert!(r.has_data);
        assert!(r.x.0 < 0.0 && r.x.1 > 99.5);
        assert!(r.y.0 < -1.0 + 1e-3 && r.y.1 > 1.0 - 1e-3);

        let fig = Figure {
            series: vec![Series::new("flat", vec![0.0, 10.0], vec![0.2, 0.2])],
            limits: vec![Limit::new(3.0, "high limit")],
            ..Figure::default()
        };
        let runs: Vec<_> = fig.series.iter().map(usable_runs).collect();
        let r = axis_ranges(&fig, &runs);
        assert!(r.y.0 < 0.2 && r.y.1 > 3.0, "{r:?}");

        assert_eq!(padded(0.0, 0.0, 0.05), (-1.0, 1.0));
        let (lo, hi) = padded(0.6, 0.6, 0.05);
        assert!(lo < 0.6 && hi > 0.6);
    }

    #[test]
    fn tick_labels_use_the_decimals_the_spacing_needs() {
        let f = TickFormat::new((-0.05, 1.05), Y_TICKS);
        assert_eq!(
            (f.format(0.2), f.format(0.30000000000000004)),
            ("0.2".into(), "0.3".into())
        );
        assert_eq!(f.format(-0.0), "0.0");
        let f = TickFormat::new((0.0, 250.0), Y_TICKS);
        assert_eq!(f.format(50.0), "50");
        let f = TickFormat::new((0.0, 5e7), Y_TICKS);
        assert!(f.scientific);
        assert_eq!(f.format(2e7), "2e7");
        assert_eq!(f.format(0.0), "0");
        let f = TickFormat::new((0.0012, 0.0018), Y_TICKS);
        assert_eq!(f.format(0.0015), "0.0015");
    }

    #[test]
    fn bad_input_gives_errors() {
        let mut fig = two_run_figure();
        assert!(matches!(
            render_svg_sized(&fig, (100, 100)),
            Err(RenderError::TooSmall { .. })
        ));
        fig.series[1].y.pop();
        let err = render_svg(&fig).unwrap_err();
        assert!(matches!(
            err,
            RenderError::LengthMismatch {
                t_len: 200,
                y_len: 199,
                ..
            }
        ));
        assert!(err.to_string().contains("run B"));
    }

    #[test]
    fn control_characters_are_flattened() {
        let mut fig = two_run_figure();
        fig.series[0].label = "two\nlines\u{0}".into();
        let svg = render_svg(&fig).unwrap();
        assert!(svg.contains("two lines "));
        assert!(!svg.contains('\u{0}'));
    }

    #[test]
    fn html_escapes_every_caller_string() {
        let mut fig = two_run_figure();
        fig.id = "<script>id".into();
        fig.title = "<script>fig</script>".into();
        let table = Table {
            caption: "<script>x</script>".into(),
            headers: vec!["<b>h</b>".into()],
            rows: vec![vec!["<img src=x onerror=alert(1)>".into()]],
            notes: vec!["note <script>".into()],
        };
        let html = render_html(
            "<script>title</script>",
            &["intro <script> & \"more\"".to_owned()],
            &[(fig, "not svg <script>".to_owned())],
            &[table],
        );
        assert!(!html.contains("<script"));
        assert!(!html.contains("<img"));
        assert!(!html.contains("<b>"));
        assert!(html.contains("<title>&lt;script&gt;title&lt;/script&gt;</title>"));
        assert!(html.contains("intro &lt;script&gt; &amp; &quot;more&quot;"));
        assert!(html.contains("&lt;img src=x onerror=alert(1)&gt;"));
        assert!(html.contains("<figure id=\"-script-id\">"));
        assert_eq!(
            escape_html("<a href='x'>&</a>"),
            "&lt;a href=&#39;x&#39;&gt;&amp;&lt;/a&gt;"
        );
    }

    #[test]
    fn html_page_structure() {
        let fig = two_run_figure();
        let svg = format!("<?xml version=\"1.0\"?>\n{}", render_svg(&fig).unwrap());
        let mut second = fig.clone();
        second.title = "Figure 10: failed".into();
        let table = Table {
            caption: "Table 1: summary".into(),
            headers: vec!["run".into(), "max speed (m/s)".into()],
            rows: vec![vec!["A".into(), "0.58".into()], vec!["B".into()]],
            notes: vec!["Limit is 0.6 m/s.".into()],
        };
        let html = render_html(
            "Salvage report",
            &["First paragraph.".to_owned()],
            &[(fig, svg), (second, "render failed: <boom>".to_owned())],
            &[table],
        );
        assert!(html.starts_with("<!DOCTYPE html>"));
        assert!(!html.contains("<?xml"));
        assert!(html.contains("<figure id=\"fig-test\">\n<svg"));
        assert!(
            html.contains("<figure id=\"fig-test-2\">"),
            "duplicate ids made unique"
        );
        assert!(html.contains("<figcaption>Figure 9: speed against time</figcaption>"));
        assert!(html.contains("<pre class=\"missing\">render failed: &lt;boom&gt;</pre>"));
        assert!(html.contains("<caption>Table 1: summary</caption>"));
        assert!(html.contains("<th scope=\"col\">max speed (m/s)</th>"));
        assert!(html.contains("<td class=\"num\">0.58</td>"));
        assert!(
            html.contains("<tr><td>B</td><td></td></tr>"),
            "short row padded"
        );
        assert!(html.contains("<li>Limit is 0.6 m/s.</li>"));
        assert!(html.contains("<a href=\"#table-1\">Table 1: summary</a>"));
        assert!(
            !html.contains("src=") && !html.contains("href=\"http"),
            "no external loads"
        );
        assert!(!html.contains("<link") && !html.contains("<script") && !html.contains("@import"));
    }

    /// Writes an example figure and page for looking at by eye:
    /// `REPORT_EXAMPLE_DIR=/tmp cargo test -p bench write_example -- --ignored`
    #[test]
    #[ignore = "writes files; run by hand to inspect the rendering"]
    fn write_example() {
        let dir = std::env::var_os("REPORT_EXAMPLE_DIR")
            .map_or_else(std::env::temp_dir, std::path::PathBuf::from);
        let n = 60_000;
        let t = ramp(n, 0.001);
        let mut series: Vec<Series> = (0..3)
            .map(|k| {
                let gain = 0.5 + 0.25 * k as f64;
                let y = t
                    .iter()
                    .map(|x| {
                        gain * (1.0 - (-x / 8.0).exp()) * 0.8
                            + 0.03 * (x * (1.5 + k as f64)).sin()
                            + if k == 2 { 0.04 * (x * 60.0).sin() } else { 0.0 }
                    })
                    .collect();
                Series::new(format!("run {} (gain {gain:.2})", k + 1), t.clone(), y)
            })
            .collect();
        series[1].y[42_000] = 0.95; // a one-sample spike that must stay visible
        let speed = Figure {
            id: "fig3-speed".into(),
            title: "Figure 3: descent speed against time".into(),
            x_label: "time (s)".into(),
            y_label: "descent speed (m/s)".into(),
            invert_y: false,
            markers: Vec::new(),
            series,
            limits: vec![
                Limit::new(0.6, "0.6 m/s limit"),
                Limit::new(0.3, "0.3 m/s landing"),
            ],
        };
        let depth = Figure {
            id: "fig4-depth".into(),
            title: "Figure 4: depth against time".into(),
            x_label: "time (s)".into(),
            y_label: "depth (m)".into(),
            invert_y: true,
            markers: Vec::new(),
            series: vec![
                Series::new(
                    "run 1",
                    t.clone(),
                    t.iter().map(|x| 2.0 + 0.5 * x).collect(),
                ),
                Series::new(
                    "run 2",
                    t.clone(),
                    t.iter().map(|x| 2.0 + 0.4 * x * x / 6.0).collect(),
                ),
            ],
            limits: vec![Limit::new(30.0, "seabed 30 m")],
        };
        let mut figures = Vec::new();
        for fig in [speed, depth] {
            let svg = render_svg(&fig).unwrap();
            std::fs::write(dir.join(format!("{}.svg", fig.id)), &svg).unwrap();
            figures.push((fig, svg));
        }
        let table = Table {
            caption: "Table 1: peak descent speed".into(),
            headers: vec!["run".into(), "peak (m/s)".into(), "verdict".into()],
            rows: vec![
                vec!["1".into(), "0.45".into(), "pass".into()],
                vec!["2".into(), "0.95".into(), "fail".into()],
            ],
            notes: vec!["Peak taken over the full run.".into()],
        };
        let html = render_html(
            "Example report",
            &["Example only.".to_owned()],
            &figures,
            &[table],
        );
        std::fs::write(dir.join("report-example.html"), html).unwrap();
    }
}
