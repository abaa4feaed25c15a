//! Answers that no linear evaluator gives together: finding a small set of them (a deletion
//! filter over margin LPs) and naming it by question. An outcome of learning, not an error.

use crate::constraint::Constraint;
use crate::lp::{self, LpOutcome};
use crate::problem::{Query, answer_constraints};
use crate::sign::Signs;

/// A margin above this makes a set of strict answers satisfiable.
const MARGIN: f64 = 1e-9;

/// Answers that no linear evaluator with the run's signs gives together.
#[derive(Debug, Clone, PartialEq)]
pub struct Contradiction {
    /// The signs every weight vector was to have.
    pub signs: Signs,
    /// A small set of the run's questions that already contradict each other: their number
    /// (1-based, in asking order) and their record.
    pub questions: Vec<(usize, Query)>,
}

impl std::fmt::Display for Contradiction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let named: Vec<String> = self
            .questions
            .iter()
            .map(|(number, query)| {
                let relation = match query.verdict {
                    1 => "preferred to",
                    -1 => "worse than",
                    _ => "as good as",
                };
                format!(
                    "question {number} (iteration {}): {:?} {relation} {:?}",
                    query.iteration, query.first_mu, query.second_mu
                )
            })
            .collect();
        let signs = self.signs.describe();
        if named.is_empty() {
            write!(
                f,
                "no linear evaluator with {signs} gives these answers together with the ones \
                 shared from other learners"
            )?;
        } else {
            write!(
                f,
                "no linear evaluator with {signs} gives {}: {}",
                match named.len() {
                    1 => "this answer".to_string(),
                    n => format!("these {n} answers"),
                },
                named.join("; ")
            )?;
        }
        if self.signs.all_known() {
            // The answers may be consistent once a feature may count the other way.
            write!(
                f,
                "; if a feature may count either way, learn with --sign any (or ? for it)"
            )?;
        }
        Ok(())
    }
}

/// Whether `constraints` leave a point strictly inside every strict answer (an LP that
/// cannot decide counts as yes: it must not stop a run).
pub(crate) fn consistent(dimension: usize, constraints: &[Constraint]) -> bool {
    match lp::strict_margin(dimension, constraints) {
        LpOutcome::Optimal { value, .. } => value > MARGIN,
        LpOutcome::Infeasible => false,
        LpOutcome::Inconclusive(_) => true,
    }
}

/// The contradiction among `constraints` (the weight set's `base` constraints first, then the
/// answers), named by the `queries` whose constraints they are.
pub(crate) fn find(
    dimension: usize,
    n_base: usize,
    constraints: &[Constraint],
    queries: &[Query],
    signs: &Signs,
) -> Contradiction {
    let (base, answers) = constraints.split_at(n_base.min(constraints.len()));
    let kept = deletion_filter(dimension, base, answers);
    let derived = answer_constraints(queries, signs);
    let questions = kept
        .iter()
        .filter_map(|constraint| derived.iter().position(|c| same(c, constraint)))
        .map(|q| (q + 1, queries[q].clone()))
        .collect();
    Contradiction {
        signs: signs.clone(),
        questions,
    }
}

/// A small subset of `answers` that with `base` is already unsatisfiable: each answer the
/// contradiction survives without is dropped.
fn deletion_filter(
    dimension: usize,
    base: &[Constraint],
    answers: &[Constraint],
) -> Vec<Constraint> {
    let satisfiable = |set: &[Constraint]| {
        let all: Vec<Constraint> = base.iter().chain(set).cloned().collect();
        matches!(lp::strict_margin(dimension, &all), LpOutcome::Optimal { value, .. } if value > MARGIN)
    };
    let mut kept: Vec<Constraint> = answers.to_vec();
    let mut index = 0;
    while index < kept.len() {
        let mut without = kept.clone();
        without.remove(index);
        if satisfiable(&without) {
            index += 1;
        } else {
            kept = without;
        }
    }
    kept
}

/// Whether two constraints are the same answer (relation and normal).
pub(crate) fn same(a: &Constraint, b: &Constraint) -> bool {
    a.relation == b.relation
        && a.normal
            .iter()
            .zip(&b.normal)
            .all(|(x, y)| (x - y).abs() <= 1e-12)
}
