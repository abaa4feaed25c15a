//! The paper's linear evaluator: f_e(mu', mu'') = sign(<w_e, mu' - mu''>).

use crate::Error;
use irle_common::{FeatureExpectations, Verdict, Weights, dot};

/// |<w_e, mu' - mu''>| below this is indifference (irle's reading of the paper, see docs/reading-table-1.md).
pub const DEFAULT_INDIFFERENCE: f64 = 1e-10;

/// An evaluator that prefers the policy with the larger <w_e, mu>.
#[derive(Debug, Clone)]
pub struct LinearEvaluator {
    weights: Weights,
    indifference: f64,
}

impl LinearEvaluator {
    /// An evaluator for `weights` with the default indifference tolerance.
    pub fn new(weights: Weights) -> Self {
        Self {
            weights,
            indifference: DEFAULT_INDIFFERENCE,
        }
    }

    /// The same evaluator with indifference below `tolerance`.
    pub fn with_indifference(mut self, tolerance: f64) -> Result<Self, Error> {
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(Error::BadTolerance(tolerance));
        }
        self.indifference = tolerance;
        Ok(self)
    }

    /// The evaluator's weights w_e.
    pub fn weights(&self) -> &Weights {
        &self.weights
    }

    /// Margins below this are indifference.
    pub fn indifference(&self) -> f64 {
        self.indifference
    }

    /// f_e(first, second).
    pub fn verdict(
        &self,
        first: &FeatureExpectations,
        second: &FeatureExpectations,
    ) -> Result<Verdict, Error> {
        let k = self.weights.len();
        for mu in [first, second] {
            if mu.len() != k {
                return Err(Error::FeatureCount {
                    expected: k,
                    actual: mu.len(),
                });
            }
        }
        let difference = first.difference(second)?;
        let margin = dot(self.weights.as_slice(), &difference);
        Ok(if margin.abs() < self.indifference {
            Verdict::Indifferent
        } else if margin > 0.0 {
            Verdict::PreferFirst
        } else {
            Verdict::PreferSecond
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mu(values: &[f64]) -> FeatureExpectations {
        FeatureExpectations::new(values.to_vec()).unwrap()
    }

    #[test]
    fn prefers_the_larger_evaluation_and_is_antisymmetric() {
        let evaluator = LinearEvaluator::new(Weights::new(vec![-0.1, -0.15, -0.75]).unwrap());
        let (cheap, costly) = (mu(&[5.0, 1.0, 1.0]), mu(&[5.0, 0.0, 2.0]));
        assert_eq!(evaluator.verdict(&cheap, &costly), Ok(Verdict::PreferFirst));
        assert_eq!(
            evaluator.verdict(&costly, &cheap),
            Ok(Verdict::PreferSecond)
        );
        assert_eq!(evaluator.verdict(&cheap, &cheap), Ok(Verdict::Indifferent));
    }

    #[test]
    fn indifference_tolerance_and_bad_input() {
        let evaluator = LinearEvaluator::new(Weights::new(vec![1.0, -1.0]).unwrap())
            .with_indifference(0.5)
            .unwrap();
        assert_eq!(
            evaluator.verdict(&mu(&[1.0, 0.6]), &mu(&[0.0, 0.0])),
            Ok(Verdict::Indifferent)
        );
        assert_eq!(
            evaluator.verdict(&mu(&[1.0, 0.0]), &mu(&[0.0, 0.0])),
            Ok(Verdict::PreferFirst)
        );
        assert!(matches!(
            evaluator.verdict(&mu(&[1.0]), &mu(&[0.0, 0.0])),
            Err(Error::FeatureCount {
                expected: 2,
                actual: 1
            })
        ));
        assert!(
            LinearEvaluator::new(Weights::new(vec![1.0]).unwrap())
                .with_indifference(f64::NAN)
                .is_err()
        );
    }
}
