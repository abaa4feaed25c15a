//! The evaluator's `verdict` service: validates each question and answers it with a judge.

use crate::judge::{Judge, Waiting};
use irle_common::ipc::{IpcNode, RpcServer, ServeEnd};
use irle_common::services::{self, Limits};
use irle_common::wire::{VerdictRequest, VerdictResponse, status};
use std::time::Duration;

/// Serves `verdict` as evaluator `name` of `experiment` until SIGINT/SIGTERM.
pub fn serve(
    node: &IpcNode,
    experiment: &str,
    name: &str,
    judge: &mut dyn Judge,
    limits: Limits,
) -> Result<ServeEnd, irle_common::Error> {
    let service = services::verdict(experiment, name);
    let server = RpcServer::<VerdictRequest, VerdictResponse>::create(node, &service, limits)?;
    tracing::info!("serving {service}");
    if judge.interactive() {
        // A person: one question at a time, learners taking turns, the queue on screen.
        let mut queue = crate::queue::FairQueue::default();
        let learner_of = |r: &VerdictRequest| {
            let (learner, robot) = r.names();
            Waiting { learner, robot }
        };
        return server.serve_queued(
            node,
            |waiting| {
                let learners: Vec<String> = waiting.iter().map(|r| learner_of(r).learner).collect();
                queue.pick(&learners.iter().map(String::as_str).collect::<Vec<_>>())
            },
            |request, others| {
                judge.waiting(&others.iter().map(|r| learner_of(r)).collect::<Vec<_>>());
                respond(judge, request)
            },
            Duration::from_secs(1),
        );
    }
    server.serve(
        node,
        |request| answer(judge, request),
        Duration::from_secs(1),
        || true,
    )
}

/// [`answer`], or `None` when the judge stopped before answering (the question stays open).
pub fn respond(judge: &mut dyn Judge, request: &VerdictRequest) -> Option<VerdictResponse> {
    let response = answer(judge, request);
    (response.status != status::STOPPED).then_some(response)
}

/// One request's answer; every failure becomes an error response, logged.
pub fn answer(judge: &mut dyn Judge, request: &VerdictRequest) -> VerdictResponse {
    let k = judge.n_features().unwrap_or(request.n_features as usize);
    let question = match request.decode() {
        Ok(question) => question,
        Err(error) => {
            tracing::warn!("refused query {}: {error}", request.query_id);
            return VerdictResponse::error(request.query_id, error.status(), k, &error.to_string());
        }
    };
    if question.first.len() != k {
        let message = format!(
            "this evaluator has {k} features, the question has {}",
            question.first.len()
        );
        tracing::warn!(
            "refused query {} from {}: {message}",
            question.query_id,
            question.learner
        );
        return VerdictResponse::error(question.query_id, status::BAD_LENGTH, k, &message);
    }
    let _span = tracing::info_span!(
        "evaluator_decide",
        learner = question.learner.as_str(),
        query_id = question.query_id
    )
    .entered();
    match judge.judge(&question) {
        Ok(verdict) => VerdictResponse::ok(question.query_id, verdict, k),
        Err(crate::Error::Stopped) => VerdictResponse::error(
            question.query_id,
            status::STOPPED,
            k,
            "the evaluator stopped",
        ),
        Err(error) => {
            tracing::warn!(
                "query {} from {}: {error}",
                question.query_id,
                question.learner
            );
            VerdictResponse::error(question.query_id, status::FAILED, k, &error.to_string())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::LinearEvaluator;
    use irle_common::wire::{VerdictQuestion, status};
    use irle_common::{FeatureExpectations, Weights};

    fn request(k: usize) -> VerdictRequest {
        let mu = |v: f64| FeatureExpectations::new(vec![v; k]).unwrap();
        let question = VerdictQuestion {
            learner: "t".into(),
            robot: "r".into(),
            query_id: 9,
            first: mu(1.0),
            second: mu(2.0),
            policy_ids: (0, 0),
            attempt: 0,
            actions: (Vec::new(), Vec::new()),
        };
        VerdictRequest::new(&question).unwrap()
    }

    #[test]
    fn a_feature_count_mismatch_is_refused_on_the_first_message() {
        let mut judge = LinearEvaluator::new(Weights::new(vec![-1.0, 0.0, 0.0]).unwrap());
        let response = answer(&mut judge, &request(4));
        assert_eq!(
            (response.status, response.query_id, response.n_features),
            (status::BAD_LENGTH, 9, 3)
        );
        let good = answer(&mut judge, &request(3));
        assert_eq!(good.status, status::OK);
        let mut bad_version = request(3);
        bad_version.version = 7;
        assert_eq!(answer(&mut judge, &bad_version).status, status::BAD_VERSION);
        let mut not_finite = request(3);
        not_finite.first_mu[1] = f64::INFINITY;
        assert_eq!(answer(&mut judge, &not_finite).status, status::NOT_FINITE);
    }
}
