//! The wire crate stays what a subscriber builds (issue 13): its whole
//! dependency tree, read from `Cargo.lock`, holds no V4L2, no tokio, no
//! nalgebra and none of HydraView's other crates. (`cargo tree -p
//! hydraview-wire -e normal` shows the same; the lock file needs no
//! cargo run inside a test.)

use std::collections::{BTreeMap, BTreeSet};

/// Package name → the names it depends on (all versions merged).
fn lock_graph() -> BTreeMap<String, BTreeSet<String>> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.lock");
    let text = std::fs::read_to_string(path).expect("Cargo.lock");
    let lock: toml::Table = text.parse().expect("Cargo.lock is TOML");
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for p in lock["package"].as_array().expect("[[package]]") {
        let name = p["name"].as_str().expect("name").to_owned();
        let deps = p
            .get("dependencies")
            .and_then(|d| d.as_array())
            .into_iter()
            .flatten()
            .filter_map(|d| d.as_str())
            // "name" or "name version" or "name version (source)".
            .filter_map(|d| d.split(' ').next())
            .map(str::to_owned);
        g.entry(name).or_default().extend(deps);
    }
    g
}

fn closure(g: &BTreeMap<String, BTreeSet<String>>, root: &str) -> BTreeSet<String> {
    let (mut seen, mut todo) = (BTreeSet::new(), vec![root.to_owned()]);
    while let Some(n) = todo.pop() {
        if seen.insert(n.clone()) {
            todo.extend(g.get(&n).into_iter().flatten().cloned());
        }
    }
    seen
}

#[test]
fn the_wire_crate_pulls_no_driver_runtime_or_algebra() {
    let g = lock_graph();
    let tree = closure(&g, "hydraview-wire");
    assert!(
        tree.contains("iceoryx2") && tree.contains("bytemuck"),
        "{tree:?}"
    );
    let banned: Vec<&String> = tree
        .iter()
        .filter(|n| {
            n.starts_with("v4l")
                || n.starts_with("tokio")
                || n.starts_with("nalgebra")
                || (n.starts_with("hydraview") && *n != "hydraview-wire")
                || ["velodyne", "camera"].contains(&n.as_str())
        })
        .collect();
    assert!(banned.is_empty(), "hydraview-wire depends on {banned:?}");
    // The check can fail: the daemon's own tree has all three.
    let daemon = closure(&g, "hydraview");
    for n in ["v4l", "tokio", "nalgebra"] {
        assert!(daemon.contains(n), "{n} not in the daemon's tree");
    }
}
