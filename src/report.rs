//! Audit report of a certificate: a self-contained HTML page (figures inlined as SVG), a Markdown
//! summary, the figures as SVG and PNG, the controller as data and the simulated trajectories as
//! CSV. Guarantees: every number called "certified" or "proved" is read from the certificate
//! (whose claims the checker verifies); everything computed here — the reference DOS estimate,
//! closed-loop simulations, f64 level sets in the figures — is labelled as an estimate or as
//! evidence. Timings appear only when given (certificates carry none, so they stay
//! byte-identical across runs). Output is deterministic for a given certificate and seed.

use crate::controller::Controller;
use crate::error::{CliError, InputError};
use crate::partition::PartitionIndex;
use crate::reference::{self, ReferenceEstimate, ReferenceSettings};
use crate::schema::{Certificate, Leaf, LeafKind, Partition};
use crate::simulate::{self, Policy, Trajectory};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Certificate (JSON).
    pub file: PathBuf,
    /// Output directory.
    #[arg(short = 'o', long = "out", default_value = "report")]
    pub out: PathBuf,
    /// Stage timings to show (JSON object: stage name → seconds).
    #[arg(long)]
    pub timings: Option<PathBuf>,
    /// Closed-loop trajectories sampled in D.
    #[arg(long, default_value_t = 8)]
    pub samples: usize,
    /// Steps per trajectory.
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Seed of the initial-state sampler.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip the (non-formal) reference DOS estimate.
    #[arg(long)]
    pub no_reference: bool,
}

/// What the report is given besides the certificate.
#[derive(Clone, Debug)]
pub struct ReportOptions {
    /// How the certificate is referred to (its path).
    pub cert_name: String,
    pub samples: usize,
    pub steps: usize,
    pub seed: u64,
    pub reference: bool,
    /// Stage name → seconds, shown in a section of their own.
    pub timings: Option<Vec<(String, f64)>>,
    /// Result of the independent checker, if it was run: (accepted, message).
    pub check: Option<(bool, String)>,
    /// Trajectories already simulated (by `run`); otherwise `samples` are drawn here.
    pub trajectories: Option<Vec<Trajectory>>,
    /// A reference estimate already computed (by `run`); otherwise computed here if asked.
    pub reference_estimate: Option<ReferenceEstimate>,
}

impl Default for ReportOptions {
    fn default() -> Self {
        ReportOptions {
            cert_name: "certificate".into(),
            samples: 8,
            steps: 1000,
            seed: 0,
            reference: true,
            timings: None,
            check: None,
            trajectories: None,
            reference_estimate: None,
        }
    }
}

/// What was written, and the numbers `run` prints.
#[derive(Clone, Debug)]
pub struct ReportOutput {
    pub html: PathBuf,
    pub markdown: PathBuf,
    pub files: Vec<PathBuf>,
    pub reference_fraction: Option<f64>,
    /// Fraction of the reference estimate's cells whose centre is in the certified set.
    pub reference_covered: Option<f64>,
    pub trajectories: usize,
    pub trajectories_ok: usize,
    /// Figures that could not be drawn (e.g. no font installed), with the reason.
    pub warnings: Vec<String>,
}

// ---------------------------------------------------------------------------------------------
// Document model, rendered both as Markdown and as HTML.

enum Block {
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

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Escape and turn `code` spans and **bold** into HTML.
fn inline_html(s: &str) -> String {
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

fn render_markdown(blocks: &[Block]) -> String {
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

fn render_html(title: &str, blocks: &[Block]) -> String {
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

fn vecs(v: &[f64]) -> String {
    format!(
        "({})",
        v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", ")
    )
}

fn mat(rows: &[Vec<f64>]) -> String {
    format!(
        "[{}]",
        rows.iter()
            .map(|r| r.iter().map(|x| num(*x)).collect::<Vec<_>>().join(", "))
            .collect::<Vec<_>>()
            .join("; ")
    )
}

fn boxs(b: &[[f64; 2]]) -> String {
    b.iter()
        .map(|[lo, hi]| format!("[{}, {}]", num(*lo), num(*hi)))
        .collect::<Vec<_>>()
        .join(" × ")
}

fn vol(b: &[[f64; 2]]) -> f64 {
    b.iter().map(|[lo, hi]| hi - lo).product()
}

fn pct(x: f64) -> String {
    format!("{:.2} %", 100.0 * x)
}

/// Volume by leaf kind of a partition, as fractions of its region.
fn kind_volumes(idx: &PartitionIndex) -> Vec<(String, usize, f64)> {
    let total = vol(&idx.region);
    let mut acc: Vec<(String, usize, f64)> = Vec::new();
    for (b, l) in idx.leaves() {
        let v = vol(&b) / total;
        match acc.iter_mut().find(|(k, _, _)| k == l.t.name()) {
            Some(e) => {
                e.1 += 1;
                e.2 += v;
            }
            None => acc.push((l.t.name().to_string(), 1, v)),
        }
    }
    acc.sort_by(|a, b| a.0.cmp(&b.0));
    acc
}

fn unproved(l: &Leaf) -> bool {
    l.t == LeafKind::Unknown || l.t == LeafKind::Refuted
}

// ---------------------------------------------------------------------------------------------
// Figures.

type Seg = ((f64, f64), (f64, f64));

/// Marching squares: segments of `{g = level}` over a grid `vals[j*nx + i]` at `xs[i], ys[j]`.
fn contour(xs: &[f64], ys: &[f64], vals: &[f64], level: f64) -> Vec<Seg> {
    let nx = xs.len();
    let mut segs = Vec::new();
    let lerp = |a: (f64, f64, f64), b: (f64, f64, f64)| {
        let t = if b.2 == a.2 {
            0.5
        } else {
            ((level - a.2) / (b.2 - a.2)).clamp(0.0, 1.0)
        };
        (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
    };
    for j in 0..ys.len().saturating_sub(1) {
        for i in 0..nx.saturating_sub(1) {
            let p00 = (xs[i], ys[j], vals[j * nx + i]);
            let p10 = (xs[i + 1], ys[j], vals[j * nx + i + 1]);
            let p11 = (xs[i + 1], ys[j + 1], vals[(j + 1) * nx + i + 1]);
            let p01 = (xs[i], ys[j + 1], vals[(j + 1) * nx + i]);
            let corners = [p00, p10, p11, p01];
            if corners.iter().any(|c| !c.2.is_finite()) {
                continue;
            }
            let mut pts = Vec::with_capacity(4);
            for e in 0..4 {
                let a = corners[e];
                let b = corners[(e + 1) % 4];
                if (a.2 <= level) != (b.2 <= level) {
                    pts.push(lerp(a, b));
                }
            }
            if pts.len() == 2 {
                segs.push((pts[0], pts[1]));
            } else if pts.len() == 4 {
                segs.push((pts[0], pts[3]));
                segs.push((pts[1], pts[2]));
            }
        }
    }
    segs
}

/// One plane section of the state space for figure 1.
struct Panel {
    title: String,
    labels: (String, String),
    xr: (f64, f64),
    yr: (f64, f64),
    /// Raster of leaf kinds: (x0, x1, y0, y1, kind) with 1 = C4 proved in D, 2 = C4 proved,
    /// 3 = C4 unknown, 4 = C4 refuted, 5 = inside E_c2 and in a proved C1/C2 leaf.
    shade: Vec<(f64, f64, f64, f64, u8)>,
    unproved: Vec<(f64, f64, f64, f64, u8)>,
    neural: Vec<Seg>,
    ell2: Vec<Seg>,
    ell1: Vec<Seg>,
    reference: Vec<Seg>,
    trajs: Vec<Vec<(f64, f64)>>,
}

const RES: usize = 240;

fn build_panels(
    ctrl: &Controller,
    c1_index: &PartitionIndex,
    unproved_boxes: &[crate::schema::UnprovedRegion],
    reference: Option<&ReferenceEstimate>,
    trajs: &[Trajectory],
) -> Vec<Panel> {
    let n = ctrl.n;
    if n < 2 {
        return Vec::new();
    }
    let dom = &ctrl.system.domain;
    let names = &ctrl.system.spec.states;
    // Slices: for n = 3, x3 at x*₃ and a quarter of X on either side; for n ≥ 4, through x*.
    let slices: Vec<Vec<f64>> = if n == 3 {
        let (lo, hi) = (dom[2].lo, dom[2].hi);
        let c = ctrl.x_eq[2];
        let q = 0.25 * (hi - lo);
        vec![(c - q).max(lo), c, (c + q).min(hi)]
            .into_iter()
            .map(|v| vec![v])
            .collect()
    } else {
        vec![ctrl.x_eq[2..].to_vec()]
    };
    let mut panels = Vec::new();
    for fixed in slices {
        let point = |a: f64, b: f64| -> Vec<f64> {
            let mut x = vec![a, b];
            x.extend_from_slice(&fixed);
            x
        };
        let xr = (dom[0].lo, dom[0].hi);
        let yr = (dom[1].lo, dom[1].hi);
        let hx = (xr.1 - xr.0) / RES as f64;
        let hy = (yr.1 - yr.0) / RES as f64;
        // Shading raster, merged into runs per row.
        let mut shade = Vec::new();
        for j in 0..RES {
            let y = yr.0 + (j as f64 + 0.5) * hy;
            let mut run: Option<(usize, u8)> = None;
            for i in 0..=RES {
                let code = if i == RES {
                    0
                } else {
                    let x = xr.0 + (i as f64 + 0.5) * hx;
                    let p = point(x, y);
                    let c4 = match ctrl.c4_index.find(&p, |_| true) {
                        Some((_, l, _)) => match l.t {
                            LeafKind::Proved if l.d == Some(true) => 1,
                            LeafKind::Proved => 2,
                            LeafKind::Unknown => 3,
                            LeafKind::Refuted => 4,
                            _ => 0,
                        },
                        None => 0,
                    };
                    let inner = |idx: &PartitionIndex| {
                        idx.find(&p, |l| l.t == LeafKind::Proved || l.t == LeafKind::Local)
                            .is_some()
                    };
                    if c4 == 0
                        && ctrl.nu(&p) <= ctrl.c2
                        && (inner(&ctrl.c2_index) || inner(c1_index))
                    {
                        5
                    } else {
                        c4
                    }
                };
                match run {
                    Some((start, c)) if c == code => {
                        let _ = start;
                    }
                    _ => {
                        if let Some((start, c)) = run {
                            if c != 0 {
                                shade.push((
                                    xr.0 + start as f64 * hx,
                                    xr.0 + i as f64 * hx,
                                    y - 0.5 * hy,
                                    y + 0.5 * hy,
                                    c,
                                ));
                            }
                        }
                        run = Some((i, code));
                    }
                }
            }
        }
        // Unproved leaves crossing this section, largest first.
        let mut unp: Vec<(f64, f64, f64, f64, u8)> = ctrl
            .c4_index
            .leaves()
            .into_iter()
            .filter(|(b, l)| {
                unproved(l)
                    && fixed.iter().enumerate().all(|(k, v)| {
                        let [lo, hi] = b[k + 2];
                        // (lo, hi], as `find` picks the lower leaf on a split plane.
                        (lo < *v || lo == dom[k + 2].lo) && *v <= hi
                    })
            })
            .map(|(b, l)| {
                (
                    b[0][0],
                    b[0][1],
                    b[1][0],
                    b[1][1],
                    if l.t == LeafKind::Refuted { 4 } else { 3 },
                )
            })
            .collect();
        for r in unproved_boxes {
            if r.lo.len() != n || r.hi.len() != n {
                continue;
            }
            let crosses = fixed.iter().enumerate().all(|(k, v)| {
                let (lo, hi) = (r.lo[k + 2], r.hi[k + 2]);
                (lo < *v || lo == dom[k + 2].lo) && *v <= hi
            });
            if crosses {
                let kind = if r.kind == LeafKind::Refuted { 4 } else { 3 };
                unp.push((r.lo[0], r.hi[0], r.lo[1], r.hi[1], kind));
            }
        }
        unp.sort_by(|a, b| {
            let va = (a.1 - a.0) * (a.3 - a.2);
            let vb = (b.1 - b.0) * (b.3 - b.2);
            vb.total_cmp(&va)
        });
        unp.truncate(2000);
        // Level sets on a grid of nodes.
        let g = 201;
        let xs: Vec<f64> = (0..g)
            .map(|i| xr.0 + (xr.1 - xr.0) * i as f64 / (g - 1) as f64)
            .collect();
        let ys: Vec<f64> = (0..g)
            .map(|j| yr.0 + (yr.1 - yr.0) * j as f64 / (g - 1) as f64)
            .collect();
        let mut om = Vec::with_capacity(g * g);
        let mut nu = Vec::with_capacity(g * g);
        for y in &ys {
            for x in &xs {
                let p = point(*x, *y);
                om.push(ctrl.omega(&p));
                nu.push(ctrl.nu(&p));
            }
        }
        // The ellipsoids are small: contour them on a finer grid around x*.
        let ell = |c: f64| -> Vec<Seg> {
            let mut r = [0.0f64; 2];
            // Extent of the section of E_c around x*: bisect along each axis direction.
            for (d, rd) in r.iter_mut().enumerate() {
                let mut hi = (dom[d].hi - dom[d].lo).max(1e-12);
                for _ in 0..60 {
                    let mut p = point(ctrl.x_eq[0], ctrl.x_eq[1]);
                    p[d] += hi;
                    if ctrl.nu(&p) > c {
                        break;
                    }
                    hi *= 2.0;
                }
                *rd = hi;
            }
            let ex: Vec<f64> = (0..g)
                .map(|i| ctrl.x_eq[0] - r[0] + 2.0 * r[0] * i as f64 / (g - 1) as f64)
                .collect();
            let ey: Vec<f64> = (0..g)
                .map(|j| ctrl.x_eq[1] - r[1] + 2.0 * r[1] * j as f64 / (g - 1) as f64)
                .collect();
            let mut v = Vec::with_capacity(g * g);
            for y in &ey {
                for x in &ex {
                    v.push(ctrl.nu(&point(*x, *y)));
                }
            }
            contour(&ex, &ey, &v, c)
        };
        // Reference outline: edges between in- and out-cells of the section.
        let mut refsegs = Vec::new();
        if let Some(e) = reference {
            let cell_in = |i: isize, j: isize| -> bool {
                if i < 0 || j < 0 || i >= e.cells[0] as isize || j >= e.cells[1] as isize {
                    return false;
                }
                let x = e.lo[0] + (i as f64 + 0.5) * e.width(0);
                let y = e.lo[1] + (j as f64 + 0.5) * e.width(1);
                e.contains(&point(x, y))
            };
            let (w0, w1) = (e.width(0), e.width(1));
            for j in 0..=e.cells[1] as isize {
                for i in 0..=e.cells[0] as isize {
                    let here = cell_in(i, j);
                    let x0 = e.lo[0] + i as f64 * w0;
                    let y0 = e.lo[1] + j as f64 * w1;
                    if here != cell_in(i - 1, j) {
                        refsegs.push(((x0, y0), (x0, y0 + w1)));
                    }
                    if here != cell_in(i, j - 1) {
                        refsegs.push(((x0, y0), (x0 + w0, y0)));
                    }
                }
            }
        }
        let trajectories = if n == 2 {
            trajs
                .iter()
                .map(|t| t.states.iter().map(|x| (x[0], x[1])).collect())
                .collect()
        } else {
            Vec::new()
        };
        let title = if n == 2 {
            "Domain of stabilization estimates".to_string()
        } else {
            let parts: Vec<String> = fixed
                .iter()
                .enumerate()
                .map(|(k, v)| format!("{} = {}", names[k + 2], num(*v)))
                .collect();
            format!("Section {}", parts.join(", "))
        };
        panels.push(Panel {
            title,
            labels: (names[0].clone(), names[1].clone()),
            xr,
            yr,
            shade,
            unproved: unp,
            neural: contour(&xs, &ys, &om, ctrl.omega2),
            ell2: ell(ctrl.c2),
            ell1: ell(ctrl.c1),
            reference: refsegs,
            trajs: trajectories,
        });
    }
    panels
}

type DynErr = Box<dyn std::error::Error>;

const PROVED_D: RGBColor = RGBColor(150, 205, 150);
const PROVED: RGBColor = RGBColor(205, 232, 205);
const UNKNOWN: RGBColor = RGBColor(255, 160, 40);
const REFUTED: RGBColor = RGBColor(200, 40, 200);
const REFC: RGBColor = RGBColor(30, 90, 230);
const ELLC: RGBColor = RGBColor(220, 20, 20);
const INNER: RGBColor = RGBColor(250, 215, 215);
const TRAJC: RGBColor = RGBColor(90, 90, 90);

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    legend: bool,
) -> Result<(), DynErr>
where
    DB::ErrorType: 'static,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(p.xr.0..p.xr.1, p.yr.0..p.yr.1)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(p.labels.0.as_str())
        .y_desc(p.labels.1.as_str())
        .label_style(("sans-serif", 14))
        .draw()?;
    let color = |k: u8| match k {
        1 => PROVED_D,
        2 => PROVED,
        3 => UNKNOWN,
        4 => REFUTED,
        _ => INNER,
    };
    for k in [5u8, 1, 2, 3, 4] {
        let rects: Vec<_> = p
            .shade
            .iter()
            .filter(|r| r.4 == k)
            .map(|r| Rectangle::new([(r.0, r.2), (r.1, r.3)], color(k).filled()))
            .collect();
        let label = match k {
            1 => "proved C4 leaves in D (ω ≤ ω2 proved)",
            2 => "proved C4 leaves (partly ω > ω2)",
            3 => "unknown C4 leaves",
            4 => "refuted C4 leaves",
            _ => "proved C1/C2 leaves (E_c2)",
        };
        let any = !rects.is_empty();
        let s = chart.draw_series(rects)?;
        if any {
            s.label(label).legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 14, y + 6)], color(k).filled())
            });
        }
    }
    chart.draw_series(p.unproved.iter().map(|r| {
        Rectangle::new(
            [(r.0, r.2), (r.1, r.3)],
            ShapeStyle::from(&if r.4 == 4 {
                REFUTED
            } else {
                RGBColor(170, 90, 0)
            })
            .stroke_width(1),
        )
    }))?;
    let segs = |v: &[Seg], style: ShapeStyle| -> Vec<PathElement<(f64, f64)>> {
        v.iter()
            .map(|(a, b)| PathElement::new(vec![*a, *b], style))
            .collect()
    };
    if !p.reference.is_empty() {
        chart
            .draw_series(segs(&p.reference, ShapeStyle::from(&REFC).stroke_width(2)))?
            .label("reference DOS estimate (grid, non-formal)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], REFC.stroke_width(2)));
    }
    for (i, t) in p.trajs.iter().enumerate() {
        let s = chart.draw_series(LineSeries::new(t.iter().copied(), TRAJC.stroke_width(1)))?;
        if i == 0 {
            s.label("closed-loop trajectories")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], TRAJC));
        }
        chart.draw_series(t.first().map(|&pt| Circle::new(pt, 3, TRAJC.filled())))?;
    }
    chart
        .draw_series(segs(&p.neural, ShapeStyle::from(&BLACK).stroke_width(2)))?
        .label("neural estimate boundary ω = ω2")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], BLACK.stroke_width(2)));
    chart
        .draw_series(segs(&p.ell2, ShapeStyle::from(&ELLC).stroke_width(2)))?
        .label("ellipsoid E_c2")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], ELLC.stroke_width(2)));
    chart
        .draw_series(segs(
            &p.ell1,
            ShapeStyle::from(&ELLC.mix(0.6)).stroke_width(1),
        ))?
        .label("ellipsoid E_c1")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], ELLC.mix(0.6)));
    if legend {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

enum Swatch {
    Fill(RGBColor),
    Line(RGBAColor, u32),
}

/// The legend as a strip under the panels (a legend inside would hide part of the sets).
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panels: &[Panel],
) -> Result<(), DynErr>
where
    DB::ErrorType: 'static,
{
    let has = |k: u8| panels.iter().any(|p| p.shade.iter().any(|r| r.4 == k));
    let mut items: Vec<(Swatch, &str)> = Vec::new();
    for (k, c, l) in [
        (1u8, PROVED_D, "proved C4 leaf, ω ≤ ω2 proved (in D)"),
        (2, PROVED, "proved C4 leaf, partly ω > ω2"),
        (5, INNER, "E_c2, covered by proved C1/C2 leaves"),
        (3, UNKNOWN, "unknown C4 leaf"),
        (4, REFUTED, "refuted C4 leaf"),
    ] {
        if has(k) {
            items.push((Swatch::Fill(c), l));
        }
    }
    items.push((
        Swatch::Line(BLACK.to_rgba(), 3),
        "neural estimate boundary ω = ω2",
    ));
    items.push((Swatch::Line(ELLC.to_rgba(), 3), "ellipsoid E_c2"));
    items.push((Swatch::Line(ELLC.mix(0.6), 1), "ellipsoid E_c1"));
    if panels.iter().any(|p| !p.reference.is_empty()) {
        items.push((
            Swatch::Line(REFC.to_rgba(), 3),
            "reference DOS estimate (grid, non-formal)",
        ));
    }
    if panels.iter().any(|p| !p.trajs.is_empty()) {
        items.push((Swatch::Line(TRAJC.to_rgba(), 1), "closed-loop trajectories"));
    }
    let font: TextStyle = ("sans-serif", 15).into_font().into();
    let (w, _) = area.dim_in_pixel();
    let (mut x, mut y) = (60i32, 8i32);
    for (sw, label) in items {
        let (tw, _) = area.estimate_text_size(label, &font)?;
        let need = 22 + tw as i32 + 28;
        if x + need > w as i32 && x > 60 {
            x = 60;
            y += 24;
        }
        match sw {
            Swatch::Fill(c) => {
                area.draw(&Rectangle::new([(x, y + 2), (x + 16, y + 14)], c.filled()))?;
            }
            Swatch::Line(c, wd) => {
                area.draw(&PathElement::new(
                    vec![(x, y + 8), (x + 16, y + 8)],
                    ShapeStyle::from(&c).stroke_width(wd),
                ))?;
            }
        }
        area.draw(&Text::new(label.to_string(), (x + 22, y), font.clone()))?;
        x += need;
    }
    Ok(())
}

fn draw_dos<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    panels: &[Panel],
) -> Result<(), DynErr>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (_, h) = root.dim_in_pixel();
    // One narrow panel needs three legend rows, a row of panels one or two.
    let strip = if panels.len() == 1 { 108 } else { 60 };
    let (top, bottom) = root.split_vertically(h.saturating_sub(strip));
    let areas = top.split_evenly((1, panels.len().max(1)));
    for (a, p) in areas.iter().zip(panels) {
        draw_panel(a, p, false)?;
    }
    draw_legend(&bottom, panels)?;
    root.present()?;
    Ok(())
}

fn palette(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

fn dist_eq(ctrl: &Controller, x: &[f64]) -> f64 {
    x.iter()
        .zip(&ctrl.x_eq)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
}

/// Steps to show: until every trajectory has settled below 0.5 % of the largest norm (+10 %).
fn plot_horizon(ctrl: &Controller, trajs: &[Trajectory]) -> usize {
    let kmax = trajs
        .iter()
        .map(|t| t.states.len())
        .max()
        .unwrap_or(1)
        .max(2)
        - 1;
    let ymax = trajs
        .iter()
        .flat_map(|t| t.states.iter().map(|x| dist_eq(ctrl, x)))
        .fold(0.0f64, f64::max);
    let last = trajs
        .iter()
        .map(|t| {
            t.states
                .iter()
                .rposition(|x| dist_eq(ctrl, x) > 0.005 * ymax)
                .unwrap_or(0)
                .max(
                    t.states
                        .len()
                        .saturating_sub(1)
                        .min(if t.ok() { 0 } else { kmax }),
                )
        })
        .max()
        .unwrap_or(0);
    ((last as f64 * 1.1).ceil() as usize).clamp(10, kmax.max(10))
}

fn draw_norms<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    ctrl: &Controller,
    trajs: &[Trajectory],
) -> Result<(), DynErr>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let kmax = plot_horizon(ctrl, trajs);
    let norm = |x: &[f64]| dist_eq(ctrl, x);
    let ymax = trajs
        .iter()
        .flat_map(|t| t.states.iter().map(|x| norm(x)))
        .fold(0.0f64, f64::max)
        .max(1e-9)
        * 1.05;
    let mut chart = ChartBuilder::on(&root)
        .caption("Closed-loop state norm |x_k − x*|", ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..kmax as f64, 0f64..ymax)?;
    chart
        .configure_mesh()
        .x_label_formatter(&|v| format!("{v:.0}"))
        .x_desc("step k")
        .y_desc("|x_k − x*|")
        .label_style(("sans-serif", 14))
        .draw()?;
    for (i, t) in trajs.iter().enumerate() {
        let c = palette(i);
        chart.draw_series(LineSeries::new(
            t.states
                .iter()
                .enumerate()
                .take(kmax + 1)
                .map(|(k, x)| (k as f64, norm(x))),
            c.stroke_width(2),
        ))?;
        if t.error.is_some() {
            // The controller stopped (state outside D): mark where.
            let k = t.states.len() - 1;
            chart.draw_series(std::iter::once(Cross::new(
                (k as f64, norm(&t.states[k])),
                6,
                c.stroke_width(2),
            )))?;
        }
    }
    root.present()?;
    Ok(())
}

fn draw_inputs<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    ctrl: &Controller,
    trajs: &[Trajectory],
) -> Result<(), DynErr>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let m = ctrl.m;
    let kmax = plot_horizon(ctrl, trajs);
    let areas = root.split_evenly((m, 1));
    for (j, area) in areas.iter().enumerate() {
        let b = ctrl.system.input_box[j];
        let pad = 0.1 * (b.hi - b.lo).max(1e-9);
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!(
                    "Control input {} (bounds of U dashed)",
                    ctrl.system.spec.inputs[j]
                ),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..kmax as f64, (b.lo - pad)..(b.hi + pad))?;
        chart
            .configure_mesh()
            .x_label_formatter(&|v| format!("{v:.0}"))
            // `+ 0.0` turns a rounded −0 into 0 so the axis never shows "-0.0".
            .y_label_formatter(&|v| format!("{:.1}", (v * 10.0).round() / 10.0 + 0.0))
            .x_desc("step k")
            .y_desc(ctrl.system.spec.inputs[j].as_str())
            .label_style(("sans-serif", 14))
            .draw()?;
        for bound in [b.lo, b.hi] {
            chart.draw_series(DashedLineSeries::new(
                vec![(0.0, bound), (kmax as f64, bound)],
                8,
                5,
                ELLC.stroke_width(2),
            ))?;
        }
        for (i, t) in trajs.iter().enumerate() {
            chart.draw_series(LineSeries::new(
                t.inputs
                    .iter()
                    .enumerate()
                    .take(kmax + 1)
                    .map(|(k, u)| (k as f64, u[j])),
                palette(i).stroke_width(2),
            ))?;
        }
    }
    root.present()?;
    Ok(())
}

/// Draw one figure as SVG (returned, and written) and PNG (written); failures become warnings.
macro_rules! figure {
    ($dir:expr, $name:expr, $size:expr, $files:expr, $warnings:expr, |$root:ident| $body:expr) => {{
        let mut svg = String::new();
        let svg_res = {
            let $root = SVGBackend::with_string(&mut svg, $size).into_drawing_area();
            $body
        };
        let png_path = $dir.join(format!("{}.png", $name));
        let png_res = {
            let $root = BitMapBackend::new(&png_path, $size).into_drawing_area();
            $body
        };
        let mut out = None;
        match svg_res {
            Ok(()) => {
                let p = $dir.join(format!("{}.svg", $name));
                match std::fs::write(&p, &svg) {
                    Ok(()) => {
                        $files.push(p);
                        out = Some(svg);
                    }
                    Err(e) => $warnings.push(format!("{}: {e}", p.display())),
                }
            }
            Err(e) => $warnings.push(format!("figure {} (SVG) could not be drawn: {e}", $name)),
        }
        match png_res {
            Ok(()) => $files.push(png_path),
            Err(e) => $warnings.push(format!("figure {} (PNG) could not be drawn: {e}", $name)),
        }
        out
    }};
}

// ---------------------------------------------------------------------------------------------
// The report.

/// Write the report for `cert` into `dir` (created if needed).
pub fn write_report(
    cert: &Certificate,
    dir: &Path,
    opts: &ReportOptions,
) -> Result<ReportOutput, CliError> {
    let ctrl = Controller::from_certificate_named(cert, &opts.cert_name)?;
    let figdir = dir.join("figures");
    std::fs::create_dir_all(&figdir)
        .map_err(|e| CliError::Failed(format!("cannot create {}: {e}", figdir.display())))?;
    let write = |p: &Path, s: &str| {
        std::fs::write(p, s)
            .map_err(|e| CliError::Failed(format!("cannot write {}: {e}", p.display())))
    };
    let mut files = Vec::new();
    let mut warnings = Vec::new();
    let th = &cert.theorem;
    let sm = &cert.summary;
    let sys = &ctrl.system;
    let spec = &sys.spec;

    // Evidence computed here.
    let trajs = match &opts.trajectories {
        Some(t) => t.clone(),
        None => {
            let x0s = simulate::sample_for_report(&ctrl, opts.samples, opts.seed, 20_000);
            simulate::simulate_with(&ctrl, &x0s, opts.steps, Policy::Certified, 1e-3)
        }
    };
    let traj_ok = trajs.iter().filter(|t| t.ok()).count();
    let reference = if let Some(e) = &opts.reference_estimate {
        Some(e.clone())
    } else if opts.reference && ctrl.n <= 3 {
        match reference::estimate_for_controller(&ctrl, &ReferenceSettings::default()) {
            Ok(e) => Some(e),
            Err(e) => {
                warnings.push(format!("reference estimate: {e}"));
                None
            }
        }
    } else {
        None
    };
    let covered = reference
        .as_ref()
        .map(|e| e.covered_fraction(|x| ctrl.in_certified_set(x)));

    let mut b: Vec<Block> = Vec::new();
    let title = format!("dosverify report: {}", spec.name);
    b.push(Block::H(1, title.clone()));
    b.push(Block::P(format!(
        "Certificate `{}` (tool {}, schema {}), model SHA-256 `{}`.",
        opts.cert_name, cert.tool_version, cert.schema_version, cert.model_sha256
    )));
    b.push(Block::P(match &opts.check {
        Some((true, msg)) => format!("**Independent checker: ACCEPTED.** {msg}"),
        Some((false, msg)) => format!(
            "**Independent checker: REJECTED.** {msg} Nothing below is proved until the checker accepts the certificate."
        ),
        None => format!(
            "The independent checker was not run by this report: the statements below hold once `dosverify check {}` accepts the certificate.",
            opts.cert_name
        ),
    }));

    // The theorem.
    let bound_steps = ((th.omega2 - th.omega1) / th.delta_omega).ceil().max(0.0)
        + ((th.c2 - th.c1) / th.delta_nu).ceil().max(0.0);
    let ubox = spec
        .input_box
        .iter()
        .map(|[a, c]| format!("[{}, {}]", num(*a), num(*c)))
        .collect::<Vec<_>>()
        .join(" × ");
    b.push(Block::H(2, "The theorem".into()));
    b.push(Block::P(format!(
        "System `{}`: x+ = f(x, u) with states ({}) and inputs ({}), f = ({}), inputs in U = {}, states in X = {}.",
        spec.name,
        spec.states.join(", "),
        spec.inputs.join(", "),
        spec.dynamics.join("; "),
        ubox,
        boxs(&spec.domain)
    )));
    b.push(Block::P(format!(
        "**Claim.** Every initial state in D = {{x ∈ X : ω(x) ≤ ω2}} ∪ E_c2, where ω is the certificate's neural network evaluated at (x, x) and E_c = {{x : (x−x*)ᵀP(x−x*) ≤ c}}, is steered to x* = {} by the switching controller — u = u* + K(x−x*) while ν(x) ≤ c1, the witness input of the C2 leaf containing x while c1 < ν(x) ≤ c2, and the witness input of the C4 leaf containing x otherwise — with every input in U and every state in X. It enters E_c1 within at most ⌈(ω2−ω1)/δω⌉ + ⌈(c2−c1)/δν⌉ = {} steps, after which ν decreases by the factor 1−κ = {} per step. D covers at least **{}** of X (sound lower bound from the proved C4 leaves marked `d`).",
        vecs(&th.x_eq),
        num(bound_steps),
        num(1.0 - th.kappa),
        pct(sm.certified_volume_fraction)
    )));
    b.push(Block::Table(
        vec!["quantity".into(), "value".into(), "meaning".into()],
        vec![
            vec![
                "x*, u*".into(),
                format!("{}, {}", vecs(&th.x_eq), vecs(&th.u_eq)),
                "equilibrium, f(x*, u*) = x*".into(),
            ],
            vec!["P".into(), mat(&th.p), "ν(x) = (x−x*)ᵀP(x−x*)".into()],
            vec![
                "K".into(),
                mat(&th.k),
                "local linear feedback u = u* + K(x−x*)".into(),
            ],
            vec![
                "c1".into(),
                num(th.c1),
                "C1: linear feedback contracts ν on E_c1".into(),
            ],
            vec!["κ".into(), num(th.kappa), "C1 contraction margin".into()],
            vec![
                "c2".into(),
                num(th.c2),
                "C2: a witness decreases ν on E_c2 \\ E_c1".into(),
            ],
            vec!["δν".into(), num(th.delta_nu), "C2 decrease per step".into()],
            vec![
                "ω1".into(),
                num(th.omega1),
                "C3: ω ≤ ω1 implies ν ≤ c2".into(),
            ],
            vec![
                "ω2".into(),
                num(th.omega2),
                "C4: a witness decreases ω on ω1 ≤ ω ≤ ω2".into(),
            ],
            vec![
                "δω".into(),
                num(th.delta_omega),
                "C4 decrease per step".into(),
            ],
        ],
    ));

    // Conditions.
    b.push(Block::H(2, "Conditions".into()));
    let parts: [(&str, &Partition, &str); 4] = [
        (
            "c1",
            &cert.conditions.c1.partition,
            "linear feedback on E_c1",
        ),
        ("c2", &cert.conditions.c2, "ellipsoid annulus c1 ≤ ν ≤ c2"),
        ("c3", &cert.conditions.c3, "inclusion {ω ≤ ω1} ⊆ E_c2"),
        (
            "c4",
            &cert.conditions.c4,
            "value-function annulus ω1 ≤ ω ≤ ω2",
        ),
    ];
    let mut rows = Vec::new();
    let mut vrows = Vec::new();
    let mut indices = Vec::new();
    for (name, p, what) in parts {
        let idx = PartitionIndex::new(p, ctrl.n, &opts.cert_name, &format!("conditions.{name}"))?;
        let s = sm.conditions.get(name);
        rows.push(vec![
            name.to_uppercase(),
            what.into(),
            s.map(|s| s.status.clone()).unwrap_or_else(|| "?".into()),
            s.map(|s| s.proved.to_string()).unwrap_or_default(),
            s.map(|s| s.excluded.to_string()).unwrap_or_default(),
            s.map(|s| s.unknown.to_string()).unwrap_or_default(),
            s.map(|s| s.refuted.to_string()).unwrap_or_default(),
            s.map(|s| num(s.target_level)).unwrap_or_default(),
            s.map(|s| num(s.certified_level)).unwrap_or_default(),
        ]);
        let kv = kind_volumes(&idx);
        let g = |k: &str| kv.iter().find(|e| e.0 == k).map(|e| e.2).unwrap_or(0.0);
        vrows.push(vec![
            name.to_uppercase(),
            boxs(&p.region),
            pct(g("proved") + g("local")),
            pct(g("excluded")),
            pct(g("unknown")),
            pct(g("refuted")),
        ]);
        indices.push((name, idx));
    }
    b.push(Block::Table(
        [
            "condition",
            "statement",
            "status",
            "proved",
            "excluded",
            "unknown",
            "refuted",
            "target level",
            "certified level",
        ]
        .map(String::from)
        .to_vec(),
        rows,
    ));
    b.push(Block::P(format!(
        "C1 proves the contraction ν(f) ≤ (1−κ)ν on the local box x* ± {} from an interval closed-loop Jacobian (LMI with margin), and on the rest of E_c1 by boxes.",
        vecs(&cert.conditions.c1.local_radius)
    )));
    b.push(Block::P(
        "Leaf counts as the certificate states them (`proved` includes C1's `local` leaves). Excluded leaves lie outside the condition's level band; unknown and refuted leaves are admissible only because they are excluded at the certified (shrunk) levels.".into(),
    ));

    // Volumes.
    b.push(Block::H(2, "Volumes".into()));
    b.push(Block::P(
        "Share of each condition's region by leaf kind:".into(),
    ));
    b.push(Block::Table(
        [
            "condition",
            "region",
            "proved",
            "excluded",
            "unknown",
            "refuted",
        ]
        .map(String::from)
        .to_vec(),
        vrows,
    ));
    let mut vol_rows = vec![
        vec![
            "certified D (C4 leaves proved inside ω ≤ ω2)".into(),
            pct(sm.certified_volume_fraction),
            "**proved** lower bound".into(),
        ],
        vec![
            "{ω ≤ ω2} ∪ E_c2, Monte Carlo".into(),
            pct(sm.estimated_volume_fraction),
            "estimate (certifier)".into(),
        ],
        vec![
            "ellipsoid E_c2".into(),
            pct(sm.ellipsoid_volume_fraction),
            "analytic".into(),
        ],
    ];
    if let (Some(e), Some(c)) = (&reference, covered) {
        vol_rows.push(vec![
            format!(
                "reference DOS estimate ({} grid, {} seed cells)",
                e.cells
                    .iter()
                    .map(|c| c.to_string())
                    .collect::<Vec<_>>()
                    .join("×"),
                e.seed_cells
            ),
            pct(e.volume_fraction),
            "**non-formal** estimate".into(),
        ]);
        vol_rows.push(vec![
            "share of the reference estimate inside D".into(),
            pct(c),
            "f64 evaluation at cell centres".into(),
        ]);
    }
    b.push(Block::P("Fractions of vol(X):".into()));
    b.push(Block::Table(
        vec!["set".into(), "fraction".into(), "kind".into()],
        vol_rows,
    ));
    if let Some(e) = &reference {
        b.push(Block::P(format!(
            "The reference estimate is a grid dynamic program, not a proof: a cell of X joins when the image of its centre under some input of a grid of U (sized from the interval hull of f(x, U)) lands in a cell already in the set, starting from the cells in E_c1; deepest cell {} steps. It shows how much of the true domain of stabilization the certified set covers.",
            e.max_depth
        )));
    }

    // Unproved regions.
    b.push(Block::H(2, "Unproved regions".into()));
    let mut any_unproved = false;
    for (name, idx) in &indices {
        let leaves: Vec<(Vec<[f64; 2]>, &Leaf)> = idx
            .leaves()
            .into_iter()
            .filter(|(_, l)| unproved(l))
            .collect();
        if leaves.is_empty() {
            continue;
        }
        any_unproved = true;
        let xvol = sys.domain_volume();
        let total: f64 = leaves.iter().map(|(b, _)| vol(b)).sum();
        let mut hull: Vec<[f64; 2]> = leaves[0].0.clone();
        for (bx, _) in &leaves {
            for (h, v) in hull.iter_mut().zip(bx) {
                h[0] = h[0].min(v[0]);
                h[1] = h[1].max(v[1]);
            }
        }
        b.push(Block::H(
            3,
            format!("{}: {} leaves", name.to_uppercase(), leaves.len()),
        ));
        b.push(Block::P(format!(
            "Total volume {} of X, all within {}.",
            pct(total / xvol),
            boxs(&hull)
        )));
        let mut reasons: Vec<(String, usize, f64)> = Vec::new();
        for (bx, l) in &leaves {
            let why = format!(
                "{}: {}",
                l.t,
                l.why.clone().unwrap_or_else(|| "(no reason given)".into())
            );
            match reasons.iter_mut().find(|r| r.0 == why) {
                Some(r) => {
                    r.1 += 1;
                    r.2 += vol(bx);
                }
                None => reasons.push((why, 1, vol(bx))),
            }
        }
        reasons.sort_by(|a, c| c.2.total_cmp(&a.2).then(a.0.cmp(&c.0)));
        b.push(Block::Table(
            vec!["why".into(), "leaves".into(), "volume (of X)".into()],
            reasons
                .iter()
                .map(|(w, c, v)| vec![w.clone(), c.to_string(), pct(v / xvol)])
                .collect(),
        ));
        let mut largest = leaves.clone();
        largest.sort_by(|a, c| vol(&c.0).total_cmp(&vol(&a.0)));
        let shown = largest.len().min(20);
        b.push(Block::P(format!(
            "The {shown} largest (ν and ω at the centre in f64, to show where they sit relative to the levels):"
        )));
        b.push(Block::Table(
            [
                "box",
                "volume (of X)",
                "kind",
                "ν(centre)",
                "ω(centre)",
                "why",
                "counterexample x",
            ]
            .map(String::from)
            .to_vec(),
            largest[..shown]
                .iter()
                .map(|(bx, l)| {
                    let c: Vec<f64> = bx.iter().map(|[a, d]| 0.5 * (a + d)).collect();
                    vec![
                        boxs(bx),
                        pct(vol(bx) / xvol),
                        l.t.name().to_string(),
                        num(ctrl.nu(&c)),
                        num(ctrl.omega(&c)),
                        l.why.clone().unwrap_or_default(),
                        l.x.as_ref().map(|x| vecs(x)).unwrap_or_default(),
                    ]
                })
                .collect(),
        ));
    }
    if !cert.unproved.is_empty() {
        any_unproved = true;
        let xvol = sys.domain_volume();
        let ub = |r: &crate::schema::UnprovedRegion| -> Vec<[f64; 2]> {
            r.lo.iter().zip(&r.hi).map(|(a, c)| [*a, *c]).collect()
        };
        b.push(Block::H(
            3,
            format!(
                "Boxes the certifier gave up on: {} (listed in the certificate's `unproved`)",
                cert.unproved.len()
            ),
        ));
        let mut groups: Vec<(String, usize, f64, f64)> = Vec::new();
        for r in &cert.unproved {
            let key = format!("{} {}: {}", r.condition, r.kind, r.why);
            let v = vol(&ub(r));
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => {
                    g.1 += 1;
                    g.2 += v;
                    g.3 = g.3.min(r.forced_level);
                }
                None => groups.push((key, 1, v, r.forced_level)),
            }
        }
        groups.sort_by(|a, c| c.2.total_cmp(&a.2).then(a.0.cmp(&c.0)));
        b.push(Block::Table(
            [
                "condition, kind: why",
                "boxes",
                "volume (of X)",
                "lowest forced level",
            ]
            .map(String::from)
            .to_vec(),
            groups
                .iter()
                .map(|(k, c, v, f)| vec![k.clone(), c.to_string(), pct(v / xvol), num(*f)])
                .collect(),
        ));
        let mut largest: Vec<&crate::schema::UnprovedRegion> = cert.unproved.iter().collect();
        largest.sort_by(|a, c| vol(&ub(c)).total_cmp(&vol(&ub(a))));
        let shown = largest.len().min(20);
        b.push(Block::P(format!(
            "The {shown} largest; each lies outside the certified set at the final levels (the checker verifies this), and `forced level` is the bound that made the level shrink:"
        )));
        b.push(Block::Table(
            [
                "condition",
                "box",
                "volume (of X)",
                "kind",
                "forced level",
                "ω(centre)",
                "why",
            ]
            .map(String::from)
            .to_vec(),
            largest[..shown]
                .iter()
                .map(|r| {
                    let bx = ub(r);
                    let c: Vec<f64> = bx.iter().map(|[a, d]| 0.5 * (a + d)).collect();
                    vec![
                        r.condition.clone(),
                        boxs(&bx),
                        pct(vol(&bx) / xvol),
                        r.kind.name().to_string(),
                        num(r.forced_level),
                        if c.len() == ctrl.n {
                            num(ctrl.omega(&c))
                        } else {
                            "(wrong dimension)".into()
                        },
                        r.why.clone(),
                    ]
                })
                .collect(),
        ));
    }
    if !any_unproved {
        b.push(Block::P(
            "None: every leaf of every condition is proved or excluded.".into(),
        ));
    } else {
        b.push(Block::P(
            "These regions are not part of the certified set: the levels were shrunk until every unproved leaf is excluded, so they do not weaken the theorem, only the size of D.".into(),
        ));
    }

    // Figures.
    b.push(Block::H(2, "Figures".into()));
    let panels = build_panels(
        &ctrl,
        &indices[0].1,
        &cert.unproved,
        reference.as_ref(),
        &trajs,
    );
    if !panels.is_empty() {
        let w = 720 * panels.len() as u32;
        let hgt = if panels.len() == 1 { 788 } else { 740 };
        let svg = figure!(figdir, "dos", (w, hgt), files, warnings, |root| draw_dos(
            root, &panels
        ));
        let what = if ctrl.n == 2 {
            "the state plane".to_string()
        } else {
            format!(
                "sections of the state space ({} fixed)",
                spec.states[2..].join(", ")
            )
        };
        b.push(Block::Figure {
            file: "figures/dos.png".into(),
            caption: format!(
                "Domain-of-stabilization estimates in {what}: neural estimate boundary ω = ω2 (black), ellipsoid E_c2 (red; E_c1 light red), proved C4 leaves (green: dark where ω ≤ ω2 is proved), unknown leaves (orange) and refuted leaves (magenta), the non-formal reference estimate (blue outline){}.",
                if ctrl.n == 2 { ", closed-loop trajectories (grey, dots at the start)" } else { "" }
            ),
            svg,
        });
    } else {
        b.push(Block::P(
            "No state-space figure for a one-dimensional state.".into(),
        ));
    }
    if !trajs.is_empty() {
        let svg = figure!(figdir, "norms", (900, 500), files, warnings, |root| {
            draw_norms(root, &ctrl, &trajs)
        });
        b.push(Block::Figure {
            file: "figures/norms.png".into(),
            caption: format!(
                "State-norm profiles |x_k − x*| of {} closed-loop trajectories from states sampled in D (seed {}).",
                trajs.len(),
                opts.seed
            ),
            svg,
        });
        let svg = figure!(
            figdir,
            "inputs",
            (900, 420 * ctrl.m as u32),
            files,
            warnings,
            |root| draw_inputs(root, &ctrl, &trajs)
        );
        b.push(Block::Figure {
            file: "figures/inputs.png".into(),
            caption:
                "Control inputs of the same trajectories; dashed red lines are the bounds of U."
                    .into(),
            svg,
        });
    }

    // Simulation.
    b.push(Block::H(2, "Closed-loop simulation".into()));
    if trajs.is_empty() {
        b.push(Block::P(
            "No initial state of D was found by sampling X; nothing simulated.".into(),
        ));
    } else {
        b.push(Block::P(format!(
            "{} initial states drawn uniformly in X and kept when the controller has an input there (x ∈ D in f64; for the figures, half of them from D \\ E_c2 when possible), {} steps each under the certified switching controller: **{traj_ok} of {} converged** (|x_T − x*| < 1e-3) with every input in U and every state in X (`ν↓`: after entering E_c1, ν shrank by the factor 1−κ at every step, as C1 promises). Simulation is evidence, not proof. All steps are in `trajectories.csv`.",
            trajs.len(),
            opts.steps,
            trajs.len()
        )));
        b.push(Block::Pre(simulate::table(&trajs)));
    }

    // Timings.
    if let Some(t) = &opts.timings {
        b.push(Block::H(2, "Timings".into()));
        b.push(Block::Table(
            vec!["stage".into(), "seconds".into()],
            t.iter()
                .map(|(k, v)| vec![k.clone(), format!("{v:.2}")])
                .collect(),
        ));
    }
    b.push(Block::H(2, "Files".into()));
    b.push(Block::P(
        "`report.html` (this page, self-contained), `report.md`, `figures/*.svg` and `figures/*.png`, `controller.json` (the switching controller as data: K, the levels, every witness box with its input), `trajectories.csv`.".into(),
    ));
    if !warnings.is_empty() {
        b.push(Block::H(2, "Warnings".into()));
        b.push(Block::Pre(warnings.join("\n")));
    }

    let md = dir.join("report.md");
    write(&md, &render_markdown(&b))?;
    let html = dir.join("report.html");
    write(&html, &render_html(&title, &b))?;
    let cj = dir.join("controller.json");
    write(
        &cj,
        &serde_json::to_string_pretty(&ctrl.to_json()).expect("json"),
    )?;
    let csv = dir.join("trajectories.csv");
    write(&csv, &simulate::to_csv(&ctrl, &trajs))?;
    files.extend([md.clone(), html.clone(), cj, csv]);
    files.sort();
    Ok(ReportOutput {
        html,
        markdown: md,
        files,
        reference_fraction: reference.as_ref().map(|e| e.volume_fraction),
        reference_covered: covered,
        trajectories: trajs.len(),
        trajectories_ok: traj_ok,
        warnings,
    })
}

/// Read a timings file: a JSON object of stage name → seconds.
pub fn read_timings(path: &Path) -> Result<Vec<(String, f64)>, InputError> {
    let v: serde_json::Map<String, serde_json::Value> = crate::error::read_json(path)?;
    v.into_iter()
        .map(|(k, x)| match x.as_f64() {
            Some(s) => Ok((k, s)),
            None => Err(InputError::new(
                path.display().to_string(),
                k,
                "must be a number of seconds",
            )),
        })
        .collect()
}

pub fn run(args: &ReportArgs) -> Result<(), CliError> {
    let name = args.file.display().to_string();
    let cert: Certificate = crate::error::read_json(&args.file)?;
    if args.steps == 0 {
        return Err(InputError::new("command line", "--steps", "must be at least 1").into());
    }
    let timings = match &args.timings {
        Some(p) => Some(read_timings(p)?),
        None => None,
    };
    let opts = ReportOptions {
        cert_name: name,
        samples: args.samples,
        steps: args.steps,
        seed: args.seed,
        reference: !args.no_reference,
        timings,
        check: None,
        trajectories: None,
        reference_estimate: None,
    };
    let out = write_report(&cert, &args.out, &opts)?;
    for w in &out.warnings {
        eprintln!("warning: {w}");
    }
    println!("wrote {}", out.html.display());
    println!("wrote {}", out.markdown.display());
    Ok(())
}
