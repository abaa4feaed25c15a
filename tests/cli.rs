//! The `irle` binary as a user runs it.

use crate::harness::{self, TempDir, binary, reproduce, reproduce_args, run_with_timeout, unique};
use irle_launcher::cli::{Command as Subcommand, WeightList};
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

const TIMEOUT: Duration = Duration::from_secs(120);

/// `irle solve --json` of `weights` for the building's `robot`, or of the MDP file `mdp`.
fn solve(robot: Option<&str>, weights: &str, mdp: Option<PathBuf>) -> Command {
    harness::irle(Subcommand::Solve {
        robot: robot.map(str::to_string),
        weights: WeightList::parse(weights).unwrap(),
        building: None,
        mdp,
        json: true,
    })
}

#[test]
fn reproduce_in_process_prints_the_tables_and_writes_the_json() {
    let dir = TempDir::new("reproduce");
    let json_path = dir.0.join("tables.json");
    let mut args = reproduce_args(harness::DEFAULT_EXPERIMENT);
    (args.in_process, args.json, args.seed) = (true, Some(json_path.clone()), Some(29));
    let output = run_with_timeout(&mut reproduce(args), TIMEOUT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let text = String::from_utf8(output.stdout).unwrap();
    for heading in ["Table II", "Table III", "Table IV", "paper"] {
        assert!(text.contains(heading), "missing {heading} in\n{text}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    // Full precision: the value, not its 4-decimal rounding.
    let optimal = json["table2"]["walker"]["w1"].as_f64().unwrap();
    assert!(
        (optimal + 0.8517).abs() < 5e-5 && optimal != -0.8517,
        "{optimal}"
    );
    assert_eq!(
        json["table3"]["walker"]["w1"]["weights"]
            .as_array()
            .map(|a| a.len()),
        Some(3)
    );
    assert!(
        json["table3"]["crawler"]["w2"]["queries"]
            .as_u64()
            .is_some()
    );
    assert!((json["table4"]["walker"]["w2"]["puller"].as_f64().unwrap() + 0.870).abs() < 5e-4);
    // The settings the run was told, as given.
    let settings = &json["settings"];
    assert_eq!(settings["strategy"], "paper", "{settings}");
    assert_eq!(settings["seed"], 29, "{settings}");
    // A script can check optimality exactly: each robot's own learned policy (Table IV's
    // diagonal) evaluates to its optimum (Table II).
    for robot in ["walker", "puller", "crawler"] {
        for objective in ["w1", "w2"] {
            let own = json["table4"][robot][objective][robot].as_f64().unwrap();
            let best = json["table2"][robot][objective].as_f64().unwrap();
            assert!(
                (own - best).abs() <= 1e-12,
                "{robot} {objective}: {own} vs {best}"
            );
        }
    }
}

#[test]
fn solve_prints_policy_mu_and_eval_as_json() {
    let output = run_with_timeout(&mut solve(Some("crawler"), "-0.1,-0.3,-0.6", None), TIMEOUT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json["policy"].as_array().map(|a| a.len()), Some(15));
    assert_eq!(json["mu"].as_array().map(|a| a.len()), Some(3));
    assert!((json["eval"].as_f64().unwrap() + 0.6812).abs() < 5e-5);
}

/// The scale of the weights never changes the policy: a tiny and a huge multiple of the same
/// weights give the policy and mu of the plain ones, and Eval at their own scale.
#[test]
fn solve_gives_the_same_policy_at_every_scale_of_the_weights() {
    let solve = |weights: &str| -> serde_json::Value {
        let output = run_with_timeout(&mut solve(Some("crawler"), weights, None), TIMEOUT);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
        serde_json::from_slice(&output.stdout).unwrap()
    };
    let plain = solve("-0.1,-0.3,-0.6");
    for scaled in ["-1e-301,-3e-301,-6e-301", "-1e300,-3e300,-6e300"] {
        let other = solve(scaled);
        assert_eq!(other["policy"], plain["policy"], "{scaled}");
        assert_eq!(other["mu"], plain["mu"], "{scaled}");
        let factor = if scaled.contains("e300") {
            1e301
        } else {
            1e-300
        };
        let eval = other["eval"].as_f64().unwrap();
        let expected = plain["eval"].as_f64().unwrap() * factor;
        assert!(
            (eval - expected).abs() <= 1e-9 * expected.abs(),
            "{scaled}: {eval} vs {expected}"
        );
    }
}

#[test]
fn solve_loads_a_general_mdp_file() {
    let mdp = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/examples/two-states.toml"
    );
    let output = run_with_timeout(&mut solve(None, "1", Some(mdp.into())), TIMEOUT);
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(json["policy"], serde_json::json!([1, 0]));
    assert!((json["eval"].as_f64().unwrap() - 1.5).abs() < 1e-12);
}

/// Command lines a user might mistype, as they would type them (`BUILDING` and `MISSING`
/// stand for a broken building file and a missing one), with what the refusal must say.
const BAD_INPUT: [(&str, &str); 32] = [
    (
        "irle solve --robot flyer --weights -1,0,0",
        "unknown robot \"flyer\"",
    ),
    (
        "irle solve --robot walker --weights -1,0",
        "2 components but the model has 3 features",
    ),
    (
        "irle solve --robot walker --weights=-1",
        "weights have 1 component but the model has 3 features",
    ),
    ("irle solve --robot walker --weights NaN,0,0", "non-finite"),
    (
        "irle solve --robot walker --weights -1,0,0 --building BUILDING",
        "broken.toml",
    ),
    (
        "irle reproduce --in-process --strategy psychic",
        "unknown strategy \"psychic\"",
    ),
    ("irle reproduce --experiment=-rel", "not starting with -"),
    // Outputs written when a run ends are checked before it starts: no answer is spent on them.
    (
        "irle reproduce --json /proc/nope/tables.json",
        "cannot write /proc/nope/tables.json: No such file",
    ),
    (
        "irle reproduce --in-process --trace /tmp",
        "cannot write /tmp: it is a directory",
    ),
    (
        "irle experiment MISSING --report /proc/nope/report",
        "cannot write /proc/nope/report: No such file",
    ),
    (
        "irle-learner --robot walker --evaluator w1 --plots /proc/nope/plots",
        "/proc/nope/plots: cannot write the pictures: No such file",
    ),
    (
        "irle solve --robot walker --weights=0,0,0",
        "every policy is optimal",
    ),
    (
        "irle solve --robot walker --weights=-1.79e308,-1.79e308,-1.79e308",
        "overflows",
    ),
    (
        "irle solve --mdp /dev/zero --weights=1",
        "the limit for an MDP file",
    ),
    (
        "irle-learner --robot r --evaluator e --learner samples",
        "\"paper\" needs the vertex list",
    ),
    (
        "irle-learner --robot r --evaluator e --strategy active --features 12 --tolerate 2",
        "does not support --tolerate",
    ),
    ("irle-simulator --mdp grid", "is not NAME=FILE"),
    ("irle-simulator --mdp grid=MISSING", "missing.toml"),
    (
        "irle reproduce --remote-evaluator w1=udp/10.0.0.2:7447",
        "the bridge speaks tcp/ or tls/, not udp/",
    ),
    (
        "irle-bridge import --evaluator w1 --connect nonsense",
        "--connect nonsense: not PROTOCOL/HOST:PORT",
    ),
    (
        "irle reproduce --in-process --strategy split --sign=+,?,-",
        "objective w1's weights count the other way on walk: give --sign any",
    ),
    // A strategy that cannot run on the signs is refused before any learner starts (before,
    // each of the six printed the same refusal).
    (
        "irle reproduce --experiment bad-sign --sign any",
        "learner walker-w1: the paper's strategy keeps the paper's simplex",
    ),
    (
        "irle-learner --robot r --evaluator e --feature-names time,doors",
        "--feature-names gives 2 names for 3 features",
    ),
    // Durations are numbers of seconds in range (before: a panic converting infinity).
    (
        "irle-bridge import --evaluator w1 --connect tcp/127.0.0.1:1 --answer-timeout=inf",
        "inf is not from 0.1 to 86400 seconds",
    ),
    (
        "irle-learner --robot r --evaluator e --linger=inf",
        "inf is not from 0 to 3600 seconds",
    ),
    // A bridge that listens nowhere and connects nowhere can reach no host.
    (
        "irle-bridge export --evaluator w1",
        "give --listen ENDPOINT",
    ),
    // The benchmarks' counts too (before: a panic, and NaN% rows).
    ("irle-bench lis --ks 0", "0 is not in 1..=64"),
    ("irle-bench noise --seeds 0", "0 is not a positive count"),
    (
        "irle-learner --robot r --evaluator e --features 65",
        "65 is not in 1..=64",
    ),
    (
        "irle-simulator --max-clients 100000",
        "100000 is not in 1..=4096",
    ),
    (
        "irle-evaluator --weights=1,2 --mdp g=x.npz",
        "the following required arguments were not provided",
    ),
    (
        "irle-evaluator --weights=1,2 --features 3",
        "--features 3 but the weights have 2 components",
    ),
];

#[test]
fn bad_input_gives_a_clear_message_and_a_non_zero_exit() {
    let dir = TempDir::new("bad-input");
    let building = dir.0.join("broken.toml");
    std::fs::write(&building, "name = \"x\"\ngamma = 2.0\n").unwrap();
    let missing = dir.0.join("missing.toml");
    for (line, expected) in BAD_INPUT {
        let line = line
            .replace("BUILDING", &building.display().to_string())
            .replace("MISSING", &missing.display().to_string());
        let mut words = line.split_whitespace();
        let program = words.next().expect("a program");
        let output = run_with_timeout(Command::new(binary(program)).args(words), TIMEOUT);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{line} succeeded");
        assert!(stderr.contains(expected), "{line}: {stderr}");
        assert!(!stderr.contains("panicked"), "{line} panicked: {stderr}");
        let printed = String::from_utf8_lossy(&output.stdout);
        assert!(
            printed.is_empty(),
            "{line} ran before it was refused: {printed}"
        );
        let reason = stderr.trim_end().rsplit(": ").next().unwrap_or_default();
        assert_eq!(
            stderr.matches(reason).count(),
            1,
            "{line} repeats itself: {stderr}"
        );
    }
}

/// `--plots DIR` writes each learner's pictures and Table IV's heat map; the multi-process run
/// draws exactly what the in-process run draws (the runs are the same).
#[test]
fn reproduce_plots_the_same_pictures_in_process_and_across_processes() {
    let dir = TempDir::new(&crate::harness::unique("plots"));
    let (single, multi) = (dir.0.join("single"), dir.0.join("multi"));
    let experiment = crate::harness::unique("plots");
    for (in_process, out) in [(true, &single), (false, &multi)] {
        let mut args = reproduce_args(&experiment);
        (args.in_process, args.plots) = (in_process, Some(out.clone()));
        let output = run_with_timeout(&mut reproduce(args), TIMEOUT);
        assert!(
            output.status.success(),
            "{}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let mut names: Vec<String> = std::fs::read_dir(&single)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names.len(), 6 * 2 + 1, "{names:?}");
    assert!(names.contains(&"table4-heat-map.svg".to_string()));
    for name in &names {
        let drawn = std::fs::read_to_string(single.join(name)).unwrap();
        assert!(
            drawn.starts_with("<svg") && drawn.trim_end().ends_with("</svg>"),
            "{name}"
        );
        assert_eq!(
            std::fs::read_to_string(multi.join(name)).unwrap(),
            drawn,
            "{name} differs across processes"
        );
        if name.ends_with("-regret.svg") {
            let (on_x, on_y) = axis_tick_labels(&drawn);
            assert!(
                on_x >= 4 && on_y >= 4,
                "{name}: {on_x} x ticks, {on_y} y ticks"
            );
        }
    }
}

/// How many numeric labels of an SVG picture share one baseline (the x axis's tick labels)
/// and how many share one left or right edge (the y axis's), the most of each.
fn axis_tick_labels(svg: &str) -> (usize, usize) {
    let attribute = |element: &str, name: &str| -> Option<String> {
        let start = element.find(&format!(" {name}=\""))? + name.len() + 3;
        Some(element[start..].split('"').next()?.to_string())
    };
    let mut by_y: std::collections::HashMap<String, usize> = Default::default();
    let mut by_x: std::collections::HashMap<String, usize> = Default::default();
    for piece in svg.split("<text").skip(1) {
        let Some((element, rest)) = piece.split_once('>') else {
            continue;
        };
        let text = rest.split("</text>").next().unwrap_or("").trim();
        if text.parse::<f64>().is_err() {
            continue;
        }
        if let (Some(x), Some(y)) = (attribute(element, "x"), attribute(element, "y")) {
            *by_x.entry(x).or_default() += 1;
            *by_y.entry(y).or_default() += 1;
        }
    }
    let most =
        |m: &std::collections::HashMap<String, usize>| m.values().copied().max().unwrap_or(0);
    (most(&by_y), most(&by_x))
}

/// Experiment files with bad numbers or names, and limits the plan cannot meet, are refused
/// before any process starts: the message names the file and the problem, nothing is retried.
#[test]
fn bad_experiment_files_are_refused_before_anything_starts() {
    let dir = TempDir::new(&unique("bad-experiments"));
    let learner = "[[learners]]\nrobot = \"walker\"\nevaluator = \"e\"\n";
    let cases = [
        (
            "port.toml",
            "[[evaluators]]\nname = \"e\"\nremote = \"tcp/10.0.0.2:99999\"\n",
            "remote \"tcp/10.0.0.2:99999\": \"99999\" is not a port",
        ),
        (
            "sign.toml",
            "[[evaluators]]\nname = \"e\"\nweights = [-0.5, 0.25, -0.25]\n",
            "the sign negative, but evaluator \"e\"'s weights count the other way on door: give sign = \"any\"",
        ),
        (
            "nan.toml",
            "[[evaluators]]\nname = \"e\"\nweights = [nan, -0.5, -0.5]\n",
            "non-finite",
        ),
        (
            "noise.toml",
            "[[evaluators]]\nname = \"e\"\nobjective = \"w1\"\nnoise = 2.0\n",
            "noise 2 is not a probability",
        ),
        (
            "twice.toml",
            "[[evaluators]]\nname = \"e\"\nobjective = \"w1\"\n[[evaluators]]\nname = \"e\"\nobjective = \"w2\"\n",
            "two evaluators are called \"e\"",
        ),
    ];
    for (name, evaluators, expected) in cases {
        let file = dir.0.join(name);
        std::fs::write(&file, format!("{evaluators}{learner}")).unwrap();
        let command = harness::experiment_command(&file, &unique("bad"), |_, _, _| {});
        let output = run_with_timeout(&mut harness::irle(command), TIMEOUT);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success(), "{name} was accepted");
        assert!(
            stderr.contains(name) && stderr.contains(expected),
            "{name}: {stderr}"
        );
        assert!(
            !stderr.contains("restarting"),
            "{name}: a process was started: {stderr}"
        );
    }
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/examples/experiment.toml"
    );
    // Too few clients or nodes for the plan: refused, with the flags that would do.
    for (clients, nodes, expected) in [
        (
            1,
            80,
            "--max-clients is 1: pass --max-clients 64 --max-nodes 80",
        ),
        (
            64,
            2,
            "but --max-nodes is 2: pass --max-clients 64 --max-nodes 80",
        ),
    ] {
        let mut command =
            harness::experiment_command(example, &unique("few-clients"), |_, _, _| {});
        if let Subcommand::Experiment { service, .. } = &mut command {
            (service.max_clients, service.max_nodes) = (clients, nodes);
        }
        let output = run_with_timeout(&mut harness::irle(command), TIMEOUT);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(
            !output.status.success() && stderr.contains(expected),
            "{stderr}"
        );
    }
    // More learners than any service takes: refused, saying to split the experiment.
    let many = dir.0.join("many.toml");
    let one = "[[learners]]\nrobot = \"walker\"\nevaluator = \"w1\"\n";
    let names = (0..4097).map(|i| format!("{one}name = \"l{i}\"\n"));
    std::fs::write(&many, names.collect::<String>()).unwrap();
    let command = harness::experiment_command(&many, &unique("too-many"), |_, _, _| {});
    let output = run_with_timeout(&mut harness::irle(command), TIMEOUT);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        !output.status.success()
            && stderr.contains("at most 4096 clients")
            && stderr.contains("split the learners"),
        "{stderr}"
    );
}

/// A learner that fails before it has any estimate (nothing serves its simulator) says so in
/// its JSON line: `"weights": null`, not zeros that read as learned weights.
#[test]
fn a_learner_that_learned_nothing_reports_no_weights() {
    let mut args = harness::learner_args(&unique("nobody"), "walker", "w1", "walker-w1");
    args.service.wait_timeout = 1;
    let output = run_with_timeout(
        &mut harness::typed("irle-learner", &args),
        Duration::from_secs(60),
    );
    assert!(!output.status.success());
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line: serde_json::Value = serde_json::from_str(stdout.trim()).expect("one JSON line");
    assert_eq!(line["state"], "failed", "{line}");
    assert_eq!(line["weights"], serde_json::Value::Null, "{line}");
}

/// A learner started with `soft` and `hard` limits of open files (as `ulimit -n` sets them);
/// its standard error.
fn learner_with_open_files(soft: u64, hard: u64) -> String {
    use std::os::unix::process::CommandExt;
    let mut args = harness::learner_args(&unique("files"), "walker", "w1", "walker-w1");
    args.service.wait_timeout = 1;
    let mut command = harness::typed("irle-learner", &args);
    // SAFETY: setrlimit(2) between fork and exec, async-signal-safe, on the child alone.
    unsafe {
        command.pre_exec(move || {
            let limit = libc::rlimit {
                rlim_cur: soft,
                rlim_max: hard,
            };
            match libc::setrlimit(libc::RLIMIT_NOFILE, &limit) {
                0 => Ok(()),
                _ => Err(std::io::Error::last_os_error()),
            }
        });
    }
    let output = run_with_timeout(&mut command, Duration::from_secs(60));
    assert!(!output.status.success(), "no simulator serves, so it fails");
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Out of open files, a process says so (iceoryx2 says only `InternalFailure`); a soft limit
/// below the hard one is raised, so the learner gets as far as waiting for its simulator.
#[test]
fn running_out_of_open_files_is_named_and_a_low_soft_limit_is_raised() {
    let out_of_files = learner_with_open_files(16, 16);
    assert!(
        out_of_files.contains("files open, its limit: raise it with `ulimit -n`"),
        "{out_of_files}"
    );
    let raised = learner_with_open_files(16, 4096);
    assert!(!raised.contains("files open"), "{raised}");
    assert!(raised.contains("no answer or sign of life"), "{raised}");
}

/// `irle convert` writes a TOML model as an `.npz` archive and that archive as TOML again: the
/// same model (names, start, every row's successors and features, bit for bit) and the same
/// solve from each file; a file it cannot read is named, and nothing is written.
#[test]
fn a_model_converts_to_npz_and_back_unchanged() {
    use irle_launcher::cli::{ConvertArgs, ModelFormat};
    let dir = TempDir::new("convert");
    let path = |name: &str| dir.0.join(name);
    let run = |command: Subcommand| {
        let output = run_with_timeout(&mut harness::irle(command), TIMEOUT);
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        (output.status.success(), stderr)
    };
    let made = run(Subcommand::Gridworld {
        side: 5,
        features: 3,
        seed: 7,
        gamma: 0.9,
        format: ModelFormat::Toml,
        output: Some(path("model.toml")),
    });
    assert!(made.0, "{}", made.1);
    for (from, to) in [("model.toml", "model.npz"), ("model.npz", "again.toml")] {
        let (mdp, output) = (path(from), path(to));
        let (ok, stderr) = run(Subcommand::Convert(ConvertArgs { mdp, output }));
        assert!(ok, "{from} -> {to}: {stderr}");
    }
    let model = |name: &str| model_contents(&irle_simulator::Mdp::from_file(&path(name)).unwrap());
    assert_eq!(model("model.toml"), model("model.npz"));
    assert_eq!(model("model.toml"), model("again.toml"));
    let solved = |name: &str| {
        let output = run_with_timeout(&mut solve(None, "0.2,-0.5,0.3", Some(path(name))), TIMEOUT);
        assert!(output.status.success() && !output.stdout.is_empty());
        output.stdout
    };
    assert_eq!(solved("model.toml"), solved("model.npz"));
    let missing = ConvertArgs {
        mdp: path("absent.toml"),
        output: path("out.npz"),
    };
    let (ok, stderr) = run(Subcommand::Convert(missing));
    assert!(!ok && stderr.contains("absent.toml"), "{stderr}");
    assert!(!path("out.npz").exists());
    // Onto itself: refused before the model is touched.
    let before = std::fs::read(path("model.npz")).unwrap();
    let onto = ConvertArgs {
        mdp: path("model.npz"),
        output: dir.0.join(".").join("model.npz"),
    };
    let (ok, stderr) = run(Subcommand::Convert(onto));
    assert!(
        !ok && stderr.contains("is the model being read"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(path("model.npz")).unwrap(), before);
    // Into a directory that is not there: the output named, nothing left behind.
    let nowhere = ConvertArgs {
        mdp: path("model.toml"),
        output: path("no/such/dir/m.npz"),
    };
    let (ok, stderr) = run(Subcommand::Convert(nowhere));
    assert!(!ok && stderr.contains("m.npz"), "{stderr}");
}

/// What a model holds, as text: its names, discount and start, and each (state, action) row's
/// features and successors in the order of their states (the formats may list them otherwise).
fn model_contents(mdp: &irle_simulator::Mdp) -> String {
    let mut text = format!(
        "{:?} {:?} {:?} {} {:?}\n",
        mdp.state_names(),
        mdp.action_names(),
        mdp.feature_names(),
        mdp.gamma(),
        mdp.initial()
    );
    for state in 0..mdp.n_states() {
        for action in 0..mdp.n_actions() {
            let (next, p) = mdp.successors(state, action);
            let mut row: Vec<(u32, f64)> = next.iter().copied().zip(p.iter().copied()).collect();
            row.sort_by_key(|(to, _)| *to);
            text += &format!("{:?} {row:?}\n", mdp.features(state, action));
        }
    }
    text
}
