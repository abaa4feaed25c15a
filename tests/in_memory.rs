//! The learner, simulator and evaluator libraries driven in one process.

use irle_common::{SplitMix64, Weights};
use irle_learner::FeasibilitySettings;
use irle_learner::experiment::{self, Tables};
use irle_simulator::{Building, ExactSolver};

fn default_tables() -> (Building, Tables) {
    let building = Building::embedded_default().unwrap();
    let tables =
        experiment::reproduce_in_process(&building, "paper", &FeasibilitySettings::default())
            .unwrap();
    (building, tables)
}

/// Theorem 1: at convergence, every weight vector of W (the relative interior of P_W) has the
/// same preferred optimal policy, and it is optimal for the evaluator on the learning robot.
///
/// The closure's vertices themselves may differ: a vertex on the boundary of a strict answer
/// (e.g. the walker's door-only corner, where every policy ties) is not in W.
#[test]
fn theorem_1_every_consistent_weight_gives_the_optimal_policy() {
    let (building, tables) = default_tables();
    let mut rng = SplitMix64::new(5);
    for (r, (robot, mdp)) in building.robots().iter().enumerate() {
        for (o, (objective, original)) in building.objectives().iter().enumerate() {
            let cell = &tables.learned[r][o];
            let report = cell.report.as_ref().unwrap();
            let optimal = tables.optimal[r][o];
            let mut solver = ExactSolver::new(mdp);
            let learned_policy = solver.solve(&report.weights).unwrap().policy;
            for _ in 0..20 {
                // A random point with all convex coefficients positive lies in the relative interior.
                let coefficients: Vec<f64> = report
                    .vertices
                    .iter()
                    .map(|_| 0.05 + rng.next_f64())
                    .collect();
                let total: f64 = coefficients.iter().sum();
                let mut point = vec![0.0; mdp.n_features()];
                for (vertex, c) in report.vertices.iter().zip(&coefficients) {
                    for (p, v) in point.iter_mut().zip(vertex.as_slice()) {
                        *p += c / total * v;
                    }
                }
                let solution = solver.solve(&Weights::new(point.clone()).unwrap()).unwrap();
                assert_eq!(
                    solution.policy, learned_policy,
                    "{robot} {objective} at {point:?}"
                );
                let eval = original.evaluate(&solution.mu);
                assert!(
                    (eval - optimal).abs() < 1e-9,
                    "{robot} {objective}: {eval} vs optimal {optimal}"
                );
            }
        }
    }
}

/// Table II and Table IV of the paper, to its three printed decimals.
#[test]
fn tables_two_and_four_match_the_paper() {
    let (_, tables) = default_tables();
    for (r, robot) in tables.robots.iter().enumerate() {
        for (o, objective) in tables.objectives.iter().enumerate() {
            let published = irle_learner::paper::table2(robot, objective).unwrap();
            assert!(
                (tables.optimal[r][o] - published).abs() < 5e-4 + 1e-12,
                "II {robot} {objective}"
            );
            for (e, on) in tables.robots.iter().enumerate() {
                let published = irle_learner::paper::table4(robot, objective, on).unwrap();
                assert!(
                    (tables.transfer[r][o][e] - published).abs() < 5e-4 + 1e-12,
                    "IV {robot} {objective} on {on}: {}",
                    tables.transfer[r][o][e]
                );
            }
        }
    }
}

/// Table III is path-dependent; it must land near the paper (averages within 0.03, counts within 6).
#[test]
fn table_three_is_near_the_paper_and_no_question_is_repeated() {
    let (_, tables) = default_tables();
    for (r, robot) in tables.robots.iter().enumerate() {
        for (o, objective) in tables.objectives.iter().enumerate() {
            let cell = &tables.learned[r][o];
            let report = cell.report.as_ref().unwrap();
            let (published, queries) = irle_learner::paper::table3(robot, objective).unwrap();
            for (ours, theirs) in cell.weights.iter().zip(published) {
                assert!(
                    (ours - theirs).abs() < 0.03,
                    "{robot} {objective}: {:?}",
                    cell.weights
                );
            }
            assert!(
                (cell.queries as i64 - queries as i64).abs() <= 6,
                "{robot} {objective}: {} questions",
                cell.queries
            );
            let mut pairs: Vec<(Vec<u64>, Vec<u64>)> = report
                .queries
                .iter()
                .map(|q| {
                    let a: Vec<u64> = q.first_mu.iter().map(|v| v.to_bits()).collect();
                    let b: Vec<u64> = q.second_mu.iter().map(|v| v.to_bits()).collect();
                    if a < b { (a, b) } else { (b, a) }
                })
                .collect();
            let before = pairs.len();
            pairs.sort();
            pairs.dedup();
            assert_eq!(
                pairs.len(),
                before,
                "{robot} {objective} asked a pair twice"
            );
            let sum: f64 = cell.weights.iter().sum();
            assert!(
                (sum + 1.0).abs() < 1e-9,
                "learned weights lie on the negative simplex"
            );
        }
    }
}

#[test]
fn runs_are_deterministic() {
    let (_, first) = default_tables();
    let (_, second) = default_tables();
    assert_eq!(first.to_json(), second.to_json());
}

/// An evaluator that contradicts itself is reported, not looped on.
#[test]
fn an_inconsistent_evaluator_is_reported() {
    use irle_common::Verdict;
    use irle_learner::ports::{Evaluator, PortError};
    struct Contrarian(usize);
    impl Evaluator for Contrarian {
        fn compare(
            &mut self,
            _: &irle_learner::ports::PolicySolution,
            _: &irle_learner::ports::PolicySolution,
        ) -> Result<Verdict, PortError> {
            // Prefers whichever comes first: a cycle no linear evaluator can produce.
            self.0 += 1;
            Ok(Verdict::PreferFirst)
        }
    }
    let building = Building::embedded_default().unwrap();
    let mdp = building.robot("puller").unwrap();
    let learner = irle_learner::IncrementalFeasibility::new(
        3,
        irle_learner::in_process::LocalSolver(ExactSolver::new(mdp)),
        Contrarian(0),
        irle_learner::strategy::PaperStrategy,
        FeasibilitySettings::default(),
    );
    match learner.run() {
        Err(irle_learner::Error::Inconsistent(_)) => {}
        other => panic!("expected an inconsistency report, got {other:?}"),
    }
}
