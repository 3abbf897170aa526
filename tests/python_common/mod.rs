//! The project's convention for tests that need a Python with packages:
//! `HYDRAVIEW_PYTHON` names the interpreter (CI sets it to a venv that
//! `.ci/run` fills), and then a missing package fails the test. Unset, the
//! test tries `python3` and, on a machine with only the Rust toolchain,
//! prints `SKIPPED:` with the reason and the install command instead of
//! failing the README's command.

use std::process::Command;

/// The interpreter to use if it imports every module of `imports` (a
/// Python `import` statement's list, e.g. `"mcap, rosbags"`), else `None`
/// after printing why (or panicking when `HYDRAVIEW_PYTHON` is set).
pub fn python_with(imports: &str, pip_packages: &str) -> Option<String> {
    let required = std::env::var("HYDRAVIEW_PYTHON").ok();
    let py = required.clone().unwrap_or_else(|| "python3".to_owned());
    let probe = Command::new(&py)
        .args(["-c", &format!("import {imports}")])
        .output();
    let missing = match &probe {
        Ok(out) if out.status.success() => return Some(py),
        Ok(out) => String::from_utf8_lossy(&out.stderr).into_owned(),
        Err(e) => format!("cannot run `{py}`: {e}"),
    };
    let how = format!(
        "`{py}` lacks {imports}: run `{py} -m pip install {pip_packages}` \
         (or point HYDRAVIEW_PYTHON at a venv that has them)\n{missing}"
    );
    assert!(
        required.is_none(),
        "HYDRAVIEW_PYTHON is set, so this must run: {how}"
    );
    println!("SKIPPED: {how}");
    None
}
