//! The simulator's services: `solve` answers (robot, w) with the preferred optimal policy's id,
//! mu and Eval; `advantages` answers it with pages of that policy's advantage features (what
//! certifies it optimal over a set of weights). Both serve every robot of a building (or every
//! named MDP file).

use crate::mdp::Mdp;
use crate::solver::{ExactSolver, Solution};
use irle_common::Weights;
use irle_common::services;
use irle_common::wire::{AdvantageRequest, AdvantageResponse, SolveRequest, SolveResponse, status};
use irle_ipc::{IpcNode, RpcServer, ServeEnd, Transport};
use std::sync::atomic::{AtomicBool, Ordering};

/// Serves `solve` for every named model (a building's robots, or MDP files) until
/// SIGINT/SIGTERM, or until `stop` is set.
pub fn serve(
    node: &IpcNode,
    experiment: &str,
    robots: &[(String, &Mdp)],
    transport: &Transport,
    stop: &AtomicBool,
) -> Result<ServeEnd, irle_ipc::Error> {
    let name = services::solve(experiment);
    let server = RpcServer::<SolveRequest, SolveResponse>::create(node, &name, transport)?;
    let mut models = Models::new(robots);
    let robots_served = irle_common::cli::count(robots.len(), "robot");
    tracing::info!("serving {robots_served} on {name}");
    server.serve(
        node,
        |request| match decode(request).and_then(|(robot, w)| models.solve(request, &robot, &w)) {
            Ok((_, solution)) => respond(request.request_id, &solution),
            Err((code, message)) => SolveResponse::error(request.request_id, code, &message),
        },
        || !stop.load(Ordering::Relaxed),
    )
}

/// Serves `advantages` for every named model until SIGINT/SIGTERM, or until `stop` is set.
pub fn serve_advantages(
    node: &IpcNode,
    experiment: &str,
    robots: &[(String, &Mdp)],
    transport: &Transport,
    stop: &AtomicBool,
) -> Result<ServeEnd, irle_ipc::Error> {
    let name = services::advantages(experiment);
    let server = RpcServer::<AdvantageRequest, AdvantageResponse>::create(node, &name, transport)?;
    let mut models = Models::new(robots);
    // The last few policies' advantages, so the pages of one policy are computed once.
    let mut recent: Vec<Computed> = Vec::new();
    server.serve(
        node,
        |request| {
            let id = request.solve.request_id;
            let fail =
                |(code, message): (i32, String)| AdvantageResponse::error(id, code, &message);
            let (robot, weights) = match decode(&request.solve) {
                Ok(decoded) => decoded,
                Err(refused) => return fail(refused),
            };
            let bits: Vec<u64> = weights.as_slice().iter().map(|w| w.to_bits()).collect();
            let known = recent
                .iter()
                .position(|(r, b, _, _)| *r == robot && *b == bits);
            let index = match known {
                Some(index) => index,
                None => {
                    let (solver, solution) = match models.solve(&request.solve, &robot, &weights) {
                        Ok(solved) => solved,
                        Err(refused) => return fail(refused),
                    };
                    let advantages = match solver.advantage_features(&solution.policy.0) {
                        Ok(advantages) => advantages,
                        Err(error) => return fail((status::FAILED, error.to_string())),
                    };
                    if recent.len() == 16 {
                        recent.remove(0);
                    }
                    recent.push((robot, bits, respond(id, &solution), advantages));
                    recent.len() - 1
                }
            };
            let (_, _, solved, advantages) = &recent[index];
            let first = request.first as usize;
            if first > advantages.len() {
                let message = format!(
                    "page from {first} asked; the policy has {} advantages",
                    advantages.len()
                );
                return fail((status::BAD_LENGTH, message));
            }
            let end = (first + irle_common::wire::ADVANTAGES_PER_PAGE).min(advantages.len());
            let solved = SolveResponse {
                request_id: id,
                ..*solved
            };
            AdvantageResponse::ok(solved, advantages.len(), first, &advantages[first..end])
        },
        || !stop.load(Ordering::Relaxed),
    )
}

/// A computed policy's advantages: (robot, the weights' bits, its `solve` answer, advantages).
type Computed = (String, Vec<u64>, SolveResponse, Vec<Vec<f64>>);

/// One warm-started solver per named model.
struct Models<'m> {
    solvers: Vec<(String, ExactSolver<'m>)>,
}

impl<'m> Models<'m> {
    fn new(robots: &[(String, &'m Mdp)]) -> Self {
        Self {
            solvers: robots
                .iter()
                .map(|(id, mdp)| (id.clone(), ExactSolver::new(mdp)))
                .collect(),
        }
    }

    /// The solver of `robot` (decoded from `request`) and its solution for `weights`; a refusal
    /// as (status, message), logged.
    fn solve(
        &mut self,
        request: &SolveRequest,
        robot: &str,
        weights: &Weights,
    ) -> Result<(&mut ExactSolver<'m>, Solution), (i32, String)> {
        let learner = irle_common::wire::read_text(&request.learner).unwrap_or("?");
        let _span =
            tracing::info_span!("simulator_solve", learner, request_id = request.request_id)
                .entered();
        let Some(index) = self.solvers.iter().position(|(name, _)| name == robot) else {
            let known: Vec<&str> = self.solvers.iter().map(|(n, _)| n.as_str()).collect();
            let message = format!(
                "unknown robot {robot:?}; this simulator serves {}",
                known.join(", ")
            );
            tracing::warn!("{message}");
            return Err((status::UNKNOWN_ROBOT, message));
        };
        let solver = &mut self.solvers[index].1;
        match solver.solve(weights) {
            Ok(solution) => Ok((solver, solution)),
            Err(error) => {
                let code = if matches!(error, crate::Error::WeightsLength { .. }) {
                    status::BAD_LENGTH
                } else {
                    status::FAILED
                };
                tracing::warn!("request {} for {robot}: {error}", request.request_id);
                Err((code, error.to_string()))
            }
        }
    }
}

/// The request's robot and weights; a malformed request as (status, message), logged.
fn decode(request: &SolveRequest) -> Result<(String, Weights), (i32, String)> {
    request.decode().map_err(|error: irle_common::Error| {
        tracing::warn!("refused request {}: {error}", request.request_id);
        (error.status(), error.to_string())
    })
}

/// The `solve` answer of a solution.
fn respond(request_id: u64, solution: &Solution) -> SolveResponse {
    SolveResponse::ok(
        request_id,
        &solution.policy.0,
        &solution.mu,
        solution.eval,
        solution.stats.policy_evaluations,
        solution.stats.warm_started,
    )
}
