//! A person at a terminal as the judge: each question shows who asks, both behaviours (drawn
//! on the building, or where they differ for a model of one's own), and the feature table;
//! the person answers `1`, `2`, `=` or `?` (help).
//! It works on plain standard input and output, so a script can drive it too.

use crate::Error;
use crate::judge::{Judge, Waiting};
use crate::scene::{self, Scene, Seen};
use irle_common::Verdict;
use irle_common::wire::MAX_SHOWN_STATES;
use irle_common::wire::VerdictQuestion;
use irle_simulator::render::{self, Behaviour};
use irle_simulator::{Building, Mdp};
use std::io::Write;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

/// What the person sees after `?`.
pub const HELP: &str = "\
  Two behaviours of the same robot are shown: the action it takes in each room
  (< backward, > forward, D through the room's door; * marks the rooms on its path from
  the start room) and what it costs on average (the feature table; lower is less of it).
  Answer which behaviour you prefer:
    1   the first behaviour
    2   the second behaviour
    =   both are equally good
    ?   this help
";

/// Waits on the person's answers, checking now and then whether to stop.
const POLL: Duration = Duration::from_millis(200);

/// A terminal front end for a person.
pub struct HumanJudge<'a, W: Write> {
    lines: Receiver<String>,
    output: W,
    scene: Scene,
    n_features: Option<usize>,
    waiting: Vec<Waiting>,
    asked: usize,
    stop: Box<dyn FnMut() -> bool + 'a>,
}

impl<'a, W: Write> HumanJudge<'a, W> {
    /// A judge reading answer lines from `lines` (closed: the person left), writing to
    /// `output`, showing behaviours as `scene` knows them, taking questions of `n_features`
    /// features (`None`: any); `stop` is asked while waiting whether to give up (a termination
    /// signal).
    pub fn new(
        lines: Receiver<String>,
        output: W,
        scene: Scene,
        n_features: Option<usize>,
        stop: Box<dyn FnMut() -> bool + 'a>,
    ) -> Self {
        Self {
            lines,
            output,
            scene,
            n_features,
            waiting: Vec::new(),
            asked: 0,
            stop,
        }
    }

    /// The question as the person sees it.
    pub fn show(&self, question: &VerdictQuestion) -> String {
        let mut out = String::new();
        let waiting = if self.waiting.is_empty() {
            "no other question waiting".to_string()
        } else {
            let mut learners: Vec<&str> = self.waiting.iter().map(|w| w.learner.as_str()).collect();
            learners.dedup();
            format!(
                "{} more waiting (from {})",
                self.waiting.len(),
                learners.join(", ")
            )
        };
        out.push_str(&format!(
            "\n=== Question {} from learner {} (robot {}; {}); {waiting}\n",
            self.asked + 1,
            question.learner,
            question.robot,
            question.progress
        ));
        let (first, second) = &question.actions;
        out.push_str(&match self.scene.robot(&question.robot) {
            Seen::Drawn(building, mdp) => drawn(building, mdp, first, second),
            Seen::Listed(mdp) => listed(mdp, first, second),
            Seen::Unknown => UNKNOWN.to_string(),
        });
        let names = self
            .scene
            .feature_names(&question.robot, question.first.len());
        out.push_str(&render::feature_table(
            &names,
            question.first.as_slice(),
            question.second.as_slice(),
        ));
        out.push_str(&format!(
            "  exact mu: {:?} vs {:?}\n",
            question.first.as_slice(),
            question.second.as_slice()
        ));
        out.push_str(
            "Which do you prefer? 1 = behaviour 1, 2 = behaviour 2, = equally good, ? help\n> ",
        );
        out
    }

    /// The next answer line, or why there is none.
    fn next_line(&mut self) -> Result<String, Error> {
        loop {
            match self.lines.recv_timeout(POLL) {
                Ok(line) => return Ok(line),
                Err(RecvTimeoutError::Timeout) if (self.stop)() => return Err(Error::Stopped),
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    // No answer can come any more: stop serving, so the learners wait for the
                    // person to come back rather than fail on every question.
                    tracing::warn!(
                        "the person's input closed (Ctrl-D, or the terminal went away): this \
                         evaluator stops, the question unanswered; its learner asks again when \
                         one serves this name"
                    );
                    return Err(Error::Stopped);
                }
            }
        }
    }
}

/// What is shown of a robot this judge does not know.
const UNKNOWN: &str = "(the behaviours cannot be drawn: unknown robot or policy)\n";

/// Both behaviours of a building's robot, as text on the building, from the first room where
/// they differ.
fn drawn(building: &Building, mdp: &Mdp, first: &[u16], second: &[u16]) -> String {
    let (Some(a), Some(b)) = (
        Behaviour::new(building, mdp, first),
        Behaviour::new(building, mdp, second),
    ) else {
        return UNKNOWN.to_string();
    };
    let start = render::telling_start(building, mdp, first, second);
    let room = &mdp.state_names()[start];
    format!(
        "Behaviour 1 (from room {room}):\n{}Behaviour 2 (from room {room}):\n{}",
        a.text(start),
        b.text(start)
    )
}

/// Both behaviours of a model of one's own, as the states where their actions differ.
fn listed(mdp: &Mdp, first: &[u16], second: &[u16]) -> String {
    let Some(found) = scene::differences(mdp, first, second) else {
        return format!(
            "(the behaviours are not shown: they are sent for models of at most {MAX_SHOWN_STATES} states)\n"
        );
    };
    if found.total == 0 {
        return "The behaviours take the same action in every state.\n".into();
    }
    let shown = match found.total > found.shown.len() {
        true => format!(", the first {} shown", found.shown.len()),
        false => String::new(),
    };
    let mut out = format!(
        "Where the behaviours differ ({}{shown}):\n  {:<16} {:<16} {:<16}\n",
        irle_common::cli::count(found.total, "state"),
        "state",
        "behaviour 1",
        "behaviour 2"
    );
    for [state, a, b] in &found.shown {
        out.push_str(&format!("  {state:<16} {a:<16} {b:<16}\n"));
    }
    out
}

/// Reads standard input line by line on a thread of its own, so a waiting judge can still
/// notice a termination signal.
pub fn stdin_lines() -> Receiver<String> {
    let (sender, receiver) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            if sender.send(line).is_err() {
                break;
            }
        }
    });
    receiver
}

impl<W: Write> Judge for HumanJudge<'_, W> {
    fn n_features(&self) -> Option<usize> {
        self.n_features
    }

    fn not_saved(&mut self, message: &str) {
        self.asked = self.asked.saturating_sub(1);
        let said = writeln!(self.output, "\n!! {message}").and_then(|()| self.output.flush());
        if let Err(error) = said {
            tracing::warn!("cannot tell the person an answer was not saved: {error}");
        }
    }

    fn waiting(&mut self, waiting: &[Waiting]) {
        self.waiting = waiting.to_vec();
    }

    fn judge(&mut self, question: &VerdictQuestion) -> Result<Verdict, Error> {
        let io = |e: std::io::Error| Error::Judge(format!("terminal: {e}"));
        let screen = self.show(question);
        write!(self.output, "{screen}").map_err(io)?;
        self.output.flush().map_err(io)?;
        loop {
            let line = self.next_line()?;
            let verdict = match line.trim() {
                "1" => Verdict::PreferFirst,
                "2" => Verdict::PreferSecond,
                "=" => Verdict::Indifferent,
                "?" | "h" | "help" => {
                    write!(self.output, "{HELP}> ").map_err(io)?;
                    self.output.flush().map_err(io)?;
                    continue;
                }
                other => {
                    write!(
                        self.output,
                        "{other:?} is not an answer: type 1, 2, = or ? and press Enter\n> "
                    )
                    .map_err(io)?;
                    self.output.flush().map_err(io)?;
                    continue;
                }
            };
            self.asked += 1;
            writeln!(
                self.output,
                "answered: {}",
                match verdict {
                    Verdict::PreferFirst => "behaviour 1",
                    Verdict::PreferSecond => "behaviour 2",
                    Verdict::Indifferent => "equally good",
                }
            )
            .map_err(io)?;
            return Ok(verdict);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use irle_common::FeatureExpectations;

    /// A judge of the embedded building and `models`, writing to a buffer, taking questions of
    /// `n_features`, that is told to stop when `stop`.
    fn judge_of(
        lines: Receiver<String>,
        models: Vec<(String, Mdp)>,
        n_features: Option<usize>,
        stop: bool,
    ) -> HumanJudge<'static, Vec<u8>> {
        let building = Building::embedded_default().unwrap();
        let scene = Scene::new(building, models);
        HumanJudge::new(lines, Vec::new(), scene, n_features, Box::new(move || stop))
    }

    fn question(building: &Building) -> VerdictQuestion {
        let mdp = building.robot("puller").unwrap();
        let n = mdp.n_states();
        VerdictQuestion {
            learner: "puller-w1".into(),
            robot: "puller".into(),
            query_id: 1,
            first: FeatureExpectations::new(vec![3.0, 0.5, 0.25]).unwrap(),
            second: FeatureExpectations::new(vec![2.0, 1.0, 0.25]).unwrap(),
            policy_ids: (1, 2),
            attempt: 0,
            actions: (vec![2; n], vec![0; n]),
            progress: irle_common::wire::AskProgress {
                answered: 2,
                at_most: Some(3),
            },
        }
    }

    #[test]
    fn the_person_sees_both_behaviours_gets_help_and_is_asked_again_after_a_typo() {
        let building = Building::embedded_default().unwrap();
        let (sender, lines) = std::sync::mpsc::channel();
        for line in ["?", "maybe", "2"] {
            sender.send(line.to_string()).unwrap();
        }
        let mut screen = Vec::new();
        let mut judge = HumanJudge::new(
            lines,
            &mut screen,
            Scene::new(building.clone(), Vec::new()),
            None,
            Box::new(|| false),
        );
        judge.waiting(&[Waiting {
            learner: "walker-w1".into(),
            robot: "walker".into(),
            waited: Duration::ZERO,
        }]);
        assert_eq!(
            judge.judge(&question(&building)).unwrap(),
            Verdict::PreferSecond
        );
        drop(judge);
        let screen = String::from_utf8(screen).unwrap();
        for needle in [
            "Question 1 from learner puller-w1 (robot puller; 2 answered, at most 3 to go by the behaviours found so far (this one included))",
            "1 more waiting (from walker-w1)",
            "Behaviour 1",
            "Behaviour 2",
            "floor  1",
            "walk",
            "+1.0000",
            "equally good",
            "\"maybe\" is not an answer",
            "answered: behaviour 2",
        ] {
            assert!(
                screen.contains(needle),
                "{needle:?} missing from:\n{screen}"
            );
        }
    }

    #[test]
    fn a_closed_input_or_a_stop_leaves_the_question_unanswered() {
        let building = Building::embedded_default().unwrap();
        let (sender, lines) = std::sync::mpsc::channel::<String>();
        drop(sender);
        let mut judge = judge_of(lines, Vec::new(), None, false);
        assert_eq!(judge.judge(&question(&building)), Err(Error::Stopped));
        let (_sender, lines) = std::sync::mpsc::channel::<String>();
        let mut judge = judge_of(lines, Vec::new(), None, true);
        assert_eq!(judge.judge(&question(&building)), Err(Error::Stopped));
    }

    #[test]
    fn a_model_with_other_features_than_the_buildings_is_shown_with_numbered_features() {
        let building = Building::embedded_default().unwrap();
        let (_sender, lines) = std::sync::mpsc::channel::<String>();
        let judge = judge_of(lines, Vec::new(), None, true);
        assert_eq!(judge.n_features(), None);
        let mut question = question(&building);
        question.robot = "taxi".into();
        question.first = FeatureExpectations::new(vec![1.0, 0.0, 0.5, 2.0]).unwrap();
        question.second = FeatureExpectations::new(vec![0.0, 1.0, 0.5, 2.0]).unwrap();
        let screen = judge.show(&question);
        for needle in ["feature 4", "cannot be drawn", "+1.0000"] {
            assert!(
                screen.contains(needle),
                "{needle:?} missing from:\n{screen}"
            );
        }
        let (_sender, lines) = std::sync::mpsc::channel::<String>();
        let judge = judge_of(lines, Vec::new(), Some(4), true);
        assert_eq!(judge.n_features(), Some(4));
    }

    #[test]
    fn a_model_of_ones_own_shows_where_the_behaviours_differ_by_its_names() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../docs/examples/two-states.toml"
        ))
        .unwrap();
        let mdp = Mdp::from_toml_str("two-states.toml", &text).unwrap();
        let building = Building::embedded_default().unwrap();
        let scene = Scene::new(building.clone(), vec![("grid".into(), mdp)]);
        let (_sender, lines) = std::sync::mpsc::channel::<String>();
        let judge = HumanJudge::new(lines, Vec::new(), scene, None, Box::new(|| true));
        let mut question = question(&building);
        question.robot = "grid".into();
        question.first = FeatureExpectations::new(vec![0.5]).unwrap();
        question.second = FeatureExpectations::new(vec![0.25]).unwrap();
        question.actions = (vec![0, 1], vec![0, 0]);
        let screen = judge.show(&question);
        for needle in [
            "Where the behaviours differ (1 state)",
            "go",
            "stay",
            "cost",
        ] {
            assert!(
                screen.contains(needle),
                "{needle:?} missing from:\n{screen}"
            );
        }
        question.actions = (Vec::new(), Vec::new());
        assert!(judge.show(&question).contains("at most 256 states"));
    }
}
