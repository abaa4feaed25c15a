//! The vertex-free learner (`learner::sampled`) on small MDPs of the simulator, answered by the
//! linear evaluator in this process.

use irle_common::{SplitMix64, Weights, dot};
use irle_evaluator::LinearEvaluator;
use irle_launcher::experiment;
use irle_launcher::in_process::{LocalEvaluator, LocalSolver};
use irle_learner::constraint::Constraint;
use irle_learner::lp::{self, LpOutcome};
use irle_learner::ports::{Evaluator, RlSolver};
use irle_learner::samples::{Certificate, certify};
use irle_learner::{
    Backend, LearnerReport, LearnerSettings, Outcome, Problem, RunSettings, Strategy, WeightSign,
};
use irle_simulator::ExactSolver;
use irle_simulator::gridworld::gridworld;

/// The vertex-free run of `strategy` (samples seeded by `seed`) on `k` positive features.
fn sampled_run(
    k: usize,
    solver: impl RlSolver,
    evaluator: impl Evaluator,
    strategy: Strategy,
    seed: u64,
) -> LearnerReport {
    let settings = LearnerSettings {
        strategy,
        backend: Backend::Samples,
        seed: Some(seed),
        ..LearnerSettings::default()
    };
    let problem = Problem::new(k, WeightSign::POSITIVE);
    experiment::learn(problem, solver, evaluator, RunSettings::of(settings)).unwrap()
}

/// On small random MDPs with a hidden linear evaluator, every rule stops with a policy of
/// zero true regret, and within the question budget.
#[test]
fn every_rule_stops_with_an_optimal_policy_on_small_random_mdps() {
    for seed in 0..4 {
        let k = 4;
        let mdp = gridworld(6, k, 0.9, 40 + seed).unwrap();
        let mut rng = SplitMix64::new(seed);
        let raw: Vec<f64> = (0..k).map(|_| rng.next_f64()).collect();
        let total: f64 = raw.iter().sum();
        let hidden = Weights::new(raw.iter().map(|w| w / total).collect()).unwrap();
        let best = ExactSolver::new(&mdp).solve(&hidden).unwrap().eval;
        for rule in [
            Strategy::Active,
            Strategy::VolumeRemoval,
            Strategy::Random,
            Strategy::Split,
        ] {
            let report = sampled_run(
                k,
                LocalSolver(ExactSolver::new(&mdp)),
                LocalEvaluator(LinearEvaluator::new(hidden.clone())),
                rule,
                seed,
            );
            assert_eq!(
                report.outcome,
                Some(Outcome::Certified),
                "{rule:?} seed {seed}: no certified stop in process"
            );
            let eval = ExactSolver::new(&mdp).solve(&report.weights).unwrap();
            let value = dot(hidden.as_slice(), eval.mu.as_slice());
            assert!(
                best - value <= 1e-7 * best.abs().max(1.0),
                "{rule:?} seed {seed}: regret {}",
                best - value
            );
        }
    }
}

/// Without advantage features (a port that withholds them, as a simulator without the
/// advantages service does), runs stop on the sampled check, uncertified, still optimal here.
#[test]
fn without_advantage_features_the_stop_is_sampled() {
    let (k, seed) = (4, 3);
    let mdp = gridworld(6, k, 0.9, 40 + seed).unwrap();
    let hidden = Weights::new(vec![0.1, 0.2, 0.3, 0.4]).unwrap();
    let best = ExactSolver::new(&mdp).solve(&hidden).unwrap().eval;
    let report = sampled_run(
        k,
        irle_learner::ports::WithoutCertificate(LocalSolver(ExactSolver::new(&mdp))),
        LocalEvaluator(LinearEvaluator::new(hidden.clone())),
        Strategy::Active,
        seed,
    );
    assert_eq!(report.outcome, Some(Outcome::SampledStop), "{report:?}");
    let eval = ExactSolver::new(&mdp).solve(&report.weights).unwrap();
    assert!(best - dot(hidden.as_slice(), eval.mu.as_slice()) <= 1e-7 * best.abs().max(1.0));
}

/// On a 4-state gridworld (256 deterministic policies), the certificate of the centre's
/// policy agrees with the exhaustive check (every policy at every vertex of W, where regret
/// is largest) at every step of a run of random answers, and a witness is a point of W
/// where some policy beats it.
#[test]
fn the_certificate_agrees_with_an_exhaustive_check_on_a_small_mdp() {
    use irle_learner::polytope::Polytope;
    let k = 3;
    let signs = irle_learner::Signs::uniform(irle_learner::FeatureSign::Positive, k);
    let (mut certified, mut refuted) = (0, 0);
    for seed in 0..6 {
        let mdp = gridworld(2, k, 0.9, 7 + seed).unwrap();
        let solver = ExactSolver::new(&mdp);
        let all: Vec<Vec<f64>> = (0..256u32)
            .map(|code| {
                let policy: Vec<u32> = (0..4).map(|s| (code >> (2 * s)) & 3).collect();
                solver
                    .feature_expectations(&policy)
                    .unwrap()
                    .as_slice()
                    .to_vec()
            })
            .collect();
        let mut rng = SplitMix64::new(seed);
        let hidden: Vec<f64> = (0..k).map(|_| rng.next_f64()).collect();
        let mut constraints = Constraint::simplex(k);
        for _ in 0..40 {
            let centre = match lp::chebyshev_center(k, &constraints) {
                LpOutcome::Optimal { point, .. } => point[..k].to_vec(),
                other => panic!("no centre: {other:?}"),
            };
            let mut port = LocalSolver(ExactSolver::new(&mdp));
            let check = port
                .optimality_check(&Weights::new(centre.clone()).unwrap())
                .unwrap()
                .unwrap();
            let current = check.solution.mu.as_slice().to_vec();
            let beats = |point: &[f64]| {
                all.iter()
                    .any(|mu| dot(point, mu) - dot(point, &current) > 1e-9)
            };
            let vertices = Polytope::from_constraints(k, &constraints).unwrap();
            let exhaustive = vertices.vertices().iter().any(|v| beats(&v.point));
            match certify(&check.advantages, &constraints, &[], &signs, 1e-10).unwrap() {
                Certificate::Optimal => {
                    assert!(!exhaustive, "seed {seed}: certified, but a policy beats it");
                    certified += 1;
                }
                Certificate::Witness(point) => {
                    assert!(exhaustive, "seed {seed}: refuted, but no policy beats it");
                    assert!(beats(&point), "seed {seed}: the witness shows nothing");
                    refuted += 1;
                }
            }
            // A random pair of policies, answered by the hidden linear evaluator.
            let (a, b) = (&all[rng.below(256)], &all[rng.below(256)]);
            let judge = LinearEvaluator::new(Weights::new(hidden.clone()).unwrap());
            let mu = |v: &Vec<f64>| irle_common::FeatureExpectations::new(v.clone()).unwrap();
            let verdict = judge.verdict(&mu(a), &mu(b)).unwrap();
            constraints.extend(signs.verdict_constraint(a, b, verdict));
        }
    }
    assert!(
        certified > 0 && refuted > 0,
        "{certified} certified, {refuted} refuted"
    );
}
