//! The problem a learner solves: how many features, which sign the evaluator's weights have,
//! and what is already known (answers the same evaluator gave other learners); and the record
//! of one question and its answer.

use crate::constraint::Constraint;
use irle_common::Verdict;
use serde::Serialize;

/// Which sign the evaluator's weights have; the learner works in u = sign * w on the simplex.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightSign {
    /// w = u: all features desirable.
    Positive,
    /// w = -u: all features undesirable (the paper's experiment).
    Negative,
}

impl serde::Serialize for WeightSign {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl WeightSign {
    /// The sign's name on command lines and in files: positive or negative.
    pub fn name(self) -> &'static str {
        match self {
            WeightSign::Positive => "positive",
            WeightSign::Negative => "negative",
        }
    }

    /// The sign called `name`, or an error that names both.
    pub fn parse(name: &str) -> Result<Self, String> {
        [WeightSign::Positive, WeightSign::Negative]
            .into_iter()
            .find(|sign| sign.name() == name)
            .ok_or_else(|| format!("sign {name:?} is neither \"positive\" nor \"negative\""))
    }

    /// w = factor * u.
    pub fn factor(self) -> f64 {
        match self {
            WeightSign::Positive => 1.0,
            WeightSign::Negative => -1.0,
        }
    }

    /// What every consistent weight vector looks like, in words (for messages).
    pub fn describe(self) -> &'static str {
        match self {
            WeightSign::Negative => "every weight <= 0",
            WeightSign::Positive => "every weight >= 0",
        }
    }

    /// The u-space normal of the hyperplane where mu' and mu'' are worth the same.
    pub fn difference(self, first: &[f64], second: &[f64]) -> Vec<f64> {
        let factor = self.factor();
        first
            .iter()
            .zip(second)
            .map(|(a, b)| factor * (a - b))
            .collect()
    }

    /// The constraint a verdict on (mu', mu'') puts on u; `None` if the two are the same.
    /// This is the one place a verdict becomes a constraint.
    pub fn verdict_constraint(
        self,
        first: &[f64],
        second: &[f64],
        verdict: Verdict,
    ) -> Option<Constraint> {
        let difference = self.difference(first, second);
        match verdict {
            Verdict::PreferFirst => Constraint::greater(difference, 0.0),
            Verdict::PreferSecond => {
                Constraint::greater(difference.iter().map(|d| -d).collect(), 0.0)
            }
            Verdict::Indifferent => Constraint::equal(difference, 0.0),
        }
    }
}

/// What a learning run starts from.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The number of features k.
    pub n_features: usize,
    /// The sign of the evaluator's weights.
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

/// The constraints (u space) that a run's answers impose, for other learners of the same
/// evaluator and features: a verdict depends only on the two feature expectations.
pub fn answer_constraints(queries: &[Query], sign: WeightSign) -> Vec<Constraint> {
    queries
        .iter()
        .filter_map(|q| {
            let verdict = q.verdict().unwrap_or(Verdict::Indifferent);
            sign.verdict_constraint(&q.first_mu, &q.second_mu, verdict)
        })
        .collect()
}
