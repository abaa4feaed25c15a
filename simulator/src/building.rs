//! Rescue buildings: rooms on floors along a corridor, open exits, one-way-opening doors and
//! robots defined by their skills, compiled into one [`Mdp`] per robot.
//!
//! The file format is documented in `docs/building-format.md`; the paper's building is embedded
//! as [`Building::embedded_default`]. Nothing about that particular layout is hard-wired here.

use crate::error::{Error, from_toml, line_of};
use crate::mdp::{Mdp, MdpBuilder, index_names};
use irle_common::cli::count;
use irle_common::{ObjectiveId, RobotId, Weights};
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// The text of the embedded default building (the paper's, reconstructed).
pub const DEFAULT_BUILDING: &str = include_str!("../buildings/rescue.toml");

/// The name given to the embedded default building in messages.
pub const DEFAULT_BUILDING_SOURCE: &str = "<embedded default building>";

/// The reserved name of the absorbing exit state.
pub const EXIT: &str = "EXIT";

/// The three actions of a building robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Move {
    /// To the next room in corridor order.
    Forward,
    /// To the previous room in corridor order.
    Backward,
    /// Through the room's door.
    RoomCross,
}

impl Move {
    /// The action's name in files and output.
    pub fn name(self) -> &'static str {
        match self {
            Move::Forward => "forward",
            Move::Backward => "backward",
            Move::RoomCross => "room-cross",
        }
    }
}

/// A skill a robot may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Skill {
    /// Go up stairs.
    Climb,
    /// Go down stairs.
    Descend,
    /// Open a door from its push side.
    Push,
    /// Open a door from its pull side.
    Pull,
}

/// What happens on a step; features are paid when their event occurs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Event {
    /// Every step from a room, failed ones included.
    Step,
    /// A successful room-cross.
    Door,
    /// A successful move between floors, up or down.
    Stair,
    /// A successful move to a higher floor.
    Climb,
    /// A successful move to a lower floor.
    Descend,
    /// Entering EXIT.
    Exit,
}

/// A validated building: its robots compiled to MDPs, and its objectives.
#[derive(Debug, Clone)]
pub struct Building {
    name: String,
    robots: Vec<(RobotId, Mdp)>,
    objectives: Vec<(ObjectiveId, Weights)>,
    rooms: Vec<RoomInfo>,
}

/// What a renderer or report needs to know about a room.
#[derive(Debug, Clone)]
pub struct RoomInfo {
    /// The room's name.
    pub name: String,
    /// The room's floor.
    pub floor: i64,
    /// Where the room's door leads (a room or EXIT), if it has one.
    pub door_to: Option<String>,
    /// The corridor moves that leave the room straight into EXIT (open exits).
    pub open_exits: Vec<Move>,
}

impl Building {
    /// The paper's rescue building, compiled from the embedded file.
    pub fn embedded_default() -> Result<Self, Error> {
        Self::from_toml_str(DEFAULT_BUILDING_SOURCE, DEFAULT_BUILDING)
    }

    /// The building in file `path`, or the embedded default if `None`.
    pub fn load(path: Option<&Path>) -> Result<Self, Error> {
        match path {
            Some(path) => Self::from_file(path),
            None => Self::embedded_default(),
        }
    }

    /// Loads a building file.
    pub fn from_file(path: &Path) -> Result<Self, Error> {
        let limit = irle_common::files::limits::BUILDING;
        let text = irle_common::files::read_text_limited(path, limit, "a building file").map_err(
            |source| Error::Io {
                path: path.to_path_buf(),
                source,
            },
        )?;
        Self::from_toml_str(&path.display().to_string(), &text)
    }

    /// Parses and compiles a building from TOML; `file` names it in error messages.
    pub fn from_toml_str(file: &str, text: &str) -> Result<Self, Error> {
        let raw: RawBuilding = toml::from_str(text).map_err(|e| from_toml(file, text, e))?;
        Compiler { file, text }.compile(raw)
    }

    /// The building's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The rooms in corridor order.
    pub fn rooms(&self) -> &[RoomInfo] {
        &self.rooms
    }

    /// The robots in file order, each with its MDP.
    pub fn robots(&self) -> &[(RobotId, Mdp)] {
        &self.robots
    }

    /// The MDP of one robot.
    pub fn robot(&self, name: &str) -> Result<&Mdp, Error> {
        self.robots
            .iter()
            .find(|(id, _)| id.as_str() == name)
            .map(|(_, mdp)| mdp)
            .ok_or_else(|| Error::UnknownRobot {
                name: name.to_string(),
                known: join(self.robots.iter().map(|(id, _)| id.as_str())),
            })
    }

    /// The objectives in file order.
    pub fn objectives(&self) -> &[(ObjectiveId, Weights)] {
        &self.objectives
    }

    /// The weights of the objective called `name`, if the building has one.
    pub fn objective(&self, name: &str) -> Option<&Weights> {
        let found = self.objectives.iter().find(|(id, _)| id.as_str() == name);
        found.map(|(_, weights)| weights)
    }
}

fn join<'a>(names: impl Iterator<Item = &'a str>) -> String {
    names.collect::<Vec<_>>().join(", ")
}

type Spanned<T> = toml::Spanned<T>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBuilding {
    name: String,
    gamma: Spanned<f64>,
    action_order: Spanned<Vec<Move>>,
    initial: Spanned<RawInitial>,
    features: Vec<Spanned<RawFeature>>,
    rooms: Vec<Spanned<RawRoom>>,
    #[serde(default)]
    exits: Vec<Spanned<RawExit>>,
    #[serde(default)]
    doors: Vec<Spanned<RawDoor>>,
    robots: Vec<Spanned<RawRobot>>,
    #[serde(default)]
    objectives: BTreeMap<String, Spanned<Vec<f64>>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawInitial {
    Named(String),
    Table(BTreeMap<String, f64>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFeature {
    name: String,
    on: Event,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRoom {
    name: String,
    floor: i64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExit {
    room: String,
    action: Move,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDoor {
    rooms: [String; 2],
    push_from: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobot {
    name: String,
    skills: Vec<Skill>,
}

/// A door seen from one room: where it leads and the skill needed from this side.
#[derive(Clone, Copy)]
struct DoorSide {
    to: usize,
    needs: Skill,
}

/// Where a step from a room goes and which events it raises.
struct Outcome {
    to: usize,
    events: Vec<Event>,
}

struct Compiler<'a> {
    file: &'a str,
    text: &'a str,
}

impl Compiler<'_> {
    fn at<T>(&self, spanned: &Spanned<T>, message: String) -> Error {
        Error::Invalid {
            file: self.file.to_string(),
            line: Some(line_of(self.text, spanned.span().start)),
            message,
        }
    }

    fn nowhere(&self, message: String) -> Error {
        Error::Invalid {
            file: self.file.to_string(),
            line: None,
            message,
        }
    }

    fn compile(&self, raw: RawBuilding) -> Result<Building, Error> {
        self.check_header(&raw)?;
        let (state_names, index) = self.states(&raw)?;
        let exit = state_names.len() - 1;
        let open_exit = self.open_exits(&raw, &index, exit)?;
        let doors = self.doors(&raw, &index, &state_names)?;
        let feature_names: Vec<String> = raw
            .features
            .iter()
            .map(|f| f.get_ref().name.clone())
            .collect();
        index_names("feature", &feature_names, |m| self.nowhere(m))?;
        let objectives = self.objectives(&raw, feature_names.len())?;
        let floors: Vec<i64> = raw.rooms.iter().map(|r| r.get_ref().floor).collect();
        let layout = Layout {
            floors: &floors,
            exit,
            open_exit: &open_exit,
            doors: &doors,
        };
        let initial = self.initial(&raw.initial, &index, state_names.len())?;
        let mut robots: Vec<(RobotId, Mdp)> = Vec::new();
        for spanned in &raw.robots {
            let r = spanned.get_ref();
            let id = RobotId::new(r.name.clone()).map_err(|e| self.at(spanned, e.to_string()))?;
            if robots.iter().any(|(other, _)| *other == id) {
                return Err(self.at(spanned, format!("robot {:?} is defined twice", r.name)));
            }
            let mdp = self.robot_mdp(&raw, &layout, &state_names, &feature_names, r, &initial)?;
            if !layout.exit_reachable(&mdp) {
                return Err(self.at(
                    spanned,
                    format!("robot {:?} cannot reach {EXIT} from any room", r.name),
                ));
            }
            robots.push((id, mdp));
        }
        if robots.is_empty() {
            return Err(self.nowhere("a building needs at least one robot".into()));
        }
        Ok(Building {
            rooms: room_infos(&raw),
            name: raw.name,
            robots,
            objectives,
        })
    }

    /// Gamma in (0, 1), the three moves each once, at least one feature and one room.
    fn check_header(&self, raw: &RawBuilding) -> Result<(), Error> {
        let gamma = *raw.gamma.get_ref();
        if !(gamma > 0.0 && gamma < 1.0) {
            return Err(self.at(&raw.gamma, format!("gamma {gamma} is outside (0, 1)")));
        }
        let mut sorted: Vec<&str> = raw
            .action_order
            .get_ref()
            .iter()
            .map(|m| m.name())
            .collect();
        sorted.sort_unstable();
        if sorted != ["backward", "forward", "room-cross"] {
            return Err(self.at(
                &raw.action_order,
                "action_order must list backward, room-cross and forward, each once".into(),
            ));
        }
        if raw.features.is_empty() {
            return Err(self.nowhere("a building needs at least one feature".into()));
        }
        if raw.rooms.is_empty() {
            return Err(self.nowhere("a building needs at least one room".into()));
        }
        Ok(())
    }

    /// The states (the rooms in corridor order, then EXIT) and their index by name.
    fn states(&self, raw: &RawBuilding) -> Result<(Vec<String>, HashMap<String, usize>), Error> {
        let mut state_names: Vec<String> = Vec::with_capacity(raw.rooms.len() + 1);
        for room in &raw.rooms {
            if room.get_ref().name == EXIT {
                return Err(self.at(room, format!("{EXIT} is reserved for the exit state")));
            }
            state_names.push(room.get_ref().name.clone());
        }
        state_names.push(EXIT.to_string());
        let index = index_names("room", &state_names, |m| self.nowhere(m))?;
        Ok((state_names, index))
    }

    /// The state of room `name`, or the error `at` makes of its absence.
    fn room(
        index: &HashMap<String, usize>,
        name: &str,
        at: &dyn Fn(String) -> Error,
    ) -> Result<usize, Error> {
        index
            .get(name)
            .copied()
            .ok_or_else(|| at(format!("unknown room {name:?}")))
    }

    /// The open exits: (room, forward or backward) moves that lead straight to EXIT.
    fn open_exits(
        &self,
        raw: &RawBuilding,
        index: &HashMap<String, usize>,
        exit: usize,
    ) -> Result<HashMap<(usize, Move), ()>, Error> {
        let mut open_exit: HashMap<(usize, Move), ()> = HashMap::new();
        for spanned in &raw.exits {
            let e = spanned.get_ref();
            let room = Self::room(index, &e.room, &|m| self.at(spanned, m))?;
            if room == exit {
                return Err(self.at(
                    spanned,
                    format!("an exit must start from a room, not {EXIT}"),
                ));
            }
            if e.action == Move::RoomCross {
                return Err(self.at(
                    spanned,
                    "an open exit is taken by forward or backward; use a door for room-cross"
                        .into(),
                ));
            }
            open_exit.insert((room, e.action), ());
        }
        Ok(open_exit)
    }

    /// Each state's door, if it has one: where it leads and the skill it needs from this side.
    fn doors(
        &self,
        raw: &RawBuilding,
        index: &HashMap<String, usize>,
        state_names: &[String],
    ) -> Result<Vec<Option<DoorSide>>, Error> {
        let exit = state_names.len() - 1;
        let mut doors: Vec<Option<DoorSide>> = vec![None; state_names.len()];
        for spanned in &raw.doors {
            let d = spanned.get_ref();
            let at = |m: String| self.at(spanned, format!("door: {m}"));
            let (a, b) = (
                Self::room(index, &d.rooms[0], &at)?,
                Self::room(index, &d.rooms[1], &at)?,
            );
            if a == b {
                return Err(self.at(
                    spanned,
                    format!("door leads from {:?} to itself", d.rooms[0]),
                ));
            }
            let push = Self::room(index, &d.push_from, &|m| {
                self.at(spanned, format!("door push_from: {m}"))
            })?;
            if push != a && push != b {
                return Err(self.at(
                    spanned,
                    format!(
                        "door push_from {:?} is not one of its rooms {:?}",
                        d.push_from, d.rooms
                    ),
                ));
            }
            for (from, to) in [(a, b), (b, a)]
                .into_iter()
                .filter(|(from, _)| *from != exit)
            {
                if doors[from].is_some() {
                    return Err(self.at(
                        spanned,
                        format!(
                            "room {:?} has a second door; a room has at most one",
                            state_names[from]
                        ),
                    ));
                }
                let needs = if from == push {
                    Skill::Push
                } else {
                    Skill::Pull
                };
                doors[from] = Some(DoorSide { to, needs });
            }
        }
        Ok(doors)
    }

    /// The named objectives, each with one finite weight per feature.
    fn objectives(
        &self,
        raw: &RawBuilding,
        n_features: usize,
    ) -> Result<Vec<(ObjectiveId, Weights)>, Error> {
        let mut objectives = Vec::new();
        for (name, weights) in &raw.objectives {
            let id = ObjectiveId::new(name.clone()).map_err(|e| self.at(weights, e.to_string()))?;
            if weights.get_ref().len() != n_features {
                return Err(self.at(
                    weights,
                    format!(
                        "objective {name:?} has {} for {}",
                        count(weights.get_ref().len(), "weight"),
                        count(n_features, "feature"),
                    ),
                ));
            }
            let w = Weights::new(weights.get_ref().clone())
                .map_err(|e| self.at(weights, format!("objective {name:?}: {e}")))?;
            objectives.push((id, w));
        }
        Ok(objectives)
    }

    /// Robot `robot`'s MDP: every move from every room, by its skills, with the features its
    /// events raise; EXIT absorbs.
    fn robot_mdp(
        &self,
        raw: &RawBuilding,
        layout: &Layout,
        state_names: &[String],
        feature_names: &[String],
        robot: &RawRobot,
        initial: &[f64],
    ) -> Result<Mdp, Error> {
        let order = raw.action_order.get_ref();
        let events: Vec<Event> = raw.features.iter().map(|f| f.get_ref().on).collect();
        let mut builder = MdpBuilder::new(
            self.file,
            *raw.gamma.get_ref(),
            state_names.to_vec(),
            order.iter().map(|m| m.name().to_string()).collect(),
            feature_names.to_vec(),
        );
        for state in 0..state_names.len() {
            for &action in order {
                let (successors, phi) = if state == layout.exit {
                    (vec![(layout.exit, 1.0)], vec![0.0; feature_names.len()])
                } else {
                    let outcome = layout.step(state, action, &robot.skills);
                    let phi = events
                        .iter()
                        .map(|e| if outcome.events.contains(e) { 1.0 } else { 0.0 })
                        .collect();
                    (vec![(outcome.to, 1.0)], phi)
                };
                builder.push_row(&successors, &phi);
            }
        }
        builder.build(initial.to_vec())
    }

    fn initial(
        &self,
        raw: &Spanned<RawInitial>,
        index: &HashMap<String, usize>,
        n: usize,
    ) -> Result<Vec<f64>, Error> {
        match raw.get_ref() {
            RawInitial::Named(name) if name == "uniform" => Ok(vec![1.0 / n as f64; n]),
            RawInitial::Named(name) if name == "uniform-rooms" => {
                let mut p = vec![1.0 / (n - 1) as f64; n];
                p[n - 1] = 0.0;
                Ok(p)
            }
            RawInitial::Named(name) => Err(self.at(raw, format!(
                "initial {name:?} is not \"uniform\", \"uniform-rooms\" or a table of probabilities"
            ))),
            RawInitial::Table(table) => {
                let mut p = vec![0.0; n];
                for (name, probability) in table {
                    let state = index.get(name).ok_or_else(|| self.at(raw, format!("initial names unknown room {name:?}")))?;
                    p[*state] = *probability;
                }
                Ok(p)
            }
        }
    }
}

/// What a person is shown of each room: its floor, door and open exits.
fn room_infos(raw: &RawBuilding) -> Vec<RoomInfo> {
    raw.rooms
        .iter()
        .map(|r| {
            let name = r.get_ref().name.clone();
            let door_to = raw.doors.iter().find_map(|d| {
                let [a, b] = &d.get_ref().rooms;
                (*a == name)
                    .then(|| b.clone())
                    .or_else(|| (*b == name).then(|| a.clone()))
            });
            let open_exits = raw
                .exits
                .iter()
                .filter(|e| e.get_ref().room == name)
                .map(|e| e.get_ref().action)
                .collect();
            RoomInfo {
                name,
                floor: r.get_ref().floor,
                door_to,
                open_exits,
            }
        })
        .collect()
}

/// The parts of a building that decide where a move goes.
struct Layout<'a> {
    floors: &'a [i64],
    exit: usize,
    open_exit: &'a HashMap<(usize, Move), ()>,
    doors: &'a [Option<DoorSide>],
}

impl Layout<'_> {
    fn step(&self, room: usize, action: Move, skills: &[Skill]) -> Outcome {
        let stay = Outcome {
            to: room,
            events: vec![Event::Step],
        };
        if self.open_exit.contains_key(&(room, action)) {
            return Outcome {
                to: self.exit,
                events: vec![Event::Step, Event::Exit],
            };
        }
        let n_rooms = self.floors.len();
        match action {
            Move::Forward | Move::Backward => {
                let target = match action {
                    Move::Forward if room + 1 < n_rooms => room + 1,
                    Move::Backward if room > 0 => room - 1,
                    _ => return stay,
                };
                let (from_floor, to_floor) = (self.floors[room], self.floors[target]);
                if from_floor == to_floor {
                    return Outcome {
                        to: target,
                        events: vec![Event::Step],
                    };
                }
                let (skill, event) = if to_floor > from_floor {
                    (Skill::Climb, Event::Climb)
                } else {
                    (Skill::Descend, Event::Descend)
                };
                if !skills.contains(&skill) {
                    return stay;
                }
                Outcome {
                    to: target,
                    events: vec![Event::Step, Event::Stair, event],
                }
            }
            Move::RoomCross => match self.doors[room] {
                Some(door) if skills.contains(&door.needs) => {
                    let mut events = vec![Event::Step, Event::Door];
                    if door.to == self.exit {
                        events.push(Event::Exit);
                    }
                    Outcome {
                        to: door.to,
                        events,
                    }
                }
                _ => stay,
            },
        }
    }

    /// Whether some room can reach EXIT under some sequence of actions.
    fn exit_reachable(&self, mdp: &Mdp) -> bool {
        (0..self.exit).any(|room| {
            (0..mdp.n_actions()).any(|a| mdp.successors(room, a).0.contains(&(self.exit as u32)))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_error(edit: (&str, &str), expected_line: Option<usize>, expected_words: &str) {
        assert!(
            DEFAULT_BUILDING.contains(edit.0),
            "test edit {:?} does not apply",
            edit.0
        );
        let text = DEFAULT_BUILDING.replacen(edit.0, edit.1, 1);
        let error = Building::from_toml_str("mine.toml", &text).unwrap_err();
        let shown = error.to_string();
        assert!(shown.starts_with("mine.toml"), "{shown}");
        assert!(shown.contains(expected_words), "{shown}");
        if let (Error::Invalid { line, .. }, Some(expected)) = (&error, expected_line) {
            assert_eq!(*line, Some(expected), "{shown}");
        }
    }

    fn line_containing(needle: &str) -> usize {
        DEFAULT_BUILDING
            .lines()
            .position(|l| l.contains(needle))
            .unwrap()
            + 1
    }

    #[test]
    fn the_default_building_has_fifteen_states_and_three_robots() {
        let building = Building::embedded_default().unwrap();
        assert_eq!(building.robots().len(), 3);
        let walker = building.robot("walker").unwrap();
        assert_eq!(walker.n_states(), 15);
        assert_eq!(walker.action_names(), ["backward", "room-cross", "forward"]);
        // The walker cannot climb from room 3 to 4: it stays and pays Walk only.
        let forward = 2;
        assert_eq!(walker.successors(2, forward).0, &[2]);
        assert_eq!(walker.features(2, forward), &[1.0, 0.0, 0.0]);
        // The crawler climbs and pays Walk and Stair.
        let crawler = building.robot("crawler").unwrap();
        assert_eq!(crawler.successors(2, forward).0, &[3]);
        assert_eq!(crawler.features(2, forward), &[1.0, 0.0, 1.0]);
        // The puller pulls the door of room 3 open to the exit; the crawler cannot.
        let cross = 1;
        assert_eq!(
            building.robot("puller").unwrap().successors(2, cross).0,
            &[14]
        );
        assert_eq!(crawler.successors(2, cross).0, &[2]);
        assert!(matches!(
            building.robot("flyer"),
            Err(Error::UnknownRobot { .. })
        ));
    }

    #[test]
    fn file_errors_name_the_file_the_line_and_the_problem() {
        let door = "{ rooms = [\"5\", \"10\"], push_from = \"5\" }";
        check_error(
            (door, "{ rooms = [\"5\", \"99\"], push_from = \"5\" }"),
            Some(line_containing(door)),
            "unknown room \"99\"",
        );
        check_error(
            (door, "{ rooms = [\"5\", \"10\"], push_from = \"7\" }"),
            Some(line_containing(door)),
            "push_from \"7\" is not one of its rooms",
        );
        check_error(
            (door, "{ rooms = [\"2\", \"10\"], push_from = \"2\" }"),
            Some(line_containing(door)),
            "second door",
        );
        check_error(
            ("gamma = 0.99", "gamma = 1.0"),
            Some(line_containing("gamma = 0.99")),
            "gamma 1 is outside (0, 1)",
        );
        check_error(
            ("w1 = [-0.10, -0.15, -0.75]", "w1 = [-0.10, -0.15]"),
            Some(line_containing("w1 = [")),
            "2 weights for 3 features",
        );
        check_error(
            ("skills = [\"descend\"]", "skills = [\"fly\"]"),
            Some(line_containing("skills = [\"descend\"]")),
            "unknown variant `fly`",
        );
        check_error(
            (
                "initial = \"uniform\"",
                "initial = { \"1\" = 0.5, EXIT = 0.4 }",
            ),
            None,
            "summing to 0.9",
        );
        check_error(
            ("initial = \"uniform\"", "initial = \"everywhere\""),
            Some(line_containing("initial = \"uniform\"")),
            "\"everywhere\" is not",
        );
        check_error(
            (
                "{ room = \"1\", action = \"backward\" },\n    { room = \"14\", action = \"forward\" },",
                "",
            ),
            None,
            "cannot reach EXIT",
        );
        check_error(
            (
                "action_order = [\"backward\", \"room-cross\", \"forward\"]",
                "action_order = [\"backward\", \"forward\"]",
            ),
            Some(line_containing("action_order =")),
            "each once",
        );
    }

    #[test]
    fn a_missing_file_is_reported_with_its_path() {
        let error = Building::from_file(Path::new("/nonexistent/building.toml")).unwrap_err();
        assert!(
            error
                .to_string()
                .starts_with("cannot read /nonexistent/building.toml"),
            "{error}"
        );
    }
}
