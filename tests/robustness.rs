//! Malformed input never panics: property tests over the message decoders (every field
//! arbitrary, NaN and infinities included) and over mutated building and MDP files.

use irle_common::wire::{
    ADVANTAGES_PER_PAGE, AdvantageResponse, MAX_FEATURES, MAX_SHOWN_STATES, MESSAGE_LEN, NAME_LEN,
    PROTOCOL_VERSION, Progress, SolveRequest, SolveResponse, VerdictRequest, VerdictResponse,
};
use proptest::prelude::*;

fn floats() -> impl Strategy<Value = [f64; MAX_FEATURES]> {
    proptest::collection::vec(any::<u64>().prop_map(f64::from_bits), MAX_FEATURES)
        .prop_map(|v| v.try_into().unwrap_or([0.0; MAX_FEATURES]))
}

fn name() -> impl Strategy<Value = [u8; NAME_LEN]> {
    proptest::collection::vec(any::<u8>(), NAME_LEN)
        .prop_map(|v| v.try_into().unwrap_or([0; NAME_LEN]))
}

fn message() -> impl Strategy<Value = [u8; MESSAGE_LEN]> {
    proptest::collection::vec(any::<u8>(), MESSAGE_LEN)
        .prop_map(|v| v.try_into().unwrap_or([0; MESSAGE_LEN]))
}

/// A count that is sometimes valid and sometimes not.
fn count() -> impl Strategy<Value = u32> {
    prop_oneof![0u32..=70, any::<u32>()]
}

/// `text` after byte edits (position, byte, 0 delete / 1 insert / 2 replace), as lossy UTF-8.
fn mutate(text: &str, edits: &[(usize, u8, u8)]) -> String {
    let mut bytes = text.as_bytes().to_vec();
    for (at, byte, kind) in edits {
        let at = at % bytes.len().max(1);
        match kind {
            0 if !bytes.is_empty() => {
                bytes.remove(at);
            }
            1 => bytes.insert(at.min(bytes.len()), *byte),
            _ if !bytes.is_empty() => bytes[at] = *byte,
            _ => {}
        }
    }
    String::from_utf8_lossy(&bytes).into_owned()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn verdict_requests_decode_or_refuse(version in prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()], n in count(), ids in any::<[u64; 4]>(), learner in name(), robot in name(), first in floats(), second in floats()) {
        let request = VerdictRequest { version, n_features: n, query_id: ids[0], reply_to: ids[1], first_policy_id: ids[2], second_policy_id: ids[3], attempt: ids[0] as u32, n_states: (ids[1] % 300) as u32, answered: ids[2] as u32, at_most: ids[3] as u32, learner, robot, first_mu: first, second_mu: second, first_actions: [7; MAX_SHOWN_STATES], second_actions: [1; MAX_SHOWN_STATES] };
        if let Ok(question) = request.decode() {
            prop_assert_eq!(version, PROTOCOL_VERSION);
            prop_assert_eq!(question.first.len(), n as usize);
            prop_assert!(question.actions.0.len() == question.actions.1.len() && question.actions.0.len() <= MAX_SHOWN_STATES);
            prop_assert!(question.first.as_slice().iter().chain(question.second.as_slice()).all(|v| v.is_finite()));
        }
    }

    #[test]
    fn solve_messages_decode_or_refuse(version in prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()], n in count(), status in prop_oneof![Just(0i32), any::<i32>()], ids in any::<[u64; 3]>(), robot in name(), learner in name(), weights in floats(), eval in any::<u64>().prop_map(f64::from_bits), text in message()) {
        let request = SolveRequest { version, n_features: n, request_id: ids[0], reply_to: ids[1], robot, learner, weights };
        if let Ok((_, w)) = request.decode() {
            prop_assert!(w.as_slice().iter().all(|v| v.is_finite()));
        }
        let response = SolveResponse { version, status, request_id: ids[0], policy_id: ids[2], eval, n_features: n, n_states: (ids[2] % 300) as u32, actions: [3; MAX_SHOWN_STATES], policy_evaluations: 1, warm_started: 0, mu: weights, message: text };
        if let Ok(answer) = response.decode() {
            prop_assert!(answer.eval.is_finite() && status == 0);
        }
    }

    #[test]
    fn advantage_pages_decode_or_refuse(n in 1u32..=MAX_FEATURES as u32, header in any::<[u32; 3]>(), small in 0u32..=40, values in proptest::collection::vec(prop_oneof![-1e3f64..1e3, any::<u64>().prop_map(f64::from_bits)], ADVANTAGES_PER_PAGE * MAX_FEATURES)) {
        let mu = irle_common::FeatureExpectations::new(vec![0.5; n as usize]).unwrap();
        let solve = SolveResponse::ok(1, &[0, 1], &mu, 0.0, 1, false);
        let (first, count, total) = (header[0] % 64, small.min(header[1]), header[2] % 128);
        let mut page = AdvantageResponse::ok(solve, total as usize, first as usize, &[]);
        page.count = count;
        page.values.copy_from_slice(&values);
        if let Ok(decoded) = page.decode() {
            prop_assert!(decoded.first + decoded.advantages.len() <= decoded.total);
            prop_assert!(decoded.advantages.iter().all(|g| g.len() == n as usize && g.iter().all(|v| v.is_finite())));
        }
    }

    #[test]
    fn verdict_responses_and_progress_decode_or_refuse(version in prop_oneof![Just(PROTOCOL_VERSION), any::<u32>()], status in prop_oneof![Just(0i32), any::<i32>()], verdict in prop_oneof![-1i32..=1, any::<i32>()], n in count(), state in prop_oneof![0u32..=2, any::<u32>()], learner in name(), weights in floats(), text in message()) {
        let response = VerdictResponse { version, status, query_id: 1, verdict, n_features: n, judge: 0, message: text };
        if response.decode().is_ok() {
            prop_assert!(status == 0 && (-1..=1).contains(&verdict));
        }
        let progress = Progress { version, state, iteration: 1, n_vertices: 1, n_queries: 1, n_features: n, pair_visits: 1, learner, weights, message: text };
        if let Ok(report) = progress.decode() {
            prop_assert!(state <= 2 && report.state.code() == state && report.weights.iter().all(|v| v.is_finite()));
        }
    }

    #[test]
    fn mutated_building_files_are_refused_or_loaded_never_panic(edits in proptest::collection::vec((any::<usize>(), any::<u8>(), 0u8..3), 1..6)) {
        let text = mutate(irle_simulator::building::DEFAULT_BUILDING, &edits);
        if let Err(error) = irle_simulator::Building::from_toml_str("mutated.toml", &text) {
            prop_assert!(error.to_string().starts_with("mutated.toml"), "{}", error);
        }
    }

    #[test]
    fn mutated_mdp_files_are_refused_or_loaded_never_panic(edits in proptest::collection::vec((any::<usize>(), any::<u8>(), 0u8..3), 1..6)) {
        let text = mutate(include_str!("../docs/examples/two-states.toml"), &edits);
        if let Err(error) = irle_simulator::Mdp::from_toml_str("mutated.toml", &text) {
            prop_assert!(error.to_string().starts_with("mutated.toml"), "{}", error);
        }
    }
}
