//! The evaluator's `verdict` service: validates each question and answers it with a judge.

use crate::judge::{Answerer, Judge, Waiting};
use irle_common::services;
use irle_common::wire::{VerdictRequest, VerdictResponse, status};
use irle_ipc::{IpcNode, RpcServer, ServeEnd, Transport};
use std::time::Duration;

/// How the `verdict` service serves its judge: chosen once, where the judge is set up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Serving {
    /// Who answers.
    pub answerer: Answerer,
    /// Whether the judge logs its answers: the waiting questions are then answered together
    /// and made durable with one log sync (`Judge::commit`) before any is sent.
    pub logged: bool,
}

/// Serves `verdict` as evaluator `name` of `experiment` until SIGINT/SIGTERM.
pub fn serve(
    node: &IpcNode,
    experiment: &str,
    name: &str,
    judge: &mut dyn Judge,
    serving: Serving,
    transport: &Transport,
) -> Result<ServeEnd, irle_ipc::Error> {
    let service = services::verdict(experiment, name);
    let server = RpcServer::<VerdictRequest, VerdictResponse>::create(node, &service, transport)?;
    // Kept while serving: learners wait for a person's answers without a deadline.
    let _person = if serving.answerer.takes_any_time() {
        let declared = services::person_answers(&service);
        Some(irle_ipc::declare(node, &declared, transport.limits)?)
    } else {
        None
    };
    tracing::info!("serving {service}");
    match serving {
        // One question at a time, and a judge that stops (a signal, its input closed) leaves
        // its question open and ends the serving.
        Serving {
            answerer: Answerer::Person | Answerer::Stream,
            ..
        } => serve_person(&server, node, judge),
        Serving { logged: true, .. } => {
            server.serve_batches(node, |requests| answer_batch(judge, requests), || true)
        }
        Serving { logged: false, .. } => {
            server.serve(node, |request| answer(judge, request), || true)
        }
    }
}

/// A person (or a stream of answers): one question at a time, learners taking turns, the queue
/// on screen.
fn serve_person(
    server: &RpcServer<VerdictRequest, VerdictResponse>,
    node: &IpcNode,
    judge: &mut dyn Judge,
) -> Result<ServeEnd, irle_ipc::Error> {
    let mut queue = crate::queue::FairQueue::default();
    let waiting_of = |r: &VerdictRequest, waited: Duration| {
        let (learner, robot) = r.names();
        Waiting {
            learner,
            robot,
            waited,
        }
    };
    server.serve_queued(
        node,
        |waiting| {
            let learners: Vec<String> = waiting.iter().map(|r| r.names().0).collect();
            queue.pick(&learners.iter().map(String::as_str).collect::<Vec<_>>())
        },
        |request, backlog| {
            let mut waiting = || -> Vec<Waiting> {
                backlog()
                    .iter()
                    .map(|(r, waited)| waiting_of(r, *waited))
                    .collect()
            };
            judge.waiting(&waiting());
            respond(judge, request, &mut waiting)
        },
    )
}

/// The answers to a batch of requests, made durable together (`Judge::commit`, one log sync)
/// before any is sent; if that fails, none is sent as answered.
pub fn answer_batch(judge: &mut dyn Judge, requests: &[&VerdictRequest]) -> Vec<VerdictResponse> {
    let mut responses: Vec<VerdictResponse> = requests.iter().map(|r| answer(judge, r)).collect();
    commit(judge, requests, &mut responses);
    responses
}

/// Makes the judge's answers durable (one log sync); if that fails, every answer of
/// `responses` becomes a failure, so none is sent as answered.
fn commit(judge: &mut dyn Judge, requests: &[&VerdictRequest], responses: &mut [VerdictResponse]) {
    let committed = {
        let _span = tracing::info_span!("answer_log_sync", answers = requests.len()).entered();
        judge.commit()
    };
    if let Err(error) = committed {
        tracing::warn!("the answers of a batch are not durable, so none is sent: {error}");
        for (response, request) in responses.iter_mut().zip(requests) {
            if response.status == status::OK {
                let k = request.n_features as usize;
                *response =
                    VerdictResponse::error(request.query_id, status::FAILED, k, &error.to_string());
            }
        }
    }
}

/// One request's answer from a judge that watches the queue (`waiting`), committed before it
/// is sent; `None` when the judge stopped before answering (the question stays open).
pub fn respond(
    judge: &mut dyn Judge,
    request: &VerdictRequest,
    waiting: &mut dyn FnMut() -> Vec<Waiting>,
) -> Option<VerdictResponse> {
    let mut response = [decide(judge, request, Some(waiting))];
    if response[0].status == status::STOPPED {
        return None;
    }
    commit(judge, &[request], &mut response);
    Some(response[0])
}

/// One request's answer; every failure becomes an error response, logged.
pub fn answer(judge: &mut dyn Judge, request: &VerdictRequest) -> VerdictResponse {
    decide(judge, request, None)
}

/// One request's answer, from a judge watching the queue if `waiting` is given.
fn decide(
    judge: &mut dyn Judge,
    request: &VerdictRequest,
    waiting: Option<&mut dyn FnMut() -> Vec<Waiting>>,
) -> VerdictResponse {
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
            "this evaluator has {}, the question has {}",
            irle_common::cli::count(k, "feature"),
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
    let verdict = match waiting {
        Some(waiting) => judge.judge_watching(&question, waiting),
        None => judge.judge(&question),
    };
    match verdict {
        Ok(verdict) => {
            VerdictResponse::ok(question.query_id, verdict, k).from_judge(judge.identity())
        }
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
    use crate::{Error, LinearEvaluator};
    use irle_common::wire::{VerdictQuestion, status};
    use irle_common::{FeatureExpectations, Verdict, Weights};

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
            progress: irle_common::wire::AskProgress::default(),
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

    /// A linear judge whose answers cannot be made durable.
    struct Unwritable(LinearEvaluator);

    impl Judge for Unwritable {
        fn n_features(&self) -> Option<usize> {
            self.0.n_features()
        }
        fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
            self.0.judge(question)
        }
        fn commit(&mut self) -> Result<(), Error> {
            Err(Error::Judge("the disk is full".into()))
        }
    }

    fn pair(query_id: u64, first: f64) -> VerdictRequest {
        let mu = |x: f64| FeatureExpectations::new(vec![x, 0.0]).unwrap();
        VerdictRequest::new(&VerdictQuestion {
            learner: "l".into(),
            robot: "r".into(),
            query_id,
            first: mu(first),
            second: mu(0.5),
            policy_ids: (1, 2),
            attempt: 0,
            actions: (Vec::new(), Vec::new()),
            progress: irle_common::wire::AskProgress::default(),
        })
        .unwrap()
    }

    #[test]
    fn a_batch_whose_answers_cannot_be_made_durable_is_answered_with_errors_only() {
        let linear = || LinearEvaluator::new(Weights::new(vec![1.0, 0.0]).unwrap());
        let requests = [pair(1, 1.0), pair(2, 0.0)];
        let refs: Vec<&VerdictRequest> = requests.iter().collect();
        let answered = answer_batch(&mut linear(), &refs);
        let verdicts: Vec<_> = answered.iter().map(|r| r.decode().unwrap()).collect();
        assert_eq!(verdicts, [Verdict::PreferFirst, Verdict::PreferSecond]);
        let refused = answer_batch(&mut Unwritable(linear()), &refs);
        assert!(
            refused.iter().all(|r| r.status == status::FAILED),
            "{refused:?}"
        );
        assert!(refused.iter().all(|r| r.decode().is_err()));
    }
}
