//! Domain types shared by every process: weights, feature expectations, verdicts and names.

use crate::Error;
use serde::{Deserialize, Serialize};
use std::fmt;

/// The inner product of two equally long slices.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The alignment of two weight vectors, cos(a, b): 1 when they point the same way (the
/// preference-learning literature's measure of learned against true weights); 0 if either is 0.
pub fn alignment(a: &[f64], b: &[f64]) -> f64 {
    let norms = dot(a, a).sqrt() * dot(b, b).sqrt();
    if norms > 0.0 { dot(a, b) / norms } else { 0.0 }
}

fn check_finite(what: &'static str, values: &[f64]) -> Result<(), Error> {
    if values.is_empty() {
        return Err(Error::Empty { what });
    }
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            what,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

/// A vector type of finite components, at least one: its constructor, its slice and the
/// serde conversions through `Vec<f64>`, which check it on receipt.
macro_rules! finite_vector {
    ($(#[$doc:meta])* $name:ident, $what:literal) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
        pub struct $name(Vec<f64>);

        impl $name {
            #[doc = concat!("The ", $what, " of these components; refuses empty or non-finite ones.")]
            pub fn new(components: Vec<f64>) -> Result<Self, Error> {
                check_finite($what, &components)?;
                Ok(Self(components))
            }

            /// The components, one per feature.
            pub fn as_slice(&self) -> &[f64] {
                &self.0
            }

            /// The number of features.
            pub fn len(&self) -> usize {
                self.0.len()
            }

            /// Always false: there is at least one component.
            pub fn is_empty(&self) -> bool {
                self.0.is_empty()
            }
        }

        impl TryFrom<Vec<f64>> for $name {
            type Error = Error;
            fn try_from(components: Vec<f64>) -> Result<Self, Error> {
                Self::new(components)
            }
        }

        impl From<$name> for Vec<f64> {
            fn from(vector: $name) -> Self {
                vector.0
            }
        }
    };
}

finite_vector!(
    /// A reward weight vector w: the reward of (s, a) is <w, phi(s, a)>.
    Weights,
    "weights"
);

impl Weights {
    /// <w, mu>, the evaluation of a policy whose feature expectations are `mu`.
    pub fn evaluate(&self, mu: &FeatureExpectations) -> f64 {
        dot(&self.0, mu.as_slice())
    }
}

finite_vector!(
    /// Feature expectations mu(pi): the expected discounted sum of feature vectors under a policy.
    FeatureExpectations,
    "feature expectations"
);

impl FeatureExpectations {
    /// `self - other`, component by component; the lengths must agree.
    pub fn difference(&self, other: &Self) -> Result<Vec<f64>, Error> {
        if self.len() != other.len() {
            return Err(Error::LengthMismatch {
                what: "feature-expectation pair",
                expected: self.len(),
                actual: other.len(),
            });
        }
        Ok(self.0.iter().zip(&other.0).map(|(a, b)| a - b).collect())
    }
}

/// A deterministic stationary policy: the index of the action taken in each state.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Policy(pub Vec<u32>);

impl Policy {
    /// The action index taken in `state`.
    pub fn action(&self, state: usize) -> usize {
        self.0[state] as usize
    }

    /// The number of states the policy covers.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True for a policy over no states.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// The evaluator's answer f_e(mu', mu'') about two feature expectations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Verdict {
    /// mu' is preferred (f_e = 1).
    PreferFirst,
    /// Neither is preferred (f_e = 0).
    Indifferent,
    /// mu'' is preferred (f_e = -1).
    PreferSecond,
}

impl Verdict {
    /// The paper's code: 1, 0 or -1.
    pub fn code(self) -> i8 {
        match self {
            Verdict::PreferFirst => 1,
            Verdict::Indifferent => 0,
            Verdict::PreferSecond => -1,
        }
    }

    /// The verdict for a code in {-1, 0, 1}.
    pub fn from_code(code: i64) -> Result<Self, Error> {
        match code {
            1 => Ok(Verdict::PreferFirst),
            0 => Ok(Verdict::Indifferent),
            -1 => Ok(Verdict::PreferSecond),
            other => Err(Error::BadVerdict(other)),
        }
    }

    /// The verdict about the pair in the other order.
    pub fn reversed(self) -> Self {
        match self {
            Verdict::PreferFirst => Verdict::PreferSecond,
            Verdict::Indifferent => Verdict::Indifferent,
            Verdict::PreferSecond => Verdict::PreferFirst,
        }
    }
}

fn check_identifier(name: &str) -> Result<(), Error> {
    // A leading '-' would read as a flag on a command line.
    let ok = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('-')
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        Ok(())
    } else {
        Err(Error::BadIdentifier(name.to_string()))
    }
}

macro_rules! identifier {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        #[serde(try_from = "String", into = "String")]
        pub struct $name(String);

        impl $name {
            /// The identifier, checked to be 1 to 64 characters of `[A-Za-z0-9_-]`, not starting with `-`.
            pub fn new(name: impl Into<String>) -> Result<Self, Error> {
                let name = name.into();
                check_identifier(&name)?;
                Ok(Self(name))
            }

            /// The identifier as text.
            pub fn as_str(&self) -> &str {
                &self.0
            }
        }

        impl TryFrom<String> for $name {
            type Error = Error;
            fn try_from(name: String) -> Result<Self, Error> {
                Self::new(name)
            }
        }

        impl From<$name> for String {
            fn from(id: $name) -> Self {
                id.0
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }
    };
}

identifier!(
    /// The name of a robot type of a building ("walker", "puller", "crawler").
    RobotId
);
identifier!(
    /// The name of an evaluator objective ("w1", "w2").
    ObjectiveId
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_refuse_non_finite_and_empty() {
        assert!(matches!(
            Weights::new(vec![1.0, f64::NAN]),
            Err(Error::NonFinite { index: 1, .. })
        ));
        assert!(matches!(Weights::new(vec![]), Err(Error::Empty { .. })));
        assert!(serde_json::from_str::<Weights>("[1.0, 2.0]").is_ok());
    }

    #[test]
    fn verdict_codes_round_trip_and_reject_others() {
        for v in [
            Verdict::PreferFirst,
            Verdict::Indifferent,
            Verdict::PreferSecond,
        ] {
            assert_eq!(Verdict::from_code(v.code() as i64), Ok(v));
            assert_eq!(v.reversed().reversed(), v);
        }
        assert_eq!(Verdict::from_code(2), Err(Error::BadVerdict(2)));
    }

    #[test]
    fn identifiers_are_checked() {
        assert!(RobotId::new("walker").is_ok());
        assert!(RobotId::new("").is_err());
        assert!(RobotId::new("-rel").is_err() && RobotId::new("a-rel").is_ok());
        assert!(ObjectiveId::new("w 1").is_err());
        assert!(
            FeatureExpectations::new(vec![1.0])
                .unwrap()
                .difference(&FeatureExpectations::new(vec![1.0, 2.0]).unwrap())
                .is_err()
        );
    }
}
