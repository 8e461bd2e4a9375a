//! The modules of each crate form layers: no import cycle between the modules of one folder, at
//! any depth. A module `A` uses a sibling `B` when any file of `A` names `crate::…::B` or
//! `super::B` (in `use` or in code), outside `#[cfg(test)]` parts. `lib.rs` and `main.rs` are the
//! roots and may name anything.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A module by its path from the crate root, e.g. `["paper", "tables"]`.
type ModulePath = Vec<String>;

struct Crate {
    /// Every module with the files that make it up (a folder module: `mod.rs` and its children).
    files: BTreeMap<ModulePath, PathBuf>,
}

impl Crate {
    fn read(src: &Path) -> Self {
        let mut files = BTreeMap::new();
        collect(src, &mut Vec::new(), &mut files);
        Self { files }
    }

    /// The modules each module names, as absolute paths (only those that exist).
    fn references(&self) -> BTreeMap<ModulePath, BTreeSet<ModulePath>> {
        let known: BTreeSet<&ModulePath> = self.files.keys().collect();
        let mut uses = BTreeMap::new();
        for (module, file) in &self.files {
            let text = code_of(&std::fs::read_to_string(file).unwrap());
            let mut named = BTreeSet::new();
            for path in paths_in(&text) {
                let base = match path.first().map(String::as_str) {
                    Some("crate") => Vec::new(),
                    Some("super") => module[..module.len() - 1].to_vec(),
                    Some("self") => module.clone(),
                    _ => continue,
                };
                let mut absolute = base;
                absolute.extend(path[1..].iter().cloned());
                // The longest prefix that is a module.
                if let Some(len) = (1..=absolute.len())
                    .rev()
                    .find(|&len| known.contains(&absolute[..len].to_vec()))
                {
                    named.insert(absolute[..len].to_vec());
                }
            }
            uses.insert(module.clone(), named);
        }
        uses
    }

    /// Each cycle among siblings, as the sorted names of its members with their folder.
    fn cycles(&self) -> Vec<String> {
        let references = self.references();
        let folders: BTreeSet<ModulePath> = self
            .files
            .keys()
            .map(|m| m[..m.len() - 1].to_vec())
            .collect();
        let mut cycles = Vec::new();
        for folder in folders {
            let siblings: Vec<&ModulePath> = self
                .files
                .keys()
                .filter(|m| m.len() == folder.len() + 1 && m.starts_with(&folder))
                .collect();
            // Sibling `a` uses sibling `b` if anything inside `a` names anything inside `b`.
            let mut edges: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
            for (from, named) in &references {
                let Some(a) = siblings.iter().find(|s| from.starts_with(s)) else {
                    continue;
                };
                for to in named {
                    if let Some(b) = siblings.iter().find(|s| to.starts_with(s))
                        && a != b
                    {
                        edges
                            .entry(a.last().unwrap())
                            .or_default()
                            .insert(b.last().unwrap());
                    }
                }
            }
            for component in strongly_connected(&edges) {
                cycles.push(format!(
                    "{}::{{{}}}",
                    folder.join("::"),
                    component.join(", ")
                ));
            }
        }
        cycles
    }
}

fn collect(dir: &Path, prefix: &mut ModulePath, files: &mut BTreeMap<ModulePath, PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().collect();
    entries.sort_by_key(|e| e.file_name());
    for entry in entries {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            prefix.push(name);
            if path.join("mod.rs").exists() {
                files.insert(prefix.clone(), path.join("mod.rs"));
            }
            collect(&path, prefix, files);
            prefix.pop();
        } else if let Some(stem) = name.strip_suffix(".rs")
            && !(prefix.is_empty() && (stem == "lib" || stem == "main"))
            && stem != "mod"
        {
            let mut module = prefix.clone();
            module.push(stem.to_owned());
            files.insert(module, path);
        }
    }
}

/// The text without line comments and without everything from the first `#[cfg(test)]` on.
fn code_of(text: &str) -> String {
    let text = text.split("#[cfg(test)]").next().unwrap_or("");
    text.lines()
        .map(|line| line.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every path that starts with `crate`, `super` or `self`, with `use` groups expanded one level:
/// `crate::{a, b::c}` gives `crate::a` and `crate::b::c`.
fn paths_in(text: &str) -> Vec<Vec<String>> {
    let mut paths = Vec::new();
    let is_word = |c: char| c.is_alphanumeric() || c == '_';
    let bytes: Vec<char> = text.chars().collect();
    let mut i = 0;
    while i < bytes.len() {
        let starts_word = i == 0 || !is_word(bytes[i - 1]);
        let rest: String = bytes[i..bytes.len().min(i + 6)].iter().collect();
        let head = ["crate", "super", "self"]
            .into_iter()
            .find(|h| starts_word && rest.starts_with(h) && rest[h.len()..].starts_with(':'));
        let Some(head) = head else {
            i += 1;
            continue;
        };
        let mut path = vec![head.to_owned()];
        let mut j = i + head.len();
        loop {
            let tail: String = bytes[j..bytes.len().min(j + 2)].iter().collect();
            if tail != "::" {
                break;
            }
            j += 2;
            if bytes.get(j) == Some(&'{') {
                let close = (j..bytes.len())
                    .find(|&k| bytes[k] == '}')
                    .unwrap_or(bytes.len());
                let group: String = bytes[j + 1..close].iter().collect();
                for item in group.split(',') {
                    let mut expanded = path.clone();
                    expanded.extend(
                        item.split("::")
                            .map(|s| s.trim().split_whitespace().next().unwrap_or("").to_owned())
                            .filter(|s| !s.is_empty() && s.chars().all(is_word)),
                    );
                    paths.push(expanded);
                }
                path.clear();
                j = close;
                break;
            }
            let start = j;
            while j < bytes.len() && is_word(bytes[j]) {
                j += 1;
            }
            path.push(bytes[start..j].iter().collect());
        }
        if !path.is_empty() {
            paths.push(path);
        }
        i = j.max(i + 1);
    }
    paths
}

/// Tarjan's strongly connected components of more than one node, each sorted.
fn strongly_connected<'a>(edges: &BTreeMap<&'a str, BTreeSet<&'a str>>) -> Vec<Vec<&'a str>> {
    struct Search<'a, 'e> {
        edges: &'e BTreeMap<&'a str, BTreeSet<&'a str>>,
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        components: Vec<Vec<&'a str>>,
    }
    impl<'a> Search<'a, '_> {
        fn visit(&mut self, v: &'a str) {
            let n = self.index.len();
            self.index.insert(v, n);
            self.low.insert(v, n);
            self.stack.push(v);
            for &w in self.edges.get(v).into_iter().flatten() {
                if !self.index.contains_key(w) {
                    self.visit(w);
                    let low = self.low[v].min(self.low[w]);
                    self.low.insert(v, low);
                } else if self.stack.contains(&w) {
                    let low = self.low[v].min(self.index[w]);
                    self.low.insert(v, low);
                }
            }
            if self.low[v] == self.index[v] {
                let at = self.stack.iter().rposition(|&x| x == v).unwrap();
                let mut component = self.stack.split_off(at);
                if component.len() > 1 {
                    component.sort();
                    self.components.push(component);
                }
            }
        }
    }
    let mut search = Search {
        edges,
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        components: Vec::new(),
    };
    let nodes: BTreeSet<&str> = edges
        .iter()
        .flat_map(|(a, bs)| std::iter::once(*a).chain(bs.iter().copied()))
        .collect();
    for v in nodes {
        if !search.index.contains_key(v) {
            search.visit(v);
        }
    }
    search.components
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn no_crate_has_an_import_cycle_between_its_modules() {
    for name in ["domains", "solvers", "harness"] {
        let cycles = Crate::read(&workspace().join(name).join("src")).cycles();
        assert!(cycles.is_empty(), "{name} has import cycles: {cycles:?}");
    }
}

#[test]
fn the_check_finds_a_cycle_between_siblings_and_inside_a_folder() {
    let dir = std::env::temp_dir().join(format!("module-layers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("outer")).unwrap();
    let write = |path: &str, text: &str| std::fs::write(dir.join(path), text).unwrap();
    write("lib.rs", "pub mod a;\npub mod b;\npub mod outer;\n");
    write("a.rs", "use crate::b::Thing;\n");
    write(
        "b.rs",
        "pub fn f() { crate::a::g(); }\n#[cfg(test)]\nuse crate::outer::x;\n",
    );
    write("outer/mod.rs", "mod x;\nmod y;\n");
    write("outer/x.rs", "use super::{y::Y, z};\n");
    write(
        "outer/y.rs",
        "// use super::x;\npub fn h() { super::x::k() }\n",
    );
    let cycles = Crate::read(&dir).cycles();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(cycles, ["::{a, b}", "outer::{x, y}"]);
}
