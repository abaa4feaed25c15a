//! Rollouts of the split rule over its witnesses: how many questions a greedy rule would still
//! ask before one candidate is optimal at every witness left, on average over the witnesses.

use irle_common::dot;

/// The witnesses' labels and, for each candidate question, the side of each witness.
pub struct Rollout {
    /// Each witness's label as one bit of a set of at most 128 candidates.
    labels: Vec<u128>,
    /// For each question, whether each witness lies on its positive side.
    sides: Vec<Vec<bool>>,
}

impl Rollout {
    /// The rollout of `witnesses` (points with labels) over the questions of `normals`; `None`
    /// when more than 128 candidates label the witnesses.
    pub fn new(witnesses: &[(Vec<f64>, usize)], normals: &[Vec<f64>]) -> Option<Self> {
        let mut dense: Vec<usize> = witnesses.iter().map(|(_, l)| *l).collect();
        dense.sort_unstable();
        dense.dedup();
        if dense.len() > 128 {
            return None;
        }
        let labels = witnesses
            .iter()
            .map(|(_, l)| 1u128 << dense.binary_search(l).unwrap_or(0))
            .collect();
        let sides = normals
            .iter()
            .map(|n| witnesses.iter().map(|(p, _)| dot(n, p) > 0.0).collect())
            .collect();
        Some(Self { labels, sides })
    }

    /// The questions still to come among the witnesses `members`, following the greedy rule for
    /// `depth` questions, then estimated as log2 of the labels left.
    pub fn questions(&self, members: &[usize], depth: usize) -> f64 {
        let labels = self.labels_of(members);
        if labels.count_ones() <= 1 {
            return 0.0;
        }
        let best = match depth {
            0 => None,
            _ => self.greedy(members),
        };
        let Some(question) = best else {
            return f64::from(labels.count_ones()).log2();
        };
        let (ahead, behind): (Vec<usize>, Vec<usize>) =
            members.iter().partition(|&&i| self.sides[question][i]);
        let total = members.len() as f64;
        1.0 + (ahead.len() as f64 * self.questions(&ahead, depth - 1)
            + behind.len() as f64 * self.questions(&behind, depth - 1))
            / total
    }

    /// The question that leaves the fewest labels on average over `members`, splitting them.
    fn greedy(&self, members: &[usize]) -> Option<usize> {
        let mut best: Option<(usize, usize)> = None;
        for (q, side) in self.sides.iter().enumerate() {
            let (mut ahead, mut behind, mut n_ahead) = (0u128, 0u128, 0usize);
            for &i in members {
                if side[i] {
                    ahead |= self.labels[i];
                    n_ahead += 1;
                } else {
                    behind |= self.labels[i];
                }
            }
            if n_ahead == 0 || n_ahead == members.len() {
                continue;
            }
            let left = n_ahead * ahead.count_ones() as usize
                + (members.len() - n_ahead) * behind.count_ones() as usize;
            if best.is_none_or(|(b, _)| left < b) {
                best = Some((left, q));
            }
        }
        best.map(|(_, q)| q)
    }

    fn labels_of(&self, members: &[usize]) -> u128 {
        members.iter().fold(0, |m, &i| m | self.labels[i])
    }
}
