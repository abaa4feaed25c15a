//! The Table IV transfer matrix as an SVG heat map (`--plots DIR`, `--report DIR`).

use crate::experiment::Tables;
use std::path::Path;

/// Table IV as a heat map: one row per learner (robot, objective), one column per robot the
/// learned weights are used on; each cell is Eval, coloured by how far it falls short of that
/// robot's optimum (green: optimal, red: 50% worse or more).
pub fn transfer_heat_map(path: &Path, tables: &Tables) -> Result<(), irle_learner::Error> {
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
    irle_learner::plots::heat_map(
        path,
        &irle_learner::plots::HeatMap {
            title: "Table IV: Eval of the policy each robot gets from learned weights",
            rows: &rows,
            columns: &columns,
            values: &values,
            badness: &badness,
            legend: "green: the robot's optimal Eval; red: 50% or more below it",
        },
    )
}
