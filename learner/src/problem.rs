//! The problem a learner solves: how many features, which way each counts, and what is
//! already known (answers the same evaluator gave other learners); and the record of one
//! question and its answer.

use crate::constraint::Constraint;
use crate::sign::{Signs, WeightSign};
use irle_common::Verdict;
use serde::Serialize;

/// What a learning run starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The number of features k.
    pub n_features: usize,
    /// The signs of the evaluator's weights.
    pub sign: WeightSign,
    /// Constraints (u space) from answers the same evaluator gave other learners
    /// ([`answer_constraints`]); they narrow W before the first question.
    pub prior: Vec<Constraint>,
}

impl Problem {
    /// A problem of `n_features` features of `sign`, nothing known yet.
    pub fn new(n_features: usize, sign: WeightSign) -> Self {
        Self {
            n_features,
            sign,
            prior: Vec::new(),
        }
    }

    /// The same problem, starting from `prior` constraints (shared answers).
    pub fn with_prior(mut self, prior: Vec<Constraint>) -> Self {
        self.prior = prior;
        self
    }
}

/// One question put to the evaluator, with everything needed to audit it.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Query {
    /// The iteration that asked it (1-based).
    pub iteration: u32,
    /// The weights of the first policy (w'), where the learner knows them.
    pub first_weights: Vec<f64>,
    /// The weights of the second policy (w'').
    pub second_weights: Vec<f64>,
    /// mu'.
    pub first_mu: Vec<f64>,
    /// mu''.
    pub second_mu: Vec<f64>,
    /// The verdict f_e(mu', mu''): 1, 0 or -1.
    pub verdict: i8,
}

impl Query {
    /// The verdict, or an error for a code outside {-1, 0, 1} (a damaged record).
    pub fn verdict(&self) -> Result<Verdict, irle_common::Error> {
        Verdict::from_code(self.verdict as i64)
    }
}

/// The constraints (u space, for `signs`) that a run's answers impose, for other learners of
/// the same evaluator and features: a verdict depends only on the two feature expectations, so
/// answers given to a learner of other signs count too.
pub fn answer_constraints(queries: &[Query], signs: &Signs) -> Vec<Constraint> {
    queries
        .iter()
        .filter_map(|q| {
            let verdict = q.verdict().unwrap_or(Verdict::Indifferent);
            signs.verdict_constraint(&q.first_mu, &q.second_mu, verdict)
        })
        .collect()
}
