//! Where the demo recording is: `fixtures/demo` under the working
//! directory, else under the source tree this binary was built from (so
//! `cargo run -- demo` works from anywhere in a checkout). One definition
//! for `demo`, `bench` and `soak`.

use std::path::{Path, PathBuf};

/// The demo recording was not found.
#[derive(Debug, thiserror::Error)]
#[error(
    "fixture recording fixtures/demo not found (run from the repository root, or pass --fixture \
     DIR; regenerate with `hydraview sim --out fixtures/demo --duration 3 --seed 1 \
     --image-scale 0.5`)"
)]
pub struct FixtureMissing;

/// `given` if set, else the first `fixtures/demo` holding a `rig.toml`.
pub fn locate(given: Option<&Path>) -> Result<PathBuf, FixtureMissing> {
    if let Some(p) = given {
        return Ok(p.to_path_buf());
    }
    [
        PathBuf::from("fixtures/demo"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/demo"),
    ]
    .into_iter()
    .find(|p| p.join("rig.toml").is_file())
    .ok_or(FixtureMissing)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn given_wins_and_the_checkout_is_found() {
        let given = Path::new("/nonexistent/rec");
        assert_eq!(locate(Some(given)).unwrap(), given);
        let found = locate(None).unwrap();
        assert!(found.join("rig.toml").is_file(), "{}", found.display());
    }
}
