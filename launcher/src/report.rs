//! The HTML report of a run (`--report DIR`): `DIR/index.html` beside the run's SVG pictures,
//! one self-contained file set (no scripts, no network) that a browser opens from disk.

use crate::experiment::Tables;
use crate::launcher::ProcessInfo;
use crate::{Error, paper};
use irle_common::telemetry::StageLatency;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// One learner's line in the report's learner table.
#[derive(Debug, Clone)]
pub struct LearnerRow {
    /// The learner's name; its pictures are `<name>-regret.svg` and `<name>-simplex.svg`.
    pub name: String,
    /// The robot it learns on.
    pub robot: String,
    /// The evaluator it asks.
    pub evaluator: String,
    /// Distinct questions asked.
    pub questions: usize,
    /// The learned weights.
    pub weights: Vec<f64>,
}

/// What a report shows.
#[derive(Debug, Clone)]
pub struct Report<'a> {
    /// The page's heading, e.g. "irle reproduce".
    pub title: String,
    /// The command line that made the run, one word per element.
    pub command: Vec<String>,
    /// Tables II-IV, for the paper's experiment.
    pub tables: Option<&'a Tables>,
    /// Whether to print the paper's values and the differences beside ours.
    pub paper: bool,
    /// Every learner of the run.
    pub learners: Vec<LearnerRow>,
    /// The processes of the run (none in process).
    pub processes: Option<&'a [ProcessInfo]>,
    /// Latency by stage, from the traces.
    pub stages: &'a [StageLatency],
}

/// Text made safe inside HTML elements and attribute values.
fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&#39;")
}

/// A word of a command line as a POSIX shell would need it quoted.
fn shell_word(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

const STYLE: &str = "body{font-family:sans-serif;margin:2em;max-width:80em;color:#222}\
table{border-collapse:collapse;margin:0.5em 0 1.5em}\
th,td{border:1px solid #ccc;padding:0.25em 0.6em;text-align:right}\
th{background:#f3f3f3}td.name,th.name{text-align:left}\
td.diff{color:#777}code{background:#f3f3f3;padding:0.1em 0.3em}\
figure{display:inline-block;margin:0.5em 1em 1em 0;vertical-align:top}\
figcaption{color:#555;font-size:0.9em}.missing{color:#b00}";

/// Ours at the paper's 3 decimals minus the paper's value, as the paper would print it.
fn difference(ours: f64, published: f64) -> String {
    let gap = (ours * 1e3).round() / 1e3 - published;
    let gap = if gap.abs() < 5e-4 { 0.0 } else { gap };
    format!("{gap:+.3}")
}

/// A cell of ours, with the paper's value and the difference after it when there is one.
fn cells(ours: f64, published: Option<f64>, paper: bool) -> String {
    match (paper, published) {
        (true, Some(p)) => format!(
            "<td>{ours:.3}</td><td>{p:.3}</td><td class='diff'>{}</td>",
            difference(ours, p)
        ),
        (true, None) => format!("<td>{ours:.3}</td><td></td><td></td>"),
        _ => format!("<td>{ours:.3}</td>"),
    }
}

/// The header of a table with one column group per robot.
fn robot_header(out: &mut String, first: &str, tables: &Tables, paper: bool) {
    let span = if paper { 3 } else { 1 };
    let _ = write!(out, "<table><tr><th class='name'>{}</th>", escape(first));
    for robot in &tables.robots {
        let _ = write!(out, "<th colspan='{span}'>{}</th>", escape(robot));
    }
    out.push_str("</tr>");
    if paper {
        out.push_str("<tr><th></th>");
        for _ in &tables.robots {
            out.push_str("<th>ours</th><th>paper</th><th>diff</th>");
        }
        out.push_str("</tr>");
    }
}

/// Table II (Eval of the optimal policies) as HTML.
fn optimal_table(out: &mut String, tables: &Tables, paper: bool) {
    out.push_str("<h2>Table II: Eval of the optimal policy</h2>");
    robot_header(out, "objective", tables, paper);
    for (o, objective) in tables.objectives.iter().enumerate() {
        let _ = write!(out, "<tr><td class='name'>{}</td>", escape(objective));
        for (r, robot) in tables.robots.iter().enumerate() {
            out.push_str(&cells(
                tables.optimal[r][o],
                paper::table2(robot, objective),
                paper,
            ));
        }
        out.push_str("</tr>");
    }
    out.push_str("</table>");
}

/// Table IV (Eval of the transferred policies) as HTML.
fn transfer_table(out: &mut String, tables: &Tables, paper: bool) {
    out.push_str(
        "<h2>Table IV: Eval under the objective of the policy each robot gets from learned weights</h2>",
    );
    robot_header(out, "learned by", tables, paper);
    for (l, learned_by) in tables.robots.iter().enumerate() {
        for (o, objective) in tables.objectives.iter().enumerate() {
            let _ = write!(
                out,
                "<tr><td class='name'>{} {}</td>",
                escape(learned_by),
                escape(objective)
            );
            for (e, on) in tables.robots.iter().enumerate() {
                let published = paper::table4(learned_by, objective, on);
                out.push_str(&cells(tables.transfer[l][o][e], published, paper));
            }
            out.push_str("</tr>");
        }
    }
    out.push_str("</table>");
}

/// Table III (learned weights and questions), with the paper's when asked.
fn weights_table(out: &mut String, report: &Report) {
    let title = if report.tables.is_some() {
        "Table III: learned weights (average of the final vertices) and questions asked"
    } else {
        "Learners: learned weights and questions asked"
    };
    let _ = write!(
        out,
        "<h2>{title}</h2><table><tr><th class='name'>learner</th><th class='name'>robot</th>\
         <th class='name'>evaluator</th><th></th><th>weights</th><th>questions</th></tr>"
    );
    for row in &report.learners {
        let weights: Vec<String> = row.weights.iter().map(|w| format!("{w:.3}")).collect();
        let _ = write!(
            out,
            "<tr><td class='name'>{}</td><td class='name'>{}</td><td class='name'>{}</td><td>ours</td><td>({})</td><td>{}</td></tr>",
            escape(&row.name),
            escape(&row.robot),
            escape(&row.evaluator),
            weights.join(", "),
            row.questions
        );
        let published = report
            .paper
            .then(|| paper::table3(&row.robot, &row.evaluator))
            .flatten();
        if let Some((weights, questions)) = published {
            let gaps: Vec<String> = row
                .weights
                .iter()
                .zip(weights)
                .map(|(a, b)| difference(*a, b))
                .collect();
            let weights: Vec<String> = weights.iter().map(|w| format!("{w:.3}")).collect();
            let _ = write!(
                out,
                "<tr><td colspan='3'></td><td>paper</td><td>({})</td><td>{questions}</td></tr>\
                 <tr><td colspan='3'></td><td>diff</td><td class='diff'>({})</td><td class='diff'>{:+}</td></tr>",
                weights.join(", "),
                gaps.join(", "),
                row.questions as i64 - questions as i64
            );
        }
    }
    out.push_str("</table>");
}

/// A figure for `file` in `dir` if it was drawn, else a line that says it is missing.
fn figure(out: &mut String, dir: &Path, file: &str, caption: &str) {
    if dir.join(file).is_file() {
        let _ = write!(
            out,
            "<figure><img src='{0}' alt='{1}'><figcaption>{1} (<a href='{0}'>{0}</a>)</figcaption></figure>",
            escape(file),
            escape(caption)
        );
    } else {
        let _ = write!(
            out,
            "<p class='missing'>{} was not drawn (the learner did not finish).</p>",
            escape(file)
        );
    }
}

/// Every picture of the run: per learner the regret plot and (k = 3) the simplex.
fn pictures(out: &mut String, dir: &Path, report: &Report) {
    out.push_str("<h2>Pictures</h2>");
    if report.tables.is_some() {
        figure(out, dir, "table4-heat-map.svg", "Table IV as a heat map");
    }
    for row in &report.learners {
        let _ = write!(out, "<h3>{}</h3>", escape(&row.name));
        figure(
            out,
            dir,
            &format!("{}-regret.svg", row.name),
            "regret bound against questions",
        );
        let simplex = format!("{}-simplex.svg", row.name);
        if row.weights.len() == 3 {
            figure(
                out,
                dir,
                &simplex,
                "the consistent weights after each iteration",
            );
        }
    }
}

/// The per-stage latency table.
fn latency(out: &mut String, stages: &[StageLatency]) {
    out.push_str(
        "<h2>Latency by stage (microseconds, from the processes' traces)</h2><table>\
         <tr><th class='name'>stage</th><th>count</th><th>p50</th><th>p90</th><th>p99</th><th>max</th></tr>",
    );
    for s in stages {
        let _ = write!(
            out,
            "<tr><td class='name'>{}</td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td><td>{:.1}</td></tr>",
            escape(&s.stage),
            s.count,
            s.p50_us,
            s.p90_us,
            s.p99_us,
            s.max_us
        );
    }
    out.push_str("</table>");
}

/// The processes table, or a line saying the run was in one process.
fn processes(out: &mut String, processes: Option<&[ProcessInfo]>) {
    out.push_str("<h2>Processes</h2>");
    let Some(processes) = processes else {
        out.push_str(
            "<p>Everything ran inside the launcher's process (<code>--in-process</code>).</p>",
        );
        return;
    };
    out.push_str(
        "<table><tr><th class='name'>role</th><th class='name'>name</th><th>pid</th>\
         <th class='name'>started by this run</th></tr>",
    );
    for p in processes {
        let pid = p.pid.map(|pid| pid.to_string()).unwrap_or_default();
        let started = if p.started {
            "yes"
        } else {
            "no: already served"
        };
        let _ = write!(
            out,
            "<tr><td class='name'>{}</td><td class='name'>{}</td><td>{pid}</td><td class='name'>{started}</td></tr>",
            escape(&p.role),
            escape(&p.name)
        );
    }
    out.push_str("</table>");
}

/// The whole page.
fn page(dir: &Path, report: &Report) -> String {
    let mut out = format!(
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>{0}</title><style>{STYLE}</style></head><body><h1>{0}</h1>",
        escape(&report.title)
    );
    let command: Vec<String> = report.command.iter().map(|w| shell_word(w)).collect();
    let _ = write!(
        out,
        "<p>Made by <code>{}</code> (irle {}).</p>",
        escape(&command.join(" ")),
        env!("CARGO_PKG_VERSION")
    );
    if let Some(tables) = report.tables {
        optimal_table(&mut out, tables, report.paper);
    }
    weights_table(&mut out, report);
    if let Some(tables) = report.tables {
        transfer_table(&mut out, tables, report.paper);
    }
    pictures(&mut out, dir, report);
    latency(&mut out, report.stages);
    processes(&mut out, report.processes);
    out.push_str("</body></html>\n");
    out
}

/// Writes `dir/index.html` (the pictures are already in `dir`) and returns its path.
pub fn write(dir: &Path, report: &Report) -> Result<PathBuf, Error> {
    let path = dir.join("index.html");
    std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&path, page(dir, report)))
        .map_err(|source| Error::Report {
            path: path.clone(),
            source,
        })?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_and_commands_are_quoted() {
        assert_eq!(escape("<a href='x'>&"), "&lt;a href=&#39;x&#39;&gt;&amp;");
        assert_eq!(shell_word("--plots=/tmp/x"), "--plots=/tmp/x");
        assert_eq!(shell_word("a b"), "'a b'");
        assert_eq!(shell_word("it's"), r"'it'\''s'");
        assert_eq!(shell_word(""), "''");
    }

    #[test]
    fn differences_are_taken_at_the_papers_precision() {
        assert_eq!(difference(-0.85204, -0.852), "+0.000");
        assert_eq!(difference(-0.8516, -0.852), "+0.000");
        assert_eq!(difference(-0.7906, -0.794), "+0.003");
        assert_eq!(difference(-0.290, -0.242), "-0.048");
    }
}
