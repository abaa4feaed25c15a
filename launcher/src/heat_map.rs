//! The Table IV transfer matrix as an SVG heat map (`--plots DIR`, `--report DIR`), drawn on
//! the learner's picture toolkit (`irle_learner::plots::write_svg`).

use crate::experiment::Tables;
use irle_learner::Error;
use irle_learner::plots::{FAMILY, write_svg};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// Table IV as a heat map: one row per learner (robot, objective), one column per robot the
/// learned weights are used on; each cell is Eval, coloured by how far it falls short of that
/// robot's optimum (green: optimal, red: 50% worse or more).
pub fn transfer_heat_map(path: &Path, tables: &Tables) -> Result<(), Error> {
    let learners: Vec<(usize, usize)> = (0..tables.robots.len())
        .flat_map(|r| (0..tables.objectives.len()).map(move |o| (r, o)))
        .collect();
    let rows: Vec<String> = learners
        .iter()
        .map(|&(r, o)| format!("{} {}", tables.robots[r], tables.objectives[o]))
        .collect();
    let columns: Vec<String> = tables.robots.iter().map(|r| format!("on {r}")).collect();
    let values: Vec<Vec<f64>> = learners
        .iter()
        .map(|&(r, o)| tables.transfer[r][o].clone())
        .collect();
    // Evals are costs (negative): the shortfall relative to the optimum, 50% or more is 1.
    let badness: Vec<Vec<f64>> = learners
        .iter()
        .map(|&(r, o)| {
            (0..tables.robots.len())
                .map(|e| {
                    let (value, optimum) = (tables.transfer[r][o][e], tables.optimal[e][o]);
                    ((optimum - value) / optimum.abs().max(1e-12)).clamp(0.0, 0.5) / 0.5
                })
                .collect()
        })
        .collect();
    heat_map(
        path,
        &HeatMap {
            title: "Table IV: Eval of the policy each robot gets from learned weights",
            rows: &rows,
            columns: &columns,
            values: &values,
            badness: &badness,
            legend: "green: the robot's optimal Eval; red: 50% or more below it",
        },
    )
}

/// A matrix as labelled coloured cells: `values[row][column]` printed in each, coloured from
/// green (`badness` 0) to red (`badness` 1).
pub struct HeatMap<'a> {
    /// The picture's title.
    pub title: &'a str,
    /// One label per row.
    pub rows: &'a [String],
    /// One label per column.
    pub columns: &'a [String],
    /// The numbers printed in the cells, by row then column.
    pub values: &'a [Vec<f64>],
    /// How bad each cell is, in [0, 1], by row then column.
    pub badness: &'a [Vec<f64>],
    /// A line under the matrix that says what the colours mean.
    pub legend: &'a str,
}

/// Draws `map` to `path`.
pub fn heat_map(path: &Path, map: &HeatMap) -> Result<(), Error> {
    let (cell_w, cell_h, left, top) = (110, 34, 150, 70);
    let width = left + cell_w * map.columns.len() as i32 + 20;
    let height = top + cell_h * map.rows.len() as i32 + 40;
    write_svg(path, (width as u32, height as u32), |root| {
        let text = |s: &str, at: (i32, i32), pos: Pos, colour: RGBColor| {
            let style = TextStyle::from((FAMILY, 15).into_font())
                .color(&colour)
                .pos(pos);
            root.draw(&Text::new(s.to_string(), at, style))
                .map_err(|e| e.to_string())
        };
        let centre = Pos::new(HPos::Center, VPos::Center);
        text(map.title, (width / 2, 20), centre, BLACK)?;
        for (c, column) in map.columns.iter().enumerate() {
            let x = left + cell_w * c as i32 + cell_w / 2;
            text(column, (x, top - 14), centre, BLACK)?;
        }
        for (r, row) in map.rows.iter().enumerate() {
            let y = top + cell_h * r as i32;
            text(
                row,
                (left - 8, y + cell_h / 2),
                Pos::new(HPos::Right, VPos::Center),
                BLACK,
            )?;
            for c in 0..map.columns.len() {
                let value = map
                    .values
                    .get(r)
                    .and_then(|v| v.get(c))
                    .copied()
                    .unwrap_or(f64::NAN);
                let bad = map
                    .badness
                    .get(r)
                    .and_then(|v| v.get(c))
                    .copied()
                    .unwrap_or(1.0);
                let bad = if bad.is_finite() {
                    bad.clamp(0.0, 1.0)
                } else {
                    1.0
                };
                let fill = RGBColor((80.0 + 175.0 * bad) as u8, (200.0 - 120.0 * bad) as u8, 90);
                let x = left + cell_w * c as i32;
                root.draw(&Rectangle::new(
                    [(x, y), (x + cell_w - 2, y + cell_h - 2)],
                    fill.filled(),
                ))
                .map_err(|e| e.to_string())?;
                let at = (x + cell_w / 2, y + cell_h / 2);
                text(&format!("{value:.3}"), at, centre, WHITE)?;
            }
        }
        let bottom = top + cell_h * map.rows.len() as i32 + 20;
        text(
            map.legend,
            (left, bottom),
            Pos::new(HPos::Left, VPos::Center),
            RGBColor(0x55, 0x55, 0x55),
        )
    })
}
