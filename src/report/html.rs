//! The HTML rendering of a report [`Document`]: one self-contained page (inline CSS, inline SVG
//! plots, no scripts, no fonts or images fetched), written as XHTML-compatible HTML5 (every
//! element closed, every attribute quoted, only the five XML entities), so it opens in any
//! browser offline and parses as XML.

use std::fmt::Write;

use super::document::{inline_runs, Block, Document, Table};
use super::plot::escape;

const STYLE: &str = "
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,Helvetica,Arial,sans-serif;color:#222;background:#fff;margin:0;line-height:1.45}
main{max-width:980px;margin:0 auto;padding:1.5em 1.2em 4em}
h1{font-size:1.7em;margin:0.2em 0 0.4em}
h2{font-size:1.35em;border-bottom:1px solid #ddd;padding-bottom:0.2em;margin-top:2em}
h3{font-size:1.1em;margin-top:1.5em}
nav ul{columns:2;padding-left:1.2em}
table{border-collapse:collapse;margin:0.8em 0;font-size:0.92em}
caption{text-align:left;font-weight:600;padding:0.3em 0}
th,td{border:1px solid #d0d0d0;padding:0.25em 0.6em;vertical-align:top}
th{background:#f3f5f8;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
figure{margin:1.2em 0}
figure svg{max-width:100%;height:auto;border:1px solid #eee}
figcaption{font-size:0.9em;color:#444;margin-top:0.3em}
code{background:#f3f4f6;padding:0 0.25em;border-radius:3px;font-size:0.92em}
pre{background:#f6f8fa;padding:0.6em 0.8em;overflow-x:auto;font-size:0.88em}
.warn li{color:#8a4b00}
footer{margin-top:3em;font-size:0.85em;color:#666}
";

/// Renders the document as one HTML5 page.
pub fn render_html(doc: &Document) -> String {
    let mut s = String::new();
    s.push_str("<!DOCTYPE html>\n");
    s.push_str("<html xmlns=\"http://www.w3.org/1999/xhtml\" lang=\"en\">\n<head>\n");
    s.push_str("<meta charset=\"utf-8\"/>\n");
    s.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"/>\n");
    s.push_str("<meta name=\"generator\" content=\"vrft report\"/>\n");
    let _ = writeln!(s, "<title>{}</title>", escape(&doc.title));
    let _ = writeln!(s, "<style>{STYLE}</style>\n</head>\n<body>\n<main>");
    let _ = writeln!(s, "<h1>{}</h1>", escape(&doc.title));
    for p in &doc.intro {
        let _ = writeln!(s, "<p>{}</p>", inline(p));
    }
    if !doc.sections.is_empty() {
        s.push_str("<nav><ul>\n");
        for sec in &doc.sections {
            let _ = writeln!(
                s,
                "<li><a href=\"#{}\">{}</a></li>",
                escape(&sec.id),
                escape(&sec.title)
            );
        }
        s.push_str("</ul></nav>\n");
    }
    for sec in &doc.sections {
        let _ = writeln!(s, "<section id=\"{}\">", escape(&sec.id));
        let _ = writeln!(s, "<h2>{}</h2>", escape(&sec.title));
        for b in &sec.blocks {
            block(&mut s, b);
        }
        s.push_str("</section>\n");
    }
    s.push_str(
        "<footer><p>Written by vrft report. Self-contained: no scripts, no network.</p></footer>\n",
    );
    s.push_str("</main>\n</body>\n</html>\n");
    s
}

fn block(s: &mut String, b: &Block) {
    match b {
        Block::Heading(h) => {
            let _ = writeln!(s, "<h3>{}</h3>", escape(h));
        }
        Block::Paragraph(p) => {
            let _ = writeln!(s, "<p>{}</p>", inline(p));
        }
        Block::List(items) => {
            s.push_str("<ul>\n");
            for i in items {
                let _ = writeln!(s, "<li>{}</li>", inline(i));
            }
            s.push_str("</ul>\n");
        }
        Block::Code(c) => {
            let _ = writeln!(s, "<pre>{}</pre>", escape(c));
        }
        Block::Table(t) => table(s, t),
        Block::Figure(f) => {
            let _ = writeln!(
                s,
                "<figure id=\"fig-{}\">\n{}\n<figcaption>{}</figcaption>\n</figure>",
                escape(&f.name),
                f.plot.to_svg(),
                escape(&f.caption)
            );
        }
    }
}

/// Escaped text with its backtick runs as `<code>`.
fn inline(text: &str) -> String {
    inline_runs(text)
        .iter()
        .map(|(code, t)| {
            if *code {
                format!("<code>{}</code>", escape(t))
            } else {
                escape(t)
            }
        })
        .collect()
}

fn table(s: &mut String, t: &Table) {
    s.push_str("<table>\n");
    if !t.caption.is_empty() {
        let _ = writeln!(s, "<caption>{}</caption>", escape(&t.caption));
    }
    s.push_str("<thead><tr>");
    for h in &t.header {
        let _ = write!(s, "<th>{}</th>", escape(h));
    }
    s.push_str("</tr></thead>\n<tbody>\n");
    let cols = t.header.len();
    for row in &t.rows {
        s.push_str("<tr>");
        for c in 0..cols.max(row.len()) {
            let cell = row.get(c).map_or("", String::as_str);
            if t.numeric.get(c).copied().unwrap_or(false) {
                let _ = write!(s, "<td class=\"num\">{}</td>", escape(cell));
            } else {
                let _ = write!(s, "<td>{}</td>", escape(cell));
            }
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</tbody>\n</table>\n");
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::document::Section;
    use crate::report::plot::Plot;

    #[test]
    fn a_page_parses_as_xml_with_its_parts() {
        let mut sec = Section::new("gains", "Gains & <models>");
        sec.para("K_P^I < 1 & \"quoted\"");
        sec.blocks.push(Block::Table(Table {
            caption: "t".into(),
            header: vec!["a".into(), "b".into()],
            rows: vec![
                vec!["1".into()],
                vec!["2".into(), "3".into(), "extra".into()],
            ],
            numeric: vec![false, true],
        }));
        sec.figure(
            "p1",
            Plot::new("p", "x", "y").line("l", vec![0.0, 1.0], vec![1.0, 2.0]),
            "cap",
        );
        sec.blocks.push(Block::List(vec!["w1".into()]));
        sec.blocks.push(Block::Code("a < b".into()));
        let doc = Document {
            title: "T".into(),
            intro: vec!["intro".into()],
            sections: vec![sec],
        };
        let html = render_html(&doc);
        assert!(html.starts_with("<!DOCTYPE html>\n"));
        let opts = roxmltree::ParsingOptions {
            allow_dtd: true,
            ..Default::default()
        };
        let x = roxmltree::Document::parse_with_options(&html, opts).unwrap();
        assert_eq!(x.descendants().filter(|n| n.has_tag_name("svg")).count(), 1);
        assert_eq!(x.descendants().filter(|n| n.has_tag_name("td")).count(), 5);
        assert!(!html.contains("<script"));
        let p: Vec<_> = x
            .descendants()
            .filter(|n| n.has_tag_name("p"))
            .filter_map(|n| n.text())
            .collect();
        assert!(p.contains(&"K_P^I < 1 & \"quoted\""));
    }
}
