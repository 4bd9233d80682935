//! The Markdown rendering of a report [`Document`]: the `.md` text, with every plot written as
//! its own SVG file in a sibling directory (`<stem>_plots/NN_name.svg`) and linked as an image.
//! Pure: the caller writes the files.

use std::fmt::Write;

use super::document::{inline_runs, Block, Document, Table};

/// A rendered Markdown report: the text and the plot files it links to.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkdownReport {
    /// The `.md` text.
    pub text: String,
    /// `(file name, SVG text)` per plot, file names relative to the plot directory.
    pub plots: Vec<(String, String)>,
}

/// Escapes text so Markdown shows it literally (emphasis, code, HTML and link characters).
pub fn escape_md(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for c in text.chars() {
        if matches!(
            c,
            '\\' | '`' | '*' | '_' | '[' | ']' | '<' | '>' | '#' | '|' | '^'
        ) {
            s.push('\\');
        }
        if c == '\n' {
            s.push(' ');
        } else {
            s.push(c);
        }
    }
    s
}

/// Renders the document as Markdown; plots are linked as `plot_dir/NN_name.svg`
/// (`plot_dir` is the directory name relative to the `.md` file, e.g. `report_plots`).
pub fn render_markdown(doc: &Document, plot_dir: &str) -> MarkdownReport {
    let mut s = String::new();
    let mut plots = Vec::new();
    let _ = writeln!(s, "# {}\n", escape_md(&doc.title));
    for p in &doc.intro {
        let _ = writeln!(s, "{}\n", inline(p));
    }
    for sec in &doc.sections {
        let _ = writeln!(s, "- [{}](#{})", escape_md(&sec.title), sec.id);
    }
    s.push('\n');
    for sec in &doc.sections {
        let _ = writeln!(s, "<a id=\"{}\"></a>\n", sec.id);
        let _ = writeln!(s, "## {}\n", escape_md(&sec.title));
        for b in &sec.blocks {
            match b {
                Block::Heading(h) => {
                    let _ = writeln!(s, "### {}\n", escape_md(h));
                }
                Block::Paragraph(p) => {
                    let _ = writeln!(s, "{}\n", inline(p));
                }
                Block::List(items) => {
                    for i in items {
                        let _ = writeln!(s, "- {}", inline(i));
                    }
                    s.push('\n');
                }
                Block::Code(c) => {
                    let _ = writeln!(s, "```text\n{}\n```\n", c.replace("```", "'''"));
                }
                Block::Table(t) => table(&mut s, t),
                Block::Figure(f) => {
                    let file = format!("{:02}_{}.svg", plots.len() + 1, f.name);
                    let _ = writeln!(
                        s,
                        "![{}]({plot_dir}/{file})\n\n*{}*\n",
                        escape_md(&f.plot.title),
                        escape_md(&f.caption)
                    );
                    plots.push((file, f.plot.to_svg()));
                }
            }
        }
    }
    MarkdownReport { text: s, plots }
}

/// Escaped text with its backtick runs kept as Markdown code spans.
fn inline(text: &str) -> String {
    inline_runs(text)
        .iter()
        .map(|(code, t)| {
            if *code {
                format!("`{}`", t.replace('\n', " "))
            } else {
                escape_md(t)
            }
        })
        .collect()
}

fn table(s: &mut String, t: &Table) {
    if !t.caption.is_empty() {
        let _ = writeln!(s, "**{}**\n", escape_md(&t.caption));
    }
    let body = markdown_table(t, escape_md);
    if !body.is_empty() {
        s.push_str(&body);
        s.push('\n');
    }
}

/// A Markdown table without its caption: the header, the alignment row (`---:` for numeric
/// columns) and the rows, each cell through `cell` (the report escapes them; the tune and eval
/// outputs show them as they are). Short rows are padded with empty cells; no columns, no text.
pub(crate) fn markdown_table(t: &Table, cell: impl Fn(&str) -> String) -> String {
    let mut s = String::new();
    let cols = t
        .header
        .len()
        .max(t.rows.iter().map(Vec::len).max().unwrap_or(0));
    if cols == 0 {
        return s;
    }
    let line = |row: &[String]| {
        let cells: Vec<String> = (0..cols)
            .map(|c| row.get(c).map_or(String::new(), |v| cell(v)))
            .collect();
        format!("| {} |\n", cells.join(" | "))
    };
    s.push_str(&line(&t.header));
    let align: Vec<&str> = (0..cols)
        .map(|c| {
            if t.numeric.get(c).copied().unwrap_or(false) {
                "---:"
            } else {
                "---"
            }
        })
        .collect();
    let _ = writeln!(s, "|{}|", align.join("|"));
    for row in &t.rows {
        s.push_str(&line(row));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::document::Section;
    use crate::report::plot::Plot;

    #[test]
    fn plots_become_linked_files() {
        let mut sec = Section::new("flight", "The flight");
        sec.para("K_P^I | *raw*");
        sec.figure(
            "roll",
            Plot::new("Roll", "t", "deg").line("a", vec![0.0, 1.0], vec![0.0, 1.0]),
            "c",
        );
        sec.figure("pitch", Plot::new("Pitch", "t", "deg"), "d");
        sec.blocks.push(Block::Table(Table {
            caption: String::new(),
            header: vec!["a".into(), "b".into()],
            rows: vec![vec!["x|y".into(), "2".into()]],
            numeric: vec![false, true],
        }));
        let doc = Document {
            title: "R".into(),
            intro: vec![],
            sections: vec![sec],
        };
        let md = render_markdown(&doc, "r_plots");
        assert_eq!(md.plots.len(), 2);
        assert_eq!(md.plots[0].0, "01_roll.svg");
        assert_eq!(md.plots[1].0, "02_pitch.svg");
        assert!(md.text.contains("![Roll](r_plots/01_roll.svg)"));
        assert!(md.text.contains("K\\_P\\^I \\| \\*raw\\*"));
        assert!(md.text.contains("| x\\|y | 2 |"));
        assert!(md.text.contains("|---|---:|"));
        assert!(md.plots[1].1.contains("no data"));
    }
}
