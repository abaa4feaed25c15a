//! A Python virtual environment with the `iceoryx2` package, made once per target directory,
//! with this checkout's `irle_evaluator` package; and the check of its layouts against Rust's.

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

/// The venv's python, creating the venv and installing `iceoryx2==0.10.0` on first use, and
/// this checkout's `irle_evaluator` package on the first use in this test process.
pub fn venv_with_iceoryx2() -> PathBuf {
    static PYTHON: OnceLock<PathBuf> = OnceLock::new();
    PYTHON
        .get_or_init(|| {
            let exe = std::env::current_exe().expect("the test binary knows its path");
            let venv = exe
                .parent()
                .and_then(|d| d.parent())
                .expect("target/<profile>/deps")
                .join("py-venv");
            let python = venv.join("bin").join("python");
            let ready = Command::new(&python)
                .args(["-c", "import iceoryx2"])
                .status()
                .map(|s| s.success())
                .unwrap_or(false);
            if !ready {
                let made = Command::new("python3")
                    .args(["-m", "venv"])
                    .arg(&venv)
                    .status()
                    .expect("python3 runs");
                assert!(made.success(), "python3 -m venv {} failed", venv.display());
                let installed = Command::new(&python)
                    .args(["-m", "pip", "install", "--quiet", "iceoryx2==0.10.0"])
                    .status()
                    .expect("pip runs");
                assert!(installed.success(), "pip install iceoryx2==0.10.0 failed");
            }
            install_package(&python);
            python
        })
        .clone()
}

/// The venv's python with the PyPI `packages` installed too (each module named as its package).
pub fn venv_with(packages: &[&str]) -> PathBuf {
    // Two tests installing into one venv at once would race; one installs at a time.
    static INSTALLING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let python = venv_with_iceoryx2();
    let _one = INSTALLING.lock().unwrap_or_else(|e| e.into_inner());
    for package in packages {
        let present = Command::new(&python)
            .args(["-c", &format!("import {package}")])
            .status()
            .is_ok_and(|s| s.success());
        if !present {
            let installed = Command::new(&python)
                .args(["-m", "pip", "install", "--quiet", package])
                .status()
                .expect("pip runs");
            assert!(installed.success(), "pip install {package} failed");
        }
    }
    python
}

/// The package's own linear evaluator (`python -m irle_evaluator`) of `experiment`, serving as
/// `name` and judging by `weights`, with `python`.
pub fn linear_evaluator(
    python: &std::path::Path,
    experiment: &str,
    name: &str,
    weights: &[f64],
) -> Command {
    let flag: Vec<String> = weights.iter().map(f64::to_string).collect();
    let mut command = Command::new(python);
    command
        .args([
            "-m",
            "irle_evaluator",
            "--experiment",
            experiment,
            "--name",
            name,
        ])
        .arg(format!("--weights={}", flag.join(",")))
        .stdout(std::process::Stdio::null());
    command
}

/// What a slow judge of the tests does over its first question, in this order.
#[derive(Clone, Copy, Default)]
pub struct FirstQuestion {
    /// Seconds of CPU in its own process.
    pub own_cpu: f64,
    /// Seconds of CPU in a child process it waits for.
    pub in_child: f64,
    /// Seconds asleep, as a judge waiting on a GPU server or the network is.
    pub asleep: f64,
    /// Whether it serves with `declare_working`.
    pub declare_working: bool,
}

/// A Python judge serving as `name` of `experiment` that takes its time over its first
/// question as `first` says, then says "computed"; it judges by the paper's w1 and says
/// "serving" once served.
pub fn slow_judge(
    python: &std::path::Path,
    (experiment, name): (&str, &str),
    first: FirstQuestion,
) -> Command {
    let judge = r#"
import subprocess, sys, time
from irle_evaluator import serve
weights, first = [-0.10, -0.15, -0.75], [True]
own, child, asleep, declare = float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]), sys.argv[6] == "1"
BUSY = "import time\nstart = time.process_time()\nwhile time.process_time() - start < {}: pass"
def judge(question):
    if first[0]:
        first[0] = False
        exec(BUSY.format(own))
        if child > 0:
            subprocess.run([sys.executable, "-c", BUSY.format(child)], check=True)
        time.sleep(asleep)
        print("computed", file=sys.stderr, flush=True)
    margin = sum(w * (a - b) for w, a, b in zip(weights, question.first_mu, question.second_mu))
    return 1 if margin > 0 else -1
serve(sys.argv[1], sys.argv[2], judge, 3, lambda s: print("serving", file=sys.stderr, flush=True), declare_working=declare)
"#;
    let mut command = Command::new(python);
    command.args(["-c", judge, experiment, name]);
    command.args([first.own_cpu, first.in_child, first.asleep].map(|s| s.to_string()));
    command.arg(if first.declare_working { "1" } else { "0" });
    command
}

/// Installs this checkout's `irle_evaluator` package into the venv of `python` (anew, so the
/// test runs the package as it is now).
fn install_package(python: &std::path::Path) {
    let package = concat!(env!("CARGO_MANIFEST_DIR"), "/../evaluator/python");
    let installed = Command::new(python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--force-reinstall",
            package,
        ])
        .status()
        .expect("pip runs");
    assert!(installed.success(), "pip install {package} failed");
}

/// The offsets of `$field`s in `$type`, as a JSON object.
macro_rules! offsets {
    ($type:ty, $($field:ident),+) => {
        serde_json::json!({ $(stringify!($field): std::mem::offset_of!($type, $field)),+ })
    };
}

/// The Python package's message layouts are Rust's: size, alignment and every field's offset.
#[test]
fn the_python_packages_layouts_are_rusts() {
    use irle_common::wire::{VerdictRequest, VerdictResponse};
    let rust = serde_json::json!({
        "IrleVerdictRequest": {
            "size": std::mem::size_of::<VerdictRequest>(),
            "align": std::mem::align_of::<VerdictRequest>(),
            "offsets": offsets!(VerdictRequest, version, n_features, query_id, reply_to,
                first_policy_id, second_policy_id, attempt, n_states, answered, at_most, learner,
                robot, first_mu, second_mu, first_actions, second_actions),
        },
        "IrleVerdictResponse": {
            "size": std::mem::size_of::<VerdictResponse>(),
            "align": std::mem::align_of::<VerdictResponse>(),
            "offsets": offsets!(VerdictResponse, version, status, query_id, verdict, n_features,
                judge, message),
        },
    });
    let output = Command::new(venv_with_iceoryx2())
        .args([
            "-c",
            "import irle_evaluator, json; print(json.dumps(irle_evaluator.layouts()))",
        ])
        .output()
        .expect("python runs");
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let python: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(python, rust);
    // The example over the package is valid Python.
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../evaluator/examples/python_evaluator.py"
    );
    let compiled = Command::new(venv_with_iceoryx2())
        .args(["-m", "py_compile", example])
        .status()
        .expect("python runs");
    assert!(compiled.success(), "{example} does not compile");
}

/// A model written from Python with numpy's `savez` as docs/mdp-format.md shows (CSR arrays by
/// hand, as scipy's csr_matrix holds them) solves exactly as the same model in TOML does.
#[test]
fn a_model_numpy_writes_solves_as_its_toml_twin() {
    let python = venv_with(&["numpy"]);
    let dir = crate::harness::TempDir::new(&crate::harness::unique("numpy-model"));
    let model = dir.0.join("two.npz");
    // docs/examples/two-states.toml: states a, b; actions stay, go; one feature.
    let script = r#"
import sys, numpy as np
rows = [{0: 1.0}, {1: 1.0}, {1: 1.0}, {0: 0.5, 1: 0.5}]   # (a, stay), (a, go), (b, stay), (b, go)
indptr = np.cumsum([0] + [len(r) for r in rows])
indices = np.array([t for r in rows for t in r], dtype=np.int32)
data = np.array([p for r in rows for p in r.values()])
np.savez(sys.argv[1], data=data, indices=indices, indptr=indptr, shape=np.array([4, 2]),
         format="csr", phi=PHI, p0=np.array([1.0, 0.0]), gamma=0.5,
         state_names=["a", "b"], action_names=["stay", "go"], feature_names=["cost"])
"#;
    let toml = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/examples/two-states.toml"
    ))
    .unwrap();
    let twin = irle_simulator::Mdp::from_toml_str("two-states.toml", &toml).unwrap();
    let phi: Vec<String> = (0..2)
        .flat_map(|s| (0..2).map(move |a| (s, a)))
        .map(|(s, a)| format!("[{}]", twin.features(s, a)[0]))
        .collect();
    let script = script.replace("PHI", &format!("np.array([{}])", phi.join(", ")));
    let written = Command::new(&python)
        .args(["-c", &script])
        .arg(&model)
        .status()
        .expect("python runs");
    assert!(written.success(), "the numpy script failed");
    let read = irle_simulator::Mdp::from_file(&model).unwrap();
    assert_eq!(read.to_toml(), twin.to_toml());
}

/// `python -m irle_evaluator` refuses weights, an indifference or names that no learner could
/// use with a one-line reason and exit status 2, as argparse does for any bad flag, never a
/// traceback.
#[test]
fn the_python_evaluator_refuses_bad_flags_in_one_line() {
    let python = venv_with_iceoryx2();
    let cases = [
        (vec!["--weights=1,x"], "is not comma-separated numbers"),
        (vec!["--weights=nan,1"], "non-finite weight"),
        (
            vec!["--weights=1", "--indifference=-1"],
            "finite and non-negative",
        ),
        (
            vec!["--weights=1", "--experiment=a b"],
            "experiment name 'a b' must be",
        ),
        (
            vec!["--weights=1", "--name=x/y"],
            "evaluator name 'x/y' must be",
        ),
    ];
    for (flags, expected) in cases {
        let output = crate::harness::run_with_timeout(
            Command::new(&python)
                .args(["-m", "irle_evaluator"])
                .args(&flags),
            std::time::Duration::from_secs(60),
        );
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert_eq!(output.status.code(), Some(2), "{flags:?}: {stderr}");
        assert!(stderr.contains(expected), "{flags:?}: {stderr}");
        assert!(!stderr.contains("Traceback"), "{flags:?}: {stderr}");
    }
}

/// The `models` helper refuses features that irle cannot take (out of [0, 1], not numbers, of
/// changing or no length) with the call that gave them, before it writes anything.
#[test]
fn the_models_helper_names_the_call_whose_features_are_wrong() {
    let python = venv_with(&["numpy"]);
    let script = r#"
import os, sys
from irle_evaluator.models import write_npz

class Env:   # two states, one action: 0 -> 1 (reward 1), 1 terminates
    P = {0: {0: [(1.0, 1, 1.0, False)]}, 1: {0: [(1.0, 1, 0.0, True)]}}

cases = [
    (lambda s, a, n, r, t: (5.0,), "= [5.0]: expected 1 number in [0, 1]"),
    (lambda s, a, n, r, t: ("x",), "not a sequence of numbers"),
    (lambda s, a, n, r, t: (1.0,) if s == 0 else (1.0, 0.0), "features(1, 0, 1, 0.0, True)"),
    (lambda s, a, n, r, t: (), "1 to 64 features were expected"),
]
for features, expected in cases:
    try:
        write_npz(Env(), sys.argv[1], features, gamma=0.9)
        sys.exit(f"written: {expected}")
    except ValueError as error:
        if expected not in str(error):
            sys.exit(f"{error!r} does not say {expected!r}")
    if os.path.exists(sys.argv[1]):
        sys.exit("a file was written")
one = lambda s, a, n, r, t: (r,)
for names, expected in [(dict(action_names=["x", "y"]), "2 action names for 1 action"),
                        (dict(state_names=["a"]), "1 state name for 2 states")]:
    try:
        write_npz(Env(), sys.argv[1], one, gamma=0.9, **names)
        sys.exit(f"written: {expected}")
    except ValueError as error:
        if expected not in str(error):
            sys.exit(f"{error!r} does not say {expected!r}")
print(write_npz(Env(), sys.argv[1], one, gamma=0.9, feature_names=["paid"],
                state_names=["start", "goal"], action_names=["walk"]))
"#;
    let dir = crate::harness::TempDir::new(&crate::harness::unique("models-helper"));
    let model = dir.0.join("two.npz");
    let output = Command::new(&python)
        .args(["-c", script])
        .arg(&model)
        .output()
        .expect("python runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert_eq!(String::from_utf8_lossy(&output.stdout).trim(), "1");
    let read = irle_simulator::Mdp::from_file(&model).unwrap();
    assert_eq!(read.n_features(), 1);
    // What a person judging it is shown (`irle-evaluator --web --mdp NAME=FILE`).
    assert_eq!(read.feature_names(), ["paid"]);
    assert_eq!(read.state_names(), ["start", "goal", "end"]);
    assert_eq!(read.action_names(), ["walk"]);
}

/// What a Python judge returns becomes a verdict only when it is one: 1, 0 or -1 as any
/// number type (a bool, numpy's sign); a score such as 0.3, which `int` would make 0
/// (indifference), or a text, goes back to the learner as the judge's failure, named.
#[test]
fn a_python_judge_that_returns_a_score_is_refused_not_read_as_indifference() {
    let script = r#"
import irle_evaluator as ie

request = ie.VerdictRequest()
request.version, request.n_features, request.query_id = ie.PROTOCOL_VERSION, 2, 7
request.first_mu[0], request.second_mu[1] = 0.5, 0.25
for given, verdict in [(1, 1), (-1, -1), (0, 0), (True, 1), (1.0, 1), (-1.0, -1)]:
    out = ie.answer(request, lambda q: given)
    assert (out.status, out.verdict, out.query_id) == (ie.STATUS_OK, verdict, 7), (given, out.status)
for given, said in [(0.3, "answered 0.3, not 1, 0 or -1"), (-0.7, "answered -0.7"),
                    ("1", "answered '1'"), (2, "answered 2"), (None, "the judge failed")]:
    out = ie.answer(request, lambda q: given)
    message = bytes(out.message).split(b"\0")[0].decode()
    assert out.status == ie.STATUS_FAILED and said in message, (given, message)
print("ok")
"#;
    let output = Command::new(venv_with_iceoryx2())
        .args(["-c", script])
        .output()
        .expect("python runs");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stderr}");
    assert_eq!(String::from_utf8_lossy(&output.stdout).trim(), "ok");
}

/// A full `/dev/shm` is told in words before iceoryx2 could die of it with only "Bus error":
/// the Python package's check names the room and the remedy for 8 KiB free, passes a roomy
/// one, and `serve` makes it first.
#[test]
fn the_python_evaluator_tells_a_full_shared_memory_in_words() {
    let python = venv_with_iceoryx2();
    let script = "import inspect, irle_evaluator as e\n\
        m = e.shared_memory_problem(8192, 65536 * 1024)\n\
        assert '/dev/shm has 8 KiB free of 65536 KiB' in m and '--shm-size' in m, m\n\
        assert e.shared_memory_problem(1 << 30, 2 << 30) is None\n\
        assert '_check_shared_memory()' in inspect.getsource(e.serve)\n\
        print('told')";
    let output = crate::harness::run_with_timeout(
        Command::new(&python).args(["-c", script]),
        std::time::Duration::from_secs(60),
    );
    let (stdout, stderr) = (
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr),
    );
    assert!(
        output.status.success() && stdout.contains("told"),
        "{stdout}{stderr}"
    );
}
