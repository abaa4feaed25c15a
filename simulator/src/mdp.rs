//! A general finite MDP without reward: states, actions, sparse stochastic transitions,
//! a feature map phi(s, a) in [0, 1]^k, an initial distribution p0 and a discount gamma.
//!
//! Buildings compile to an [`Mdp`]; users can also load one from a TOML file whose format is
//! documented in `docs/mdp-format.md`. Transitions are stored row-compressed, one row per
//! (state, action), so memory grows with the number of successors, not with |S|^2.
//! The order of `actions` is the preferred order used to break ties between optimal actions.

use crate::error::{Error, from_toml, line_of};
use irle_common::cli::count;
use serde::Deserialize;
use std::collections::HashMap;
use std::path::Path;

/// Probabilities of one row may miss 1 by at most this much.
pub const PROBABILITY_TOLERANCE: f64 = 1e-9;

/// The size of TOML text above which loading it says that an `.npz` of the model reads faster
/// (144 MB of TOML, a gridworld of 160,000 states, took 7-13 s and 4.1 GB to read, its
/// `.npz` 0.5 s and 0.2 GB).
const LARGE_TOML: usize = 32_000_000;

/// A validated finite MDP without reward, with transitions stored row-compressed.
#[derive(Debug, Clone)]
pub struct Mdp {
    gamma: f64,
    state_names: Vec<String>,
    action_names: Vec<String>,
    feature_names: Vec<String>,
    initial: Vec<f64>,
    /// Row `state * n_actions + action` spans `row_start[row]..row_start[row + 1]`.
    row_start: Vec<usize>,
    successor: Vec<u32>,
    probability: Vec<f64>,
    /// phi(s, a), `n_features` values per row.
    features: Vec<f64>,
}

/// Adds transitions one (state, action) row at a time, in state-major, action-minor order.
#[derive(Debug)]
pub struct MdpBuilder {
    mdp: Mdp,
    source: String,
}

impl MdpBuilder {
    /// A builder for an MDP with the given names; `source` names the model in error messages.
    pub fn new(
        source: &str,
        gamma: f64,
        state_names: Vec<String>,
        action_names: Vec<String>,
        feature_names: Vec<String>,
    ) -> Self {
        let rows = state_names.len() * action_names.len();
        let mdp = Mdp {
            gamma,
            initial: Vec::new(),
            row_start: Vec::with_capacity(rows + 1),
            successor: Vec::new(),
            probability: Vec::new(),
            features: Vec::with_capacity(rows * feature_names.len()),
            state_names,
            action_names,
            feature_names,
        };
        let mut builder = Self {
            mdp,
            source: source.to_string(),
        };
        builder.mdp.row_start.push(0);
        builder
    }

    /// Appends the next row: its successors with probabilities, and phi of the row.
    pub fn push_row(&mut self, successors: &[(usize, f64)], features: &[f64]) {
        for (next, p) in successors {
            self.mdp.successor.push(*next as u32);
            self.mdp.probability.push(*p);
        }
        self.mdp.features.extend_from_slice(features);
        self.mdp.row_start.push(self.mdp.successor.len());
    }

    /// Validates everything and returns the MDP; `initial` is p0 over states.
    pub fn build(mut self, initial: Vec<f64>) -> Result<Mdp, Error> {
        self.mdp.initial = initial;
        self.mdp.validate(&self.source)?;
        Ok(self.mdp)
    }
}

impl Mdp {
    /// The discount factor gamma, in (0, 1).
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// |S|.
    pub fn n_states(&self) -> usize {
        self.state_names.len()
    }

    /// |A|.
    pub fn n_actions(&self) -> usize {
        self.action_names.len()
    }

    /// k, the number of features.
    pub fn n_features(&self) -> usize {
        self.feature_names.len()
    }

    /// State names, by index.
    pub fn state_names(&self) -> &[String] {
        &self.state_names
    }

    /// Action names in preferred order (index 0 is preferred among tied actions).
    pub fn action_names(&self) -> &[String] {
        &self.action_names
    }

    /// Feature names, by index.
    pub fn feature_names(&self) -> &[String] {
        &self.feature_names
    }

    /// The initial distribution p0.
    pub fn initial(&self) -> &[f64] {
        &self.initial
    }

    /// The row index of (state, action).
    pub fn row(&self, state: usize, action: usize) -> usize {
        state * self.action_names.len() + action
    }

    /// The successors of (state, action) and their probabilities.
    pub fn successors(&self, state: usize, action: usize) -> (&[u32], &[f64]) {
        let row = self.row(state, action);
        let span = self.row_start[row]..self.row_start[row + 1];
        (&self.successor[span.clone()], &self.probability[span])
    }

    /// phi(state, action).
    pub fn features(&self, state: usize, action: usize) -> &[f64] {
        let k = self.feature_names.len();
        let row = self.row(state, action);
        &self.features[row * k..(row + 1) * k]
    }

    /// Writes the MDP as a NumPy `.npz` archive (see [`crate::npz`]).
    pub fn to_npz(&self, path: &Path) -> Result<(), Error> {
        crate::npz::write(self, path)
    }

    /// Loads an MDP from a file in a documented format: NumPy `.npz` if the name ends so,
    /// else TOML.
    pub fn from_file(path: &Path) -> Result<Self, Error> {
        if path.extension().is_some_and(|e| e == "npz") {
            return crate::npz::read(path);
        }
        let limit = irle_common::files::limits::MDP;
        let text = irle_common::files::read_text_limited(path, limit, "an MDP file").map_err(
            |source| Error::Io {
                path: path.to_path_buf(),
                source,
            },
        )?;
        if text.len() > LARGE_TOML {
            tracing::info!(
                "{}: reading {} MB of TOML takes long and about 30 times its size in memory; \
                 the same model as .npz reads in a fraction: irle convert {} --output MODEL.npz",
                path.display(),
                text.len() / 1_000_000,
                path.display()
            );
        }
        Self::from_toml_str(&path.display().to_string(), &text)
    }

    /// The MDP as TOML in the documented format (floats written to round-trip exactly), so a
    /// model built in code can be saved and served with `irle-simulator --mdp`.
    pub fn to_toml(&self) -> String {
        use std::fmt::Write;
        let string = |name: &String| toml::Value::String(name.clone()).to_string();
        let quoted = |names: &[String]| {
            let items: Vec<String> = names.iter().map(string).collect();
            format!("[{}]", items.join(", "))
        };
        let map = |entries: &mut dyn Iterator<Item = (usize, f64)>| {
            let items: Vec<String> = entries
                .map(|(s, p)| format!("{} = {p:?}", string(&self.state_names[s])))
                .collect();
            format!("{{ {} }}", items.join(", "))
        };
        let mut text = String::new();
        let _ = writeln!(text, "gamma = {:?}", self.gamma);
        let _ = writeln!(text, "states = {}", quoted(&self.state_names));
        let _ = writeln!(text, "actions = {}", quoted(&self.action_names));
        let _ = writeln!(text, "features = {}", quoted(&self.feature_names));
        let mut initial = self
            .initial
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, p)| *p > 0.0);
        let _ = writeln!(text, "initial = {}", map(&mut initial));
        for state in 0..self.n_states() {
            for action in 0..self.n_actions() {
                let (next, p) = self.successors(state, action);
                let phi: Vec<String> = self
                    .features(state, action)
                    .iter()
                    .map(|v| format!("{v:?}"))
                    .collect();
                let mut successors = next.iter().map(|t| *t as usize).zip(p.iter().copied());
                let _ = writeln!(
                    text,
                    "\n[[transitions]]\nstate = {}\naction = {}\nfeatures = [{}]\nnext = {}",
                    string(&self.state_names[state]),
                    string(&self.action_names[action]),
                    phi.join(", "),
                    map(&mut successors)
                );
            }
        }
        text
    }

    /// Parses an MDP from TOML text; `file` names it in error messages.
    pub fn from_toml_str(file: &str, text: &str) -> Result<Self, Error> {
        let raw: RawMdp = toml::from_str(text).map_err(|e| from_toml(file, text, e))?;
        raw.compile(file, text)
    }

    fn validate(&self, source: &str) -> Result<(), Error> {
        let fail = |message: String| Error::Invalid {
            file: source.to_string(),
            line: None,
            message,
        };
        if !(self.gamma > 0.0 && self.gamma < 1.0) {
            return Err(fail(format!("gamma {} is outside (0, 1)", self.gamma)));
        }
        if self.state_names.is_empty() || self.action_names.is_empty() {
            return Err(fail(
                "an MDP needs at least one state and one action".into(),
            ));
        }
        if self.feature_names.is_empty() {
            return Err(fail("an MDP needs at least one feature".into()));
        }
        let (n, rows) = (self.n_states(), self.n_states() * self.n_actions());
        if self.row_start.len() != rows + 1 {
            return Err(fail(format!(
                "expected {rows} (state, action) rows, got {}",
                self.row_start.len() - 1
            )));
        }
        if self.initial.len() != n {
            return Err(fail(format!(
                "initial distribution has {} for {}",
                count(self.initial.len(), "value"),
                count(n, "state")
            )));
        }
        check_distribution(&self.initial)
            .map_err(|why| fail(format!("initial distribution {why}")))?;
        for state in 0..n {
            for action in 0..self.n_actions() {
                let (next, p) = self.successors(state, action);
                let name = || {
                    format!(
                        "transition from {:?} by {:?}",
                        self.state_names[state], self.action_names[action]
                    )
                };
                if let Some(bad) = next.iter().find(|s| **s as usize >= n) {
                    return Err(fail(format!(
                        "{} leads to state index {bad}, out of range",
                        name()
                    )));
                }
                check_distribution(p).map_err(|why| fail(format!("{} {why}", name())))?;
                let phi = self.features(state, action);
                if let Some(v) = phi.iter().find(|v| !(0.0..=1.0).contains(*v)) {
                    return Err(fail(format!(
                        "{} has feature value {v} outside [0, 1]",
                        name()
                    )));
                }
            }
        }
        Ok(())
    }
}

fn check_distribution(p: &[f64]) -> Result<(), String> {
    if let Some(v) = p.iter().find(|v| !v.is_finite() || **v < 0.0) {
        return Err(format!(
            "has probability {v}, not a finite non-negative number"
        ));
    }
    let total: f64 = p.iter().sum();
    if (total - 1.0).abs() > PROBABILITY_TOLERANCE {
        return Err(format!("has probabilities summing to {total}, not 1"));
    }
    Ok(())
}

/// The TOML form of an MDP file, before validation.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMdp {
    gamma: f64,
    states: Vec<String>,
    actions: Vec<String>,
    features: Vec<String>,
    initial: toml::Spanned<HashMap<String, f64>>,
    transitions: Vec<toml::Spanned<RawTransition>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTransition {
    state: String,
    action: String,
    features: Vec<f64>,
    next: HashMap<String, f64>,
}

/// Indexes names, refusing duplicates.
pub(crate) fn index_names(
    kind: &str,
    names: &[String],
    fail: impl Fn(String) -> Error,
) -> Result<HashMap<String, usize>, Error> {
    let mut index = HashMap::new();
    for (i, name) in names.iter().enumerate() {
        if index.insert(name.clone(), i).is_some() {
            return Err(fail(format!("{kind} {name:?} is defined twice")));
        }
    }
    Ok(index)
}

/// One (state, action) row while a file is compiled: successors with probabilities, and phi.
type Row = (Vec<(usize, f64)>, Vec<f64>);

impl RawMdp {
    fn compile(self, file: &str, text: &str) -> Result<Mdp, Error> {
        let at = |offset: usize, message: String| Error::Invalid {
            file: file.to_string(),
            line: Some(line_of(text, offset)),
            message,
        };
        let no_line = |message: String| Error::Invalid {
            file: file.to_string(),
            line: None,
            message,
        };
        let state_index = index_names("state", &self.states, no_line)?;
        let action_index = index_names("action", &self.actions, no_line)?;
        let (n, m, k) = (self.states.len(), self.actions.len(), self.features.len());

        let initial_at = self.initial.span().start;
        let mut initial = vec![0.0; n];
        for (name, p) in self.initial.into_inner() {
            let state = *state_index
                .get(&name)
                .ok_or_else(|| at(initial_at, format!("initial names unknown state {name:?}")))?;
            initial[state] = p;
        }

        let mut rows: Vec<Option<Row>> = vec![None; n * m];
        for spanned in self.transitions {
            let offset = spanned.span().start;
            let t = spanned.into_inner();
            let state = *state_index
                .get(&t.state)
                .ok_or_else(|| at(offset, format!("unknown state {:?}", t.state)))?;
            let action = *action_index
                .get(&t.action)
                .ok_or_else(|| at(offset, format!("unknown action {:?}", t.action)))?;
            if t.features.len() != k {
                return Err(at(
                    offset,
                    format!(
                        "{} given, the MDP has {}",
                        irle_common::cli::count(t.features.len(), "feature value"),
                        irle_common::cli::count(k, "feature")
                    ),
                ));
            }
            let mut successors = Vec::with_capacity(t.next.len());
            for (name, p) in t.next {
                let next = *state_index
                    .get(&name)
                    .ok_or_else(|| at(offset, format!("next names unknown state {name:?}")))?;
                successors.push((next, p));
            }
            // HashMap order is random: sort so the stored model is deterministic.
            successors.sort_by_key(|(next, _)| *next);
            if let Err(why) =
                check_distribution(&successors.iter().map(|s| s.1).collect::<Vec<_>>())
            {
                return Err(at(offset, format!("transition {why}")));
            }
            let row = &mut rows[state * m + action];
            if row.is_some() {
                return Err(at(
                    offset,
                    format!(
                        "transition from {:?} by {:?} is given twice",
                        t.state, t.action
                    ),
                ));
            }
            *row = Some((successors, t.features));
        }

        let mut builder =
            MdpBuilder::new(file, self.gamma, self.states, self.actions, self.features);
        for (row_index, row) in rows.into_iter().enumerate() {
            let (successors, features) = row.ok_or_else(|| {
                no_line(format!(
                    "no transition for state {:?} and action {:?}: every pair needs one",
                    builder.mdp.state_names[row_index / m],
                    builder.mdp.action_names[row_index % m]
                ))
            })?;
            builder.push_row(&successors, &features);
        }
        builder.build(initial)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_STATES: &str = include_str!("../../docs/examples/two-states.toml");

    /// The 1-based line of the last `[[transitions]]` header.
    fn last_transition_line() -> usize {
        TWO_STATES
            .lines()
            .enumerate()
            .filter(|(_, l)| l.starts_with("[[transitions]]"))
            .last()
            .unwrap()
            .0
            + 1
    }

    /// A model written with `to_toml` loads back identical, names with quotes included.
    #[test]
    fn to_toml_round_trips_exactly() {
        let mut mdp = crate::gridworld::gridworld(3, 4, 0.9, 5).unwrap();
        mdp.state_names[0] = "the \"first\" room".into();
        let back = Mdp::from_toml_str("written.toml", &mdp.to_toml()).unwrap();
        assert_eq!(back.gamma, mdp.gamma);
        assert_eq!(back.state_names, mdp.state_names);
        assert_eq!(back.action_names, mdp.action_names);
        assert_eq!(back.feature_names, mdp.feature_names);
        assert_eq!(back.initial, mdp.initial);
        for s in 0..mdp.n_states() {
            for a in 0..mdp.n_actions() {
                // Files store successors in state order; the builder keeps them as pushed.
                let sorted = |(next, p): (&[u32], &[f64])| {
                    let mut pairs: Vec<(u32, f64)> =
                        next.iter().copied().zip(p.iter().copied()).collect();
                    pairs.sort_by_key(|(t, _)| *t);
                    pairs
                };
                assert_eq!(sorted(back.successors(s, a)), sorted(mdp.successors(s, a)));
                assert_eq!(back.features(s, a), mdp.features(s, a));
            }
        }
    }

    #[test]
    fn loads_a_two_state_file() {
        let mdp = Mdp::from_toml_str("two.toml", TWO_STATES).unwrap();
        assert_eq!(
            (mdp.n_states(), mdp.n_actions(), mdp.n_features()),
            (2, 2, 1)
        );
        assert_eq!(mdp.successors(1, 1), (&[0u32, 1][..], &[0.5, 0.5][..]));
        assert_eq!(mdp.features(0, 1), &[1.0]);
        assert_eq!(mdp.initial(), &[1.0, 0.0]);
    }

    fn check_error(text: &str, expected_line: Option<usize>, expected_words: &str) {
        let error = Mdp::from_toml_str("bad.toml", text).unwrap_err();
        let shown = error.to_string();
        assert!(shown.contains(expected_words), "{shown}");
        match error {
            Error::Invalid { file, line, .. } => {
                assert_eq!(file, "bad.toml");
                assert_eq!(line, expected_line, "{shown}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    #[test]
    fn errors_name_the_line_and_the_problem() {
        check_error(
            &TWO_STATES.replace("next = { a = 0.5, b = 0.5 }", "next = { a = 0.5, b = 0.6 }"),
            Some(last_transition_line()),
            "summing to 1.1",
        );
        check_error(
            &TWO_STATES.replace(
                "state = \"b\"\naction = \"go\"",
                "state = \"c\"\naction = \"go\"",
            ),
            Some(last_transition_line()),
            "unknown state \"c\"",
        );
        check_error(
            &TWO_STATES.replace("gamma = 0.5", "gamma = 1.5"),
            None,
            "gamma 1.5",
        );
        check_error(
            &TWO_STATES.replace("features = [0.5]", "features = [2.0]"),
            None,
            "outside [0, 1]",
        );
        check_error(
            &TWO_STATES.replace("gamma = 0.5", "gamma = \"x\""),
            Some(2),
            "invalid type",
        );
    }
}
