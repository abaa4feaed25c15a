//! A Python virtual environment with the `iceoryx2` package, made once per target directory.

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

/// The venv's python, creating the venv and installing `iceoryx2==0.10.0` on first use.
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
            python
        })
        .clone()
}
