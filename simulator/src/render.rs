//! Behaviours a person can look at: a building robot's policy drawn on the building (floors,
//! rooms, doors, stairs, the action in each room) and its most likely path from a start room,
//! as text for a terminal and as SVG for a page; and two feature-expectation vectors side by
//! side, named by feature.

use crate::building::{Building, EXIT};
use crate::mdp::Mdp;
use std::fmt::Write;

/// A policy of one building robot, ready to show.
pub struct Behaviour<'a> {
    building: &'a Building,
    mdp: &'a Mdp,
    actions: &'a [u16],
}

/// Steps after which a path is cut off (a policy that wanders).
const MAX_PATH: usize = 64;

impl<'a> Behaviour<'a> {
    /// The behaviour of `actions` (an action index per state of `mdp`), if they fit the MDP.
    pub fn new(building: &'a Building, mdp: &'a Mdp, actions: &'a [u16]) -> Option<Self> {
        let fits = actions.len() == mdp.n_states()
            && actions.iter().all(|a| (*a as usize) < mdp.n_actions());
        fits.then_some(Self {
            building,
            mdp,
            actions,
        })
    }

    /// The short sign of the action taken in `state`: `<` backward, `>` forward, `D` door.
    fn sign(&self, state: usize) -> &'static str {
        match self.mdp.action_names()[self.actions[state] as usize].as_str() {
            "forward" => ">",
            "backward" => "<",
            "room-cross" => "D",
            _ => "?",
        }
    }

    fn state_of(&self, room: &str) -> Option<usize> {
        self.mdp.state_names().iter().position(|n| n == room)
    }

    /// The most likely path from `start`: states visited until EXIT, a repeat, or a cut-off.
    pub fn path(&self, start: usize) -> Vec<usize> {
        let mut path = vec![start];
        let mut state = start;
        while self.mdp.state_names()[state] != EXIT && path.len() <= MAX_PATH {
            let (next, probabilities) = self.mdp.successors(state, self.actions[state] as usize);
            let Some(best) = (0..next.len()).max_by(|a, b| {
                probabilities[*a]
                    .total_cmp(&probabilities[*b])
                    .then(b.cmp(a))
            }) else {
                break;
            };
            state = next[best] as usize;
            let repeats = path.contains(&state);
            path.push(state);
            if repeats {
                break;
            }
        }
        path
    }

    /// The path from `start` in words, e.g. `7 > 8 > 9 D 6 ... EXIT (5 steps)`.
    pub fn path_text(&self, start: usize) -> String {
        let path = self.path(start);
        let names = self.mdp.state_names();
        let mut text = names[path[0]].clone();
        for pair in path.windows(2) {
            let _ = write!(text, " {} {}", self.sign(pair[0]), names[pair[1]]);
        }
        let steps = path.len() - 1;
        let last = *path.last().unwrap_or(&start);
        if names[last] == EXIT {
            let plural = if steps == 1 { "" } else { "s" };
            let _ = write!(text, "  ({steps} step{plural})");
        } else {
            text.push_str("  (never reaches EXIT: loops)");
        }
        text
    }

    /// The building as text, top floor first: each room with its action, `*` on the path
    /// from `start`; then the doors, stairs and path.
    pub fn text(&self, start: usize) -> String {
        let path = self.path(start);
        let mut floors: Vec<i64> = self.building.rooms().iter().map(|r| r.floor).collect();
        floors.sort_unstable();
        floors.dedup();
        let mut out = String::new();
        for floor in floors.iter().rev() {
            let _ = write!(out, "  floor {floor:>2} |");
            for room in self.building.rooms().iter().filter(|r| r.floor == *floor) {
                let Some(state) = self.state_of(&room.name) else {
                    continue;
                };
                let mark = if path.contains(&state) { "*" } else { " " };
                let _ = write!(out, "{mark}{:>3} {:<1} |", room.name, self.sign(state));
            }
            out.push('\n');
        }
        let doors: Vec<String> = self
            .building
            .rooms()
            .iter()
            .filter_map(|r| {
                let to = r.door_to.as_ref()?;
                (to == EXIT || r.name < *to).then(|| format!("{}-{to}", r.name))
            })
            .collect();
        let stairs: Vec<String> = self
            .building
            .rooms()
            .windows(2)
            .filter(|w| w[0].floor != w[1].floor)
            .map(|w| format!("{}-{}", w[0].name, w[1].name))
            .collect();
        let _ = writeln!(
            out,
            "  doors {}   stairs {}   (< backward, > forward, D through the door)",
            doors.join(" "),
            stairs.join(" ")
        );
        let _ = writeln!(out, "  path  {}", self.path_text(start));
        out
    }

    /// The building as an SVG drawing: floors as bands, rooms as boxes with their action,
    /// doors dashed, the path from `start` as a line with a dot that moves along it.
    pub fn svg(&self, start: usize, title: &str) -> String {
        let canvas = self.canvas();
        let mut svg = String::new();
        let _ = writeln!(
            svg,
            r#"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {w:.0} {h:.0}" width="{w:.0}" height="{h:.0}" font-family="sans-serif" font-size="12">"#,
            w = canvas.width,
            h = canvas.height
        );
        let _ = writeln!(svg, "<title>{}</title>", escape(title));
        let _ = writeln!(svg, r#"<rect width="100%" height="100%" fill="white"/>"#);
        self.draw_floors(&canvas, &mut svg);
        self.draw_ways_out(&canvas, &mut svg);
        self.draw_doors_and_stairs(&canvas, &mut svg);
        let path = self.path(start);
        self.draw_rooms(&canvas, &path, &mut svg);
        self.draw_path(&canvas, &path, &mut svg);
        let _ = writeln!(
            svg,
            r##"<text x="{}" y="{:.1}" fill="#333">{}</text>"##,
            MARGIN,
            canvas.height - 8.0,
            escape(&format!("path: {}", self.path_text(start)))
        );
        svg.push_str("</svg>\n");
        svg
    }

    /// Where everything goes: floors top first, rooms left to right in corridor order.
    fn canvas(&self) -> Canvas {
        let rooms = self.building.rooms();
        let mut floors: Vec<i64> = rooms.iter().map(|r| r.floor).collect();
        floors.sort_unstable();
        floors.dedup();
        let per_floor = floors
            .iter()
            .map(|f| rooms.iter().filter(|r| r.floor == *f).count())
            .max()
            .unwrap_or(1);
        let width = MARGIN * 2.0 + 54.0 + per_floor as f64 * (BOX_W + GAP) + 20.0;
        let height = MARGIN * 2.0 + floors.len() as f64 * (BOX_H + 2.0 * GAP) + 20.0;
        let mut centre = vec![None; self.mdp.n_states()];
        for (row, floor) in floors.iter().rev().enumerate() {
            let y = MARGIN + 20.0 + row as f64 * (BOX_H + 2.0 * GAP) + BOX_H / 2.0;
            for (column, room) in rooms.iter().filter(|r| r.floor == *floor).enumerate() {
                if let Some(state) = self.state_of(&room.name) {
                    let x = MARGIN + 54.0 + column as f64 * (BOX_W + GAP) + BOX_W / 2.0;
                    centre[state] = Some((x, y));
                }
            }
        }
        Canvas {
            floors,
            centre,
            width,
            height,
        }
    }

    /// A grey band per floor, labelled.
    fn draw_floors(&self, canvas: &Canvas, svg: &mut String) {
        for (row, floor) in canvas.floors.iter().rev().enumerate() {
            let y = MARGIN + 20.0 + row as f64 * (BOX_H + 2.0 * GAP);
            let _ = writeln!(
                svg,
                r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="#f2f2f2"/><text x="{:.1}" y="{:.1}" fill="#555">floor {floor}</text>"##,
                MARGIN,
                y - GAP / 2.0,
                canvas.width - 2.0 * MARGIN,
                BOX_H + GAP,
                MARGIN + 2.0,
                y + BOX_H / 2.0 + 4.0
            );
        }
    }

    /// Green tabs: above a room for a door to EXIT, at its side for an open exit.
    fn draw_ways_out(&self, canvas: &Canvas, svg: &mut String) {
        for room in self.building.rooms() {
            let Some((x, y)) = self.state_of(&room.name).and_then(|s| canvas.centre[s]) else {
                continue;
            };
            if room.door_to.as_deref() == Some(EXIT) {
                let _ = writeln!(
                    svg,
                    r##"<rect x="{:.1}" y="{:.1}" width="22" height="8" fill="#66bb6a"><title>door to EXIT</title></rect>"##,
                    x - 11.0,
                    y - BOX_H / 2.0 - 9.0
                );
            }
            for side in &room.open_exits {
                let dx = if *side == crate::building::Move::Forward {
                    BOX_W / 2.0 + 1.0
                } else {
                    -BOX_W / 2.0 - 9.0
                };
                let _ = writeln!(
                    svg,
                    r##"<rect x="{:.1}" y="{:.1}" width="8" height="22" fill="#66bb6a"><title>open exit</title></rect>"##,
                    x + dx,
                    y - 11.0
                );
            }
        }
    }

    /// Doors as dashed lines between their rooms, stairs between consecutive rooms on
    /// different floors.
    fn draw_doors_and_stairs(&self, canvas: &Canvas, svg: &mut String) {
        let rooms = self.building.rooms();
        let at = |name: &str| self.state_of(name).and_then(|s| canvas.centre[s]);
        for room in rooms {
            let to = room.door_to.as_deref().and_then(at);
            let (Some(from), Some(to)) = (at(&room.name), to) else {
                continue;
            };
            let _ = writeln!(
                svg,
                r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#a0522d" stroke-dasharray="4 3"/>"##,
                from.0, from.1, to.0, to.1
            );
        }
        for pair in rooms.windows(2).filter(|w| w[0].floor != w[1].floor) {
            if let (Some(a), Some(b)) = (at(&pair[0].name), at(&pair[1].name)) {
                let _ = writeln!(
                    svg,
                    r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#4682b4" stroke-width="3" opacity="0.5"/>"##,
                    a.0, a.1, b.0, b.1
                );
            }
        }
    }

    /// Each room as a box with its name and the policy's action, yellow on the path.
    fn draw_rooms(&self, canvas: &Canvas, path: &[usize], svg: &mut String) {
        for room in self.building.rooms() {
            let Some(state) = self.state_of(&room.name) else {
                continue;
            };
            let Some((x, y)) = canvas.centre[state] else {
                continue;
            };
            let fill = if path.contains(&state) {
                "#fff3b0"
            } else {
                "#ffffff"
            };
            let _ = writeln!(
                svg,
                r##"<rect class="room" data-room="{}" x="{:.1}" y="{:.1}" width="{BOX_W}" height="{BOX_H}" rx="4" fill="{fill}" stroke="#333"/><text x="{:.1}" y="{:.1}">{}</text><text x="{:.1}" y="{:.1}" font-size="16" font-weight="bold">{}</text>"##,
                escape(&room.name),
                x - BOX_W / 2.0,
                y - BOX_H / 2.0,
                x - BOX_W / 2.0 + 4.0,
                y - BOX_H / 2.0 + 13.0,
                escape(&room.name),
                x + 2.0,
                y + 12.0,
                escape(self.sign(state))
            );
        }
    }

    /// The path as a red line through the rooms to the way out, with a dot moving along it.
    fn draw_path(&self, canvas: &Canvas, path: &[usize], svg: &mut String) {
        let exit = self.state_of(EXIT);
        // Where a room's way out is drawn: a tab above it for a door to EXIT, at its side for
        // an open exit.
        let exit_point = |state: usize| -> Option<(f64, f64)> {
            let (x, y) = canvas.centre[state]?;
            Some(
                match self.mdp.action_names()[self.actions[state] as usize].as_str() {
                    "forward" => (x + BOX_W / 2.0 + 9.0, y),
                    "backward" => (x - BOX_W / 2.0 - 9.0, y),
                    _ => (x, y - BOX_H / 2.0 - 7.0),
                },
            )
        };
        let points: Vec<String> = path
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                if Some(*s) == exit {
                    exit_point(*path.get(i.wrapping_sub(1))?)
                } else {
                    canvas.centre[*s]
                }
            })
            .map(|(x, y)| format!("{x:.1} {y:.1}"))
            .collect();
        if points.len() > 1 {
            let d = format!("M {}", points.join(" L "));
            let _ = writeln!(
                svg,
                r##"<path class="path" d="{d}" fill="none" stroke="#c62828" stroke-width="2.5" opacity="0.8"/><circle r="6" fill="#c62828"><animateMotion dur="{}s" repeatCount="indefinite" path="{d}"/></circle>"##,
                points.len().max(2)
            );
        }
    }
}

/// Sizes of the SVG drawing, in pixels.
const BOX_W: f64 = 56.0;
const BOX_H: f64 = 40.0;
const GAP: f64 = 12.0;
const MARGIN: f64 = 30.0;

/// The drawing's floors (bottom first), each state's room centre, and its size.
struct Canvas {
    floors: Vec<i64>,
    centre: Vec<Option<(f64, f64)>>,
    width: f64,
    height: f64,
}

/// The first room (in corridor order) where two policies act differently: the start that
/// shows their difference best; the first room if they agree everywhere.
pub fn telling_start(building: &Building, mdp: &Mdp, first: &[u16], second: &[u16]) -> usize {
    building
        .rooms()
        .iter()
        .filter_map(|r| mdp.state_names().iter().position(|n| *n == r.name))
        .find(|s| first.get(*s) != second.get(*s))
        .or_else(|| {
            building
                .rooms()
                .first()
                .and_then(|r| mdp.state_names().iter().position(|n| *n == r.name))
        })
        .unwrap_or(0)
}

/// The names of a question's `n` features: `mdp`'s when it has exactly `n`, else "feature i".
pub fn feature_names(mdp: Option<&Mdp>, n: usize) -> Vec<String> {
    match mdp {
        Some(mdp) if mdp.n_features() == n => mdp.feature_names().to_vec(),
        _ => (1..=n).map(|i| format!("feature {i}")).collect(),
    }
}

/// Two feature-expectation vectors side by side with their difference, one row per feature.
pub fn feature_table(names: &[String], first: &[f64], second: &[f64]) -> String {
    let mut out = format!(
        "  {:<12} {:>12} {:>12} {:>12}\n",
        "feature", "behaviour 1", "behaviour 2", "1 minus 2"
    );
    for (i, (a, b)) in first.iter().zip(second).enumerate() {
        let name = names
            .get(i)
            .map_or_else(|| format!("feature {}", i + 1), Clone::clone);
        let _ = writeln!(out, "  {name:<12} {a:>12.4} {b:>12.4} {:>+12.4}", a - b);
    }
    out
}

/// The states where the policies `first` and `second` of `mdp` (an action index per state)
/// take different actions, in order: each state's name and both actions' names; `None` when
/// the actions do not fit the model.
pub fn differences(mdp: &Mdp, first: &[u16], second: &[u16]) -> Option<Vec<[String; 3]>> {
    let fits = |actions: &[u16]| {
        actions.len() == mdp.n_states() && actions.iter().all(|a| usize::from(*a) < mdp.n_actions())
    };
    if !fits(first) || !fits(second) {
        return None;
    }
    let action = |a: u16| mdp.action_names()[usize::from(a)].clone();
    let differing = (0..mdp.n_states()).filter(|s| first[*s] != second[*s]);
    Some(
        differing
            .map(|s| {
                [
                    mdp.state_names()[s].clone(),
                    action(first[s]),
                    action(second[s]),
                ]
            })
            .collect(),
    )
}

/// Text made safe for SVG and HTML.
pub fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ExactSolver;
    use irle_common::Weights;

    fn policy(building: &Building, robot: &str, w: [f64; 3]) -> Vec<u16> {
        let mdp = building.robot(robot).unwrap();
        let solution = ExactSolver::new(mdp)
            .solve(&Weights::new(w.to_vec()).unwrap())
            .unwrap();
        solution.policy.0.iter().map(|a| *a as u16).collect()
    }

    #[test]
    fn an_optimal_walker_leaves_the_building_and_the_drawings_say_so() {
        let building = Building::embedded_default().unwrap();
        let mdp = building.robot("walker").unwrap();
        let actions = policy(&building, "walker", [-0.1, -0.15, -0.75]);
        let behaviour = Behaviour::new(&building, mdp, &actions).unwrap();
        let start = mdp.state_names().iter().position(|n| n == "7").unwrap();
        let path = behaviour.path(start);
        assert_eq!(mdp.state_names()[*path.last().unwrap()], EXIT, "{path:?}");
        let text = behaviour.text(start);
        assert!(
            text.contains("floor  2") && text.contains("floor  0"),
            "{text}"
        );
        assert!(text.contains("path  7 "), "{text}");
        assert!(text.contains(" step"), "{text}");
        let svg = behaviour.svg(start, "walker <w1>");
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(
            svg.matches(r#"class="room""#).count(),
            building.rooms().len()
        );
        assert!(svg.contains("animateMotion") && svg.contains("walker &lt;w1&gt;"));
    }

    #[test]
    fn policies_that_do_not_fit_are_refused_and_differences_pick_the_start() {
        let building = Building::embedded_default().unwrap();
        let mdp = building.robot("puller").unwrap();
        assert!(Behaviour::new(&building, mdp, &[0, 1]).is_none());
        assert!(Behaviour::new(&building, mdp, &vec![9; mdp.n_states()]).is_none());
        let a = vec![0u16; mdp.n_states()];
        let mut b = a.clone();
        let fifth = mdp.state_names().iter().position(|n| n == "5").unwrap();
        b[fifth] = 1;
        assert_eq!(telling_start(&building, mdp, &a, &b), fifth);
        let table = feature_table(&["walk".into()], &[2.0], &[0.5]);
        assert!(
            table.contains("walk") && table.contains("+1.5000"),
            "{table}"
        );
    }
}
