//! The report's figures, drawn with plotters: the DOS panels (the state plane, or sections of a
//! 3-D state space), the closed-loop state norms and the control inputs. Guarantees: every shaded
//! box is read from the certificate's trees; level sets and trajectories are f64 illustrations
//! (labelled as such); a figure that cannot be drawn becomes a warning, never a failed report.

use super::contour::{contour, Seg};
use super::render::num;
use super::unproved;
use crate::controller::Controller;
use crate::partition::PartitionIndex;
use crate::reference::ReferenceEstimate;
use crate::schema::{LeafKind, UnprovedRegion};
use crate::simulate::Trajectory;
use plotters::coord::Shift;
use plotters::prelude::*;

pub(super) struct Panel {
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

pub(super) fn build_panels(
    ctrl: &Controller,
    c1_index: &PartitionIndex,
    unproved_boxes: &[UnprovedRegion],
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

pub(super) fn draw_dos<DB: DrawingBackend>(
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

pub(super) fn draw_norms<DB: DrawingBackend>(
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

pub(super) fn draw_inputs<DB: DrawingBackend>(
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
pub(super) use figure;
