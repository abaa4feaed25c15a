//! The learner's ports over iceoryx2: the simulator's `solve` and an evaluator's `verdict`
//! services as [`RlSolver`] and [`Evaluator`], and the `progress` publisher.

use crate::ports::{Evaluator, PolicySolution, PortError, RlSolver};
use irle_common::ipc::{IpcError, IpcNode, ProgressPublisher, RpcClient, WaitSettings};
use irle_common::services::{self, Limits};
use irle_common::wire::{
    Progress, ProgressReport, SolveRequest, SolveResponse, VerdictQuestion, VerdictRequest,
    VerdictResponse,
};
use irle_common::{Verdict, Weights};

/// The simulator's `solve` service for one robot.
pub struct RemoteSolver<'n> {
    node: &'n IpcNode,
    client: RpcClient<SolveRequest, SolveResponse>,
    learner: String,
    robot: String,
    wait: WaitSettings,
    next_request: u64,
}

impl<'n> RemoteSolver<'n> {
    /// A client of experiment `experiment`'s simulator, solving for `robot` as `learner`.
    pub fn connect(
        node: &'n IpcNode,
        experiment: &str,
        learner: &str,
        robot: &str,
        limits: Limits,
        wait: WaitSettings,
    ) -> Result<Self, IpcError> {
        let client =
            RpcClient::create(node, &services::solve(experiment), "the simulator", limits)?;
        Ok(Self {
            node,
            client,
            learner: learner.to_string(),
            robot: robot.to_string(),
            wait,
            next_request: 1,
        })
    }
}

impl RlSolver for RemoteSolver<'_> {
    fn solve(&mut self, weights: &Weights) -> Result<PolicySolution, PortError> {
        let request = SolveRequest::new(self.next_request, &self.learner, &self.robot, weights)?;
        let _span = tracing::info_span!(
            "solve_request",
            learner = self.learner.as_str(),
            request_id = request.request_id
        )
        .entered();
        self.next_request += 1;
        let response = self.client.call(self.node, request, &self.wait)?;
        if response.request_id != request.request_id {
            return Err(format!(
                "the simulator answered request {} to request {}",
                response.request_id, request.request_id
            )
            .into());
        }
        let answer = response.decode()?;
        Ok(PolicySolution {
            policy_id: answer.policy_id,
            mu: answer.mu,
            eval: answer.eval,
        })
    }
}

/// An evaluator's `verdict` service.
pub struct RemoteEvaluator<'n> {
    node: &'n IpcNode,
    client: RpcClient<VerdictRequest, VerdictResponse>,
    learner: String,
    robot: String,
    wait: WaitSettings,
    next_query: u64,
}

impl<'n> RemoteEvaluator<'n> {
    /// A client of evaluator `evaluator`, asking as learner `learner` of robot `robot`.
    pub fn connect(
        node: &'n IpcNode,
        experiment: &str,
        evaluator: &str,
        learner: &str,
        robot: &str,
        limits: Limits,
        wait: WaitSettings,
    ) -> Result<Self, IpcError> {
        let client = RpcClient::create(
            node,
            &services::verdict(experiment, evaluator),
            &format!("evaluator {evaluator:?}"),
            limits,
        )?;
        Ok(Self {
            node,
            client,
            learner: learner.to_string(),
            robot: robot.to_string(),
            wait,
            next_query: 1,
        })
    }
}

impl Evaluator for RemoteEvaluator<'_> {
    fn compare(
        &mut self,
        first: &PolicySolution,
        second: &PolicySolution,
    ) -> Result<Verdict, PortError> {
        let question = VerdictQuestion {
            learner: self.learner.clone(),
            robot: self.robot.clone(),
            query_id: self.next_query,
            first: first.mu.clone(),
            second: second.mu.clone(),
            policy_ids: (first.policy_id, second.policy_id),
        };
        self.next_query += 1;
        let _span = tracing::info_span!(
            "verdict_request",
            learner = self.learner.as_str(),
            query_id = question.query_id
        )
        .entered();
        let response = self
            .client
            .call(self.node, VerdictRequest::new(&question)?, &self.wait)?;
        if response.query_id != question.query_id {
            return Err(format!(
                "the evaluator answered query {} to query {}",
                response.query_id, question.query_id
            )
            .into());
        }
        Ok(response.decode()?)
    }
}

/// Publishes a learner's progress.
pub struct ProgressSender {
    publisher: ProgressPublisher<Progress>,
}

impl ProgressSender {
    /// The publisher of learner `learner`'s `progress` service.
    pub fn create(
        node: &IpcNode,
        experiment: &str,
        learner: &str,
        limits: Limits,
    ) -> Result<Self, IpcError> {
        Ok(Self {
            publisher: ProgressPublisher::create(
                node,
                &services::progress(experiment, learner),
                limits,
            )?,
        })
    }

    /// Publishes one report.
    pub fn send(&self, report: &ProgressReport) -> Result<(), PortError> {
        self.publisher.publish(Progress::new(report)?)?;
        Ok(())
    }

    /// How many monitors listen.
    pub fn subscribers(&self) -> usize {
        self.publisher.subscribers()
    }
}
