//! The layers of the crate, checked from its source: `http | web → service → db | estimate |
//! trace`, `estimate/` pure maths, and no import cycle between the crate's top-level modules.
//!
//! A module's imports are the `crate::<module>` paths in its files, test code left out (a
//! `#[cfg(test)]` module runs against simulators and is not part of the layering).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            if path.file_name().is_some_and(|n| n != "tests") {
                rust_files(&path, out);
            }
        } else if path.extension().is_some_and(|e| e == "rs")
            // `tests.rs`, `shape_tests.rs`, …: test modules, declared under `#[cfg(test)]`.
            && path
                .file_name()
                .is_some_and(|n| !n.to_string_lossy().ends_with("tests.rs"))
        {
            out.push(path);
        }
    }
}

/// The file's text without its test module (by convention the last item, after
/// `#[cfg(test)]`) and without comments.
fn production_code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).expect("a source file");
    let text = text.split("#[cfg(test)]").next().unwrap_or_default();
    text.lines()
        .filter(|line| !line.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

struct Source {
    /// Top-level module (`http`, `service`, …; `main` for the binary).
    module: String,
    /// Path below `src/`, for messages.
    file: String,
    code: String,
}

fn sources() -> Vec<Source> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files
        .into_iter()
        .map(|path| {
            let relative = path.strip_prefix(&src).expect("below src");
            let first = relative
                .components()
                .next()
                .and_then(|c| c.as_os_str().to_str())
                .unwrap_or_default();
            let module = first.trim_end_matches(".rs").to_owned();
            Source {
                module,
                file: relative.display().to_string(),
                code: production_code(&path),
            }
        })
        .collect()
}

/// The top-level modules a piece of code names through `crate::`.
fn imports(code: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, _) in code.match_indices("crate::") {
        let rest = &code[i + "crate::".len()..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            out.insert(name);
        }
    }
    // `use crate::{a, b::c}` groups.
    for (i, _) in code.match_indices("crate::{") {
        let group = &code[i + "crate::{".len()..];
        let group = group.split('}').next().unwrap_or_default();
        for item in group.split(',') {
            let name: String = item
                .trim()
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect();
            if !name.is_empty() {
                out.insert(name);
            }
        }
    }
    out
}

fn graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for source in sources() {
        let entry = graph.entry(source.module.clone()).or_default();
        for import in imports(&source.code) {
            if import != source.module {
                entry.insert(import);
            }
        }
    }
    graph
}

/// Strongly connected components with more than one module (Tarjan's algorithm).
fn cycles(graph: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    struct State<'g> {
        graph: &'g BTreeMap<String, BTreeSet<String>>,
        index: BTreeMap<&'g str, usize>,
        low: BTreeMap<&'g str, usize>,
        stack: Vec<&'g str>,
        on_stack: BTreeSet<&'g str>,
        found: Vec<Vec<String>>,
    }
    fn visit<'g>(s: &mut State<'g>, v: &'g str) {
        let n = s.index.len();
        s.index.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on_stack.insert(v);
        let graph = s.graph;
        for w in graph.get(v).into_iter().flatten() {
            let w = w.as_str();
            if !graph.contains_key(w) {
                continue;
            }
            if !s.index.contains_key(w) {
                visit(s, w);
                let low = s.low[v].min(s.low[w]);
                s.low.insert(v, low);
            } else if s.on_stack.contains(w) {
                let low = s.low[v].min(s.index[w]);
                s.low.insert(v, low);
            }
        }
        if s.low[v] == s.index[v] {
            let mut component = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on_stack.remove(w);
                component.push(w.to_owned());
                if w == v {
                    break;
                }
            }
            if component.len() > 1 {
                component.sort();
                s.found.push(component);
            }
        }
    }
    let mut state = State {
        graph,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on_stack: BTreeSet::new(),
        found: Vec::new(),
    };
    for v in graph.keys() {
        if !state.index.contains_key(v.as_str()) {
            visit(&mut state, v);
        }
    }
    state.found
}

#[test]
fn no_import_cycle_between_top_level_modules() {
    let graph = graph();
    assert!(graph.len() > 10, "the source was read: {graph:?}");
    let found = cycles(&graph);
    assert!(found.is_empty(), "import cycles: {found:?}");
}

#[test]
fn the_cycle_finder_finds_a_cycle() {
    let mut graph = BTreeMap::new();
    for (from, to) in [("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")] {
        graph
            .entry(from.to_owned())
            .or_insert_with(BTreeSet::new)
            .insert(to.to_owned());
    }
    graph.insert("d".to_owned(), BTreeSet::new());
    assert_eq!(cycles(&graph), vec![vec!["a", "b", "c"]]);
}

/// What each layer may name. Anything not listed is refused.
fn allowed(module: &str) -> Option<&'static [&'static str]> {
    Some(match module {
        // Pure maths: nothing but itself (its tests may use the simulators).
        "estimate" => &[],
        "issue" | "ids" | "timestamp" | "auth" => &[],
        "config" => &["auth"],
        "client" => &["domain", "issue", "service", "timestamp"],
        "trace" => &["domain", "issue"],
        "domain" => &["estimate", "issue", "trace", "timestamp"],
        "db" => &[
            "auth",
            "config",
            "domain",
            "estimate",
            "ids",
            "trace",
            "timestamp",
        ],
        "figures" => &["db", "estimate", "trace", "timestamp"],
        "service" => &[
            "auth",
            "db",
            "domain",
            "error",
            "estimate",
            "figures",
            "ids",
            "issue",
            "state",
            "trace",
            "timestamp",
        ],
        "http" => &[
            "auth",
            "db",
            "domain",
            "error",
            "estimate",
            "extract",
            "ids",
            "issue",
            "service",
            "state",
            "trace",
            "timestamp",
        ],
        "web" => &[
            "auth",
            "db",
            "domain",
            "error",
            "estimate",
            "extract",
            "figures",
            "ids",
            "issue",
            "service",
            "state",
            "trace",
            "timestamp",
        ],
        _ => return None,
    })
}

#[test]
fn each_layer_names_only_the_layers_below_it() {
    let mut wrong = Vec::new();
    for source in sources() {
        let Some(allowed) = allowed(&source.module) else {
            continue;
        };
        for import in imports(&source.code) {
            if import != source.module && !allowed.contains(&import.as_str()) {
                wrong.push(format!("{} names crate::{import}", source.file));
            }
        }
    }
    assert!(wrong.is_empty(), "layering broken:\n{}", wrong.join("\n"));
}

#[test]
fn handlers_and_pages_hold_no_sql_and_call_no_queries() {
    let mut wrong = Vec::new();
    for source in sources() {
        if source.module != "http" && source.module != "web" {
            continue;
        }
        if source.code.contains("sqlx") {
            wrong.push(format!("{} uses sqlx", source.file));
        }
        // A query is a function of a db module (`db::traces::get(`); the idempotency
        // middleware is the one HTTP-level piece that keeps its own table.
        if source.file.ends_with("idempotency.rs") {
            continue;
        }
        for (i, _) in source.code.match_indices("db::") {
            let rest = &source.code[i + 4..];
            let call: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            let is_function =
                call.rsplit("::").next().is_some_and(|last| {
                    last.chars().next().is_some_and(|c| c.is_ascii_lowercase())
                }) && rest[call.len()..].starts_with('(');
            if is_function {
                wrong.push(format!("{} calls db::{call}", source.file));
            }
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}
