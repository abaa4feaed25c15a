//! SVG pictures of learning runs (`--plots DIR`, the report and the questions benchmark): the
//! regret bound against questions, and for k = 3 the consistent set on the weight simplex after
//! each iteration; and [`write_svg`], on which other pictures of irle are drawn.
//!
//! Drawn with `plotters`' SVG backend. Its layout measures labels with an embedded cut-down
//! DejaVu Sans (`assets/`); the SVG names the family `sans-serif`, so viewers draw the text with
//! their own font and nothing is looked up on the host.

use crate::Error;
use crate::report::LearnerReport;
use crate::settings::Backend;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// The font family every picture names.
pub const FAMILY: &str = "sans-serif";
/// The glyphs used to measure labels (see `assets/FONT-LICENSE`).
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");
/// Regret bounds below this are drawn at it, so an exact zero has a place on a log axis.
const REGRET_FLOOR: f64 = 1e-6;
/// The lines' colours, in order (ColorBrewer Dark2).
const COLOURS: [RGBColor; 5] = [
    RGBColor(0x1b, 0x9e, 0x77),
    RGBColor(0xd9, 0x5f, 0x02),
    RGBColor(0x75, 0x70, 0xb3),
    RGBColor(0xe7, 0x29, 0x8a),
    RGBColor(0x66, 0xa6, 0x1e),
];

/// A drawing area of an SVG picture.
pub type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Registers the measuring font with plotters once per process.
fn register_font() -> Result<(), String> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    ok.then_some(())
        .ok_or_else(|| "the embedded font cannot be read".to_string())
}

/// Draws a picture of `size` pixels with `draw` and writes it to `path`, its labels measured
/// with the embedded font.
pub fn write_svg(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area) -> Result<(), String>,
) -> Result<(), Error> {
    let picture_error = |reason: String| Error::Picture {
        path: path.to_path_buf(),
        reason,
    };
    register_font().map_err(picture_error)?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| picture_error(e.to_string()))?;
        draw(&root).map_err(picture_error)?;
        root.present().map_err(|e| picture_error(e.to_string()))?;
    }
    std::fs::write(path, svg).map_err(|source| Error::PictureIo {
        path: path.to_path_buf(),
        source,
    })
}

/// A tick label of a log10 axis: `1`, `1e-3`, `1e2`.
fn power_of_ten(exponent: f64) -> String {
    match exponent.round() as i32 {
        0 => "1".to_string(),
        e => format!("1e{e}"),
    }
}

/// The decades a log axis spans: whole powers of ten around the values, at least four apart.
fn decades(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (low, high) = values
        .map(|v| v.max(REGRET_FLOOR).log10())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
            (l.min(v), h.max(v))
        });
    if !low.is_finite() {
        return (REGRET_FLOOR.log10(), 0.0);
    }
    let (low, high) = (low.floor(), high.ceil());
    (low.min(high - 4.0), high)
}

/// One line of a regret plot: `(questions asked, regret)` points and the run's question count.
#[derive(Debug, Clone)]
pub struct Series<'a> {
    /// The legend's name of the line.
    pub name: &'a str,
    /// Questions asked before each point, and the regret (bound) there.
    pub points: Vec<(usize, f64)>,
    /// Distinct questions the run asked in all.
    pub questions: usize,
}

impl<'a> Series<'a> {
    /// The regret bound over W (or the largest gain found, without vertices) at the start of
    /// each iteration of a run.
    pub fn of(name: &'a str, report: &LearnerReport) -> Self {
        Self {
            name,
            points: report
                .history
                .iter()
                .map(|h| (h.questions, h.regret_bound))
                .collect(),
            questions: report.queries.len(),
        }
    }
}

/// The y axis of the regret plot of a vertex learner's run.
pub const REGRET_BOUND: &str = "regret bound of the current policy over W";

/// Regret (log scale, floored at 1e-6) against questions asked, one line per series; `y_label`
/// says what the regret is.
pub fn regret_plot(path: &Path, title: &str, y_label: &str, runs: &[Series]) -> Result<(), Error> {
    let points = || runs.iter().flat_map(|r| r.points.iter());
    let most = points().map(|p| p.0).max().unwrap_or(0);
    let max_questions = u32::try_from(most).unwrap_or(u32::MAX).max(4);
    let (low, high) = decades(points().map(|p| p.1));
    write_svg(path, (720, 440), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 16))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(0..max_questions, low..high)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("questions asked")
            .y_desc(y_label)
            .x_labels(12)
            .y_labels((high - low) as usize + 1)
            .y_label_formatter(&|v| power_of_ten(*v))
            .label_style((FAMILY, 13))
            .light_line_style(WHITE.mix(0.0))
            .draw()
            .map_err(|e| e.to_string())?;
        for (index, run) in runs.iter().enumerate() {
            let colour = COLOURS[index % COLOURS.len()];
            let points: Vec<(u32, f64)> = run
                .points
                .iter()
                .map(|&(q, regret)| {
                    let q = u32::try_from(q).unwrap_or(u32::MAX);
                    (q, regret.max(REGRET_FLOOR).log10())
                })
                .collect();
            let plural = if run.questions == 1 { "" } else { "s" };
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(format!("{} ({} question{plural})", run.name, run.questions))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(
                    points
                        .into_iter()
                        .map(|p| Circle::new(p, 3, colour.filled())),
                )
                .map_err(|e| e.to_string())?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FAMILY, 13))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK.mix(0.4))
            .draw()
            .map_err(|e| e.to_string())
    })
}

/// One panel of the simplex picture: the triangle, its corner labels, W and its vertices.
fn simplex_panel(panel: &Area, features: &[String], vertices: &[Vec<f64>]) -> Result<(), String> {
    let (width, height) = panel.dim_in_pixel();
    let (width, height) = (width as i32, height as i32);
    let (side, label) = (14, 16);
    // Barycentric (u0, u1, u2) -> bottom left, bottom right, top; labels sit outside the corners.
    let corners = [
        (side, height - label - 2),
        (width - side, height - label - 2),
        (width / 2, label + 2),
    ];
    let project = |u: &[f64]| {
        let along = |axis: fn(&(i32, i32)) -> i32| -> i32 {
            let sum: f64 = (0..3)
                .map(|i| u.get(i).copied().unwrap_or(0.0) * f64::from(axis(&corners[i])))
                .sum();
            sum.round() as i32
        };
        (along(|c| c.0), along(|c| c.1))
    };
    let grey = RGBColor(0x99, 0x99, 0x99);
    let mut outline = corners.to_vec();
    outline.push(corners[0]);
    panel
        .draw(&PathElement::new(outline, grey))
        .map_err(|e| e.to_string())?;
    // Below the bottom corners, above the top one.
    let anchors = [
        (Pos::new(HPos::Left, VPos::Top), 3),
        (Pos::new(HPos::Right, VPos::Top), 3),
        (Pos::new(HPos::Center, VPos::Bottom), -3),
    ];
    for ((corner, name), (anchor, shift)) in corners.iter().zip(features).zip(anchors) {
        let style = TextStyle::from((FAMILY, 11).into_font())
            .color(&RGBColor(0x55, 0x55, 0x55))
            .pos(anchor);
        panel
            .draw(&Text::new(
                name.clone(),
                (corner.0, corner.1 + shift),
                style,
            ))
            .map_err(|e| e.to_string())?;
    }
    let projected: Vec<(i32, i32)> = vertices.iter().map(|v| project(v)).collect();
    let purple = COLOURS[2];
    panel
        .draw(&Polygon::new(
            convex_outline(&projected),
            purple.mix(0.35).filled(),
        ))
        .map_err(|e| e.to_string())?;
    for point in projected {
        panel
            .draw(&Circle::new(point, 3, COLOURS[1].filled()))
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

/// The points of a convex set ordered by angle around their centre, so they outline it.
fn convex_outline(points: &[(i32, i32)]) -> Vec<(i32, i32)> {
    let count = points.len().max(1) as f64;
    let (sx, sy) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + f64::from(*x), b + f64::from(*y))
    });
    let (cx, cy) = (sx / count, sy / count);
    let angle = |p: &(i32, i32)| (f64::from(p.1) - cy).atan2(f64::from(p.0) - cx);
    let mut ordered = points.to_vec();
    ordered.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
    ordered
}

/// The consistent set on the simplex (u space, k = 3) after each iteration, one panel each.
pub fn simplex_plot(
    path: &Path,
    title: &str,
    features: &[String],
    report: &LearnerReport,
) -> Result<(), Error> {
    let panels = report.history.len().max(1);
    let columns = panels.min(5);
    let rows = panels.div_ceil(columns);
    let size = (columns as u32 * 200, rows as u32 * 210 + 40);
    write_svg(path, size, |root| {
        let body = root
            .titled(title, (FAMILY, 14))
            .map_err(|e| e.to_string())?;
        let cells = body.split_evenly((rows, columns));
        for (index, (record, cell)) in report.history.iter().zip(&cells).enumerate() {
            let asked = irle_common::cli::count(record.questions, "question");
            let caption = format!("iteration {} ({asked})", index + 1);
            let panel = cell
                .margin(4, 4, 6, 6)
                .titled(&caption, (FAMILY, 12))
                .map_err(|e| e.to_string())?;
            simplex_panel(&panel, features, &record.vertices)?;
        }
        Ok(())
    })
}

/// Creates the pictures' directory.
fn picture_dir(dir: &Path) -> Result<(), Error> {
    std::fs::create_dir_all(dir).map_err(|source| Error::PictureIo {
        path: dir.to_path_buf(),
        source,
    })
}

/// The pictures of one learner's run: `<name>-regret.svg` (the exact regret bound, or without
/// vertices the largest gain over the current policy found at W's samples) and, for k = 3
/// with vertices, `<name>-simplex.svg`.
pub fn pictures(
    dir: &Path,
    name: &str,
    features: &[String],
    report: &LearnerReport,
) -> Result<(), Error> {
    picture_dir(dir)?;
    let regret = dir.join(format!("{name}-regret.svg"));
    if report.backend == Backend::Samples {
        return regret_plot(
            &regret,
            &format!("{name}: regret of the current policy found at W's samples"),
            "largest gain found over the current policy",
            &[Series::of(name, report)],
        );
    }
    regret_plot(
        &regret,
        &format!("{name}: regret bound of the current policy against questions"),
        REGRET_BOUND,
        &[Series::of(name, report)],
    )?;
    if features.len() == 3 {
        simplex_plot(
            &dir.join(format!("{name}-simplex.svg")),
            &format!("{name}: the consistent weights W after each iteration (dots: its vertices)"),
            features,
            report,
        )?;
    }
    Ok(())
}
