//! The learner, simulator and evaluator libraries driven in one process.

use irle_common::{SplitMix64, Weights};
use irle_evaluator::LinearEvaluator;
use irle_launcher::experiment::{self, Learning, Tables};
use irle_launcher::in_process::LocalSolver;
use irle_learner::ports::Evaluator;
use irle_learner::{Learner, LearnerSettings, Outcome, Problem, Strategy, WeightSign};
use irle_simulator::{Building, ExactSolver, Mdp};
use irle_tests::bench::floor::difference_rank;

fn default_tables() -> (Building, Tables) {
    let building = Building::embedded_default().unwrap();
    let tables =
        experiment::reproduce_in_process(&building, &Learning::of(Strategy::Paper)).unwrap();
    (building, tables)
}

/// A learner of `mdp` (negative weights), asking `evaluator` as `settings` say.
fn learner<E: Evaluator>(
    mdp: &Mdp,
    evaluator: E,
    settings: LearnerSettings,
) -> Learner<LocalSolver<'_>, E> {
    let problem = Problem::new(mdp.n_features(), WeightSign::NEGATIVE);
    Learner::new(
        problem,
        &settings,
        LocalSolver(ExactSolver::new(mdp)),
        evaluator,
    )
    .unwrap()
}

/// The contradiction a run ended with; a panic if it ended otherwise.
fn contradiction_of(outcome: Option<Outcome>) -> String {
    match outcome {
        Some(Outcome::Inconsistent(contradiction)) => contradiction.to_string(),
        other => panic!("expected an inconsistency report, got {other:?}"),
    }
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
            let published = irle_launcher::paper::table2(robot, objective).unwrap();
            assert!(
                (tables.optimal[r][o] - published).abs() < 5e-4 + 1e-12,
                "II {robot} {objective}"
            );
            for (e, on) in tables.robots.iter().enumerate() {
                let published = irle_launcher::paper::table4(robot, objective, on).unwrap();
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
            let (published, queries) = irle_launcher::paper::table3(robot, objective).unwrap();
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
        fn compare_attempt(
            &mut self,
            pairs: &[(
                &irle_learner::ports::PolicySolution,
                &irle_learner::ports::PolicySolution,
            )],
            _: u32,
        ) -> Result<Vec<Verdict>, PortError> {
            // Prefers whichever comes first: a cycle no linear evaluator can produce.
            self.0 += pairs.len();
            Ok(vec![Verdict::PreferFirst; pairs.len()])
        }
    }
    let building = Building::embedded_default().unwrap();
    let mdp = building.robot("puller").unwrap();
    let report = learner(mdp, Contrarian(0), LearnerSettings::default())
        .run()
        .unwrap();
    // The report names the contradicting answers.
    let message = contradiction_of(report.outcome);
    assert!(message.matches("question ").count() >= 1, "{message}");
    assert!(message.contains("preferred to"), "{message}");
}

/// Learns each of the six rescue runs with `learning`, checks that its final policy is the
/// learning robot's optimal one, and hands the report to `check` with the run's label and
/// the learning robot's model.
fn each_rescue_run(
    building: &Building,
    learning: &Learning,
    mut check: impl FnMut(&str, &irle_learner::LearnerReport, &Mdp),
) {
    let optimal = irle_launcher::experiment::optimal_evaluations(building).unwrap();
    let strategy = learning.settings.strategy;
    for (r, (robot, mdp)) in building.robots().iter().enumerate() {
        for (o, (objective, original)) in building.objectives().iter().enumerate() {
            let report = experiment::learn_in_process(building, r, o, learning).unwrap();
            let mu = ExactSolver::new(mdp).solve(&report.weights).unwrap().mu;
            let eval = original.evaluate(&mu);
            let label = format!("{strategy} {robot} {objective}");
            assert!(
                (eval - optimal[r][o]).abs() < 1e-9,
                "{label}: {eval} vs {}",
                optimal[r][o]
            );
            check(&label, &report, mdp);
        }
    }
}

/// Every strategy ends with the learning robot's optimal policy on all six rescue scenarios,
/// and every strategy but the paper's stops on the regret certificate.
#[test]
fn every_strategy_reaches_the_optimal_policy_and_certifies_it() {
    let building = Building::embedded_default().unwrap();
    for strategy in Strategy::ALL {
        each_rescue_run(&building, &Learning::of(strategy), |label, report, _| {
            assert_eq!(report.certified(), strategy != Strategy::Paper, "{label}");
            if strategy != Strategy::Paper {
                let bounds = report.regret_bounds();
                assert!(
                    bounds.last().copied().unwrap_or(1.0) <= 1e-6,
                    "{label}: {bounds:?}"
                );
            }
        });
    }
}

/// With no sign known (`--sign any`), every strategy but the paper's still ends with the
/// optimal policy on the six rescue runs, certified, its weights reported with |w|_1 = 1, after
/// no fewer answers than a certificate can take; the paper's strategy refuses, since Tables
/// II-IV are defined on its simplex.
#[test]
fn every_strategy_but_the_papers_learns_the_six_runs_without_the_signs() {
    let building = Building::embedded_default().unwrap();
    for strategy in Strategy::ALL {
        let learning = Learning {
            sign: WeightSign::ANY,
            ..Learning::of(strategy)
        };
        if strategy == Strategy::Paper {
            let error = experiment::learn_in_process(&building, 0, 0, &learning).unwrap_err();
            assert!(error.to_string().contains("--sign"), "{error}");
            continue;
        }
        each_rescue_run(&building, &learning, |label, report, mdp| {
            assert!(report.certified(), "{label}");
            let norm: f64 = report.weights.as_slice().iter().map(|w| w.abs()).sum();
            assert!((norm - 1.0).abs() < 1e-9, "{label}: |w|_1 = {norm}");
            let rank = policies_rank(mdp, &report.weights);
            assert!(
                report.queries.len() >= rank,
                "{label}: certified after {} answers, fewer than the rank {rank} of the policies' differences",
                report.queries.len()
            );
        });
    }
}

/// A lower bound on the answers any certificate needs with no sign known: the rank of the
/// differences between the policy optimal at `weights` and the policies optimal at the sign
/// patterns of `mdp`'s features ([`difference_rank`]).
fn policies_rank(mdp: &Mdp, weights: &Weights) -> usize {
    let k = mdp.n_features();
    let mut solver = ExactSolver::new(mdp);
    let patterns = (0..3usize.pow(k as u32)).map(|code| {
        let digits = (0..k).map(|i| (code / 3usize.pow(i as u32) % 3) as f64 - 1.0);
        digits.map(|d| d * 0.5 + 0.01).collect::<Vec<f64>>()
    });
    let mut policies = vec![solver.solve(weights).unwrap().mu.as_slice().to_vec()];
    for w in patterns {
        let mu = solver.solve(&Weights::new(w).unwrap()).unwrap().mu;
        policies.push(mu.as_slice().to_vec());
    }
    difference_rank(&policies)
}

/// A strategy's seed (`--seed`) changes only its draws: no seed is the strategy's own (split:
/// 29), other seeds ask other questions somewhere in the six runs, and every run still ends
/// certified with the optimal policy.
#[test]
fn another_strategy_seed_draws_other_questions_and_still_certifies() {
    let building = Building::embedded_default().unwrap();
    let with_seed = |seed| Learning {
        sign: WeightSign::ANY,
        settings: LearnerSettings {
            seed,
            ..LearnerSettings::of(Strategy::Split)
        },
    };
    let questions = |seed| {
        let mut asked = Vec::new();
        each_rescue_run(&building, &with_seed(seed), |label, report, _| {
            assert!(report.certified(), "{label}, seed {seed:?}");
            asked.push(report.queries.clone());
        });
        asked
    };
    let own = questions(None);
    assert_eq!(own, questions(Some(29)), "split's own seed is 29");
    let others: Vec<_> = (1..=3).map(|seed| questions(Some(seed))).collect();
    assert!(
        others.iter().any(|asked| *asked != own),
        "seeds 1-3 asked what split's own seed asks"
    );
}

/// A seeded secret of `k` weights of random signs, |w|_1 = 1.
fn mixed_secret(k: usize, rng: &mut SplitMix64) -> Weights {
    let raw: Vec<f64> = (0..k).map(|_| 0.05 + rng.next_f64()).collect();
    let total: f64 = raw.iter().sum();
    let signed = raw.iter().map(|x| match rng.below(2) {
        0 => x / total,
        _ => -x / total,
    });
    Weights::new(signed.collect()).unwrap()
}

/// Secret weights of mixed signs, learned without the signs by `split` with either backend
/// (the vertex learner and the vertex-free one): every run certified, its policy optimal for
/// the secret, and the learned weights in the secret's half-space of policies.
#[test]
fn mixed_sign_secrets_are_learned_without_the_signs_by_either_backend() {
    let building = Building::embedded_default().unwrap();
    let mut rng = SplitMix64::new(28);
    for backend in [
        irle_learner::Backend::Vertices,
        irle_learner::Backend::Samples,
    ] {
        for (robot, mdp) in building.robots() {
            for _ in 0..4 {
                let secret = mixed_secret(mdp.n_features(), &mut rng);
                let settings = LearnerSettings {
                    backend,
                    ..LearnerSettings::of(Strategy::Split)
                };
                let report = experiment::learn(
                    Problem::new(mdp.n_features(), WeightSign::ANY),
                    LocalSolver(ExactSolver::new(mdp)),
                    irle_launcher::in_process::LocalEvaluator(LinearEvaluator::new(secret.clone())),
                    irle_learner::RunSettings::of(settings),
                )
                .unwrap();
                let mut solver = ExactSolver::new(mdp);
                let best = solver.solve(&secret).unwrap().mu;
                let learned = solver.solve(&report.weights).unwrap().mu;
                let value = |mu: &irle_common::FeatureExpectations| {
                    irle_common::dot(secret.as_slice(), mu.as_slice())
                };
                let label = format!("{backend:?} {robot} {:?}", secret.as_slice());
                assert!(report.certified(), "{label}: {:?}", report.outcome);
                assert!(
                    value(&best) - value(&learned) <= 1e-9 * value(&best).abs().max(1.0),
                    "{label}: the learned policy is not optimal"
                );
                let alignment =
                    irle_common::alignment(report.weights.as_slice(), secret.as_slice());
                assert!(alignment > 0.0, "{label}: alignment {alignment}");
            }
        }
    }
}

/// A solver port whose every policy has the same id (an external simulator may fingerprint
/// policies badly): the learner matches policies by their feature expectations, not the id.
struct OneId<'m>(LocalSolver<'m>);

impl irle_learner::ports::RlSolver for OneId<'_> {
    fn solve(
        &mut self,
        weights: &Weights,
    ) -> Result<irle_learner::ports::PolicySolution, irle_learner::ports::PortError> {
        let solution = self.0.solve(weights)?;
        Ok(irle_learner::ports::PolicySolution {
            policy_id: 7,
            ..solution
        })
    }
}

/// The same questions and weights whether the solver's policy ids are fingerprints or all one.
#[test]
fn policies_are_told_apart_by_their_features_not_their_ids() {
    let building = Building::embedded_default().unwrap();
    let (_, mdp) = &building.robots()[1];
    let (_, secret) = &building.objectives()[1];
    let run = |solver: &mut dyn irle_learner::ports::RlSolver| {
        experiment::learn(
            Problem::new(mdp.n_features(), WeightSign::ANY),
            solver,
            irle_launcher::in_process::LocalEvaluator(LinearEvaluator::new(secret.clone())),
            irle_learner::RunSettings::of(LearnerSettings::of(Strategy::Split)),
        )
        .unwrap()
    };
    let fingerprinted = run(&mut LocalSolver(ExactSolver::new(mdp)));
    let one_id = run(&mut OneId(LocalSolver(ExactSolver::new(mdp))));
    assert!(fingerprinted.certified() && one_id.certified());
    assert!(
        fingerprinted.queries.len() > 2,
        "{}",
        fingerprinted.queries.len()
    );
    assert_eq!(fingerprinted.queries.len(), one_id.queries.len());
    assert_eq!(fingerprinted.weights, one_id.weights);
}

/// `split` asks fewer questions than `active` on the six rescue runs, each stop certified (the
/// test above), and says how many candidates each question leaves at worst.
#[test]
fn split_asks_fewer_questions_than_active() {
    let building = Building::embedded_default().unwrap();
    let total = |strategy: Strategy| -> usize {
        experiment::reproduce_in_process(&building, &Learning::of(strategy))
            .unwrap()
            .learned
            .iter()
            .flatten()
            .map(|c| c.queries)
            .sum()
    };
    let (split, active) = (total(Strategy::Split), total(Strategy::Active));
    assert!(split < active, "split {split} vs active {active}");
    let (_, mdp) = &building.robots()[1];
    let (_, weights) = &building.objectives()[0];
    let evaluator =
        irle_launcher::in_process::LocalEvaluator(LinearEvaluator::new(weights.clone()));
    let mut learner = learner(mdp, evaluator, LearnerSettings::of(Strategy::Split));
    while learner.step().unwrap() == irle_learner::Step::Continue {
        let split = learner
            .last_split()
            .expect("the split rule chose the question");
        assert!(
            1 <= split.worst && split.worst < split.live,
            "a question must leave fewer candidates whatever the answer: {split:?}"
        );
    }
}

/// Records the progress each question is asked with, answering as a linear evaluator.
struct ProgressRecorder {
    inner: irle_launcher::in_process::LocalEvaluator,
    current: irle_common::wire::AskProgress,
    seen: Vec<irle_common::wire::AskProgress>,
}

impl irle_learner::ports::Evaluator for ProgressRecorder {
    fn set_progress(&mut self, progress: irle_common::wire::AskProgress) {
        self.current = progress;
    }
    fn compare_attempt(
        &mut self,
        pairs: &[(
            &irle_learner::ports::PolicySolution,
            &irle_learner::ports::PolicySolution,
        )],
        attempt: u32,
    ) -> Result<Vec<irle_common::Verdict>, irle_learner::ports::PortError> {
        self.seen.extend(pairs.iter().map(|_| self.current));
        self.inner.compare_attempt(pairs, attempt)
    }
}

/// With `split` every question carries the answers so far and a bound on those to come; with
/// the paper's strategy (a batch of questions per iteration) the answers before its batch.
#[test]
fn questions_say_how_far_the_learner_is() {
    let building = Building::embedded_default().unwrap();
    let (_, mdp) = &building.robots()[2];
    let (_, weights) = &building.objectives()[0];
    for strategy in [Strategy::Split, Strategy::Paper] {
        let mut recorder = ProgressRecorder {
            inner: irle_launcher::in_process::LocalEvaluator(irle_evaluator::LinearEvaluator::new(
                weights.clone(),
            )),
            current: Default::default(),
            seen: Vec::new(),
        };
        let report = learner(mdp, &mut recorder, LearnerSettings::of(strategy))
            .run()
            .unwrap();
        assert_eq!(recorder.seen.len(), report.queries.len(), "{strategy}");
        for (i, progress) in recorder.seen.iter().enumerate() {
            match strategy {
                Strategy::Split => {
                    assert_eq!(progress.answered as usize, i);
                    assert!(
                        progress.at_most.is_some_and(|n| n >= 1),
                        "question {i}: {progress:?}"
                    );
                }
                _ => {
                    assert!(
                        progress.answered as usize <= i,
                        "question {i}: {progress:?}"
                    );
                    assert_eq!(progress.at_most, None);
                }
            }
        }
    }
}

/// `implied` asks a subset of the paper strategy's questions, in the same order.
#[test]
fn the_implied_strategy_only_drops_questions() {
    let building = Building::embedded_default().unwrap();
    for r in 0..building.robots().len() {
        for o in 0..building.objectives().len() {
            let paper =
                experiment::learn_in_process(&building, r, o, &Learning::of(Strategy::Paper))
                    .unwrap();
            let implied =
                experiment::learn_in_process(&building, r, o, &Learning::of(Strategy::Implied))
                    .unwrap();
            let key = |q: &irle_learner::Query| {
                (
                    q.first_mu.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    q.second_mu.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                )
            };
            let paper_keys: Vec<_> = paper.queries.iter().map(key).collect();
            let mut position = 0;
            for question in &implied.queries {
                let found = paper_keys[position..]
                    .iter()
                    .position(|k| *k == key(question));
                assert!(
                    found.is_some(),
                    "implied asked a question the paper strategy did not"
                );
                position += found.unwrap() + 1;
            }
            assert!(implied.queries.len() <= paper.queries.len());
        }
    }
}

/// On small random MDPs, whenever a strategy stops on its certificate, an exhaustive check over
/// every deterministic policy finds no consistent weight vertex with positive regret, and the
/// final policy is optimal for the hidden evaluator.
#[test]
fn the_certified_stop_agrees_with_an_exhaustive_check() {
    use irle_simulator::MdpBuilder;
    for seed in 0..12u64 {
        let mut rng = SplitMix64::new(seed);
        let (n, m, k) = (3usize, 2usize, 3usize);
        let names = |p: &str, c: usize| (0..c).map(|i| format!("{p}{i}")).collect::<Vec<_>>();
        let mut builder =
            MdpBuilder::new("random", 0.9, names("s", n), names("a", m), names("f", k));
        for _ in 0..n * m {
            let next = rng.below(n);
            let other = rng.below(n);
            let successors = if next == other {
                vec![(next, 1.0)]
            } else {
                vec![(next.min(other), 0.6), (next.max(other), 0.4)]
            };
            let phi: Vec<f64> = (0..k).map(|_| rng.next_f64()).collect();
            builder.push_row(&successors, &phi);
        }
        let mdp = builder.build(vec![1.0 / n as f64; n]).unwrap();
        let raw: Vec<f64> = (0..k).map(|_| 0.05 + rng.next_f64()).collect();
        let total: f64 = raw.iter().sum();
        let hidden = Weights::new(raw.iter().map(|w| -w / total).collect()).unwrap();
        // Every deterministic policy's mu, for the exhaustive check.
        let exact = ExactSolver::new(&mdp);
        let all_mu: Vec<Vec<f64>> = (0..m.pow(n as u32))
            .map(|code| {
                let policy: Vec<u32> = (0..n)
                    .map(|s| ((code / m.pow(s as u32)) % m) as u32)
                    .collect();
                exact
                    .feature_expectations(&policy)
                    .unwrap()
                    .as_slice()
                    .to_vec()
            })
            .collect();
        let best = all_mu
            .iter()
            .map(|mu| irle_common::dot(hidden.as_slice(), mu))
            .fold(f64::NEG_INFINITY, f64::max);
        for strategy in [
            Strategy::Implied,
            Strategy::Active,
            Strategy::VolumeRemoval,
            Strategy::Random,
            Strategy::Split,
        ] {
            let evaluator =
                irle_launcher::in_process::LocalEvaluator(LinearEvaluator::new(hidden.clone()));
            let report = learner(&mdp, evaluator, LearnerSettings::of(strategy))
                .run()
                .unwrap();
            let current = ExactSolver::new(&mdp).solve(&report.weights).unwrap().mu;
            let eval = hidden.evaluate(&current);
            assert!(
                (eval - best).abs() < 1e-9,
                "seed {seed} {strategy}: {eval} vs best {best}"
            );
            assert!(
                report.certified(),
                "seed {seed} {strategy} stopped without its certificate"
            );
            {
                for vertex in &report.vertices {
                    let value = |mu: &[f64]| irle_common::dot(vertex.as_slice(), mu);
                    let regret = all_mu
                        .iter()
                        .map(|mu| value(mu))
                        .fold(f64::NEG_INFINITY, f64::max)
                        - value(current.as_slice());
                    assert!(
                        regret <= 1e-7,
                        "seed {seed} {strategy}: regret {regret} at a vertex after a certified stop"
                    );
                }
            }
        }
    }
}

/// With a shared answer pool per objective, every final policy is still optimal for its robot
/// and no strategy needs more questions in all than without the pool.
#[test]
fn shared_answers_keep_policies_optimal_and_save_questions() {
    let building = Building::embedded_default().unwrap();
    for strategy in [
        Strategy::Paper,
        Strategy::Implied,
        Strategy::Active,
        Strategy::Split,
    ] {
        let alone = experiment::reproduce_in_process(&building, &Learning::of(strategy)).unwrap();
        let shared =
            experiment::reproduce_with_shared_answers(&building, &Learning::of(strategy)).unwrap();
        let total = |t: &Tables| t.learned.iter().flatten().map(|c| c.queries).sum::<usize>();
        assert!(
            total(&shared) <= total(&alone),
            "{strategy}: {} shared vs {} alone",
            total(&shared),
            total(&alone)
        );
        for r in 0..shared.robots.len() {
            for o in 0..shared.objectives.len() {
                assert!(
                    (shared.transfer[r][o][r] - shared.optimal[r][o]).abs() < 1e-9,
                    "{strategy}: robot {r} objective {o}"
                );
            }
        }
    }
}

/// An evaluator that changes its mind is stopped with the contradicting answers named.
#[test]
fn a_contradiction_names_the_answers_that_cause_it() {
    let building = Building::embedded_default().unwrap();
    let w1 = building.objectives()[0].1.clone();
    let puller = building.robot("puller").unwrap();
    let report = learner(
        puller,
        ChangesMind(LinearEvaluator::new(w1), 0),
        LearnerSettings::default(),
    )
    .run()
    .unwrap();
    let Some(Outcome::Inconsistent(contradiction)) = report.outcome else {
        panic!(
            "reversed answer accepted: {:?} after {} questions",
            report.outcome,
            report.queries.len()
        );
    };
    // The culprit is a reversed answer (after the 8th), alone or with honest ones.
    let named: Vec<usize> = contradiction.questions.iter().map(|(q, _)| *q).collect();
    assert!(
        !named.is_empty() && named.iter().any(|q| *q > 8),
        "{contradiction}"
    );
    let message = contradiction.to_string();
    assert!(
        message.contains(&format!("question {} ", named[0])),
        "{message}"
    );
}

/// Tolerant mode: an evaluator that changes its mind is not stopped; the fewest answers that
/// contradict the rest (least total violation) are overruled and counted, and the run ends
/// with weights that fit every answer it kept.
#[test]
fn the_tolerant_mode_overrules_contradicting_answers_and_counts_them() {
    let building = Building::embedded_default().unwrap();
    let w1 = building.objectives()[0].1.clone();
    let settings = LearnerSettings {
        tolerate: 100,
        ..LearnerSettings::default()
    };
    let puller = building.robot("puller").unwrap();
    let report = learner(puller, ChangesMind(LinearEvaluator::new(w1), 0), settings)
        .run()
        .unwrap();
    assert_eq!(
        report.outcome,
        Some(Outcome::Converged),
        "tolerant mode goes on"
    );
    assert!(
        report.overruled > 0 && report.overruled <= report.queries.len(),
        "{} overruled of {}",
        report.overruled,
        report.queries.len()
    );
    let sum: f64 = report.weights.as_slice().iter().sum();
    assert!(
        (sum + 1.0).abs() < 1e-9,
        "learned weights stay on the simplex"
    );
}

/// Answers as its linear evaluator would for 8 questions, then reverses every answer (a person
/// changing their mind).
struct ChangesMind(LinearEvaluator, usize);

impl irle_learner::ports::Evaluator for ChangesMind {
    fn compare_attempt(
        &mut self,
        pairs: &[(
            &irle_learner::ports::PolicySolution,
            &irle_learner::ports::PolicySolution,
        )],
        _: u32,
    ) -> Result<Vec<irle_common::Verdict>, irle_learner::ports::PortError> {
        let mut verdicts = Vec::with_capacity(pairs.len());
        for (first, second) in pairs {
            self.1 += 1;
            let honest = self.0.verdict(&first.mu, &second.mu)?;
            verdicts.push(if self.1 > 8 {
                honest.reversed()
            } else {
                honest
            });
        }
        Ok(verdicts)
    }
}

/// An evaluator that flips 10% of its answers (seeded): asking each question until one verdict
/// leads by 3, with the tolerant mode on, every rescue scenario still ends with the evaluator's
/// optimal policy, and the noise did reach the learner (some first answers were outvoted).
#[test]
fn majority_voting_and_the_tolerant_mode_recover_the_optimal_policy_from_noise() {
    let building = Building::embedded_default().unwrap();
    let optimal = irle_launcher::experiment::optimal_evaluations(&building).unwrap();
    let learning = Learning {
        settings: LearnerSettings {
            tolerate: 10,
            ..LearnerSettings::default()
        },
        ..Learning::of(Strategy::Paper)
    };
    let mut outvoted = 0;
    for (r, (robot, mdp)) in building.robots().iter().enumerate() {
        for (o, (objective, weights)) in building.objectives().iter().enumerate() {
            let judge = irle_evaluator::NoisyEvaluator {
                inner: LinearEvaluator::new(weights.clone()),
                noise: 0.1,
                seed: 2026 + (r * 2 + o) as u64,
            };
            let run = experiment::learn_with_judge(&building, r, &learning, judge, 3).unwrap();
            assert!(
                run.outcome.as_ref().is_some_and(|o| o.is_success()),
                "{:?}",
                run.outcome
            );
            let mu = ExactSolver::new(mdp).solve(&run.weights).unwrap().mu;
            assert!(
                (weights.evaluate(&mu) - optimal[r][o]).abs() < 1e-9,
                "{robot} {objective}: {} vs optimal {}",
                weights.evaluate(&mu),
                optimal[r][o]
            );
            assert!(run.askings >= 3 * run.queries.len());
            outvoted += run.outvoted;
        }
    }
    assert!(
        outvoted > 0,
        "the noise never showed; the test tests nothing"
    );
}
