//! The split rule: among candidate policies, the pair whose answer leaves, in the worse case,
//! the fewest candidates still optimal somewhere in W.
//!
//! In a finite set of candidate policies, the run is over once one candidate is optimal
//! everywhere in W, so each question should shrink the set of candidates that are optimal
//! somewhere in W (the *live* ones), whichever way it is answered. A candidate c is live in a
//! region R when R ∩ {u : v_c . u >= v_x . u for every live x} has an interior: its Chebyshev
//! depth is positive (an LP). Interior samples of W labelled with the policy optimal there are
//! witnesses that save most of these LPs; without `exact`, the witnesses alone decide (the
//! vertex-free learner, where W has too many dimensions for one LP per candidate and pair).

use crate::constraint::Constraint;
use crate::lp::{self, LpOutcome};
use crate::rollout::Rollout;
use irle_common::dot;

/// A candidate is live when its cell's Chebyshev depth exceeds this (u is on the simplex).
const DEPTH: f64 = 1e-8;

/// Candidate policies and what is known of W.
#[derive(Debug, Clone, Copy)]
pub struct Pool<'a> {
    /// Each candidate's value direction: its value at u is `values[c] . u`.
    pub values: &'a [Vec<f64>],
    /// Interior points of W, each with the candidate optimal there.
    pub witnesses: &'a [(Vec<f64>, usize)],
    /// W's constraints (u space).
    pub constraints: &'a [Constraint],
    /// Points of W that span it (its vertices, or samples), to tell whether a hyperplane cuts W.
    pub span: &'a [Vec<f64>],
    /// W's centre, for the last tie-break.
    pub centre: &'a [f64],
    /// Whether LPs decide what the witnesses do not show (else the witnesses alone decide).
    pub exact: bool,
    /// Whether pairs are ranked first by what the answer leaves unknown of the witnesses'
    /// labels (their expected entropy), and the best few by a rollout of further questions,
    /// rather than by the live candidates the worse answer leaves (used with unknown signs).
    /// With `exact`, each live cell no witness shows then gets one at its centre.
    pub by_information: bool,
}

/// The chosen question: two candidates and how many stay live after the worse answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Split {
    /// The first candidate's index.
    pub first: usize,
    /// The second candidate's index.
    pub second: usize,
    /// Live candidates left by the worse answer: with strict answers, an upper bound on the
    /// questions still to come, this one included, while no new candidate appears.
    pub worst: usize,
    /// Live candidates now.
    pub live: usize,
}

/// A pair of candidates with its score.
type Ranked = (Score, usize, usize);

/// Candidates a question may compare, when more are live (pairs grow with the square).
const MAX_ENDPOINTS: usize = 24;

/// Pairs re-ranked by a rollout of further questions (with unknown signs).
const LOOKED_AHEAD: usize = 12;

/// Pairs whose split the LPs check, after ranking every pair by its witnesses alone.
const CHECKED_PAIRS: usize = 6;

/// Questions a rollout follows before it estimates the rest.
const ROLLOUT_DEPTH: usize = 6;

impl Pool<'_> {
    /// The candidates of `among` optimal somewhere in W (a positive-volume cell), in order.
    pub fn live(&self, among: &[usize]) -> Vec<usize> {
        let witnessed: Vec<usize> = among
            .iter()
            .copied()
            .filter(|&c| self.witnessed(c, None))
            .collect();
        if !self.exact {
            return witnessed;
        }
        among
            .iter()
            .copied()
            .filter(|&c| {
                // A cell among fewer rivals is larger: if even that one is empty, c is dead.
                witnessed.contains(&c)
                    || self.has_cell(c, &witnessed, None) && self.has_cell(c, among, None)
            })
            .collect()
    }

    /// The question by the split rule among the `live` candidates; `None` when no pair of them
    /// cuts W. Ties go to the more even split, then to the hyperplane nearest the centre.
    /// Every pair is ranked by its witnesses; with `exact`, LPs then count the best few.
    pub fn choose(&self, live: &[usize]) -> Option<Split> {
        if !(self.by_information && self.exact) {
            return self.ranked_choice(live);
        }
        let shown = self.with_slivers(live);
        Pool {
            witnesses: &shown,
            ..*self
        }
        .ranked_choice(live)
    }

    /// The witnesses, and one more at the centre of each live cell no witness shows (a sliver
    /// the samples missed): the certificate must rule out every live cell whatever its size, so
    /// a ranking by information must see each one.
    fn with_slivers(&self, live: &[usize]) -> Vec<(Vec<f64>, usize)> {
        let mut shown = self.witnesses.to_vec();
        for &c in live.iter().filter(|&&c| !self.witnessed(c, None)) {
            if let Some(centre) = self.deepest(c, live, None) {
                shown.push((centre, c));
            }
        }
        shown
    }

    /// [`Pool::choose`] by these witnesses as they are.
    fn ranked_choice(&self, live: &[usize]) -> Option<Split> {
        let ends = self.endpoints(live);
        let mut ranked: Vec<Ranked> = Vec::new();
        for (n, &a) in ends.iter().enumerate() {
            for &b in &ends[n + 1..] {
                let normal = difference(&self.values[a], &self.values[b]);
                if !self.cuts(&normal) {
                    continue;
                }
                if let Some(score) = self.score(live, &normal, false, usize::MAX) {
                    ranked.push((score, a, b));
                }
            }
        }
        ranked.sort_by_key(|x| x.0);
        if self.by_information {
            self.look_ahead(&ends, &mut ranked);
        }
        if self.exact {
            ranked = self.checked(live, ranked);
        }
        ranked.first().map(|(score, a, b)| Split {
            first: *a,
            second: *b,
            worst: score.worst,
            live: live.len(),
        })
    }

    /// The best [`CHECKED_PAIRS`] of `ranked`, their scores counted by LPs, best first.
    fn checked(&self, live: &[usize], mut ranked: Vec<Ranked>) -> Vec<Ranked> {
        ranked.truncate(CHECKED_PAIRS);
        let mut checked: Vec<Ranked> = Vec::new();
        for (_, a, b) in ranked {
            // A pair whose worse answer leaves more cannot win on the worst case (it may on
            // information).
            let bound = match self.by_information {
                true => usize::MAX,
                false => checked
                    .iter()
                    .map(|c| c.0.worst)
                    .min()
                    .unwrap_or(usize::MAX),
            };
            let normal = difference(&self.values[a], &self.values[b]);
            if let Some(score) = self.score(live, &normal, true, bound) {
                checked.push((score, a, b));
            }
        }
        checked.sort_by_key(|x| x.0);
        checked
    }

    /// Re-ranks the best few of `ranked` by a rollout: the questions a greedy rule would still
    /// ask after each, on average over the witnesses (a rule that looks further is less greedy).
    fn look_ahead(&self, ends: &[usize], ranked: &mut [Ranked]) {
        let pairs: Vec<Vec<f64>> = ends
            .iter()
            .enumerate()
            .flat_map(|(n, &a)| ends[n + 1..].iter().map(move |&b| (a, b)))
            .map(|(a, b)| difference(&self.values[a], &self.values[b]))
            .collect();
        let Some(tree) = Rollout::new(self.witnesses, &pairs) else {
            return;
        };
        let n = ranked.len().min(LOOKED_AHEAD);
        let all: Vec<usize> = (0..self.witnesses.len()).collect();
        let mut keyed: Vec<(f64, Ranked)> = ranked[..n]
            .iter()
            .map(|&(score, a, b)| {
                let normal = difference(&self.values[a], &self.values[b]);
                let (ahead, behind): (Vec<usize>, Vec<usize>) = all
                    .iter()
                    .partition(|&&i| dot(&normal, &self.witnesses[i].0) > 0.0);
                let total = all.len().max(1) as f64;
                let rest = (ahead.len() as f64 * tree.questions(&ahead, ROLLOUT_DEPTH)
                    + behind.len() as f64 * tree.questions(&behind, ROLLOUT_DEPTH))
                    / total;
                (rest, (score, a, b))
            })
            .collect();
        keyed.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.0.cmp(&y.1.0)));
        for (slot, (_, scored)) in ranked.iter_mut().zip(keyed) {
            *slot = scored;
        }
    }

    /// The candidates a question may compare: every live one, or with many, the
    /// [`MAX_ENDPOINTS`] optimal at most witnesses (the largest cells), in index order.
    fn endpoints(&self, live: &[usize]) -> Vec<usize> {
        if live.len() <= MAX_ENDPOINTS {
            return live.to_vec();
        }
        let mut mass = vec![0usize; self.values.len()];
        self.witnesses
            .iter()
            .for_each(|(_, label)| mass[*label] += 1);
        let mut ends = live.to_vec();
        ends.sort_by(|a, b| mass[*b].cmp(&mass[*a]).then(a.cmp(b)));
        ends.truncate(MAX_ENDPOINTS);
        ends.sort_unstable();
        ends
    }

    /// How the answer to `normal`'s question splits the live candidates (with LPs if `exact`);
    /// `None` when its worse side holds more than `bound`.
    fn score(&self, live: &[usize], normal: &[f64], exact: bool, bound: usize) -> Option<Score> {
        let ahead = self.count_side(live, normal, exact, bound)?;
        let back: Vec<f64> = normal.iter().map(|x| -x).collect();
        let behind = self.count_side(live, &back, exact, bound)?;
        let mass = self
            .witnesses
            .iter()
            .filter(|(point, _)| dot(normal, point) > 0.0)
            .count();
        Some(Score {
            entropy: match self.by_information {
                true => self.entropy(normal),
                false => 0,
            },
            worst: ahead.max(behind),
            uneven: mass.abs_diff(self.witnesses.len() - mass),
            distance: dot(normal, self.centre).abs() / norm(normal).max(1e-300),
        })
    }

    /// Expected entropy (milli-nats) of the witnesses' labels after the answer.
    fn entropy(&self, normal: &[f64]) -> usize {
        let mut sides = [
            vec![0usize; self.values.len()],
            vec![0usize; self.values.len()],
        ];
        for (point, label) in self.witnesses {
            sides[usize::from(dot(normal, point) > 0.0)][*label] += 1;
        }
        let total = self.witnesses.len().max(1) as f64;
        let mut h = 0.0;
        for side in &sides {
            let n: usize = side.iter().sum();
            for &c in side.iter().filter(|&&c| c > 0) {
                let p = c as f64 / n as f64;
                h -= n as f64 / total * p * p.ln();
            }
        }
        (h * 1000.0) as usize
    }

    /// The live candidates still live on the side `normal . u >= 0`; `None` as soon as more
    /// than `bound` are (such a pair cannot win).
    fn count_side(
        &self,
        live: &[usize],
        normal: &[f64],
        exact: bool,
        bound: usize,
    ) -> Option<usize> {
        let mut seen = vec![false; self.values.len()];
        for (point, label) in self.witnesses {
            if dot(normal, point) > 0.0 {
                seen[*label] = true;
            }
        }
        let mut count = live.iter().filter(|&&c| seen[c]).count();
        if exact {
            for &c in live.iter().filter(|&&c| !seen[c]) {
                if count > bound {
                    return None;
                }
                if self.has_cell(c, live, Some(normal)) {
                    count += 1;
                }
            }
        }
        (count <= bound).then_some(count)
    }

    /// Whether a witness shows `c` optimal in W (on the side `normal . u > 0`, if given).
    fn witnessed(&self, c: usize, normal: Option<&[f64]>) -> bool {
        self.witnesses
            .iter()
            .any(|(point, label)| *label == c && normal.is_none_or(|n| dot(n, point) > 0.0))
    }

    /// Whether `c`'s cell among `rivals` has an interior in W (on `normal`'s side, if given).
    fn has_cell(&self, c: usize, rivals: &[usize], normal: Option<&[f64]>) -> bool {
        self.deepest(c, rivals, normal).is_some()
    }

    /// The deepest point of `c`'s cell among `rivals` in W (on `normal`'s side, if given);
    /// `None` when the cell has no interior.
    fn deepest(&self, c: usize, rivals: &[usize], normal: Option<&[f64]>) -> Option<Vec<f64>> {
        let mut constraints = self.constraints.to_vec();
        constraints.extend(normal.and_then(|n| Constraint::at_least(n.to_vec(), 0.0)));
        for &x in rivals.iter().filter(|&&x| x != c) {
            let gap = difference(&self.values[c], &self.values[x]);
            constraints.extend(Constraint::at_least(gap, 0.0));
        }
        let dimension = self.centre.len();
        match lp::chebyshev_center(dimension, &constraints) {
            LpOutcome::Optimal { value, mut point } if value > DEPTH => {
                point.truncate(dimension);
                Some(point)
            }
            _ => None,
        }
    }

    /// Whether the hyperplane `normal . u = 0` leaves points of W strictly on both sides.
    fn cuts(&self, normal: &[f64]) -> bool {
        let scale = norm(normal).max(1e-300);
        let (low, high) = self
            .span
            .iter()
            .map(|p| dot(normal, p) / scale)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                (l.min(x), h.max(x))
            });
        low < -DEPTH && high > DEPTH
    }
}

/// A pair's split, ordered best first: fewest live after the worse answer, then the more
/// even split, then the hyperplane nearest the centre.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Score {
    /// The witnesses' label entropy the answer leaves (milli-nats), when the pool ranks so.
    entropy: usize,
    worst: usize,
    uneven: usize,
    distance: f64,
}

impl Eq for Score {}

impl PartialOrd for Score {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Score {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        (self.entropy, self.worst, self.uneven)
            .cmp(&(other.entropy, other.worst, other.uneven))
            .then(self.distance.total_cmp(&other.distance))
    }
}

fn difference(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

fn norm(v: &[f64]) -> f64 {
    dot(v, v).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// a = 3t, b = 1.6, c = 3(1 - t) on the segment u = (t, 1 - t): b is best for t in
    /// (0.467, 0.533), a above, c below.
    const THIRDS: [[f64; 2]; 3] = [[3.0, 0.0], [1.6, 1.6], [0.0, 3.0]];

    /// Runs `check` on the pool of `values` over the segment, with `witnesses`.
    fn on_segment(
        values: &[[f64; 2]],
        witnesses: &[(Vec<f64>, usize)],
        exact: bool,
        check: impl FnOnce(Pool),
    ) {
        let values: Vec<Vec<f64>> = values.iter().map(|v| v.to_vec()).collect();
        let constraints = Constraint::simplex(2);
        let span = vec![vec![1.0, 0.0], vec![0.0, 1.0]];
        check(Pool {
            values: &values,
            witnesses,
            constraints: &constraints,
            span: &span,
            centre: &[0.5, 0.5],
            exact,
            by_information: false,
        });
    }

    #[test]
    fn every_candidate_with_a_cell_is_live_even_without_witnesses() {
        on_segment(&THIRDS, &[], true, |pool| {
            assert_eq!(pool.live(&[0, 1, 2]), vec![0, 1, 2]);
        });
        // Without LPs and witnesses nothing is known to be live.
        on_segment(&THIRDS, &[], false, |pool| {
            assert_eq!(pool.live(&[0, 1, 2]), Vec::<usize>::new());
        });
    }

    #[test]
    fn the_pair_that_leaves_fewest_either_way_is_chosen() {
        on_segment(&THIRDS, &[], true, |pool| {
            let split = pool.choose(&[0, 1, 2]).expect("a pair cuts W");
            // Every pair leaves two at worst; a vs c (t = 1/2) leaves two either way, a vs b
            // and b vs c leave one or two: the even split wins.
            assert_eq!(
                (split.first, split.second, split.worst, split.live),
                (0, 2, 2, 3)
            );
        });
        // A candidate dominated everywhere is not live.
        on_segment(&[[3.0, 0.0], [0.0, 3.0], [0.5, 0.5]], &[], true, |pool| {
            assert_eq!(pool.live(&[0, 1, 2]), vec![0, 1]);
            let split = pool.choose(&[0, 1]).expect("a pair cuts W");
            assert_eq!((split.first, split.second, split.worst), (0, 1, 1));
        });
    }

    #[test]
    fn a_live_cell_no_witness_shows_gets_one_at_its_centre() {
        let witnesses = vec![(vec![0.9, 0.1], 0), (vec![0.1, 0.9], 2)];
        on_segment(&THIRDS, &witnesses, true, |pool| {
            let shown = Pool {
                by_information: true,
                ..pool
            }
            .with_slivers(&[0, 1, 2]);
            assert_eq!(shown.len(), 3);
            let (point, label) = &shown[2];
            assert_eq!(*label, 1);
            // b's cell is t in (0.467, 0.533); its centre is its middle.
            assert!((point[0] - 0.5).abs() < 0.02, "{point:?}");
        });
        // Every live cell shown: nothing added.
        let all = vec![
            (vec![0.9, 0.1], 0),
            (vec![0.5, 0.5], 1),
            (vec![0.1, 0.9], 2),
        ];
        on_segment(&THIRDS, &all, true, |pool| {
            assert_eq!(pool.with_slivers(&[0, 1, 2]).len(), 3);
        });
    }

    #[test]
    fn witnesses_decide_without_lps_when_not_exact() {
        let witnesses = vec![(vec![0.9, 0.1], 0), (vec![0.1, 0.9], 2)];
        on_segment(&THIRDS, &witnesses, false, |pool| {
            assert_eq!(pool.live(&[0, 1, 2]), vec![0, 2]);
            let split = pool.choose(&[0, 2]).expect("a pair cuts W");
            assert_eq!((split.first, split.second, split.worst), (0, 2, 1));
        });
    }
}
