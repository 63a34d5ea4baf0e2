//! The report's figures, drawn with plotters: the DOS panels (the state plane, or sections of a
//! 3-D state space) with the C5 layer bands under the other elements, the closed-loop state
//! norms and the control inputs. Guarantees: every shaded box comes from the certificate's trees
//! (see `panels`); level sets and trajectories are f64 illustrations (labelled as such); the
//! legend lists only what is drawn; a figure that cannot be drawn becomes a warning, never a
//! failed report.

use super::contour::Seg;
use super::extension::Bands;
use super::panels::{Panel, BAND0, INNER_EC2, PROVED_C4, PROVED_IN_D, REFUTED_C4, UNKNOWN_C4};
use crate::controller::Controller;
use crate::simulate::Trajectory;
use plotters::coord::Shift;
use plotters::prelude::*;

type DynErr = Box<dyn std::error::Error>;

const PROVED_D: RGBColor = RGBColor(150, 205, 150);
const PROVED: RGBColor = RGBColor(205, 232, 205);
const UNKNOWN: RGBColor = RGBColor(255, 160, 40);
const REFUTED: RGBColor = RGBColor(200, 40, 200);
const REFC: RGBColor = RGBColor(30, 90, 230);
const ELLC: RGBColor = RGBColor(220, 20, 20);
const INNER: RGBColor = RGBColor(250, 215, 215);
const TRAJC: RGBColor = RGBColor(90, 90, 90);

/// The fill of a raster code.
fn fill(code: u8, bands: &Bands) -> RGBColor {
    match code {
        PROVED_IN_D => PROVED_D,
        PROVED_C4 => PROVED,
        UNKNOWN_C4 => UNKNOWN,
        REFUTED_C4 => REFUTED,
        INNER_EC2 => INNER,
        c => {
            let (r, g, b) = bands.color((c.saturating_sub(BAND0)) as usize);
            RGBColor(r, g, b)
        }
    }
}

/// Raster codes in drawing order: the C5 bands first (under everything), then the rest.
fn codes(bands: &Bands) -> Vec<u8> {
    let mut v: Vec<u8> = (0..bands.count()).map(|b| BAND0 + b as u8).collect();
    v.extend([INNER_EC2, PROVED_IN_D, PROVED_C4, UNKNOWN_C4, REFUTED_C4]);
    v
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    bands: &Bands,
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
    for k in codes(bands) {
        let c = fill(k, bands);
        chart.draw_series(
            p.shade
                .iter()
                .filter(|r| r.4 == k)
                .map(|r| Rectangle::new([(r.0, r.2), (r.1, r.3)], c.filled())),
        )?;
    }
    chart.draw_series(p.unproved.iter().map(|r| {
        Rectangle::new(
            [(r.0, r.2), (r.1, r.3)],
            ShapeStyle::from(&if r.4 == REFUTED_C4 {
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
        chart.draw_series(segs(&p.reference, ShapeStyle::from(&REFC).stroke_width(2)))?;
    }
    for t in &p.trajs {
        chart.draw_series(LineSeries::new(t.iter().copied(), TRAJC.stroke_width(1)))?;
        chart.draw_series(t.first().map(|&pt| Circle::new(pt, 3, TRAJC.filled())))?;
    }
    chart.draw_series(segs(&p.neural, ShapeStyle::from(&BLACK).stroke_width(2)))?;
    chart.draw_series(segs(&p.ell2, ShapeStyle::from(&ELLC).stroke_width(2)))?;
    chart.draw_series(segs(
        &p.ell1,
        ShapeStyle::from(&ELLC.mix(0.6)).stroke_width(1),
    ))?;
    Ok(())
}

enum Swatch {
    Fill(RGBColor),
    Line(RGBAColor, u32),
}

/// The legend entries for what the panels show.
fn legend_items(panels: &[Panel], bands: &Bands, autonomous: bool) -> Vec<(Swatch, String)> {
    let has = |k: u8| panels.iter().any(|p| p.shade.iter().any(|r| r.4 == k));
    let mut items: Vec<(Swatch, String)> = Vec::new();
    for (k, l) in [
        (PROVED_IN_D, "proved C4 leaf, ω ≤ ω2 proved (in D)"),
        (PROVED_C4, "proved C4 leaf, partly ω > ω2"),
        (INNER_EC2, "E_c2, covered by proved C1/C2 leaves"),
        (UNKNOWN_C4, "unknown C4 leaf"),
        (REFUTED_C4, "refuted C4 leaf"),
    ] {
        if has(k) {
            items.push((Swatch::Fill(fill(k, bands)), l.to_string()));
        }
    }
    for b in 0..bands.count() {
        if has(BAND0 + b as u8) {
            items.push((Swatch::Fill(fill(BAND0 + b as u8, bands)), bands.label(b)));
        }
    }
    items.push((
        Swatch::Line(BLACK.to_rgba(), 3),
        "neural estimate boundary ω = ω2".into(),
    ));
    items.push((Swatch::Line(ELLC.to_rgba(), 3), "ellipsoid E_c2".into()));
    items.push((Swatch::Line(ELLC.mix(0.6), 1), "ellipsoid E_c1".into()));
    if panels.iter().any(|p| !p.reference.is_empty()) {
        let what = if autonomous { "DOA" } else { "DOS" };
        items.push((
            Swatch::Line(REFC.to_rgba(), 3),
            format!("reference {what} estimate (grid, non-formal)"),
        ));
    }
    if panels.iter().any(|p| !p.trajs.is_empty()) {
        items.push((
            Swatch::Line(TRAJC.to_rgba(), 1),
            "closed-loop trajectories".into(),
        ));
    }
    items
}

const LEGEND_X0: i32 = 60;
const LEGEND_ROW: i32 = 24;

/// Positions of the legend entries in a strip `width` pixels wide, given each label's width.
fn legend_layout(widths: &[i32], width: i32) -> Vec<(i32, i32)> {
    let (mut x, mut y) = (LEGEND_X0, 8i32);
    let mut out = Vec::with_capacity(widths.len());
    for tw in widths {
        let need = 22 + tw + 28;
        if x + need > width && x > LEGEND_X0 {
            x = LEGEND_X0;
            y += LEGEND_ROW;
        }
        out.push((x, y));
        x += need;
    }
    out
}

/// The strip height for a layout.
fn strip_height(pos: &[(i32, i32)]) -> u32 {
    (pos.iter().map(|p| p.1).max().unwrap_or(8) + LEGEND_ROW + 12) as u32
}

/// The DOS figure's size: 720 × 680 pixels per panel plus the legend strip (label widths
/// estimated at 9 px per character; drawing measures them).
pub(super) fn dos_size(panels: &[Panel], bands: &Bands, autonomous: bool) -> (u32, u32) {
    let w = 720 * panels.len().max(1) as u32;
    let widths: Vec<i32> = legend_items(panels, bands, autonomous)
        .iter()
        .map(|(_, l)| 9 * l.chars().count() as i32)
        .collect();
    (w, 680 + strip_height(&legend_layout(&widths, w as i32)))
}

/// The legend as a strip under the panels (a legend inside would hide part of the sets).
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    items: &[(Swatch, String)],
    pos: &[(i32, i32)],
    font: &TextStyle,
) -> Result<(), DynErr>
where
    DB::ErrorType: 'static,
{
    for ((sw, label), &(x, y)) in items.iter().zip(pos) {
        match sw {
            Swatch::Fill(c) => {
                area.draw(&Rectangle::new([(x, y + 2), (x + 16, y + 14)], c.filled()))?;
            }
            Swatch::Line(c, wd) => {
                area.draw(&PathElement::new(
                    vec![(x, y + 8), (x + 16, y + 8)],
                    ShapeStyle::from(c).stroke_width(*wd),
                ))?;
            }
        }
        area.draw(&Text::new(label.clone(), (x + 22, y), font.clone()))?;
    }
    Ok(())
}

pub(super) fn draw_dos<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    panels: &[Panel],
    bands: &Bands,
    autonomous: bool,
) -> Result<(), DynErr>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (w, h) = root.dim_in_pixel();
    let items = legend_items(panels, bands, autonomous);
    let font: TextStyle = ("sans-serif", 15).into_font().into();
    let mut widths = Vec::with_capacity(items.len());
    for (_, l) in &items {
        widths.push(root.estimate_text_size(l, &font)?.0 as i32);
    }
    let pos = legend_layout(&widths, w as i32);
    let strip = strip_height(&pos).min(h / 2);
    let (top, bottom) = root.split_vertically(h.saturating_sub(strip));
    let areas = top.split_evenly((1, panels.len().max(1)));
    for (a, p) in areas.iter().zip(panels) {
        draw_panel(a, p, bands)?;
    }
    draw_legend(&bottom, &items, &pos, &font)?;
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
