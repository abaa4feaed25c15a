//! SVG pictures of learning runs (`--plots DIR`, and the questions benchmark): the regret bound
//! against questions, and for k = 3 the consistent set on the weight simplex after each iteration
//! (its vertices are the policies compared).
//!
//! Plain SVG text rather than a plotting crate: plotters, the one that fits, needs a font
//! library (font-kit with fontconfig, or an embedded TTF through ab_glyph) only to measure axis
//! labels; these pictures need lines, polygons and text, which SVG viewers lay out.

use crate::FeasibilityReport;
use std::fmt::Write;
use std::path::Path;

const COLOURS: [&str; 5] = ["#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e"];

/// Regret bound (log scale, floored at 1e-6) against questions asked, one line per strategy.
pub fn regret_plot(
    path: &Path,
    title: &str,
    runs: &[(&str, &FeasibilityReport)],
) -> std::io::Result<()> {
    let (width, height, margin) = (640.0, 400.0, 60.0);
    let max_questions = runs
        .iter()
        .flat_map(|(_, r)| r.history.iter().map(|h| h.questions))
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let floor = 1e-6f64;
    let max_regret = runs
        .iter()
        .flat_map(|(_, r)| r.history.iter().map(|h| h.regret_bound))
        .fold(floor * 10.0, f64::max);
    let x = |q: f64| margin + q / max_questions * (width - 2.0 * margin);
    let y = |r: f64| {
        let (low, high) = (floor.log10(), max_regret.log10());
        height
            - margin
            - (r.max(floor).log10() - low) / (high - low).max(1e-9) * (height - 2.0 * margin)
    };
    let mut svg = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n"
    );
    let _ = writeln!(
        svg,
        "<text x='{}' y='20' text-anchor='middle' font-size='14'>{title}</text>",
        width / 2.0
    );
    let _ = writeln!(
        svg,
        "<line x1='{margin}' y1='{}' x2='{}' y2='{}' stroke='black'/>",
        height - margin,
        width - margin,
        height - margin
    );
    let _ = writeln!(
        svg,
        "<line x1='{margin}' y1='{margin}' x2='{margin}' y2='{}' stroke='black'/>",
        height - margin
    );
    let _ = writeln!(
        svg,
        "<text x='{}' y='{}' text-anchor='middle'>questions asked</text>",
        width / 2.0,
        height - 20.0
    );
    let _ = writeln!(
        svg,
        "<text x='15' y='{}' transform='rotate(-90 15 {})' text-anchor='middle'>regret bound over W (log)</text>",
        height / 2.0,
        height / 2.0
    );
    for (index, (name, report)) in runs.iter().enumerate() {
        let colour = COLOURS[index % COLOURS.len()];
        let points: Vec<String> = report
            .history
            .iter()
            .map(|h| format!("{:.1},{:.1}", x(h.questions as f64), y(h.regret_bound)))
            .collect();
        let _ = writeln!(
            svg,
            "<polyline fill='none' stroke='{colour}' stroke-width='2' points='{}'/>",
            points.join(" ")
        );
        let _ = writeln!(
            svg,
            "<text x='{}' y='{}' fill='{colour}'>{name} ({} questions)</text>",
            width - margin - 160.0,
            margin + 16.0 * index as f64,
            report.queries.len()
        );
    }
    svg.push_str("</svg>\n");
    std::fs::write(path, svg)
}

/// The consistent set on the simplex (u space, k = 3) after each iteration, one panel each.
pub fn simplex_plot(
    path: &Path,
    title: &str,
    features: &[String],
    report: &FeasibilityReport,
) -> std::io::Result<()> {
    let panels = report.history.len().max(1);
    let columns = panels.min(5);
    let rows = panels.div_ceil(columns);
    let (size, pad) = (180.0, 20.0);
    let (width, height) = (columns as f64 * size, rows as f64 * size + 30.0);
    // Barycentric coordinates (u0, u1, u2) -> the triangle with corners walk, door, stair.
    let corner = [
        (pad, size - pad),
        (size - pad, size - pad),
        (size / 2.0, pad),
    ];
    let project = |u: &[f64], ox: f64, oy: f64| {
        let px: f64 = (0..3)
            .map(|i| u.get(i).copied().unwrap_or(0.0) * corner[i].0)
            .sum();
        let py: f64 = (0..3)
            .map(|i| u.get(i).copied().unwrap_or(0.0) * corner[i].1)
            .sum();
        (ox + px, oy + py)
    };
    let mut svg = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' font-family='sans-serif' font-size='11'>\n<rect width='100%' height='100%' fill='white'/>\n"
    );
    let _ = writeln!(
        svg,
        "<text x='{}' y='18' text-anchor='middle' font-size='13'>{title}</text>",
        width / 2.0
    );
    for (index, record) in report.history.iter().enumerate() {
        let (ox, oy) = (
            (index % columns) as f64 * size,
            (index / columns) as f64 * size + 30.0,
        );
        let triangle: Vec<String> = corner
            .iter()
            .map(|(cx, cy)| format!("{:.1},{:.1}", ox + cx, oy + cy))
            .collect();
        let _ = writeln!(
            svg,
            "<polygon points='{}' fill='none' stroke='#999'/>",
            triangle.join(" ")
        );
        for ((cx, cy), label) in corner.iter().zip(features) {
            let _ = writeln!(
                svg,
                "<text x='{:.1}' y='{:.1}' fill='#666' font-size='9' text-anchor='middle'>{label}</text>",
                ox + cx,
                oy + cy + if *cy < size / 2.0 { -4.0 } else { 11.0 }
            );
        }
        // The vertices of a convex set, ordered by angle around their centre, outline it.
        let projected: Vec<(f64, f64)> =
            record.vertices.iter().map(|v| project(v, ox, oy)).collect();
        let (cx, cy) = projected
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
        let count = projected.len().max(1) as f64;
        let mut ordered = projected.clone();
        ordered.sort_by(|a, b| {
            (a.1 - cy / count)
                .atan2(a.0 - cx / count)
                .total_cmp(&(b.1 - cy / count).atan2(b.0 - cx / count))
        });
        let outline: Vec<String> = ordered
            .iter()
            .map(|(x, y)| format!("{x:.1},{y:.1}"))
            .collect();
        let _ = writeln!(
            svg,
            "<polygon points='{}' fill='#7570b3' fill-opacity='0.35' stroke='#7570b3'/>",
            outline.join(" ")
        );
        for (x, y) in &projected {
            let _ = writeln!(
                svg,
                "<circle cx='{x:.1}' cy='{y:.1}' r='2.5' fill='#d95f02'/>"
            );
        }
        let _ = writeln!(
            svg,
            "<text x='{}' y='{}'>iteration {} ({} questions)</text>",
            ox + 8.0,
            oy + size - 2.0,
            index + 1,
            record.questions
        );
    }
    svg.push_str("</svg>\n");
    std::fs::write(path, svg)
}

/// The pictures of one learner's run: `<name>-regret.svg` and, for k = 3, `<name>-simplex.svg`.
pub fn learner_pictures(
    dir: &Path,
    name: &str,
    features: &[String],
    report: &FeasibilityReport,
) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    regret_plot(
        &dir.join(format!("{name}-regret.svg")),
        &format!("{name}: regret bound of the current policy against questions"),
        &[(name, report)],
    )?;
    if features.len() == 3 {
        simplex_plot(
            &dir.join(format!("{name}-simplex.svg")),
            &format!(
                "{name}: the consistent weights after each iteration (dots: vertices, whose policies are compared)"
            ),
            features,
            report,
        )?;
    }
    Ok(())
}
