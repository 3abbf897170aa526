//! No import circle inside `src/` (issue 13): the modules of each directory
//! (and the top-level modules of the crate) form a graph without cycles,
//! so each can be read, tested and moved without the ones that use it.
//!
//! Read from the sources: every `crate::`, `super::` and `self::` path
//! outside `#[cfg(test)]` code (tests may reach anywhere), use-groups
//! included, names the module it lands in; an edge between two modules is
//! lifted to the children of their nearest common ancestor (`pipeline::core
//! → pipeline::stats`, `bench::measure → pipeline` becomes `bench →
//! pipeline`). References from a module to its own ancestors or
//! descendants are not edges (a `mod.rs` declares and re-exports its
//! children).

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// Module path (`pipeline::core`, `` for the crate root) → source text.
fn modules(src: &Path) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let mut dirs = vec![src.to_path_buf()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).expect("read src dir") {
            let path = entry.expect("dir entry").path();
            if path.is_dir() {
                dirs.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = path
                .strip_prefix(src)
                .expect("under src")
                .with_extension("");
            let mut parts: Vec<String> = rel
                .components()
                .map(|c| c.as_os_str().to_string_lossy().into_owned())
                .collect();
            if matches!(
                parts.last().map(String::as_str),
                Some("mod" | "lib" | "main")
            ) {
                parts.pop();
            }
            let text = std::fs::read_to_string(&path).expect("read source");
            out.insert(parts.join("::"), code_only(&text));
        }
    }
    out
}

/// The text without line comments and without the test module.
fn code_only(text: &str) -> String {
    let body = text.split("#[cfg(test)]").next().unwrap_or("");
    body.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every path a `crate::`/`super::`/`self::` reference names, use-groups
/// expanded (`super::{a, b::{C, D}}` gives `super::a`, `super::b::C`, ...).
fn references(code: &str) -> Vec<Vec<String>> {
    let bytes = code.as_bytes();
    let mut out = Vec::new();
    for start in ["crate::", "super::", "self::"] {
        let mut from = 0;
        while let Some(i) = code[from..].find(start).map(|i| i + from) {
            from = i + start.len();
            let boundary = i == 0 || {
                let c = bytes[i - 1];
                !(c.is_ascii_alphanumeric() || c == b'_' || c == b':')
            };
            if boundary {
                let mut pos = i;
                tree(code, &mut pos, Vec::new(), &mut out);
            }
        }
    }
    out
}

/// Parses a use-tree at `pos`: `seg::seg::{tree, tree}` or `seg::seg`.
fn tree(code: &str, pos: &mut usize, mut prefix: Vec<String>, out: &mut Vec<Vec<String>>) {
    let bytes = code.as_bytes();
    loop {
        let s = *pos;
        while *pos < bytes.len() && (bytes[*pos].is_ascii_alphanumeric() || bytes[*pos] == b'_') {
            *pos += 1;
        }
        if *pos > s {
            prefix.push(code[s..*pos].to_owned());
        }
        if code[*pos..].starts_with("::{") {
            *pos += 3;
            loop {
                while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
                    *pos += 1;
                }
                if *pos >= bytes.len() || bytes[*pos] == b'}' {
                    *pos += 1;
                    return;
                }
                tree(code, pos, prefix.clone(), out);
                while *pos < bytes.len() && !matches!(bytes[*pos], b',' | b'}') {
                    *pos += 1;
                }
                if *pos < bytes.len() && bytes[*pos] == b',' {
                    *pos += 1;
                }
            }
        }
        if code[*pos..].starts_with("::") {
            *pos += 2;
            continue;
        }
        out.push(prefix);
        return;
    }
}

/// The module a reference from `module` lands in: the longest prefix of
/// the path that is a module.
fn resolve(module: &str, path: &[String], known: &BTreeSet<String>) -> Option<String> {
    let mut base: Vec<String> = if module.is_empty() {
        Vec::new()
    } else {
        module.split("::").map(str::to_owned).collect()
    };
    let mut segs = path.iter().peekable();
    match segs.next().map(String::as_str) {
        Some("crate") => base.clear(),
        Some("self") => {}
        Some("super") => {
            base.pop();
            while segs.peek().map(|s| s.as_str()) == Some("super") {
                segs.next();
                base.pop();
            }
        }
        _ => return None,
    }
    let mut best = None;
    let mut cur = base;
    if known.contains(&cur.join("::")) {
        best = Some(cur.join("::"));
    }
    for s in segs {
        cur.push(s.clone());
        let m = cur.join("::");
        if known.contains(&m) {
            best = Some(m);
        }
    }
    best
}

/// `(a, b)` lifted to the children of their nearest common ancestor, or
/// `None` when one contains the other.
fn lift(a: &str, b: &str) -> Option<(String, String)> {
    let split = |m: &str| -> Vec<String> {
        if m.is_empty() {
            Vec::new()
        } else {
            m.split("::").map(str::to_owned).collect()
        }
    };
    let (a, b) = (split(a), split(b));
    let k = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    if k >= a.len() || k >= b.len() {
        return None;
    }
    Some((a[..=k].join("::"), b[..=k].join("::")))
}

fn graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mods = modules(src);
    let known: BTreeSet<String> = mods.keys().cloned().collect();
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (m, code) in &mods {
        for path in references(code) {
            if let Some(t) = resolve(m, &path, &known) {
                if let Some((x, y)) = lift(m, &t) {
                    g.entry(x).or_default().insert(y);
                }
            }
        }
    }
    g
}

fn cycles(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    fn dfs(
        u: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        stack: &mut Vec<String>,
        found: &mut Vec<Vec<String>>,
    ) {
        state.insert(u.to_owned(), 1);
        stack.push(u.to_owned());
        for v in g.get(u).into_iter().flatten() {
            match state.get(v) {
                Some(1) => {
                    let at = stack.iter().position(|s| s == v).unwrap_or(0);
                    let mut c = stack[at..].to_vec();
                    c.push(v.clone());
                    found.push(c);
                }
                Some(_) => {}
                None => dfs(v, g, state, stack, found),
            }
        }
        stack.pop();
        state.insert(u.to_owned(), 2);
    }
    let (mut state, mut stack, mut found) = (BTreeMap::new(), Vec::new(), Vec::new());
    for u in g.keys() {
        if !state.contains_key(u) {
            dfs(u, g, &mut state, &mut stack, &mut found);
        }
    }
    found
}

#[test]
fn src_has_no_import_circle() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let g = graph(&src);
    // The check sees the edges it must: the pipeline's core uses its
    // statistics, the bench's measuring the pipeline, and in the binary
    // (whose `crate::` is its own) the calib dispatcher its commands.
    for (from, to) in [
        ("pipeline::core", "pipeline::stats"),
        ("bench", "pipeline"),
        ("cli::calib", "cli::calib_extrinsics_recording"),
    ] {
        assert!(
            g.get(from).is_some_and(|t| t.contains(to)),
            "edge {from} → {to} not found: {g:#?}"
        );
    }
    let found = cycles(&g);
    assert!(
        found.is_empty(),
        "import circles in src/:\n{}",
        found
            .iter()
            .map(|c| c.join(" → "))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn the_check_finds_a_circle_and_expands_groups() {
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into());
    g.entry("b".into()).or_default().insert("c".into());
    g.entry("c".into()).or_default().insert("a".into());
    assert_eq!(cycles(&g), [["a", "b", "c", "a"]]);
    let refs = references(
        "use super::{core::{PipelineCore, X}, stats::Counter};\nlet y = crate::rig::Rig::load(p);",
    );
    let refs: Vec<String> = refs.iter().map(|r| r.join("::")).collect();
    for want in [
        "super::core::PipelineCore",
        "super::core::X",
        "super::stats::Counter",
        "crate::rig::Rig::load",
    ] {
        assert!(refs.iter().any(|r| r == want), "{want} not in {refs:?}");
    }
    let known: BTreeSet<String> = ["pipeline", "pipeline::core", "pipeline::stats"]
        .into_iter()
        .map(String::from)
        .collect();
    let path: Vec<String> = ["super", "core", "PipelineCore"].map(String::from).to_vec();
    assert_eq!(
        resolve("pipeline::stats", &path, &known).as_deref(),
        Some("pipeline::core")
    );
    assert_eq!(
        lift("pipeline::stats", "pipeline::core"),
        Some(("pipeline::stats".into(), "pipeline::core".into()))
    );
    assert_eq!(
        lift("bench::measure", "pipeline"),
        Some(("bench".into(), "pipeline".into()))
    );
    assert_eq!(lift("pipeline", "pipeline::core"), None);
}
