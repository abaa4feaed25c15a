//! Seeded random gridworlds for scale tests and benchmarks: a square grid, 4 actions (up,
//! down, left, right), each moving as intended with probability 0.7 and to each of the other
//! three neighbours with 0.1 (walls keep the robot in place), and k random features per
//! (state, action) in [0, 1].

use crate::error::Error;
use crate::mdp::{Mdp, MdpBuilder};
use irle_common::SplitMix64;

/// A `side` x `side` gridworld with `n_features` random features, discount `gamma`, uniform p0.
pub fn gridworld(side: usize, n_features: usize, gamma: f64, seed: u64) -> Result<Mdp, Error> {
    let n = side * side;
    let mut rng = SplitMix64::new(seed);
    let names = |prefix: &str, count: usize| {
        (0..count)
            .map(|i| format!("{prefix}{i}"))
            .collect::<Vec<_>>()
    };
    let actions = ["up", "down", "left", "right"].map(String::from).to_vec();
    let mut builder = MdpBuilder::new(
        "<gridworld>",
        gamma,
        names("s", n),
        actions,
        names("f", n_features),
    );
    let mut phi = vec![0.0; n_features];
    for state in 0..n {
        let (row, column) = (state / side, state % side);
        let neighbour = |direction: usize| -> usize {
            match direction {
                0 if row > 0 => state - side,
                1 if row + 1 < side => state + side,
                2 if column > 0 => state - 1,
                3 if column + 1 < side => state + 1,
                _ => state,
            }
        };
        for action in 0..4 {
            let mut successors: Vec<(usize, f64)> = Vec::with_capacity(4);
            for direction in 0..4 {
                let p = if direction == action { 0.7 } else { 0.1 };
                let next = neighbour(direction);
                match successors.iter_mut().find(|(s, _)| *s == next) {
                    Some(entry) => entry.1 += p,
                    None => successors.push((next, p)),
                }
            }
            phi.iter_mut().for_each(|v| *v = rng.next_f64());
            builder.push_row(&successors, &phi);
        }
    }
    builder.build(vec![1.0 / n as f64; n])
}
