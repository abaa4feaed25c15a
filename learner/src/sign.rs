//! Which way each feature counts, and the space the learner works in.
//!
//! [`WeightSign`] is the sign as a user gives it: `negative` (the paper's, every feature
//! undesirable), `positive`, `any` (unknown), or one of `+`, `-`, `?` per feature. [`Signs`]
//! is that sign for a problem's k features, with the linear map w = A u between the learner's
//! coordinates u and the weights:
//!
//! - When every sign is known, u_i = s_i w_i and W lies on the simplex face of those signs,
//!   sum(u) = 1, u >= 0: for `negative` that is the paper's u = -w.
//! - When some sign is unknown, preferences do not change when w is scaled by a positive
//!   number, so the consistent weights are a convex cone; the learner takes its part in the L1
//!   ball with the known signs, W = { w : |w|_1 <= 1, the known signs, the answers }, a
//!   polytope holding 0. It works on the standard simplex of m = k + (unknown) + 1
//!   coordinates: a known feature i has one coordinate (w_i = s_i u), an unknown one two
//!   (w_i = u_plus - u_minus), and a last, slack coordinate has no feature. Every w of the ball
//!   is the image of a point of that simplex, and every vertex of W the image of one of its
//!   vertices, so the regret bound over its vertices stays exact; at w = 0 every policy ties.
//!
//! Everything downstream (constraints, LPs, vertices, samples) lives in u; only [`Signs`]
//! knows the map.

use crate::constraint::Constraint;
use irle_common::Verdict;

/// How one feature's weight counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FeatureSign {
    /// Desirable: its weight is at least 0 (`+`).
    Positive,
    /// Undesirable: its weight is at most 0 (`-`).
    Negative,
    /// Either way: the learner finds out (`?`).
    Unknown,
}

impl FeatureSign {
    /// The sign's symbol in a list: `+`, `-` or `?`.
    pub fn symbol(self) -> char {
        match self {
            FeatureSign::Positive => '+',
            FeatureSign::Negative => '-',
            FeatureSign::Unknown => '?',
        }
    }

    /// Whether a weight of `weight` counts this way (0 counts every way).
    pub fn admits(self, weight: f64) -> bool {
        match self {
            FeatureSign::Positive => weight >= 0.0,
            FeatureSign::Negative => weight <= 0.0,
            FeatureSign::Unknown => true,
        }
    }

    /// The sign of `symbol` (`+`, `-` or `?`).
    fn of_symbol(symbol: &str) -> Option<Self> {
        match symbol.trim() {
            "+" => Some(FeatureSign::Positive),
            "-" => Some(FeatureSign::Negative),
            "?" => Some(FeatureSign::Unknown),
            _ => None,
        }
    }
}

/// The signs of the weights as given on a command line or in a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WeightSign {
    /// Every feature counts this way: `negative`, `positive`, or `any` (unknown).
    All(FeatureSign),
    /// One sign per feature, in feature order: `+,-,?`.
    Each(Vec<FeatureSign>),
}

impl WeightSign {
    /// Every feature undesirable: the paper's experiment, and the default.
    pub const NEGATIVE: WeightSign = WeightSign::All(FeatureSign::Negative);
    /// Every feature desirable.
    pub const POSITIVE: WeightSign = WeightSign::All(FeatureSign::Positive);
    /// No sign known.
    pub const ANY: WeightSign = WeightSign::All(FeatureSign::Unknown);

    /// The sign's name on command lines and in files: `negative`, `positive`, `any`, or the
    /// list of symbols (`+,-,?`).
    pub fn name(&self) -> String {
        match self {
            WeightSign::All(FeatureSign::Negative) => "negative".into(),
            WeightSign::All(FeatureSign::Positive) => "positive".into(),
            WeightSign::All(FeatureSign::Unknown) => "any".into(),
            WeightSign::Each(each) => {
                let symbols: Vec<String> = each.iter().map(|s| s.symbol().to_string()).collect();
                symbols.join(",")
            }
        }
    }

    /// The sign called `text`, or an error that says what a sign can be.
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.trim() {
            "negative" => return Ok(Self::NEGATIVE),
            "positive" => return Ok(Self::POSITIVE),
            "any" => return Ok(Self::ANY),
            _ => {}
        }
        let each: Option<Vec<FeatureSign>> = text.split(',').map(FeatureSign::of_symbol).collect();
        each.filter(|each| !each.is_empty())
            .map(WeightSign::Each)
            .ok_or_else(|| {
                format!(
                    "sign {text:?} is not negative, positive, any, or a list of +, - and ? (one \
                     per feature, e.g. +,-,?)"
                )
            })
    }

    /// The features (by `names`) on which `weights`, an evaluator's true weights, count the
    /// other way than these signs say, and the signs those weights have (`+`, `-`, `?` for 0);
    /// `None` when they fit.
    pub fn against(&self, weights: &[f64], names: &[String]) -> Option<(Vec<String>, String)> {
        let signs = self.of(weights.len()).ok()?;
        let against: Vec<String> = (signs.each().iter().zip(weights).enumerate())
            .filter(|(_, (sign, w))| !sign.admits(**w))
            .map(|(i, _)| {
                names
                    .get(i)
                    .cloned()
                    .unwrap_or_else(|| format!("feature {}", i + 1))
            })
            .collect();
        if against.is_empty() {
            return None;
        }
        let theirs: Vec<&str> = weights
            .iter()
            .map(|w| match w.partial_cmp(&0.0) {
                Some(std::cmp::Ordering::Greater) => "+",
                Some(std::cmp::Ordering::Less) => "-",
                _ => "?",
            })
            .collect();
        Some((against, theirs.join(",")))
    }

    /// These signs for `n_features` features, or why they do not fit.
    pub fn of(&self, n_features: usize) -> Result<Signs, String> {
        let each = match self {
            WeightSign::All(sign) => vec![*sign; n_features],
            WeightSign::Each(each) if each.len() == n_features => each.clone(),
            WeightSign::Each(each) => {
                return Err(format!(
                    "the sign {} gives {} for {}",
                    self.name(),
                    irle_common::cli::count(each.len(), "sign"),
                    irle_common::cli::count(n_features, "feature")
                ));
            }
        };
        Ok(Signs::new(each))
    }
}

impl Default for WeightSign {
    fn default() -> Self {
        Self::NEGATIVE
    }
}

impl std::fmt::Display for WeightSign {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(&self.name())
    }
}

impl serde::Serialize for WeightSign {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.name())
    }
}

/// What one coordinate of u stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Column {
    /// The feature it adds to (none for the slack coordinate).
    feature: Option<usize>,
    /// w_feature += factor * u.
    factor: f64,
}

/// The signs of a problem's features, and the map w = A u between the learner's coordinates
/// and the weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Signs {
    each: Vec<FeatureSign>,
    /// One per coordinate of u.
    columns: Vec<Column>,
}

impl Signs {
    /// The map for the signs `each`, one per feature.
    pub fn new(each: Vec<FeatureSign>) -> Self {
        let mut columns = Vec::new();
        for (feature, sign) in each.iter().enumerate() {
            let column = |factor| Column {
                feature: Some(feature),
                factor,
            };
            match sign {
                FeatureSign::Positive => columns.push(column(1.0)),
                FeatureSign::Negative => columns.push(column(-1.0)),
                FeatureSign::Unknown => columns.extend([column(1.0), column(-1.0)]),
            }
        }
        if each.contains(&FeatureSign::Unknown) {
            // |w|_1 <= 1 rather than = 1: the slack takes what the features leave.
            columns.push(Column {
                feature: None,
                factor: 0.0,
            });
        }
        Self { each, columns }
    }

    /// Every feature of the same known sign (the paper's `negative`, or `positive`).
    pub fn uniform(sign: FeatureSign, n_features: usize) -> Self {
        Self::new(vec![sign; n_features])
    }

    /// The number of features k.
    pub fn n_features(&self) -> usize {
        self.each.len()
    }

    /// The number of coordinates m of u (k when every sign is known).
    pub fn dimension(&self) -> usize {
        self.columns.len()
    }

    /// Each feature's sign.
    pub fn each(&self) -> &[FeatureSign] {
        &self.each
    }

    /// Whether every feature's sign is known (then W is the simplex face of those signs).
    pub fn all_known(&self) -> bool {
        !self.each.contains(&FeatureSign::Unknown)
    }

    /// These signs as a user gives them.
    pub fn given(&self) -> WeightSign {
        match self.each.first() {
            Some(first) if self.each.iter().all(|s| s == first) => WeightSign::All(*first),
            _ => WeightSign::Each(self.each.clone()),
        }
    }

    /// The weights w = A u of the point `u`.
    pub fn to_weights(&self, u: &[f64]) -> Vec<f64> {
        let mut w = vec![0.0; self.n_features()];
        for (column, x) in self.columns.iter().zip(u) {
            if let Some(feature) = column.feature {
                w[feature] += column.factor * x;
            }
        }
        // No -0.0 in weights: a negated zero coordinate is zero.
        w.iter().map(|x| x + 0.0).collect()
    }

    /// The weights to solve for at `u`: w = A u, scaled to |w|_1 = 1 when some sign is unknown
    /// (the preferred optimal policy does not change with a positive scale, and W's points may
    /// lie near 0, where ties would be judged at a tiny scale); 0 stays 0, where every policy
    /// ties.
    pub fn solving_weights(&self, u: &[f64]) -> Vec<f64> {
        let w = self.to_weights(u);
        if self.all_known() {
            return w;
        }
        normalised(w)
    }

    /// The learned weights of `u` as reported: w = A u, with |w|_1 = 1 (when w is not 0). With
    /// every sign known u is on the simplex face, where |w|_1 = 1 already, and w is left as is.
    pub fn reported_weights(&self, u: &[f64]) -> Vec<f64> {
        self.solving_weights(u)
    }

    /// The points of `points` (u space) that stand for distinct weights: without those whose
    /// weights are 0 or repeat an earlier point's. With every sign known each point of u is its
    /// own weights, and all are kept; the lifted coordinates of unknown signs give many
    /// vertices of the same weights (0 above all), which would crowd a sample toward them.
    pub fn distinct<'a>(&self, points: &[&'a [f64]]) -> Vec<&'a [f64]> {
        if self.all_known() {
            return points.to_vec();
        }
        let mut seen: Vec<Vec<f64>> = Vec::new();
        let mut kept = Vec::new();
        for point in points {
            let w = self.reported_weights(point);
            let zero = w.iter().all(|x| x.abs() <= 1e-12);
            let repeated = seen
                .iter()
                .any(|s| s.iter().zip(&w).all(|(a, b)| (a - b).abs() <= 1e-9));
            if !zero && !repeated {
                seen.push(w);
                kept.push(*point);
            }
        }
        if kept.is_empty() {
            points.to_vec()
        } else {
            kept
        }
    }

    /// A point of u whose weights are uniform on the unit L1 sphere of these signs (magnitudes
    /// Dirichlet(1), each unknown sign even odds), from the uniform draws of `draw`.
    pub fn sphere_point(&self, mut draw: impl FnMut() -> f64) -> Vec<f64> {
        let mut w: Vec<f64> = self
            .each
            .iter()
            .map(|sign| {
                let magnitude = -(1.0 - draw()).ln();
                match sign {
                    FeatureSign::Positive => magnitude,
                    FeatureSign::Negative => -magnitude,
                    FeatureSign::Unknown if draw() < 0.5 => -magnitude,
                    FeatureSign::Unknown => magnitude,
                }
            })
            .collect();
        let norm: f64 = w.iter().map(|x| x.abs()).sum();
        w.iter_mut().for_each(|x| *x /= norm.max(f64::MIN_POSITIVE));
        self.columns
            .iter()
            .map(|c| c.feature.map_or(0.0, |i| (c.factor * w[i]).max(0.0)))
            .collect()
    }

    /// A^T v: the u-space direction of the w-space direction `v` (<v, A u> = <A^T v, u>).
    pub fn values(&self, v: &[f64]) -> Vec<f64> {
        self.columns
            .iter()
            .map(|column| column.feature.map_or(0.0, |f| column.factor * v[f]))
            .collect()
    }

    /// The u-space normal of the hyperplane where mu' and mu'' are worth the same.
    pub fn difference(&self, first: &[f64], second: &[f64]) -> Vec<f64> {
        let d: Vec<f64> = first.iter().zip(second).map(|(a, b)| a - b).collect();
        self.values(&d)
    }

    /// The constraint a verdict on (mu', mu'') puts on u; `None` if the two are the same.
    /// This is the one place a verdict becomes a constraint.
    pub fn verdict_constraint(
        &self,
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

    /// What every consistent weight vector looks like, in words (for messages).
    pub fn describe(&self) -> String {
        match self.given() {
            WeightSign::All(FeatureSign::Negative) => "every weight <= 0".into(),
            WeightSign::All(FeatureSign::Positive) => "every weight >= 0".into(),
            WeightSign::All(FeatureSign::Unknown) => "weights of any sign".into(),
            given => format!("weights of the signs {given}"),
        }
    }
}

/// `w` scaled to |w|_1 = 1; 0 stays 0.
fn normalised(w: Vec<f64>) -> Vec<f64> {
    let norm: f64 = w.iter().map(|x| x.abs()).sum();
    if norm > 0.0 && norm.is_finite() {
        w.iter().map(|x| x / norm + 0.0).collect()
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sign_admits_its_weights_and_zero() {
        use FeatureSign::*;
        assert!(Positive.admits(0.5) && Positive.admits(0.0) && !Positive.admits(-0.5));
        assert!(Negative.admits(-0.5) && Negative.admits(0.0) && !Negative.admits(0.5));
        assert!(Unknown.admits(0.5) && Unknown.admits(-0.5));
    }

    #[test]
    fn signs_parse_print_and_fit_the_features() {
        for text in ["negative", "positive", "any", "+,-,?"] {
            assert_eq!(WeightSign::parse(text).unwrap().name(), text);
        }
        assert!(WeightSign::parse("sideways").is_err());
        assert!(WeightSign::parse("+,x").is_err());
        let each = WeightSign::parse("+,-,?").unwrap();
        assert!(each.of(2).is_err(), "three signs for two features");
        assert_eq!(each.of(3).unwrap().dimension(), 5, "k + unknown + slack");
        assert_eq!(WeightSign::NEGATIVE.of(3).unwrap().dimension(), 3);
    }

    /// The map and its transpose agree: <v, A u> = <A^T v, u>, for every kind of sign.
    #[test]
    fn the_map_and_its_transpose_agree() {
        let signs = WeightSign::parse("+,-,?").unwrap().of(3).unwrap();
        let u = [0.1, 0.2, 0.3, 0.15, 0.25];
        assert_eq!(signs.to_weights(&u), vec![0.1, -0.2, 0.3 - 0.15]);
        let v = [2.0, 3.0, -5.0];
        let lhs = irle_common::dot(&v, &signs.to_weights(&u));
        let rhs = irle_common::dot(&signs.values(&v), &u);
        assert!((lhs - rhs).abs() < 1e-12);
        let reported = signs.reported_weights(&u);
        let norm: f64 = reported.iter().map(|x| x.abs()).sum();
        assert!((norm - 1.0).abs() < 1e-12);
        assert_eq!(
            signs.reported_weights(&[0.0, 0.0, 0.0, 0.0, 1.0]),
            vec![0.0; 3]
        );
    }

    /// Known signs are today's map: u = s w on the face sum(u) = 1, with no scaling.
    #[test]
    fn known_signs_keep_the_simplex_face() {
        let negative = WeightSign::NEGATIVE.of(3).unwrap();
        assert_eq!(
            negative.to_weights(&[0.2, 0.3, 0.5]),
            vec![-0.2, -0.3, -0.5]
        );
        assert_eq!(
            negative.solving_weights(&[0.2, 0.3, 0.5]),
            vec![-0.2, -0.3, -0.5]
        );
        assert_eq!(
            negative.difference(&[1.0, 2.0, 3.0], &[0.0, 0.0, 1.0]),
            vec![-1.0, -2.0, -2.0]
        );
    }
}
