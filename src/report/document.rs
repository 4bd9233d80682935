//! The document model of `vrft report`: sections of paragraphs, lists, tables and plots, built
//! once (by [`super::flight`]) and rendered twice, as one self-contained HTML page
//! ([`super::html`]) and as Markdown with the plots as sibling SVG files
//! ([`super::markdown_report`]). Text here is plain: each renderer escapes it.

use super::plot::Plot;

/// A whole report.
#[derive(Clone, Debug, PartialEq)]
pub struct Document {
    /// Page title.
    pub title: String,
    /// Paragraphs under the title.
    pub intro: Vec<String>,
    /// Sections in order.
    pub sections: Vec<Section>,
}

/// One section.
#[derive(Clone, Debug, PartialEq)]
pub struct Section {
    /// Anchor id (letters, digits and `-` only).
    pub id: String,
    /// Heading.
    pub title: String,
    /// Content in order.
    pub blocks: Vec<Block>,
}

/// A piece of content.
#[derive(Clone, Debug, PartialEq)]
pub enum Block {
    /// A sub-heading.
    Heading(String),
    /// A paragraph of plain text.
    Paragraph(String),
    /// A bulleted list.
    List(Vec<String>),
    /// Preformatted text (equations, coefficients).
    Code(String),
    /// A table.
    Table(Table),
    /// A figure.
    Figure(Figure),
}

/// A table of text cells.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Table {
    /// Caption (empty for none).
    pub caption: String,
    /// Column headings.
    pub header: Vec<String>,
    /// Rows (each as long as `header`; shorter rows are padded when rendered).
    pub rows: Vec<Vec<String>>,
    /// Right-align a column (numbers); missing entries are left-aligned.
    pub numeric: Vec<bool>,
}

impl Table {
    /// A table with `caption` (empty for none), column headings and right-aligned columns, no rows
    /// yet.
    pub fn new(caption: impl Into<String>, header: &[&str], numeric: &[bool]) -> Table {
        Table {
            caption: caption.into(),
            header: header.iter().map(|h| h.to_string()).collect(),
            numeric: numeric.to_vec(),
            rows: Vec::new(),
        }
    }
}

/// A plot with a caption and a file stem for renderers that write plots to files.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem (letters, digits, `_`, `-`), unique in the document.
    pub name: String,
    /// The plot.
    pub plot: Plot,
    /// Caption: how to read the plot.
    pub caption: String,
}

impl Document {
    /// Every figure, in document order.
    pub fn figures(&self) -> impl Iterator<Item = &Figure> {
        self.sections.iter().flat_map(|s| {
            s.blocks.iter().filter_map(|b| match b {
                Block::Figure(f) => Some(f),
                _ => None,
            })
        })
    }
}

impl Section {
    /// An empty section.
    pub fn new(id: &str, title: &str) -> Section {
        Section {
            id: id.to_string(),
            title: title.to_string(),
            blocks: Vec::new(),
        }
    }

    /// Appends a paragraph.
    pub(crate) fn para(&mut self, text: impl Into<String>) {
        self.blocks.push(Block::Paragraph(text.into()));
    }

    /// Appends a figure.
    pub(crate) fn figure(&mut self, name: &str, plot: Plot, caption: impl Into<String>) {
        self.blocks.push(Block::Figure(Figure {
            name: name.to_string(),
            plot,
            caption: caption.into(),
        }));
    }
}

/// Splits text at backticks into (is code, text) runs: `` `vrft tune` `` marks inline code in
/// paragraphs and list items. An unmatched backtick is kept as a literal character.
pub(crate) fn inline_runs(text: &str) -> Vec<(bool, String)> {
    let parts: Vec<&str> = text.split('`').collect();
    let mut out: Vec<(bool, String)> = Vec::new();
    let paired = parts.len() % 2 == 1;
    for (i, p) in parts.iter().enumerate() {
        let code = i % 2 == 1;
        if code && !paired && i == parts.len() - 1 {
            // the text after an unmatched backtick
            match out.last_mut() {
                Some((false, last)) => {
                    last.push('`');
                    last.push_str(p);
                }
                _ => out.push((false, format!("`{p}"))),
            }
            continue;
        }
        if !p.is_empty() || code {
            out.push((code, p.to_string()));
        }
    }
    out
}

/// `x` with `sig` significant digits, in plain notation for magnitudes 1e-4 … 1e6 and in
/// exponent notation otherwise (`NaN`, `inf` as Rust prints them). The report's gains use
/// six, so a reader can type them into a ground station.
pub(crate) fn fmt_sig(x: f64, sig: usize) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == 0.0 {
        return "0".to_string();
    }
    let sig = sig.clamp(1, 17);
    let mag = x.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{:.*e}", sig - 1, x);
    }
    let decimals = (sig as i32 - 1 - mag).max(0) as usize;
    format!("{x:.decimals$}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backticks_mark_code() {
        assert_eq!(
            inline_runs("run `vrft tune` now"),
            vec![
                (false, "run ".to_string()),
                (true, "vrft tune".to_string()),
                (false, " now".to_string())
            ]
        );
        assert_eq!(inline_runs("a ` b"), vec![(false, "a ` b".to_string())]);
        assert_eq!(inline_runs("`x`"), vec![(true, "x".to_string())]);
        assert_eq!(inline_runs(""), vec![]);
    }

    #[test]
    fn significant_digits() {
        assert_eq!(fmt_sig(0.00301234567, 6), "0.00301235");
        assert_eq!(fmt_sig(6.5, 6), "6.50000");
        assert_eq!(fmt_sig(-123.456789, 6), "-123.457");
        assert_eq!(fmt_sig(0.0, 6), "0");
        assert_eq!(fmt_sig(1.5e-7, 3), "1.50e-7");
        assert_eq!(fmt_sig(f64::NAN, 3), "NaN");
        assert_eq!(fmt_sig(2.5e7, 3), "2.50e7");
    }
}
