//! The paper's experiment: every robot learns every objective, then every learned weight
//! vector is transferred to every robot (Tables II, III and IV), and the report of it.

use crate::in_process::{JudgeEvaluator, LocalEvaluator, LocalSolver};
use crate::{Error, paper};
use irle_evaluator::LinearEvaluator;
use irle_learner::constraint::Constraint;
use irle_learner::ports::{Evaluator, RlSolver};
use irle_learner::{
    LearnerReport, LearnerSettings, Ports, Problem, RunSettings, Strategy, WeightSign,
    answer_constraints,
};
use irle_simulator::{Building, ExactSolver};
use serde_json::{Map, Value, json};
use std::fmt::Write;

/// One learning run's row of Table III.
#[derive(Debug, Clone)]
pub struct LearnedCell {
    /// The average of the final vertices, in w space.
    pub weights: Vec<f64>,
    /// Distinct questions put to the evaluator.
    pub queries: usize,
    /// The full report of the run, when it ran in this process.
    pub report: Option<LearnerReport>,
}

/// Tables II-IV of one experiment, indexed by the building's robot and objective order.
#[derive(Debug, Clone)]
pub struct Tables {
    /// Robot names, in building order.
    pub robots: Vec<String>,
    /// Objective names, in building order.
    pub objectives: Vec<String>,
    /// Each objective's weights (its evaluator's, when the evaluator is linear).
    pub objective_weights: Vec<Vec<f64>>,
    /// Table II: `optimal[robot][objective]`, Eval of the optimal policy.
    pub optimal: Vec<Vec<f64>>,
    /// Table III: `learned[robot][objective]`.
    pub learned: Vec<Vec<LearnedCell>>,
    /// Table IV: `transfer[learned_by][objective][evaluated_on]`, Eval under the objective.
    pub transfer: Vec<Vec<Vec<f64>>>,
}

/// Table II: Eval of each robot's optimal policy under each objective.
pub fn optimal_evaluations(building: &Building) -> Result<Vec<Vec<f64>>, Error> {
    building
        .robots()
        .iter()
        .map(|(_, mdp)| {
            let mut solver = ExactSolver::new(mdp);
            building
                .objectives()
                .iter()
                .map(|(_, w)| Ok(solver.solve(w)?.eval))
                .collect()
        })
        .collect()
}

/// How the learners of an experiment learn: their settings and the sign they are told.
#[derive(Debug, Clone, PartialEq)]
pub struct Learning {
    /// Every learner's settings.
    pub settings: LearnerSettings,
    /// The sign of the objectives' weights.
    pub sign: WeightSign,
}

impl Learning {
    /// The paper's experiment with `strategy`: negative weights, default settings.
    pub fn of(strategy: Strategy) -> Self {
        Self {
            settings: LearnerSettings::of(strategy),
            sign: WeightSign::NEGATIVE,
        }
    }
}

/// What to tell a user whose sign an evaluator's true weights contradict, `theirs` being those
/// weights' signs, as a setting of an experiment file (`in_file`) or a flag.
pub fn give_the_sign(theirs: &str, in_file: bool) -> String {
    let [any, these] = match in_file {
        true => ["sign = \"any\"".to_string(), format!("sign = \"{theirs}\"")],
        false => ["--sign any".to_string(), format!("--sign={theirs}")],
    };
    format!(
        "give {any} to learn which way the features count, or {these} (the signs of those weights)"
    )
}

/// Refuses a sign that the building's objectives, the evaluators of the paper's experiment,
/// contradict: its learners would search where their evaluators are not, and their answers may
/// well not show it.
pub fn check_objectives_fit(building: &Building, sign: &WeightSign) -> Result<(), Error> {
    let names = building
        .robots()
        .first()
        .map(|(_, mdp)| mdp.feature_names().to_vec())
        .unwrap_or_default();
    for (id, weights) in building.objectives() {
        if let Some((against, theirs)) = sign.against(weights.as_slice(), &names) {
            return Err(Error::Usage(format!(
                "--sign {sign}: objective {id}'s weights count the other way on {}: {}",
                against.join(", "),
                give_the_sign(&theirs, false)
            )));
        }
    }
    Ok(())
}

/// One learning run in this process: `robot` learns objective `objective`.
pub fn learn_in_process(
    building: &Building,
    robot: usize,
    objective: usize,
    learning: &Learning,
) -> Result<LearnerReport, Error> {
    learn_with_prior(building, robot, objective, learning, Vec::new())
}

/// One learning run in this process that starts from `prior` constraints (shared answers).
pub fn learn_with_prior(
    building: &Building,
    robot: usize,
    objective: usize,
    learning: &Learning,
    prior: Vec<Constraint>,
) -> Result<LearnerReport, Error> {
    let (_, mdp) = &building.robots()[robot];
    let (_, weights) = &building.objectives()[objective];
    let evaluator = LocalEvaluator(LinearEvaluator::new(weights.clone()));
    let problem = Problem::new(mdp.n_features(), learning.sign.clone()).with_prior(prior);
    let solver = LocalSolver(ExactSolver::new(mdp));
    learn(
        problem,
        solver,
        evaluator,
        RunSettings::of(learning.settings.clone()),
    )
}

/// One learning run in this process against `judge` (noisy, logged, scripted), asking each
/// question until one verdict leads by `lead` answers; the report counts the askings.
pub fn learn_with_judge<J: irle_evaluator::Judge>(
    building: &Building,
    robot: usize,
    learning: &Learning,
    judge: J,
    lead: u32,
) -> Result<LearnerReport, Error> {
    let (name, mdp) = &building.robots()[robot];
    let problem = Problem::new(mdp.n_features(), learning.sign.clone());
    let settings = RunSettings {
        confirm: lead,
        ..RunSettings::of(learning.settings.clone())
    };
    let evaluator = JudgeEvaluator::new(judge, name.as_str());
    learn(
        problem,
        LocalSolver(ExactSolver::new(mdp)),
        evaluator,
        settings,
    )
}

/// A whole run in this process over `solver` and `evaluator`, to its end.
pub fn learn(
    problem: Problem,
    solver: impl RlSolver,
    evaluator: impl Evaluator,
    settings: RunSettings,
) -> Result<LearnerReport, Error> {
    let ports = Ports { solver, evaluator };
    Ok(irle_learner::run(
        problem,
        ports,
        settings,
        &mut |_| {},
        &mut || true,
    )?)
}

/// Table IV for learned weights: `transfer[learned_by][objective][evaluated_on]`.
pub fn transfer_evaluations(
    building: &Building,
    learned: &[Vec<Vec<f64>>],
) -> Result<Vec<Vec<Vec<f64>>>, Error> {
    let mut transfer = Vec::new();
    for per_objective in learned {
        let mut row = Vec::new();
        for (objective, learned_weights) in per_objective.iter().enumerate() {
            let original = &building.objectives()[objective].1;
            let learned_weights = irle_common::Weights::new(learned_weights.clone())?;
            let mut cells = Vec::new();
            for (_, mdp) in building.robots() {
                let solution = ExactSolver::new(mdp).solve(&learned_weights)?;
                cells.push(original.evaluate(&solution.mu));
            }
            row.push(cells);
        }
        transfer.push(row);
    }
    Ok(transfer)
}

/// Runs the whole experiment in this process.
pub fn reproduce_in_process(building: &Building, learning: &Learning) -> Result<Tables, Error> {
    reproduce_runs(building, learning, false)
}

/// As [`reproduce_in_process`], with one answer pool per objective: each learner starts from
/// the answers the objective's evaluator gave the learners before it (robots in building order).
pub fn reproduce_with_shared_answers(
    building: &Building,
    learning: &Learning,
) -> Result<Tables, Error> {
    reproduce_runs(building, learning, true)
}

fn reproduce_runs(building: &Building, learning: &Learning, share: bool) -> Result<Tables, Error> {
    let mut pools: Vec<Vec<Constraint>> = vec![Vec::new(); building.objectives().len()];
    let mut learned = Vec::new();
    for robot in 0..building.robots().len() {
        let mut row = Vec::new();
        for (objective, pool) in pools.iter_mut().enumerate() {
            let prior = if share { pool.clone() } else { Vec::new() };
            let report = learn_with_prior(building, robot, objective, learning, prior)?;
            if let Some(outcome) = report.outcome.as_ref().filter(|o| !o.is_success()) {
                let (robot, _) = &building.robots()[robot];
                let (objective, _) = &building.objectives()[objective];
                return Err(Error::Learner {
                    learner: format!("{robot}-{objective}"),
                    message: outcome.to_string(),
                });
            }
            if share {
                let signs = learning.sign.of(building.robots()[robot].1.n_features());
                let signs = signs.map_err(|m| Error::Learn(irle_learner::Error::Unsupported(m)))?;
                pool.extend(answer_constraints(&report.queries, &signs));
            }
            row.push(LearnedCell {
                weights: report.weights.as_slice().to_vec(),
                queries: report.queries.len(),
                report: Some(report),
            });
        }
        learned.push(row);
    }
    assemble(building, learned)
}

/// Builds Tables II and IV around the learning runs of Table III.
pub fn assemble(building: &Building, learned: Vec<Vec<LearnedCell>>) -> Result<Tables, Error> {
    let weights: Vec<Vec<Vec<f64>>> = learned
        .iter()
        .map(|row| row.iter().map(|c| c.weights.clone()).collect())
        .collect();
    Ok(Tables {
        robots: building
            .robots()
            .iter()
            .map(|(id, _)| id.to_string())
            .collect(),
        objectives: building
            .objectives()
            .iter()
            .map(|(id, _)| id.to_string())
            .collect(),
        objective_weights: building
            .objectives()
            .iter()
            .map(|(_, w)| w.as_slice().to_vec())
            .collect(),
        optimal: optimal_evaluations(building)?,
        transfer: transfer_evaluations(building, &weights)?,
        learned,
    })
}

fn round(value: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    (value * scale).round() / scale
}

impl Tables {
    /// The JSON document of `--json`: `table2[robot][objective]`, `table3[robot][objective]`,
    /// `table4[learned_by][objective][evaluated_on]`, every number at full precision (the
    /// shortest text that reads back as the same f64); only the printed tables round. Each
    /// Table III cell also has the field's measures against the objective's weights:
    /// `alignment`, cos(learned, objective), and `regret`, the objective's Eval of its optimal
    /// policy less that of the learned weights' policy on the same robot.
    pub fn to_json(&self) -> Value {
        let mut table2 = Map::new();
        let mut table3 = Map::new();
        let mut table4 = Map::new();
        for (r, robot) in self.robots.iter().enumerate() {
            let mut t2 = Map::new();
            let mut t3 = Map::new();
            let mut t4 = Map::new();
            for (o, objective) in self.objectives.iter().enumerate() {
                t2.insert(objective.clone(), json!(self.optimal[r][o]));
                let cell = &self.learned[r][o];
                let alignment = irle_common::alignment(&cell.weights, &self.objective_weights[o]);
                let regret = self.optimal[r][o] - self.transfer[r][o][r];
                t3.insert(
                    objective.clone(),
                    json!({"weights": cell.weights, "queries": cell.queries,
                           "alignment": alignment, "regret": regret}),
                );
                let mut on = Map::new();
                for (e, evaluated_on) in self.robots.iter().enumerate() {
                    on.insert(evaluated_on.clone(), json!(self.transfer[r][o][e]));
                }
                t4.insert(objective.clone(), Value::Object(on));
            }
            table2.insert(robot.clone(), Value::Object(t2));
            table3.insert(robot.clone(), Value::Object(t3));
            table4.insert(robot.clone(), Value::Object(t4));
        }
        json!({"table2": table2, "table3": table3, "table4": table4})
    }

    /// The three tables as text; with `paper`, the published values and the differences too.
    pub fn render(&self, paper: bool) -> String {
        let mut out = String::new();
        let cell = |ours: f64, published: Option<f64>| match (paper, published) {
            (true, Some(p)) => format!("{ours:>7.3} {p:>7.3} {:>+7.3}", round(ours, 3) - p),
            _ => format!("{ours:>7.3}"),
        };
        let header = |out: &mut String, first: &str| {
            let _ = write!(out, "{first:<12}");
            for robot in &self.robots {
                let width = if paper { 23 } else { 7 };
                let _ = write!(out, " | {robot:^width$}");
            }
            out.push('\n');
            if paper {
                let _ = write!(out, "{:<12}", "");
                for _ in &self.robots {
                    let _ = write!(out, " | {:>7} {:>7} {:>7}", "ours", "paper", "diff");
                }
                out.push('\n');
            }
        };

        out.push_str("Table II: Eval of the optimal policy\n");
        header(&mut out, "objective");
        for (o, objective) in self.objectives.iter().enumerate() {
            let _ = write!(out, "{objective:<12}");
            for (r, robot) in self.robots.iter().enumerate() {
                let _ = write!(
                    out,
                    " | {}",
                    cell(self.optimal[r][o], paper::table2(robot, objective))
                );
            }
            out.push('\n');
        }

        out.push_str(
            "\nTable III: learned weights (average of the final vertices) and questions asked\n",
        );
        for (r, robot) in self.robots.iter().enumerate() {
            for (o, objective) in self.objectives.iter().enumerate() {
                let learned = &self.learned[r][o];
                let weights: Vec<String> = learned
                    .weights
                    .iter()
                    .map(|w| format!("{w:>7.3}"))
                    .collect();
                let _ = write!(
                    out,
                    "{robot:<8} {objective:<4} ours  ({}) queries {:>3}",
                    weights.join(","),
                    learned.queries
                );
                if let (true, Some((published, queries))) = (paper, paper::table3(robot, objective))
                {
                    let published: Vec<String> =
                        published.iter().map(|w| format!("{w:>7.3}")).collect();
                    let gaps: Vec<String> = learned
                        .weights
                        .iter()
                        .zip(
                            paper::table3(robot, objective)
                                .map(|p| p.0)
                                .unwrap_or_default(),
                        )
                        .map(|(a, b)| format!("{:>+7.3}", round(*a, 3) - b))
                        .collect();
                    let _ = write!(
                        out,
                        "\n              paper ({}) queries {queries:>3}\n              diff  ({}) queries {:>+3}",
                        published.join(","),
                        gaps.join(","),
                        learned.queries as i64 - queries as i64
                    );
                }
                out.push('\n');
            }
        }

        out.push_str("\nTable IV: Eval under the objective of the policy each robot gets from learned weights\n");
        header(&mut out, "learned by");
        for (l, learned_by) in self.robots.iter().enumerate() {
            for (o, objective) in self.objectives.iter().enumerate() {
                let _ = write!(out, "{:<12}", format!("{learned_by} {objective}"));
                for (e, evaluated_on) in self.robots.iter().enumerate() {
                    let _ = write!(
                        out,
                        " | {}",
                        cell(
                            self.transfer[l][o][e],
                            paper::table4(learned_by, objective, evaluated_on)
                        )
                    );
                }
                out.push('\n');
            }
        }
        out
    }
}
