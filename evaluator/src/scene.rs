//! What a person is shown of the robot a question is about: a building's robot drawn on the
//! building, or a model of the user's own (`--mdp NAME=FILE`, a Gymnasium environment, a
//! gridworld) by the names of its states, actions and features.

use irle_simulator::render;
use irle_simulator::{Building, Mdp};

/// States listed where two behaviours of a model of one's own differ; the rest are counted.
pub const MAX_DIFFERENCES: usize = 12;

/// The robots a person's judge can show: the building's, and models given by name.
#[derive(Debug, Clone)]
pub struct Scene {
    building: Building,
    models: Vec<(String, Mdp)>,
}

/// A robot as a person sees it.
pub enum Seen<'a> {
    /// One of the building's robots: its behaviours are drawn on `building`.
    Drawn(&'a Building, &'a Mdp),
    /// A model of the user's own: its behaviours are listed where they differ.
    Listed(&'a Mdp),
    /// A robot this judge does not know: only the features are shown.
    Unknown,
}

/// Where two behaviours of a listed model differ: the first [`MAX_DIFFERENCES`] states, each
/// with both actions, and how many states differ in all.
pub struct Differences {
    /// Each shown state's name, and the action of behaviour 1 and of behaviour 2 there.
    pub shown: Vec<[String; 3]>,
    /// The states where the behaviours differ, shown or not.
    pub total: usize,
}

impl Scene {
    /// The building's robots and `models` (whose names come first when both have one).
    pub fn new(building: Building, models: Vec<(String, Mdp)>) -> Self {
        Self { building, models }
    }

    /// How the robot `name` is shown.
    pub fn robot(&self, name: &str) -> Seen<'_> {
        if let Some((_, mdp)) = self.models.iter().find(|(known, _)| known == name) {
            return Seen::Listed(mdp);
        }
        match self.building.robot(name) {
            Ok(mdp) => Seen::Drawn(&self.building, mdp),
            Err(_) => Seen::Unknown,
        }
    }

    /// The names of a question's `n` features about `robot` ("feature i" where unknown).
    pub fn feature_names(&self, robot: &str, n: usize) -> Vec<String> {
        let mdp = match self.robot(robot) {
            Seen::Drawn(_, mdp) | Seen::Listed(mdp) => Some(mdp),
            Seen::Unknown => None,
        };
        render::feature_names(mdp, n)
    }
}

/// Where the behaviours `first` and `second` of `mdp` differ; `None` when they were not sent
/// (a model of more than `MAX_SHOWN_STATES` states) or do not fit it.
pub fn differences(mdp: &Mdp, first: &[u16], second: &[u16]) -> Option<Differences> {
    let all = render::differences(mdp, first, second)?;
    let total = all.len();
    let shown = all.into_iter().take(MAX_DIFFERENCES).collect();
    Some(Differences { shown, total })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gridworld() -> Mdp {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../docs/examples/two-states.toml"
        ))
        .unwrap();
        Mdp::from_toml_str("two-states.toml", &text).unwrap()
    }

    #[test]
    fn a_model_of_ones_own_is_listed_by_its_names_and_comes_before_the_buildings() {
        let building = Building::embedded_default().unwrap();
        let walker = building.robot("walker").unwrap().clone();
        let scene = Scene::new(building, vec![("walker".into(), gridworld())]);
        assert!(matches!(scene.robot("walker"), Seen::Listed(_)));
        assert!(matches!(scene.robot("puller"), Seen::Drawn(..)));
        assert!(matches!(scene.robot("taxi"), Seen::Unknown));
        assert_eq!(scene.feature_names("walker", 1), ["cost"]);
        assert_eq!(
            scene.feature_names("walker", 3),
            ["feature 1", "feature 2", "feature 3"]
        );
        assert_eq!(scene.feature_names("puller", 3), walker.feature_names());
    }

    #[test]
    fn differences_name_the_states_and_both_actions() {
        let mdp = gridworld();
        let found = differences(&mdp, &[0, 1], &[0, 0]).unwrap();
        assert_eq!(found.total, 1);
        assert_eq!(found.shown, [["b".to_string(), "go".into(), "stay".into()]]);
        assert_eq!(differences(&mdp, &[0, 1], &[0, 1]).unwrap().total, 0);
        assert!(differences(&mdp, &[], &[]).is_none(), "nothing sent");
        assert!(
            differences(&mdp, &[0, 7], &[0, 0]).is_none(),
            "not the model's"
        );
    }
}
