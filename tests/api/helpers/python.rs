//! A Python with a package from PyPI, for tests that check our output with the
//! reader or server others use (a Standard Webhooks library, an SMTP server).

use std::path::PathBuf;
use std::process::Command;

/// The Python of a venv under the target dir holding `package` (importable as
/// `module`), made and installed on first use.
pub fn python_with(package: &str, module: &str) -> PathBuf {
    let venv = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{package}-venv"));
    let python = venv.join("bin/python");
    let has_it = |python: &PathBuf| {
        Command::new(python)
            .args(["-c", &format!("import {module}")])
            .status()
            .is_ok_and(|s| s.success())
    };
    if !has_it(&python) {
        let made = Command::new("python3")
            .arg("-m")
            .arg("venv")
            .arg(&venv)
            .status()
            .expect("python3 runs");
        assert!(made.success(), "python3 -m venv {}", venv.display());
        let installed = Command::new(venv.join("bin/pip"))
            .args(["install", "--quiet", "--disable-pip-version-check", package])
            .status()
            .expect("pip runs");
        assert!(installed.success(), "pip install {package}");
    }
    python
}
