//! SVG line plots for the report, written by hand (no plotting crate, no fonts): line series,
//! linear or logarithmic axes with "nice" ticks and labels, a legend, and shaded spans (the
//! windows a fit used, and those it left out). A plot is data plus labels; [`Plot::to_svg`]
//! renders it as one self-contained `<svg>` element with a `viewBox`, valid inline in XHTML.
//!
//! Long series are thinned per pixel column (first, lowest, highest and last point of each
//! column, in order), so a 50 000-sample flight draws the same envelope in a few thousand
//! points. Non-finite values break a line; a plot with nothing finite to draw says "no data".

use std::fmt::Write;

/// Axis scale.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scale {
    /// Linear.
    Linear,
    /// Base-10 logarithmic (only positive values are drawn).
    Log,
}

/// One line series.
#[derive(Clone, Debug, PartialEq)]
pub struct Line {
    /// Legend text.
    pub label: String,
    /// Abscissae (same length as `y`; extra points of either are ignored).
    pub x: Vec<f64>,
    /// Ordinates.
    pub y: Vec<f64>,
    /// CSS colour.
    pub color: String,
    /// Dashed stroke.
    pub dashed: bool,
}

/// What a shaded span marks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpanKind {
    /// A span an estimate used.
    Used,
    /// A span that was found but left out.
    Rejected,
    /// A span the window/doublet detector refused (hatched grey; the report's table says why).
    Refused,
    /// A manoeuvre the detector found (doublet, pulse, 3-2-1-1).
    Detected,
}

/// A shaded span of the x axis with a label.
#[derive(Clone, Debug, PartialEq)]
pub struct Span {
    /// Start (x units).
    pub x0: f64,
    /// End (x units).
    pub x1: f64,
    /// Text drawn at the top of the span when it fits.
    pub label: String,
    /// Used or rejected.
    pub kind: SpanKind,
}

/// A plot: lines, spans, labels and scales.
#[derive(Clone, Debug, PartialEq)]
pub struct Plot {
    /// Title, drawn above the frame.
    pub title: String,
    /// X axis label (with unit).
    pub x_label: String,
    /// Y axis label (with unit).
    pub y_label: String,
    /// X scale.
    pub x_scale: Scale,
    /// Y scale.
    pub y_scale: Scale,
    /// Series, drawn in order.
    pub lines: Vec<Line>,
    /// Shaded spans, drawn under the lines.
    pub spans: Vec<Span>,
    /// Fixed x range (default: the data's).
    pub x_range: Option<(f64, f64)>,
    /// Width, px (the viewBox width).
    pub width: f64,
    /// Height, px.
    pub height: f64,
}

/// Colours of successive series (colour-blind-safe Tableau 10 order).
pub const PALETTE: [&str; 8] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf",
];

/// Ticks of a linear axis: the axis runs from `lo` to `hi`, both multiples of `step`, which is
/// 1, 2 or 5 times a power of ten.
#[derive(Clone, Debug, PartialEq)]
pub struct Ticks {
    /// Axis start (≤ the data minimum).
    pub lo: f64,
    /// Axis end (≥ the data maximum).
    pub hi: f64,
    /// Spacing.
    pub step: f64,
    /// Tick values from `lo` to `hi`.
    pub values: Vec<f64>,
}

/// The nice number nearest `x` > 0: 1, 2, 5 or 10 times a power of ten (after Heckbert,
/// "Nice numbers for graph labels", Graphics Gems 1990).
fn nice_number(x: f64) -> f64 {
    let p = 10f64.powf(x.log10().floor());
    let f = x / p;
    let n = if f < 1.5 {
        1.0
    } else if f < 3.0 {
        2.0
    } else if f < 7.0 {
        5.0
    } else {
        10.0
    };
    n * p
}

/// About `target` nice ticks covering `[min, max]` (swapped when reversed; a zero-width range
/// is widened around its value; non-finite input gives the ticks of [0, 1]).
pub fn nice_ticks(min: f64, max: f64, target: usize) -> Ticks {
    let (mut a, mut b) = if min <= max { (min, max) } else { (max, min) };
    if !(a.is_finite() && b.is_finite()) {
        (a, b) = (0.0, 1.0);
    }
    if b - a <= f64::EPSILON * a.abs().max(b.abs()).max(1e-300) {
        let d = if a == 0.0 { 1.0 } else { a.abs() * 0.1 };
        (a, b) = (a - d, b + d);
    }
    let target = target.max(2);
    let step = nice_number((b - a) / (target - 1) as f64);
    let lo = (a / step).floor() * step;
    let hi = (b / step).ceil() * step;
    let count = ((hi - lo) / step).round() as usize;
    let values = (0..=count.min(1000))
        .map(|i| {
            let v = lo + i as f64 * step;
            if v.abs() < step * 1e-9 {
                0.0
            } else {
                v
            }
        })
        .collect();
    Ticks {
        lo,
        hi,
        step,
        values,
    }
}

/// The label of a linear tick, with as many decimals as the step needs.
pub fn tick_label(v: f64, step: f64) -> String {
    let big = v.abs().max(step);
    if big >= 1e6 || (step < 1e-4 && v != 0.0) {
        return format!("{v:.1e}");
    }
    let decimals = (-step.log10().floor()).clamp(0.0, 9.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.starts_with('-') && s.trim_start_matches(['-', '0', '.']).is_empty() {
        s[1..].to_string()
    } else {
        s
    }
}

/// The label of a decade tick 10^k.
fn decade_label(k: i32) -> String {
    if (-3..=4).contains(&k) {
        let v = 10f64.powi(k);
        let decimals = (-k).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("1e{k}")
    }
}

/// How data values map to one pixel axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AxisMap {
    /// Value at the start of the axis.
    pub lo: f64,
    /// Value at the end.
    pub hi: f64,
    /// Logarithmic.
    pub log: bool,
}

impl AxisMap {
    /// Position along the axis, 0 at `lo` and 1 at `hi` (None for a non-positive value on a
    /// log axis or a non-finite value).
    pub fn fraction(&self, v: f64) -> Option<f64> {
        if !v.is_finite() {
            return None;
        }
        let f = if self.log {
            if v <= 0.0 {
                return None;
            }
            (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        };
        f.is_finite().then_some(f)
    }
}

/// The plot area in SVG pixels and the data-to-pixel mapping.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Left edge, px.
    pub left: f64,
    /// Top edge, px.
    pub top: f64,
    /// Width, px.
    pub width: f64,
    /// Height, px.
    pub height: f64,
    /// X mapping.
    pub x: AxisMap,
    /// Y mapping.
    pub y: AxisMap,
    /// X ticks (value, label, major).
    pub x_ticks: Vec<(f64, String, bool)>,
    /// Y ticks (value, label, major).
    pub y_ticks: Vec<(f64, String, bool)>,
    /// Legend rows: (label, colour, dashed, is a span swatch) per item, per row.
    legend: Vec<Vec<LegendItem>>,
}

#[derive(Clone, Debug, PartialEq)]
struct LegendItem {
    label: String,
    color: String,
    dashed: bool,
    span: Option<SpanKind>,
    width: f64,
}

impl Frame {
    /// Pixel x of a data x (None when it cannot be drawn).
    pub fn px(&self, x: f64) -> Option<f64> {
        self.x.fraction(x).map(|f| self.left + f * self.width)
    }

    /// Pixel y of a data y (None when it cannot be drawn).
    pub fn py(&self, y: f64) -> Option<f64> {
        self.y
            .fraction(y)
            .map(|f| self.top + self.height - f * self.height)
    }
}

/// Estimated width of `text` at `size` px in a sans-serif face (0.6 em per character, a little
/// wider than the average so labels never collide).
fn text_width(text: &str, size: f64) -> f64 {
    text.chars().count() as f64 * size * 0.6
}

/// Escapes text for XML (element content and quoted attributes).
pub fn escape(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            '\'' => s.push_str("&#39;"),
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => {}
            c => s.push(c),
        }
    }
    s
}

const TITLE_SIZE: f64 = 14.0;
const FONT_SIZE: f64 = 12.0;
const LEGEND_ROW: f64 = 17.0;
const RIGHT: f64 = 16.0;
const BOTTOM: f64 = 46.0;
const LOG_MAX_DECADES: f64 = 9.0;

impl Plot {
    /// An empty linear plot of the default size (760 × 300 px).
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Plot {
        Plot {
            title: title.to_string(),
            x_label: x_label.to_string(),
            y_label: y_label.to_string(),
            x_scale: Scale::Linear,
            y_scale: Scale::Linear,
            lines: Vec::new(),
            spans: Vec::new(),
            x_range: None,
            width: 760.0,
            height: 300.0,
        }
    }

    /// Adds a series in the next palette colour.
    pub fn line(mut self, label: &str, x: Vec<f64>, y: Vec<f64>) -> Plot {
        let color = PALETTE[self.lines.len() % PALETTE.len()].to_string();
        self.lines.push(Line {
            label: label.to_string(),
            x,
            y,
            color,
            dashed: false,
        });
        self
    }

    /// Adds a series with its own colour and stroke.
    pub fn styled_line(
        mut self,
        label: &str,
        x: Vec<f64>,
        y: Vec<f64>,
        color: &str,
        dashed: bool,
    ) -> Plot {
        self.lines.push(Line {
            label: label.to_string(),
            x,
            y,
            color: color.to_string(),
            dashed,
        });
        self
    }

    /// The finite, drawable points of a line under the plot's scales.
    fn drawable<'a>(&'a self, l: &'a Line) -> impl Iterator<Item = (f64, f64)> + 'a {
        let ok = |v: f64, s: Scale| v.is_finite() && (s == Scale::Linear || v > 0.0);
        l.x.iter()
            .zip(&l.y)
            .map(|(a, b)| (*a, *b))
            .filter(move |&(a, b)| ok(a, self.x_scale) && ok(b, self.y_scale))
    }

    /// The data extent: (x min, x max, y min, y max) over drawable points inside the x range.
    fn extent(&self) -> Option<(f64, f64, f64, f64)> {
        let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for l in &self.lines {
            for (x, y) in self.drawable(l) {
                if let Some((a, b)) = self.x_range {
                    if x < a.min(b) || x > a.max(b) {
                        continue;
                    }
                }
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if !(x0.is_finite() && y0.is_finite()) {
            return None;
        }
        if let Some((a, b)) = self.x_range {
            if a.is_finite() && b.is_finite() && a != b {
                (x0, x1) = (a.min(b), a.max(b));
            }
        }
        Some((x0, x1, y0, y1))
    }

    fn legend_items(&self) -> Vec<LegendItem> {
        let mut items: Vec<LegendItem> = self
            .lines
            .iter()
            .filter(|l| !l.label.is_empty() && self.drawable(l).next().is_some())
            .map(|l| LegendItem {
                label: l.label.clone(),
                color: l.color.clone(),
                dashed: l.dashed,
                span: None,
                width: 30.0 + text_width(&l.label, FONT_SIZE) + 14.0,
            })
            .collect();
        for (kind, label) in [
            (SpanKind::Used, "window used"),
            (SpanKind::Rejected, "left out"),
            (SpanKind::Refused, "refused (see table)"),
            (SpanKind::Detected, "manoeuvre detected"),
        ] {
            if self.spans.iter().any(|s| s.kind == kind) {
                items.push(LegendItem {
                    label: label.to_string(),
                    color: String::new(),
                    dashed: false,
                    span: Some(kind),
                    width: 30.0 + text_width(label, FONT_SIZE) + 14.0,
                });
            }
        }
        items
    }

    /// The layout: frame position, mappings and ticks (None when there is nothing to draw).
    pub fn frame(&self) -> Option<Frame> {
        let (x0, x1, y0, y1) = self.extent()?;
        let (x, x_ticks) = axis(x0, x1, self.x_scale, true, 8);
        // a little room above and below the data, so lines never run along the frame and the
        // span labels at the top stay readable
        let (y0, y1) = match self.y_scale {
            Scale::Linear if y1 > y0 => (y0 - 0.04 * (y1 - y0), y1 + 0.04 * (y1 - y0)),
            _ => (y0, y1),
        };
        let (y, y_ticks) = axis(y0, y1, self.y_scale, false, 6);
        let label_w = y_ticks
            .iter()
            .filter(|t| t.2)
            .map(|t| text_width(&t.1, FONT_SIZE))
            .fold(0.0, f64::max);
        let left = 30.0 + label_w + 8.0;
        // legend rows, wrapped to the width right of the y labels
        let avail = (self.width - left - RIGHT).max(100.0);
        let mut legend: Vec<Vec<LegendItem>> = Vec::new();
        let mut used = f64::INFINITY;
        for it in self.legend_items() {
            if used + it.width > avail {
                legend.push(Vec::new());
                used = 0.0;
            }
            used += it.width;
            if let Some(row) = legend.last_mut() {
                row.push(it);
            }
        }
        let top = 28.0 + legend.len() as f64 * LEGEND_ROW + 8.0;
        let width = (self.width - left - RIGHT).max(10.0);
        let height = (self.height - top - BOTTOM).max(10.0);
        Some(Frame {
            left,
            top,
            width,
            height,
            x,
            y,
            x_ticks,
            y_ticks,
            legend,
        })
    }

    /// Renders the plot as one `<svg>` element (XML-valid, with `viewBox`).
    pub fn to_svg(&self) -> String {
        let mut s = String::new();
        let (w, h) = (self.width, self.height);
        let _ = write!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w} {h}" width="{w}" height="{h}" font-family="sans-serif" font-size="{FONT_SIZE}" role="img" aria-label="{}">"#,
            escape(&self.title)
        );
        let _ = write!(s, "<title>{}</title>", escape(&self.title));
        let _ = write!(
            s,
            r##"<rect x="0" y="0" width="{w}" height="{h}" fill="#ffffff"/>"##
        );
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="18" font-size="{TITLE_SIZE}" font-weight="bold" fill="#222">{}</text>"##,
            8.0,
            escape(&self.title)
        );
        let Some(f) = self.frame() else {
            let (l, t) = (60.0, 36.0);
            let _ = write!(
                s,
                r##"<rect x="{l}" y="{t}" width="{:.1}" height="{:.1}" fill="#fafafa" stroke="#999"/>"##,
                w - l - RIGHT,
                h - t - BOTTOM
            );
            let _ = write!(
                s,
                r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="16" fill="#666">no data</text>"##,
                (l + w - RIGHT) / 2.0,
                (t + h - BOTTOM) / 2.0
            );
            let _ = write!(
                s,
                r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" fill="#666">{}</text>"##,
                (l + w - RIGHT) / 2.0,
                (t + h - BOTTOM) / 2.0 + 20.0,
                escape("(nothing finite to draw)")
            );
            s.push_str("</svg>");
            return s;
        };
        self.draw_grid(&mut s, &f);
        self.draw_spans(&mut s, &f);
        for l in &self.lines {
            let d = self.path_data(l, &f);
            if d.is_empty() {
                continue;
            }
            let dash = if l.dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = write!(
                s,
                r#"<path d="{d}" fill="none" stroke="{}" stroke-width="1.4" stroke-linejoin="round"{dash}/>"#,
                escape(&l.color)
            );
        }
        let _ = write!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="none" stroke="#333"/>"##,
            f.left, f.top, f.width, f.height
        );
        self.draw_labels(&mut s, &f);
        self.draw_legend(&mut s, &f);
        s.push_str("</svg>");
        s
    }

    fn draw_grid(&self, s: &mut String, f: &Frame) {
        let bottom = f.top + f.height;
        for (v, label, major) in &f.x_ticks {
            let Some(x) = f.px(*v) else { continue };
            let stroke = if *major { "#dddddd" } else { "#efefef" };
            let _ = write!(
                s,
                r#"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{bottom:.1}" stroke="{stroke}"/>"#,
                f.top
            );
            if *major {
                let _ = write!(
                    s,
                    r##"<line x1="{x:.1}" y1="{bottom:.1}" x2="{x:.1}" y2="{:.1}" stroke="#333"/><text x="{x:.1}" y="{:.1}" text-anchor="middle" fill="#333">{}</text>"##,
                    bottom + 4.0,
                    bottom + 17.0,
                    escape(label)
                );
            }
        }
        let right = f.left + f.width;
        for (v, label, major) in &f.y_ticks {
            let Some(y) = f.py(*v) else { continue };
            let stroke = if *major { "#dddddd" } else { "#efefef" };
            let _ = write!(
                s,
                r#"<line x1="{:.1}" y1="{y:.1}" x2="{right:.1}" y2="{y:.1}" stroke="{stroke}"/>"#,
                f.left
            );
            if *major {
                let _ = write!(
                    s,
                    r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#333"/><text x="{:.1}" y="{:.1}" text-anchor="end" fill="#333">{}</text>"##,
                    f.left - 4.0,
                    f.left,
                    f.left - 6.0,
                    y + 4.0,
                    escape(label)
                );
            }
        }
    }

    fn draw_spans(&self, s: &mut String, f: &Frame) {
        let right = f.left + f.width;
        for sp in &self.spans {
            let (Some(a), Some(b)) = (f.px(sp.x0), f.px(sp.x1)) else {
                continue;
            };
            let (a, b) = (a.min(b).max(f.left), a.max(b).min(right));
            if b <= a {
                continue;
            }
            let (fill, opacity, stroke) = match sp.kind {
                SpanKind::Used => ("#4c78a8", 0.16, "#4c78a8"),
                SpanKind::Rejected => ("#b0b0b0", 0.30, "#888888"),
                SpanKind::Refused => ("#b0b0b0", 0.18, "#666666"),
                SpanKind::Detected => ("#59a14f", 0.14, "#59a14f"),
            };
            let _ = write!(
                s,
                r#"<rect x="{a:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{fill}" fill-opacity="{opacity}" stroke="{stroke}" stroke-opacity="0.5" stroke-dasharray="3 3"/>"#,
                f.top,
                (b - a).max(1.0),
                f.height
            );
            if sp.kind == SpanKind::Refused {
                hatch(s, a, b, f.top, f.height);
            }
            let size = 10.0;
            if !sp.label.is_empty() && text_width(&sp.label, size) + 6.0 <= b - a {
                let _ = write!(
                    s,
                    r##"<text x="{:.1}" y="{:.1}" font-size="{size}" fill="#294d73" stroke="#ffffff" stroke-width="3" stroke-opacity="0.8" paint-order="stroke">{}</text>"##,
                    a + 3.0,
                    f.top + 12.0,
                    escape(&sp.label)
                );
            }
        }
    }

    fn draw_labels(&self, s: &mut String, f: &Frame) {
        let _ = write!(
            s,
            r##"<text x="{:.1}" y="{:.1}" text-anchor="middle" fill="#222">{}</text>"##,
            f.left + f.width / 2.0,
            self.height - 8.0,
            escape(&self.x_label)
        );
        let (x, y) = (14.0, f.top + f.height / 2.0);
        let _ = write!(
            s,
            r##"<text x="{x:.1}" y="{y:.1}" text-anchor="middle" transform="rotate(-90 {x:.1} {y:.1})" fill="#222">{}</text>"##,
            escape(&self.y_label)
        );
    }

    fn draw_legend(&self, s: &mut String, f: &Frame) {
        for (r, row) in f.legend.iter().enumerate() {
            let y = 30.0 + r as f64 * LEGEND_ROW + 6.0;
            let mut x = f.left;
            for it in row {
                match it.span {
                    None => {
                        let dash = if it.dashed {
                            r#" stroke-dasharray="6 4""#
                        } else {
                            ""
                        };
                        let _ = write!(
                            s,
                            r#"<line x1="{x:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="2"{dash}/>"#,
                            y - 4.0,
                            x + 24.0,
                            y - 4.0,
                            escape(&it.color)
                        );
                    }
                    Some(kind) => {
                        let fill = match kind {
                            SpanKind::Used => r##"fill="#4c78a8" fill-opacity="0.25""##,
                            SpanKind::Rejected => r##"fill="#b0b0b0" fill-opacity="0.45""##,
                            SpanKind::Refused => r##"fill="#b0b0b0" fill-opacity="0.25""##,
                            SpanKind::Detected => r##"fill="#59a14f" fill-opacity="0.3""##,
                        };
                        let _ = write!(
                            s,
                            r#"<rect x="{x:.1}" y="{:.1}" width="24" height="10" {fill}/>"#,
                            y - 9.0
                        );
                        if kind == SpanKind::Refused {
                            hatch(s, x, x + 24.0, y - 9.0, 10.0);
                        }
                    }
                }
                let _ = write!(
                    s,
                    r##"<text x="{:.1}" y="{y:.1}" fill="#222">{}</text>"##,
                    x + 30.0,
                    escape(&it.label)
                );
                x += it.width;
            }
        }
    }

    /// The `d` attribute of a line: pixel coordinates, thinned per pixel column, broken at
    /// non-finite values, clamped to the frame.
    fn path_data(&self, l: &Line, f: &Frame) -> String {
        let mut d = String::new();
        let (top, bottom) = (f.top, f.top + f.height);
        let (left, right) = (f.left, f.left + f.width);
        let mut pts: Vec<(f64, f64)> = Vec::new();
        let flush = |pts: &mut Vec<(f64, f64)>, d: &mut String| {
            for (i, (x, y)) in pts.iter().enumerate() {
                let _ = match i {
                    0 => write!(d, "M{x:.1} {y:.1}"),
                    1 => write!(d, "L{x:.1} {y:.1}"),
                    _ => write!(d, " {x:.1} {y:.1}"),
                };
            }
            pts.clear();
        };
        // per pixel column: first, min, max, last (in index order)
        let mut col: Option<i64> = None;
        let mut bucket: Vec<(usize, f64, f64)> = Vec::new();
        let emit = |bucket: &mut Vec<(usize, f64, f64)>, pts: &mut Vec<(f64, f64)>| {
            if bucket.len() <= 4 {
                pts.extend(bucket.iter().map(|b| (b.1, b.2)));
            } else {
                let first = 0;
                let last = bucket.len() - 1;
                let (mut lo, mut hi) = (0, 0);
                for (i, b) in bucket.iter().enumerate() {
                    if b.2 < bucket[lo].2 {
                        lo = i;
                    }
                    if b.2 > bucket[hi].2 {
                        hi = i;
                    }
                }
                let mut keep = [first, lo, hi, last];
                keep.sort_unstable();
                let mut prev = usize::MAX;
                for k in keep {
                    if k != prev {
                        pts.push((bucket[k].1, bucket[k].2));
                        prev = k;
                    }
                }
            }
            bucket.clear();
        };
        let n = l.x.len().min(l.y.len());
        for k in 0..n {
            let p = match (f.px(l.x[k]), f.py(l.y[k])) {
                (Some(x), Some(y)) if x >= left - 0.5 && x <= right + 0.5 => {
                    Some((x, y.clamp(top, bottom)))
                }
                _ => None,
            };
            let Some((x, y)) = p else {
                emit(&mut bucket, &mut pts);
                flush(&mut pts, &mut d);
                col = None;
                continue;
            };
            let c = x.floor() as i64;
            if col != Some(c) {
                emit(&mut bucket, &mut pts);
                col = Some(c);
            }
            bucket.push((k, x, y));
        }
        emit(&mut bucket, &mut pts);
        flush(&mut pts, &mut d);
        d
    }
}

/// An axis over [v0, v1]: its mapping and ticks. `tight` keeps the data range (ticks inside
/// it) instead of widening it to whole ticks.
fn axis(
    v0: f64,
    v1: f64,
    scale: Scale,
    tight: bool,
    target: usize,
) -> (AxisMap, Vec<(f64, String, bool)>) {
    match scale {
        Scale::Linear => {
            let t = nice_ticks(v0, v1, target);
            let (lo, hi) = if tight && v1 > v0 {
                (v0, v1)
            } else {
                (t.lo, t.hi)
            };
            let ticks = t
                .values
                .iter()
                .filter(|v| **v >= lo - 1e-9 * t.step && **v <= hi + 1e-9 * t.step)
                .map(|v| (*v, tick_label(*v, t.step), true))
                .collect();
            (AxisMap { lo, hi, log: false }, ticks)
        }
        Scale::Log => {
            let hi_k = v1.log10().ceil();
            let mut lo_k = v0.log10().floor();
            if !tight {
                lo_k = lo_k.max(hi_k - LOG_MAX_DECADES);
            }
            if hi_k <= lo_k {
                lo_k = hi_k - 1.0;
            }
            let (lo, hi) = if tight && v1 > v0 {
                (v0, v1)
            } else {
                (10f64.powf(lo_k), 10f64.powf(hi_k))
            };
            let decades = (hi_k - lo_k) as i32;
            let every = if decades > 6 { 2 } else { 1 };
            let mut ticks = Vec::new();
            for k in (lo_k as i32)..=(hi_k as i32) {
                let v = 10f64.powi(k);
                if v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9) {
                    let major = (k - lo_k as i32) % every == 0;
                    ticks.push((v, decade_label(k), major));
                }
                if decades <= 6 {
                    for m in 2..10 {
                        let v = m as f64 * 10f64.powi(k);
                        if v > lo && v < hi {
                            ticks.push((v, String::new(), false));
                        }
                    }
                }
            }
            (AxisMap { lo, hi, log: true }, ticks)
        }
    }
}

/// Diagonal hatching (45°, every 6 px) over the rectangle `x0..x1` × `top..top + h`, clipped
/// to it, as one path (no `<defs>`, so many SVGs can share a page).
fn hatch(s: &mut String, x0: f64, x1: f64, top: f64, h: f64) {
    if !(x1 > x0 && h > 0.0 && x0.is_finite() && x1.is_finite()) {
        return;
    }
    let step = 6.0f64.max((x1 - x0 + h) / 400.0);
    let bottom = top + h;
    let mut d = String::new();
    let mut start = x0 - h;
    while start < x1 {
        // the line from (start, bottom) to (start + h, top), clipped to x0..x1
        let t0 = (x0 - start).max(0.0);
        let t1 = (x1 - start).min(h);
        if t1 > t0 {
            let _ = write!(
                d,
                "M{:.1} {:.1}L{:.1} {:.1}",
                start + t0,
                bottom - t0,
                start + t1,
                bottom - t1
            );
        }
        start += step;
    }
    if !d.is_empty() {
        let _ = write!(
            s,
            r##"<path d="{d}" stroke="#777777" stroke-opacity="0.55" stroke-width="1" fill="none"/>"##
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `d` attribute of the first `<path>` of an SVG.
    fn first_path(svg: &str) -> &str {
        svg.split("<path d=\"")
            .nth(1)
            .and_then(|p| p.split('"').next())
            .expect("a path")
    }

    fn is_nice(step: f64) -> bool {
        let p = 10f64.powf(step.log10().floor());
        let m = step / p;
        [1.0, 2.0, 5.0, 10.0].iter().any(|n| (m - n).abs() < 1e-9)
    }

    #[test]
    fn ticks_are_nice_and_cover_the_range() {
        for &(a, b) in &[
            (0.0, 1.0),
            (-0.37, 0.41),
            (10.0, 58.8),
            (0.00312, 0.00318),
            (-1234.0, 98765.0),
            (5.0, 5.0),
            (3.0, -2.0),
            (1e-9, 3e-9),
        ] {
            let t = nice_ticks(a, b, 6);
            assert!(is_nice(t.step), "{a}..{b}: step {}", t.step);
            assert!(t.lo <= a.min(b) && t.hi >= a.max(b), "{a}..{b}: {t:?}");
            assert!(
                t.values.len() >= 3 && t.values.len() <= 12,
                "{a}..{b}: {t:?}"
            );
            for w in t.values.windows(2) {
                assert!((w[1] - w[0] - t.step).abs() < 1e-9 * t.step);
            }
            for v in &t.values {
                assert!(((v / t.step).round() - v / t.step).abs() < 1e-6);
            }
        }
        let t = nice_ticks(0.0, 1.0, 6);
        assert_eq!(t.values, vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]);
        assert_eq!(
            t.values
                .iter()
                .map(|v| tick_label(*v, t.step))
                .collect::<Vec<_>>(),
            ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]
        );
        let t = nice_ticks(10.0, 58.8, 8);
        assert_eq!((t.lo, t.hi, t.step), (10.0, 60.0, 5.0));
        assert_eq!(tick_label(-0.0, 0.1), "0.0");
        assert_eq!(tick_label(25.0, 5.0), "25");
        assert_eq!(nice_ticks(f64::NAN, 1.0, 5).lo, 0.0);
    }

    #[test]
    fn a_known_point_lands_on_its_pixel() {
        let p = Plot::new("t", "x", "y").line("a", vec![0.0, 10.0], vec![0.0, 1.0]);
        let f = p.frame().unwrap();
        // x is tight on the data; y is the data ± 4 % widened to whole ticks: −0.04 … 1.04
        // → −0.2 … 1.2 in steps of 0.2
        assert_eq!((f.x.lo, f.x.hi), (0.0, 10.0));
        assert!(
            (f.y.lo + 0.2).abs() < 1e-12 && (f.y.hi - 1.2).abs() < 1e-12,
            "{:?}",
            f.y
        );
        assert_eq!(f.px(5.0), Some(f.left + f.width / 2.0));
        assert!((f.py(0.5).unwrap() - (f.top + f.height / 2.0)).abs() < 1e-9);
        assert!((f.py(1.2).unwrap() - f.top).abs() < 1e-9);
        assert!((f.py(-0.2).unwrap() - (f.top + f.height)).abs() < 1e-9);
        // the path starts at (0, 0) and ends at (10, 1)
        let svg = p.to_svg();
        let y_at = |v: f64| f.top + f.height * (1.2 - v) / 1.4;
        let start = format!("M{:.1} {:.1}", f.left, y_at(0.0));
        let end = format!("L{:.1} {:.1}", f.left + f.width, y_at(1.0));
        assert!(svg.contains(&start), "{svg}");
        assert!(svg.contains(&end), "{svg}");
        assert!(svg.contains(r#"viewBox="0 0 760 300""#));
    }

    #[test]
    fn log_axes_map_decades_evenly() {
        let mut p = Plot::new("psd", "Hz", "x").line(
            "a",
            vec![0.1, 1.0, 10.0, 100.0],
            vec![1e-6, 1e-4, 1e-2, 1.0],
        );
        p.x_scale = Scale::Log;
        p.y_scale = Scale::Log;
        let f = p.frame().unwrap();
        let (a, b, c) = (f.px(0.1).unwrap(), f.px(1.0).unwrap(), f.px(10.0).unwrap());
        assert!((b - a - (c - b)).abs() < 1e-9);
        assert_eq!(f.px(0.0), None);
        assert_eq!(f.py(-1.0), None);
        let labels: Vec<&str> = f
            .y_ticks
            .iter()
            .filter(|t| t.2)
            .map(|t| t.1.as_str())
            .collect();
        assert!(
            labels.contains(&"1e-6") && labels.contains(&"1") && labels.contains(&"0.01"),
            "{labels:?}"
        );
        // a zero in log data is skipped (the path breaks), never drawn
        let mut q = Plot::new("psd", "Hz", "x").line("a", vec![1.0, 2.0, 3.0], vec![1.0, 0.0, 2.0]);
        q.y_scale = Scale::Log;
        let svg = q.to_svg();
        let d = first_path(&svg);
        assert_eq!(d.matches('M').count(), 2, "{d}");
    }

    #[test]
    fn nan_and_empty_series_say_no_data() {
        for p in [
            Plot::new("empty", "x", "y"),
            Plot::new("nan", "x", "y").line("a", vec![f64::NAN, 1.0], vec![0.0, f64::NAN]),
            Plot::new("no points", "x", "y").line("a", vec![], vec![]),
        ] {
            assert!(p.frame().is_none());
            let svg = p.to_svg();
            assert!(svg.contains("no data"), "{svg}");
            assert!(roxmltree::Document::parse(&svg).is_ok());
        }
        // a NaN in the middle breaks the line in two
        let p = Plot::new("gap", "x", "y").line(
            "a",
            vec![0.0, 1.0, 2.0, 3.0, 4.0],
            vec![0.0, 1.0, f64::NAN, 1.0, 0.0],
        );
        let svg = p.to_svg();
        let d = first_path(&svg);
        assert_eq!(d.matches('M').count(), 2, "{d}");
    }

    #[test]
    fn long_series_are_thinned_to_the_pixel_envelope() {
        let n = 100_000;
        let x: Vec<f64> = (0..n).map(|k| k as f64).collect();
        let y: Vec<f64> = (0..n).map(|k| ((k * 7919) % 1000) as f64).collect();
        let p = Plot::new("big", "x", "y").line("a", x, y);
        let svg = p.to_svg();
        let d = first_path(&svg);
        // "Mx y" then "Lx y" then " x y" pairs: two numbers per point
        let points = d.split(' ').count() / 2;
        let f0 = p.frame().unwrap();
        assert!(points <= 4 * (f0.width as usize + 1), "{points} points");
        // the envelope is kept: the extremes are drawn
        let f = p.frame().unwrap();
        assert!(d.contains(&format!("{:.1}", f.py(999.0).unwrap())));
        assert!(d.contains(&format!("{:.1}", f.py(0.0).unwrap())));
    }

    #[test]
    fn spans_labels_and_escaping() {
        let mut p =
            Plot::new("a < b & \"c\"", "t (s)", "y").line("x<y", vec![0.0, 100.0], vec![0.0, 1.0]);
        p.spans.push(Span {
            x0: 10.0,
            x1: 60.0,
            label: "roll · excitation".into(),
            kind: SpanKind::Used,
        });
        p.spans.push(Span {
            x0: 70.0,
            x1: 70.5,
            label: "too narrow for its label".into(),
            kind: SpanKind::Rejected,
        });
        let svg = p.to_svg();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        let texts: Vec<String> = doc
            .descendants()
            .filter(|n| n.has_tag_name("text"))
            .filter_map(|n| n.text().map(str::to_string))
            .collect();
        assert!(texts.contains(&"a < b & \"c\"".to_string()));
        assert!(texts.contains(&"roll · excitation".to_string()));
        assert!(!texts.contains(&"too narrow for its label".to_string()));
        assert!(
            texts.contains(&"window used".to_string()) && texts.contains(&"left out".to_string())
        );
        let rects = doc.descendants().filter(|n| n.has_tag_name("rect")).count();
        assert!(rects >= 4);
    }
}
