//! The Table IV transfer matrix as an SVG heat map (`--plots DIR`).

use crate::experiment::Tables;
use std::fmt::Write;
use std::path::Path;

/// Table IV as a heat map: one row per learner (robot, objective), one column per robot the
/// learned weights are used on; each cell is Eval, coloured by how far it falls short of that
/// robot's optimum (green: optimal, red: 50% worse or more).
pub fn transfer_heat_map(path: &Path, tables: &Tables) -> std::io::Result<()> {
    let (cell_w, cell_h, left, top) = (110.0, 34.0, 130.0, 60.0);
    let rows: Vec<(usize, usize)> = (0..tables.robots.len())
        .flat_map(|r| (0..tables.objectives.len()).map(move |o| (r, o)))
        .collect();
    let width = left + cell_w * tables.robots.len() as f64 + 20.0;
    let height = top + cell_h * rows.len() as f64 + 40.0;
    let mut svg = format!(
        "<svg xmlns='http://www.w3.org/2000/svg' width='{width}' height='{height}' font-family='sans-serif' font-size='12'>\n<rect width='100%' height='100%' fill='white'/>\n"
    );
    let _ = writeln!(
        svg,
        "<text x='{}' y='20' text-anchor='middle' font-size='14'>Table IV: Eval of the policy each robot gets from learned weights</text>",
        width / 2.0
    );
    for (e, robot) in tables.robots.iter().enumerate() {
        let _ = writeln!(
            svg,
            "<text x='{:.1}' y='{:.1}' text-anchor='middle'>on {robot}</text>",
            left + cell_w * (e as f64 + 0.5),
            top - 10.0
        );
    }
    for (row, (r, o)) in rows.iter().enumerate() {
        let y = top + cell_h * row as f64;
        let _ = writeln!(
            svg,
            "<text x='{:.1}' y='{:.1}' text-anchor='end'>{} {}</text>",
            left - 8.0,
            y + cell_h / 2.0 + 4.0,
            tables.robots[*r],
            tables.objectives[*o]
        );
        for e in 0..tables.robots.len() {
            let value = tables.transfer[*r][*o][e];
            let optimum = tables.optimal[e][*o];
            // Evals are costs (negative): the shortfall relative to the optimum, in [0, 1].
            let shortfall = ((optimum - value) / optimum.abs().max(1e-12)).clamp(0.0, 0.5) / 0.5;
            let (red, green) = (
                (80.0 + 175.0 * shortfall) as u8,
                (200.0 - 120.0 * shortfall) as u8,
            );
            let _ = writeln!(
                svg,
                "<rect x='{:.1}' y='{y:.1}' width='{cell_w}' height='{cell_h}' fill='rgb({red},{green},90)' stroke='white'/><text x='{:.1}' y='{:.1}' text-anchor='middle' fill='white' font-weight='bold'>{value:.3}</text>",
                left + cell_w * e as f64,
                left + cell_w * (e as f64 + 0.5),
                y + cell_h / 2.0 + 4.0
            );
        }
    }
    let _ = writeln!(
        svg,
        "<text x='{left}' y='{:.1}' fill='#555'>green: the robot's optimal Eval; red: 50% or more below it</text>",
        height - 12.0
    );
    svg.push_str("</svg>\n");
    std::fs::write(path, svg)
}
