//! The layer rule of `ARCHITECTURE.md`, checked on the source itself: every
//! `crate::` path in `src/**/*.rs` (in `use` lines and in code, comments and
//! strings left out) is an edge from the file's module to the module it
//! names. An edge from a lower layer to a higher one, or between two layers
//! of the same rank, fails; so does any cycle among the modules, and any
//! path through the crate root's re-exports (`crate::Config`), which would
//! hide the layer it comes from. Each failure names the file and the line.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers, lowest first, with their rank. Layers of one rank are peers
/// and may not import one another.
const LAYERS: [(&str, u32); 9] = [
    ("core", 0),
    ("intake", 1),
    ("field", 1),
    ("method", 2),
    ("mesh", 3),
    ("export", 4),
    ("flow", 5),
    ("stream", 6),
    ("phantom", 7),
];

fn rank(layer: &str) -> Option<u32> {
    LAYERS.iter().find(|(l, _)| *l == layer).map(|(_, r)| *r)
}

/// One `crate::` path found in a file.
#[derive(Debug, Clone)]
struct Edge {
    file: PathBuf,
    line: usize,
    /// The path's segments after `crate::`.
    path: Vec<String>,
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a source file: `src/method/ring.rs` is
/// `["method", "ring"]`, `src/method/mod.rs` is `["method"]`.
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).unwrap();
    let mut parts: Vec<String> = rel
        .iter()
        .map(|s| s.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().unwrap();
    let stem = last.trim_end_matches(".rs");
    if stem != "mod" && stem != "lib" {
        parts.push(stem.to_string());
    }
    parts
}

/// The source with comments and string literals blanked (newlines kept, so
/// that line numbers stay right).
fn code_only(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let rest = &b[i..];
        if rest.starts_with(b"//") {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if rest.starts_with(b"/*") {
            let mut depth = 0;
            while i < b.len() {
                if b[i..].starts_with(b"/*") {
                    depth += 1;
                    i += 2;
                } else if b[i..].starts_with(b"*/") {
                    depth -= 1;
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    if b[i] == b'\n' {
                        out.push(b'\n');
                    }
                    i += 1;
                }
            }
        } else if rest.starts_with(b"r\"") || rest.starts_with(b"r#") {
            let hashes = rest[1..].iter().take_while(|&&c| c == b'#').count();
            if rest.get(1 + hashes) != Some(&b'"') {
                out.push(b[i]);
                i += 1;
                continue;
            }
            let close: Vec<u8> = std::iter::once(b'"')
                .chain(std::iter::repeat_n(b'#', hashes))
                .collect();
            i += 2 + hashes;
            while i < b.len() && !b[i..].starts_with(&close) {
                if b[i] == b'\n' {
                    out.push(b'\n');
                }
                i += 1;
            }
            i += close.len();
        } else if b[i] == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                if b[i] == b'\\' {
                    i += 1;
                }
                if i < b.len() && b[i] == b'\n' {
                    out.push(b'\n');
                }
                i += 1;
            }
            i += 1;
        } else if rest.starts_with(b"'\"'") {
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).unwrap()
}

fn is_ident(c: u8) -> bool {
    c.is_ascii_alphanumeric() || c == b'_'
}

/// Expands a `use` tree (`a::{b, c::{d, self}}`) from `s` into full paths.
fn expand_tree(s: &[u8], i: &mut usize, prefix: &[String], out: &mut Vec<Vec<String>>) {
    let mut path = prefix.to_vec();
    loop {
        while *i < s.len() && s[*i].is_ascii_whitespace() {
            *i += 1;
        }
        if *i >= s.len() {
            break;
        }
        if s[*i] == b'{' {
            *i += 1;
            loop {
                expand_tree(s, i, &path, out);
                while *i < s.len() && s[*i].is_ascii_whitespace() {
                    *i += 1;
                }
                if *i < s.len() && s[*i] == b',' {
                    *i += 1;
                    continue;
                }
                if *i < s.len() && s[*i] == b'}' {
                    *i += 1;
                }
                return;
            }
        }
        let start = *i;
        while *i < s.len() && is_ident(s[*i]) {
            *i += 1;
        }
        if start == *i {
            // `*`, `}` or `,`: the path ends here.
            if *i < s.len() && s[*i] == b'*' {
                *i += 1;
            }
            break;
        }
        let seg = String::from_utf8_lossy(&s[start..*i]).into_owned();
        if seg != "self" {
            path.push(seg);
        }
        if s[*i..].starts_with(b"::") {
            *i += 2;
            continue;
        }
        break;
    }
    if path.len() > prefix.len() || !prefix.is_empty() {
        out.push(path);
    }
}

/// Every `crate::` path of one file, with its line.
fn crate_paths(file: &Path, text: &str) -> Vec<Edge> {
    let code = code_only(text);
    let b = code.as_bytes();
    let mut edges = Vec::new();
    let mut i = 0;
    while let Some(off) = code[i..].find("crate::") {
        let at = i + off;
        i = at + "crate::".len();
        if at > 0 && (is_ident(b[at - 1]) || b[at - 1] == b':') {
            continue;
        }
        let line = code[..at].matches('\n').count() + 1;
        let mut paths = Vec::new();
        let mut j = i;
        expand_tree(b, &mut j, &[], &mut paths);
        for path in paths {
            edges.push(Edge {
                file: file.to_path_buf(),
                line,
                path,
            });
        }
    }
    edges
}

/// The module an imported path lands in: the longest prefix of it that is
/// a module of the crate.
fn target_module(path: &[String], modules: &BTreeSet<Vec<String>>) -> Vec<String> {
    (1..=path.len())
        .rev()
        .map(|n| path[..n].to_vec())
        .find(|p| modules.contains(p))
        .unwrap_or_default()
}

struct Graph {
    modules: BTreeSet<Vec<String>>,
    edges: Vec<(Vec<String>, Vec<String>, Edge)>,
}

fn graph(src: &Path) -> Graph {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    files.sort();
    let modules: BTreeSet<Vec<String>> = files
        .iter()
        .filter(|f| !f.ends_with("main.rs"))
        .map(|f| module_of(src, f))
        .collect();
    let mut edges = Vec::new();
    for f in files.iter().filter(|f| !f.ends_with("main.rs")) {
        let from = module_of(src, f);
        let text = std::fs::read_to_string(f).unwrap();
        for e in crate_paths(f, &text) {
            let to = target_module(&e.path, &modules);
            edges.push((from.clone(), to, e));
        }
    }
    Graph { modules, edges }
}

/// What is wrong with the graph, one line per fault.
fn faults(g: &Graph) -> Vec<String> {
    let mut out = Vec::new();
    for (from, to, e) in &g.edges {
        let at = format!(
            "{}:{}: `crate::{}`",
            e.file.display(),
            e.line,
            e.path.join("::")
        );
        if from.is_empty() {
            continue; // lib.rs: the module list and the public API
        }
        let Some(from_rank) = rank(&from[0]) else {
            out.push(format!("{at}: file outside every layer ({})", from[0]));
            continue;
        };
        if to.is_empty() {
            out.push(format!(
                "{at}: goes through the crate root's re-exports; name the layer's module"
            ));
            continue;
        }
        let Some(to_rank) = rank(&to[0]) else {
            out.push(format!("{at}: names a module outside every layer"));
            continue;
        };
        if from[0] != to[0] && to_rank >= from_rank {
            out.push(format!(
                "{at}: layer `{}` (rank {from_rank}) imports layer `{}` (rank {to_rank}); \
                 a layer imports only lower ranks",
                from[0], to[0]
            ));
        }
    }
    out.extend(cycles(g));
    out
}

/// Cycles among modules (module A imports B imports … A), each named by
/// one of its edges.
fn cycles(g: &Graph) -> Vec<String> {
    let mut adj: BTreeMap<&Vec<String>, BTreeMap<&Vec<String>, &Edge>> = BTreeMap::new();
    for (from, to, e) in &g.edges {
        // A module's own items, and a parent's `mod` lines, are not edges.
        if from == to || from.is_empty() || to.is_empty() || to.starts_with(from) {
            continue;
        }
        adj.entry(from).or_default().entry(to).or_insert(e);
    }
    // Depth-first search with colours; each back edge closes a cycle.
    let mut colour: BTreeMap<&Vec<String>, u8> = BTreeMap::new();
    let mut stack: Vec<&Vec<String>> = Vec::new();
    let mut out = Vec::new();
    fn visit<'a>(
        m: &'a Vec<String>,
        adj: &BTreeMap<&'a Vec<String>, BTreeMap<&'a Vec<String>, &'a Edge>>,
        colour: &mut BTreeMap<&'a Vec<String>, u8>,
        stack: &mut Vec<&'a Vec<String>>,
        out: &mut Vec<String>,
    ) {
        colour.insert(m, 1);
        stack.push(m);
        if let Some(next) = adj.get(m) {
            for (&n, e) in next {
                match colour.get(n).copied().unwrap_or(0) {
                    0 => visit(n, adj, colour, stack, out),
                    1 => {
                        let pos = stack.iter().position(|s| *s == n).unwrap();
                        let names: Vec<String> =
                            stack[pos..].iter().map(|s| s.join("::")).collect();
                        out.push(format!(
                            "{}:{}: `crate::{}` closes the cycle {} -> {}",
                            e.file.display(),
                            e.line,
                            e.path.join("::"),
                            names.join(" -> "),
                            n.join("::")
                        ));
                    }
                    _ => {}
                }
            }
        }
        stack.pop();
        colour.insert(m, 2);
    }
    for m in &g.modules {
        if colour.get(m).copied().unwrap_or(0) == 0 {
            visit(m, &adj, &mut colour, &mut stack, &mut out);
        }
    }
    out
}

fn src_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn no_upward_import_and_no_cycle() {
    let g = graph(&src_dir());
    // The check must have seen the tree: every layer has a folder, and the
    // layers use one another.
    for (layer, _) in LAYERS {
        assert!(
            g.modules.contains(&vec![layer.to_string()]),
            "layer `{layer}` has no src/{layer}/mod.rs"
        );
    }
    let crossing = g
        .edges
        .iter()
        .filter(|(f, t, _)| !f.is_empty() && !t.is_empty() && f[0] != t[0]);
    assert!(
        crossing.count() > 50,
        "too few imports between layers found: the parser is broken"
    );
    let f = faults(&g);
    assert!(
        f.is_empty(),
        "{} layer fault(s):\n{}",
        f.len(),
        f.join("\n")
    );
}

#[test]
fn every_file_is_in_a_layer() {
    let mut files = Vec::new();
    rust_files(&src_dir(), &mut files);
    for f in files {
        let m = module_of(&src_dir(), &f);
        let top = f.ends_with("main.rs") || m.is_empty();
        assert!(
            top || rank(&m[0]).is_some(),
            "{} is in no layer of ARCHITECTURE.md",
            f.display()
        );
    }
}

/// The checker itself, on a made-up tree: an upward import and a cycle are
/// found and named, comments and strings are not read as imports.
#[test]
fn the_checker_finds_planted_faults() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    let write = |p: &str, s: &str| {
        let p = src.join(p);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, s).unwrap();
    };
    for (layer, _) in LAYERS {
        write(&format!("{layer}/mod.rs"), "pub mod a;\npub mod b;\n");
        write(&format!("{layer}/a.rs"), "");
        write(&format!("{layer}/b.rs"), "");
    }
    // An upward import inside a use tree, and one in a code path.
    write(
        "field/a.rs",
        "use crate::core::{config::Config, error};\nuse crate::{intake::a, method::{b, a::X}};\n",
    );
    write("core/b.rs", "fn f() { let _ = crate::mesh::a::build(); }\n");
    // A cycle within a layer.
    write("method/a.rs", "use crate::method::b::Y;\n");
    write("method/b.rs", "use crate::method::a::Z;\n");
    // Not imports: a comment, a doc link, a string.
    write(
        "mesh/a.rs",
        "// crate::stream::x\n/// [`crate::stream::y`]\nconst S: &str = \"crate::phantom\";\n",
    );
    let g = graph(src);
    let f = faults(&g);
    let has = |needle: &str| f.iter().any(|l| l.contains(needle));
    assert!(
        has(
            "field/a.rs:2: `crate::intake::a`: layer `field` (rank 1) imports layer `intake` (rank 1)"
        ),
        "{f:#?}"
    );
    assert!(
        has("field/a.rs:2: `crate::method::a::X`: layer `field`"),
        "{f:#?}"
    );
    assert!(has("field/a.rs:2: `crate::method::b`"), "{f:#?}");
    assert!(has("core/b.rs:1: `crate::mesh::a::build`"), "{f:#?}");
    assert!(
        has("closes the cycle method::a -> method::b -> method::a"),
        "{f:#?}"
    );
    assert!(!f.iter().any(|l| l.contains("mesh/a.rs")), "{f:#?}");
    assert!(
        !f.iter().any(|l| l.contains("crate::core::config")),
        "{f:#?}"
    );
    assert_eq!(f.len(), 5, "{f:#?}");
}

/// `ARCHITECTURE.md`'s file table matches the tree: every source file has
/// its line, and every source file it names exists.
#[test]
fn the_architecture_file_table_matches_the_tree() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let doc = std::fs::read_to_string(root.join("ARCHITECTURE.md")).unwrap();
    let mut files = Vec::new();
    rust_files(&src_dir(), &mut files);
    let mut missing = Vec::new();
    for f in &files {
        let rel = f
            .strip_prefix(root)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        if !doc.contains(&format!("| `{rel}`")) {
            missing.push(rel);
        }
    }
    assert!(
        missing.is_empty(),
        "ARCHITECTURE.md has no line for {missing:?}"
    );
    let mut gone = Vec::new();
    for (i, _) in doc.match_indices("`src/") {
        let rest = &doc[i + 1..];
        let end = rest.find('`').unwrap();
        let path = &rest[..end];
        if path.ends_with(".rs") && !path.contains('*') && !root.join(path).is_file() {
            gone.push(path.to_string());
        }
    }
    assert!(
        gone.is_empty(),
        "ARCHITECTURE.md names files that do not exist: {gone:?}"
    );
}
