//! The report's document model — headings, paragraphs, tables, figures, preformatted text — and
//! its two renderings (Markdown, self-contained HTML), plus the number formatting every section
//! uses. Guarantees: HTML output escapes all text (only `code` spans and **bold** become markup);
//! figures are inlined as SVG so the page needs no other file; formatting is deterministic.

use std::fmt::Write as _;

// ---------------------------------------------------------------------------------------------
// Document model, rendered both as Markdown and as HTML.

pub(super) enum Block {
    H(u8, String),
    P(String),
    Table(Vec<String>, Vec<Vec<String>>),
    Figure {
        file: String,
        caption: String,
        svg: Option<String>,
    },
    Pre(String),
}

pub(super) fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Escape and turn `code` spans and **bold** into HTML.
pub(super) fn inline_html(s: &str) -> String {
    let mut out = String::new();
    for (i, part) in esc(s).split('`').enumerate() {
        if i % 2 == 1 {
            let _ = write!(out, "<code>{part}</code>");
        } else {
            for (j, b) in part.split("**").enumerate() {
                if j % 2 == 1 {
                    let _ = write!(out, "<strong>{b}</strong>");
                } else {
                    out.push_str(b);
                }
            }
        }
    }
    out
}

pub(super) fn render_markdown(blocks: &[Block]) -> String {
    let mut s = String::new();
    for b in blocks {
        match b {
            Block::H(l, t) => {
                let _ = writeln!(s, "{} {t}\n", "#".repeat(*l as usize));
            }
            Block::P(t) => {
                let _ = writeln!(s, "{t}\n");
            }
            Block::Table(h, rows) => {
                let _ = writeln!(s, "| {} |", h.join(" | "));
                let _ = writeln!(s, "|{}|", vec!["---"; h.len()].join("|"));
                for r in rows {
                    let _ = writeln!(s, "| {} |", r.join(" | ").replace('\n', " "));
                }
                s.push('\n');
            }
            Block::Figure { file, caption, .. } => {
                let _ = writeln!(s, "![figure]({file})\n\n*{caption}*\n");
            }
            Block::Pre(t) => {
                let _ = writeln!(s, "```\n{t}\n```\n");
            }
        }
    }
    s
}

pub(super) fn render_html(title: &str, blocks: &[Block]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <title>{}</title><style>\
         body{{font-family:sans-serif;max-width:1250px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}}\
         table{{border-collapse:collapse;margin:0.5em 0 1.2em}}\
         td,th{{border:1px solid #bbb;padding:3px 8px;text-align:left;font-size:0.92em}}\
         th{{background:#eee}} code{{background:#f3f3f3;padding:0 3px}}\
         pre{{background:#f6f6f6;padding:0.7em;overflow-x:auto}}\
         figure{{margin:1em 0}} figcaption{{font-style:italic;color:#444}}\
         svg{{max-width:100%;height:auto}}\
         </style></head><body>\n",
        esc(title)
    );
    for b in blocks {
        match b {
            Block::H(l, t) => {
                let _ = writeln!(s, "<h{l}>{}</h{l}>", inline_html(t));
            }
            Block::P(t) => {
                let _ = writeln!(s, "<p>{}</p>", inline_html(t));
            }
            Block::Table(h, rows) => {
                s.push_str("<table><tr>");
                for c in h {
                    let _ = write!(s, "<th>{}</th>", inline_html(c));
                }
                s.push_str("</tr>\n");
                for r in rows {
                    s.push_str("<tr>");
                    for c in r {
                        let _ = write!(s, "<td>{}</td>", inline_html(c));
                    }
                    s.push_str("</tr>\n");
                }
                s.push_str("</table>\n");
            }
            Block::Figure { caption, svg, file } => {
                s.push_str("<figure>");
                match svg {
                    Some(svg) => {
                        let body = match svg.find("<svg") {
                            Some(i) => &svg[i..],
                            None => svg.as_str(),
                        };
                        s.push_str(body);
                    }
                    None => {
                        let _ = write!(s, "<p>(figure {} could not be drawn)</p>", esc(file));
                    }
                }
                let _ = writeln!(
                    s,
                    "<figcaption>{}</figcaption></figure>",
                    inline_html(caption)
                );
            }
            Block::Pre(t) => {
                let _ = writeln!(s, "<pre>{}</pre>", esc(t));
            }
        }
    }
    s.push_str("</body></html>\n");
    s
}

// ---------------------------------------------------------------------------------------------
// Numbers.

/// A compact human-readable number.
pub fn num(x: f64) -> String {
    if x == 0.0 {
        "0".into()
    } else if !x.is_finite() {
        format!("{x}")
    } else if x.abs() < 1e-3 || x.abs() >= 1e5 {
        format!("{x:.4e}")
    } else {
        let s = format!("{x:.6}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    }
}

pub(super) fn vecs(v: &[f64]) -> String {
    format!(
        "({})",
        v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")
    )
}

pub(super) fn mat(rows: &[Vec<f64>]) -> String {
    format!(
        "[{}]",
        rows.iter()
            .map(|r| r.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", "))
            .collect::<Vec<_>>()
            .join("; ")
    )
}

pub(super) fn boxs(b: &[[f64; 2]]) -> String {
    b.iter()
        .map(|[lo, hi]| format!("[{}, {}]", num(*lo), num(*hi)))
        .collect::<Vec<_>>()
        .join(" × ")
}

pub(super) fn vol(b: &[[f64; 2]]) -> f64 {
    b.iter().map(|[lo, hi]| hi - lo).product()
}

pub(super) fn pct(x: f64) -> String {
    format!("{:.2} %", 100.0 * x)
}
