//! The learner's ports over iceoryx2: the simulator's `solve` (and `advantages`) and an
//! evaluator's `verdict` services as [`RlSolver`] and [`Evaluator`], and the `progress` publisher.

use crate::ports::{Evaluator, OptimalityCheck, PolicySolution, PortError, RlSolver};
use crate::report::{LearnerReport, Snapshot};
use crate::run::Ports;
use irle_common::services::{self, Limits};
use irle_common::wire::{
    ADVANTAGES_PER_PAGE, AdvantageRequest, AdvantageResponse, AskProgress, Progress,
    ProgressReport, ProgressState, SolveRequest, SolveResponse, VerdictQuestion, VerdictRequest,
    VerdictResponse, status::NOT_SERVED,
};
use irle_common::{Verdict, Weights};
use irle_ipc::{IpcNode, ProgressPublisher, RpcClient, Transport, is_served};

/// The simulator's `solve` service for one robot (and its `advantages` service, if served).
pub struct RemoteSolver<'n> {
    node: &'n IpcNode,
    client: RpcClient<SolveRequest, SolveResponse>,
    /// `None` until first needed; then the client, or `None` if the simulator does not serve it.
    advantages: Option<Option<RpcClient<AdvantageRequest, AdvantageResponse>>>,
    experiment: String,
    transport: Transport,
    learner: String,
    robot: String,
    next_request: u64,
}

impl<'n> RemoteSolver<'n> {
    /// A client of experiment `experiment`'s simulator, solving for `robot` as `learner`.
    pub fn connect(
        node: &'n IpcNode,
        experiment: &str,
        learner: &str,
        robot: &str,
        transport: &Transport,
    ) -> Result<Self, irle_ipc::Error> {
        let client = RpcClient::create(
            node,
            &services::solve(experiment),
            "the simulator",
            transport,
        )?
        .with_label(learner);
        Ok(Self {
            node,
            client,
            advantages: None,
            experiment: experiment.to_string(),
            transport: *transport,
            learner: learner.to_string(),
            robot: robot.to_string(),
            next_request: 1,
        })
    }
}

impl RlSolver for RemoteSolver<'_> {
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError> {
        let mut solutions = self.solve_many(std::slice::from_ref(weights))?;
        solutions
            .pop()
            .ok_or_else(|| "the simulator returned no solution".into())
    }

    fn solve_many(&mut self, weights: &[Weights]) -> Result<Vec<PolicySolution>, PortError> {
        let first_id = self.next_request;
        let requests = weights
            .iter()
            .enumerate()
            .map(|(i, w)| SolveRequest::new(first_id + i as u64, &self.learner, &self.robot, w))
            .collect::<Result<Vec<_>, _>>()?;
        self.next_request += requests.len() as u64;
        let _span = tracing::info_span!(
            "solve_request",
            learner = self.learner.as_str(),
            request_id = first_id,
            count = requests.len()
        )
        .entered();
        let responses = self.client.call_many(self.node, &requests)?;
        requests
            .iter()
            .zip(responses)
            .map(|(request, response)| {
                if response.request_id != request.request_id {
                    return Err(format!(
                        "the simulator answered request {} to request {}",
                        response.request_id, request.request_id
                    )
                    .into());
                }
                Ok(response.decode()?)
            })
            .collect()
    }

    fn optimality_check(
        &mut self,
        weights: &Weights,
    ) -> Result<Option<OptimalityCheck>, PortError> {
        if self.advantages.is_none() {
            let name = services::advantages(&self.experiment);
            let served = is_served::<AdvantageRequest, AdvantageResponse>(
                self.node,
                &name,
                self.transport.limits,
            )?;
            self.advantages = Some(if served {
                Some(
                    RpcClient::create(self.node, &name, "the simulator", &self.transport)?
                        .with_label(&self.learner),
                )
            } else {
                None
            });
        }
        let Some(Some(client)) = &self.advantages else {
            return Ok(None);
        };
        let _span =
            tracing::info_span!("advantages_request", learner = self.learner.as_str()).entered();
        let request = |id: u64, first: usize| -> Result<AdvantageRequest, PortError> {
            let solve = SolveRequest::new(id, &self.learner, &self.robot, weights)?;
            Ok(AdvantageRequest::new(solve, first))
        };
        let id = self.next_request;
        let first = match client.call(self.node, request(id, 0)?)?.decode() {
            Err(irle_common::Error::Remote { status, message }) if status == NOT_SERVED => {
                tracing::info!("{message}: this learner's stop is checked on samples");
                self.advantages = Some(None);
                self.next_request += 1;
                return Ok(None);
            }
            decoded => decoded?,
        };
        let pages: Vec<AdvantageRequest> = (1..first.total.div_ceil(ADVANTAGES_PER_PAGE))
            .map(|page| request(id + page as u64, page * ADVANTAGES_PER_PAGE))
            .collect::<Result<_, _>>()?;
        self.next_request += 1 + pages.len() as u64;
        let mut advantages = first.advantages;
        for (request, response) in pages.iter().zip(client.call_many(self.node, &pages)?) {
            if response.solve.request_id != request.solve.request_id {
                return Err(format!(
                    "the simulator answered request {} to request {}",
                    response.solve.request_id, request.solve.request_id
                )
                .into());
            }
            let page = response.decode()?;
            if page.answer.policy_id != first.answer.policy_id || page.total != first.total {
                return Err("the simulator's pages of advantages are of different policies".into());
            }
            advantages.extend(page.advantages);
        }
        if advantages.len() != first.total {
            return Err(format!(
                "the simulator sent {} of {} advantages",
                advantages.len(),
                first.total
            )
            .into());
        }
        Ok(Some(OptimalityCheck {
            solution: first.answer,
            advantages,
        }))
    }
}

/// An evaluator's `verdict` service.
pub struct RemoteEvaluator<'n> {
    node: &'n IpcNode,
    client: RpcClient<VerdictRequest, VerdictResponse>,
    learner: String,
    robot: String,
    next_query: u64,
    /// How far the learner is, sent with every question.
    progress: AskProgress,
    /// The evaluator's name, for messages.
    evaluator: String,
    /// The identity of the judge that has answered so far (none declared yet).
    judge: Option<u64>,
}

impl<'n> RemoteEvaluator<'n> {
    /// A client of evaluator `evaluator`, asking as learner `learner` of robot `robot`.
    pub fn connect(
        node: &'n IpcNode,
        experiment: &str,
        evaluator: &str,
        learner: &str,
        robot: &str,
        transport: &Transport,
    ) -> Result<Self, irle_ipc::Error> {
        let client = RpcClient::create(
            node,
            &services::verdict(experiment, evaluator),
            &format!("evaluator {evaluator:?}"),
            transport,
        )?
        .with_label(learner)
        .patient_with_people();
        Ok(Self {
            node,
            client,
            learner: learner.to_string(),
            robot: robot.to_string(),
            next_query: 1,
            progress: AskProgress::default(),
            evaluator: format!("evaluator {evaluator:?}"),
            judge: None,
        })
    }

    /// Notes the judge of `response`: an error if it is another than the one so far.
    fn same_judge(&mut self, response: &VerdictResponse) -> Result<(), PortError> {
        match (self.judge, response.judge) {
            (_, 0) => Ok(()),
            (Some(before), now) if before != now => {
                Err(crate::ports::judge_changed(&self.evaluator, before, now))
            }
            (_, now) => {
                self.judge = Some(now);
                Ok(())
            }
        }
    }
}

impl Evaluator for RemoteEvaluator<'_> {
    fn set_progress(&mut self, progress: AskProgress) {
        self.progress = progress;
    }

    fn judge(&self) -> Option<u64> {
        self.judge
    }

    fn compare_attempt(
        &mut self,
        pairs: &[(&PolicySolution, &PolicySolution)],
        attempt: u32,
    ) -> Result<Vec<Verdict>, PortError> {
        let first_id = self.next_query;
        let mut requests = Vec::with_capacity(pairs.len());
        for (i, (first, second)) in pairs.iter().enumerate() {
            let question = VerdictQuestion {
                learner: self.learner.clone(),
                robot: self.robot.clone(),
                query_id: first_id + i as u64,
                first: first.mu.clone(),
                second: second.mu.clone(),
                policy_ids: (first.policy_id, second.policy_id),
                attempt,
                actions: (first.actions.clone(), second.actions.clone()),
                // The questions of a batch are shown in order, each after the ones before.
                progress: AskProgress {
                    answered: self.progress.answered + i as u32,
                    ..self.progress
                },
            };
            requests.push(VerdictRequest::new(&question)?);
        }
        self.next_query += requests.len() as u64;
        let _span = tracing::info_span!(
            "verdict_request",
            learner = self.learner.as_str(),
            query_id = first_id,
            count = requests.len()
        )
        .entered();
        let responses = self.client.call_many(self.node, &requests)?;
        requests
            .iter()
            .zip(responses)
            .map(|(request, response)| {
                let verdict = response.answer_to(request)?;
                self.same_judge(&response)?;
                Ok(verdict)
            })
            .collect()
    }
}

/// Learner `name`'s progress publisher and its two ports, as its flags `args` say.
pub fn connect<'n>(
    node: &'n IpcNode,
    args: &crate::cli::Args,
    name: &str,
) -> Result<(ProgressSender, Ports<RemoteSolver<'n>, RemoteEvaluator<'n>>), irle_ipc::Error> {
    let (experiment, transport) = (&args.service.experiment, args.service.transport());
    let progress = ProgressSender::create(node, experiment, name, transport.limits)?;
    let solver = RemoteSolver::connect(node, experiment, name, &args.robot, &transport)?;
    let evaluator = RemoteEvaluator::connect(
        node,
        experiment,
        &args.evaluator,
        name,
        &args.robot,
        &transport,
    )?;
    Ok((progress, Ports { solver, evaluator }))
}

/// Publishes a learner's progress.
pub struct ProgressSender {
    publisher: ProgressPublisher<Progress>,
    learner: String,
}

impl ProgressSender {
    /// The publisher of learner `learner`'s `progress` service.
    pub fn create(
        node: &IpcNode,
        experiment: &str,
        learner: &str,
        limits: Limits,
    ) -> Result<Self, irle_ipc::Error> {
        Ok(Self {
            publisher: ProgressPublisher::create(
                node,
                &services::progress(experiment, learner),
                limits,
            )?,
            learner: learner.to_string(),
        })
    }

    /// Publishes one report.
    pub fn send(&self, report: &ProgressReport) -> Result<(), PortError> {
        self.publisher.publish(Progress::new(report)?)?;
        Ok(())
    }

    /// Publishes where a running learner is.
    pub fn running(&self, snapshot: &Snapshot) -> Result<(), PortError> {
        self.send(&self.report_of(snapshot, ProgressState::Running, String::new()))
    }

    /// Publishes how a run ended: done, or failed with its outcome.
    pub fn finished(&self, report: &LearnerReport) -> Result<(), PortError> {
        let outcome = report.outcome.as_ref();
        let (state, message) = match outcome {
            Some(outcome) if outcome.is_success() => (ProgressState::Done, String::new()),
            Some(outcome) => (ProgressState::Failed, outcome.to_string()),
            None => (ProgressState::Failed, "the run did not end".to_string()),
        };
        let snapshot = Snapshot {
            iteration: report.iterations,
            vertices: report.vertices.len(),
            questions: report.queries.len(),
            pair_visits: report.pair_visits,
            weights: report.weights.clone(),
        };
        self.send(&self.report_of(&snapshot, state, message))
    }

    /// Publishes a failure of the run itself (a port) of `n_features` features, from where
    /// it last was.
    pub fn failed(
        &self,
        last: Option<&Snapshot>,
        n_features: usize,
        message: String,
    ) -> Result<(), PortError> {
        let report = match last {
            Some(snapshot) => self.report_of(snapshot, ProgressState::Failed, message),
            None => ProgressReport {
                learner: self.learner.clone(),
                state: ProgressState::Failed,
                iteration: 0,
                n_vertices: 0,
                n_queries: 0,
                pair_visits: 0,
                weights: vec![0.0; n_features],
                message,
            },
        };
        self.send(&report)
    }

    fn report_of(
        &self,
        snapshot: &Snapshot,
        state: ProgressState,
        message: String,
    ) -> ProgressReport {
        ProgressReport {
            learner: self.learner.clone(),
            state,
            iteration: snapshot.iteration,
            n_vertices: snapshot.vertices as u32,
            n_queries: snapshot.questions as u32,
            pair_visits: snapshot.pair_visits as u64,
            weights: snapshot.weights.as_slice().to_vec(),
            message,
        }
    }

    /// How many monitors listen.
    pub fn subscribers(&self) -> usize {
        self.publisher.subscribers()
    }
}
