//! The simulator's `solve` service: answers (robot, w) with the preferred optimal policy's id,
//! mu and Eval, for every robot of a building (or every named MDP file).

use crate::mdp::Mdp;
use crate::solver::ExactSolver;
use irle_common::ipc::{IpcError, IpcNode, RpcServer, ServeEnd};
use irle_common::services::{self, Limits};
use irle_common::wire::{SolveRequest, SolveResponse, status};
use std::time::Duration;

/// Serves `solve` for every named model (a building's robots, or MDP files) until SIGINT/SIGTERM.
pub fn serve(
    node: &IpcNode,
    experiment: &str,
    robots: &[(String, &Mdp)],
    limits: Limits,
) -> Result<ServeEnd, IpcError> {
    let name = services::solve(experiment);
    let server = RpcServer::<SolveRequest, SolveResponse>::create(node, &name, limits)?;
    let mut solvers: Vec<(String, ExactSolver)> = robots
        .iter()
        .map(|(id, mdp)| (id.clone(), ExactSolver::new(mdp)))
        .collect();
    eprintln!("irle-simulator: serving {} robots on {name}", solvers.len());
    server.serve(
        node,
        |request| answer(&mut solvers, request),
        Duration::from_secs(1),
        || true,
    )
}

/// One request's answer; every failure becomes an error response.
fn answer(solvers: &mut [(String, ExactSolver)], request: &SolveRequest) -> SolveResponse {
    let learner = irle_common::wire::read_text(&request.learner).unwrap_or("?");
    let _span =
        tracing::info_span!("simulator_solve", learner, request_id = request.request_id).entered();
    let (robot, weights) = match request.decode() {
        Ok(decoded) => decoded,
        Err(error) => {
            eprintln!(
                "irle-simulator: refused request {}: {error}",
                request.request_id
            );
            return SolveResponse::error(request.request_id, error.status(), &error.to_string());
        }
    };
    let Some((_, solver)) = solvers.iter_mut().find(|(name, _)| *name == robot) else {
        let known: Vec<&str> = solvers.iter().map(|(n, _)| n.as_str()).collect();
        let message = format!(
            "unknown robot {robot:?}; this simulator serves {}",
            known.join(", ")
        );
        eprintln!("irle-simulator: {message}");
        return SolveResponse::error(request.request_id, status::UNKNOWN_ROBOT, &message);
    };
    match solver.solve(&weights) {
        Ok(solution) => SolveResponse::ok(
            request.request_id,
            &solution.policy.0,
            &solution.mu,
            solution.eval,
            solution.stats.policy_evaluations,
            solution.stats.warm_started,
        ),
        Err(error) => {
            let code = if matches!(error, crate::Error::WeightsLength { .. }) {
                status::BAD_LENGTH
            } else {
                status::FAILED
            };
            eprintln!(
                "irle-simulator: request {} for {robot}: {error}",
                request.request_id
            );
            SolveResponse::error(request.request_id, code, &error.to_string())
        }
    }
}
