//! What the docs name exists: the README, `docs/*.md` and the READMEs of the
//! controller library and the Cortex-M example are read, and every name of
//! the tree in them is looked up in the repository's source folders (this
//! crate sits beside all of them). Three kinds of name are checked:
//!
//! 1. **Rust paths** of the workspace's crates, anywhere in a doc:
//!    `pepper_core::a::b::C::d` (also `pepper_formats`, `pepper_agent`,
//!    `pepper_visual`, `pepper_sim`, `pepper_sim_cli`, `model_export`; a
//!    trailing `::{x, y}` group is checked name by name). From the crate's
//!    `src/lib.rs`, each segment is a module while it can be: the current
//!    module file declares `mod a` and `a.rs` or `a/mod.rs` exists beside it
//!    (beside `lib.rs`/`mod.rs`, else in the folder named after the file).
//!    The first segment that is not a module must be an item the module file
//!    declares (`fn`, `struct`, `enum`, `const`, `static`, `type`, `trait`,
//!    `union`, `macro_rules!`, with or without `pub`, also inside a macro's
//!    body) or re-exports (a `pub use` statement naming it). Segments after
//!    the item (a method, a variant, an associated constant) must occur as a
//!    word in that module file or, for a re-exported item, in a file of the
//!    module's folder: a typo or a removed name fails, a member of another
//!    type of the same name there would pass.
//! 2. **File paths** in inline code spans outside fenced blocks (`` `agent/core/src/cloud.rs` ``,
//!    `` `scripts/fuzz.sh` ``, `` `docs/protocol.md` ``, folders ending in `/`),
//!    and relative link targets (`[x](../../docs/protocol.md)`): a span is a
//!    path when it has a `/`, no whitespace and no placeholder characters
//!    (`<>*{}$|` or `...`), and its first segment is an entry of the
//!    repository's root or of the doc's own folder; it must exist relative
//!    to the doc's folder or to the root.
//! 3. **The README's data path** (the block under "The data path"): every
//!    `name.rs` and `name/` in it names a file or folder. A name with two or
//!    more `/` is a path from the root (`agent/src/link/`,
//!    `formats/src/spool.rs`). A folder `name/` is looked up in
//!    `agent/core/src/` (the block's default), else in the last folder named
//!    before it (`learned/` after `policy/`). A file (`canny.rs`,
//!    `record/recorder.rs`) is looked up in the last folder named or one of
//!    its parents, else in `agent/core/src/`.
//!
//! Each failure names the doc, the line and the name.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The workspace's library crates and their roots, relative to the
/// repository root. Longer names first: `pepper_sim_cli` before `pepper_sim`.
const CRATES: &[(&str, &str)] = &[
    ("pepper_sim_cli", "boards/sim/cli/src/lib.rs"),
    ("pepper_formats", "formats/src/lib.rs"),
    ("pepper_visual", "visual/src/lib.rs"),
    ("pepper_agent", "agent/src/lib.rs"),
    ("pepper_core", "agent/core/src/lib.rs"),
    ("pepper_sim", "boards/sim/src/lib.rs"),
    ("model_export", "model_export/src/lib.rs"),
];

/// The data path's default folder.
const CORE_SRC: &str = "agent/core/src";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits in the repository root")
        .to_path_buf()
}

/// The docs to check, relative to the root.
fn docs(root: &Path) -> Vec<PathBuf> {
    let mut v = vec![
        PathBuf::from("README.md"),
        PathBuf::from("boards/controller-py/README.md"),
        PathBuf::from("agent/core/cortex-m-example/README.md"),
    ];
    let mut in_docs: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/ exists")
        .map(|e| e.expect("a docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .map(|p| PathBuf::from("docs").join(p.file_name().unwrap()))
        .collect();
    in_docs.sort();
    v.extend(in_docs);
    v
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// `true` when `word` occurs in `text` not as part of a longer identifier.
fn has_word(text: &str, word: &str) -> bool {
    text.match_indices(word).any(|(i, _)| {
        let before = text[..i].chars().next_back();
        let after = text[i + word.len()..].chars().next();
        !before.is_some_and(is_ident) && !after.is_some_and(is_ident)
    })
}

/// The 1-based line of byte offset `at`.
fn line_of(text: &str, at: usize) -> usize {
    text[..at].matches('\n').count() + 1
}

/// Rust paths of the workspace's crates in `text`: (byte offset, crate,
/// segments after the crate). A `::{a, b}` group yields one path per name.
fn rust_paths(text: &str) -> Vec<(usize, &'static str, Vec<String>)> {
    let mut out = Vec::new();
    for &(krate, _) in CRATES {
        for (at, _) in text.match_indices(krate) {
            let before = text[..at].chars().next_back();
            let rest = &text[at + krate.len()..];
            if before.is_some_and(is_ident) || !rest.starts_with("::") {
                continue;
            }
            let mut segs = Vec::new();
            let mut rest = rest;
            while let Some(r) = rest.strip_prefix("::") {
                let len = r.find(|c: char| !is_ident(c)).unwrap_or(r.len());
                if len == 0 {
                    // `::{a, b}`: one path per name of the group.
                    if let Some(group) = r.strip_prefix('{').and_then(|g| g.split('}').next()) {
                        for name in group.split(',').map(str::trim) {
                            if !name.is_empty() && name.chars().all(is_ident) && name != "self" {
                                let mut s = segs.clone();
                                s.push(name.to_string());
                                out.push((at, krate, s));
                            }
                        }
                        segs.clear();
                    }
                    break;
                }
                segs.push(r[..len].to_string());
                rest = &r[len..];
            }
            if !segs.is_empty() {
                out.push((at, krate, segs));
            }
        }
    }
    out
}

/// The file of module `name` declared in module file `file`, if it is one.
fn child_module(file: &Path, name: &str) -> Option<PathBuf> {
    let text = std::fs::read_to_string(file).ok()?;
    let declared = text.match_indices(&format!("mod {name}")).any(|(i, _)| {
        let after = text[i + 4 + name.len()..].trim_start().chars().next();
        let before = text[..i].chars().next_back();
        !before.is_some_and(is_ident) && matches!(after, Some(';') | Some('{'))
    });
    if !declared {
        return None;
    }
    let stem = file.file_stem()?.to_str()?;
    let dir = if matches!(stem, "lib" | "mod" | "main") {
        file.parent()?.to_path_buf()
    } else {
        file.parent()?.join(stem)
    };
    [
        dir.join(format!("{name}.rs")),
        dir.join(name).join("mod.rs"),
    ]
    .into_iter()
    .find(|p| p.is_file())
    // An inline `mod name { ... }`: its items are in this file.
    .or_else(|| {
        text.contains(&format!("mod {name} {{"))
            .then(|| file.to_path_buf())
    })
}

/// The `.rs` files of module file `file`'s folder and below (for `lib.rs`
/// or `mod.rs` the folder it is in; else the folder named after it).
fn module_folder(file: &Path) -> Vec<PathBuf> {
    let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    let dir = match file.parent() {
        Some(p) if matches!(stem, "lib" | "mod" | "main") => p.to_path_buf(),
        Some(p) => p.join(stem),
        None => return Vec::new(),
    };
    let mut out = Vec::new();
    let mut todo = vec![dir];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                todo.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out
}

/// `true` when module file text `text` declares or re-exports `name`.
fn declares_item(text: &str, name: &str) -> bool {
    const KINDS: &[&str] = &[
        "fn ",
        "struct ",
        "enum ",
        "const ",
        "static ",
        "type ",
        "trait ",
        "union ",
        "macro_rules! ",
    ];
    const PREFIXES: &[&str] = &[
        "pub(crate) ",
        "pub(super) ",
        "pub ",
        "const ",
        "async ",
        "unsafe ",
        "extern \"C\" ",
    ];
    let declared = text.lines().any(|line| {
        let mut l = line.trim_start();
        while let Some(p) = PREFIXES.iter().find(|p| l.starts_with(**p)) {
            // `const fn` is a prefix, `const NAME` a kind: try the kind first.
            if *p == "const " && !l["const ".len()..].starts_with("fn ") {
                break;
            }
            l = &l[p.len()..];
        }
        KINDS.iter().any(|k| {
            l.strip_prefix(k).is_some_and(|r| {
                r.strip_prefix(name)
                    .is_some_and(|after| !after.starts_with(is_ident))
            })
        })
    });
    let reexported = text.match_indices("pub use ").any(|(i, _)| {
        let stmt = text[i..].split(';').next().unwrap_or("");
        has_word(stmt, name)
    });
    declared || reexported
}

/// Resolves `krate::segs` against the source tree; `Err` says what is missing.
fn resolve(root: &Path, krate: &str, segs: &[String]) -> Result<(), String> {
    let lib = CRATES.iter().find(|(k, _)| *k == krate).unwrap().1;
    let mut file = root.join(lib);
    for (i, seg) in segs.iter().enumerate() {
        if let Some(child) = child_module(&file, seg) {
            file = child;
            continue;
        }
        let text = read(&file);
        let rel = file
            .strip_prefix(root)
            .unwrap_or(&file)
            .display()
            .to_string();
        if !declares_item(&text, seg) {
            return Err(format!("no module or item `{seg}` in {rel}"));
        }
        let members = &segs[i + 1..];
        let named = |m: &String| {
            has_word(&text, m) || module_folder(&file).iter().any(|f| has_word(&read(f), m))
        };
        if let Some(m) = members.iter().find(|m| !named(m)) {
            return Err(format!(
                "`{m}` (a member of `{seg}`) is not named in {rel} or its folder"
            ));
        }
        return Ok(());
    }
    Ok(())
}

/// The doc without its fenced code blocks (lines kept, as blank lines).
fn prose(text: &str) -> String {
    let mut fenced = false;
    text.lines()
        .map(|l| {
            if l.trim_start().starts_with("```") {
                fenced = !fenced;
                ""
            } else if fenced {
                ""
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Entries of a folder (names), for telling paths from other code spans.
fn entries(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n != "target" && (!n.starts_with('.') || n == ".ci"))
                .collect()
        })
        .unwrap_or_default()
}

/// Repository paths named in `text`, a doc whose folder and the root have the
/// entries `known_roots`: (byte offset in the prose, path).
fn file_paths(text: &str, known_roots: &BTreeSet<String>) -> Vec<(usize, String)> {
    let text = prose(text);
    let mut out = Vec::new();
    let mut offset = 0;
    for (i, part) in text.split('`').enumerate() {
        let at = offset;
        offset += part.len() + 1;
        if i % 2 == 1 {
            out.push((at, part.to_string()));
        }
    }
    for (at, _) in text.match_indices("](") {
        let target = text[at + 2..].split(')').next().unwrap_or("");
        let target = target.split('#').next().unwrap_or("");
        if !target.is_empty() && !target.contains(':') {
            out.push((at, target.to_string()));
        }
    }
    out.retain(|(_, p)| {
        let first = p.trim_start_matches("../").split('/').next().unwrap_or("");
        p.contains('/')
            && !p.contains(char::is_whitespace)
            && !p.contains(|c| "<>*{}$|".contains(c))
            && !p.contains("...")
            && !p.starts_with('/')
            && (p.starts_with("../") || known_roots.contains(first))
    });
    out
}

/// The `name.rs` and `name/` tokens of the README's data-path block that do
/// not exist, with their line in the README.
fn data_path_misses(root: &Path, readme: &str) -> Vec<(usize, String)> {
    let start = readme
        .find("### The data path")
        .expect("the README has a section `### The data path`");
    let open = start + readme[start..].find("```text\n").expect("a ```text block") + 8;
    let len = readme[open..].find("```").expect("the block is closed");
    let block = &readme[open..open + len];
    let core = root.join(CORE_SRC);
    let mut last_dir = core.clone();
    let mut misses = Vec::new();
    let mut offset = open;
    for line in block.split('\n') {
        for raw in line.split(|c: char| c.is_whitespace() || "(),;:".contains(c)) {
            let tok = raw.trim_end_matches('.');
            let is_dir = tok.ends_with('/') && tok.len() > 1;
            if !(tok.ends_with(".rs") || is_dir)
                || !tok.starts_with(|c: char| c.is_ascii_lowercase())
            {
                continue;
            }
            let found = if tok.matches('/').count() > 1 {
                // From the root: agent/src/link/, formats/src/spool.rs.
                Some(root.join(tok)).filter(|p| p.exists())
            } else if is_dir {
                [core.join(tok), last_dir.join(tok)]
                    .into_iter()
                    .find(|p| p.is_dir())
            } else {
                // canny.rs, serve.rs, record/recorder.rs
                last_dir
                    .ancestors()
                    .take_while(|a| a.starts_with(root))
                    .map(|a| a.join(tok))
                    .chain([core.join(tok)])
                    .find(|p| p.is_file())
            };
            match found {
                Some(p) if is_dir => last_dir = p,
                Some(_) => {}
                None => misses.push((line_of(readme, offset), tok.to_string())),
            }
        }
        offset += line.len() + 1;
    }
    misses
}

/// Everything `doc` (relative to `root`) names that does not exist.
fn stale_names(root: &Path, doc: &Path, text: &str) -> Vec<String> {
    let name = doc.display();
    let doc_dir = root.join(doc).parent().unwrap().to_path_buf();
    let mut known = entries(root);
    known.extend(entries(&doc_dir));
    let mut bad = Vec::new();
    for (at, krate, segs) in rust_paths(text) {
        if let Err(why) = resolve(root, krate, &segs) {
            let path = format!("{krate}::{}", segs.join("::"));
            bad.push(format!("{name}:{}: `{path}`: {why}", line_of(text, at)));
        }
    }
    let prose_text = prose(text);
    for (at, p) in file_paths(text, &known) {
        if !doc_dir.join(&p).exists() && !root.join(&p).exists() {
            bad.push(format!(
                "{name}:{}: `{p}` does not exist",
                line_of(&prose_text, at)
            ));
        }
    }
    bad
}

#[test]
fn every_path_the_docs_name_exists() {
    let root = root();
    let mut bad = Vec::new();
    let mut checked = 0;
    for doc in docs(&root) {
        let text = read(&root.join(&doc));
        checked += rust_paths(&text).len();
        bad.extend(stale_names(&root, &doc, &text));
    }
    assert!(
        checked > 20,
        "only {checked} Rust paths found: is the scanner broken?"
    );
    assert!(
        bad.is_empty(),
        "names in the docs that the tree does not have:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_readme_data_path_names_files_that_exist() {
    let root = root();
    let readme = read(&root.join("README.md"));
    let misses = data_path_misses(&root, &readme);
    assert!(
        misses.is_empty(),
        "README.md's data path names files that do not exist:\n{}",
        misses
            .iter()
            .map(|(l, t)| format!("README.md:{l}: {t}"))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

/// The checker itself: names that existed before the restructure (issue 21)
/// are reported, the names that replaced them are not.
#[test]
fn the_checker_reports_stale_names() {
    let root = root();
    let doc = Path::new("docs/planted.md");
    let stale = "The code is `agent/src/runtime/`; the camera is \
        `pepper_agent::runtime::capture::Camera`, the model file \
        `pepper_agent::model_file`, the policy `pepper_core::policy::select::Policy`, \
        a method `pepper_core::policy::learned::select::Policy::stepp`, \
        framing in `agent/core/src/protocol/frame.rs`, see [the spec](../docs/protocl.md), \
        and `pepper_formats::model_file::{ModelFile, ModelView}`.\n";
    let bad = stale_names(&root, doc, stale);
    for name in [
        "agent/src/runtime/",
        "pepper_agent::runtime::capture::Camera",
        "pepper_agent::model_file",
        "pepper_core::policy::select::Policy",
        "Policy::stepp",
        "agent/core/src/protocol/frame.rs",
        "../docs/protocl.md",
        "pepper_formats::model_file::ModelView",
    ] {
        assert!(
            bad.iter().any(|b| b.contains(name)),
            "{name} not reported; reports: {bad:#?}"
        );
    }
    assert_eq!(bad.len(), 8, "{bad:#?}");
    let fresh = "The code is `agent/src/capture/`; the camera is \
        `pepper_agent::capture::Camera`, the model file `pepper_formats::model_file`, \
        the policy `pepper_core::policy::learned::select::Policy::step`, framing in \
        `agent/core/src/protocol/framing.rs`, see [the spec](../docs/protocol.md), \
        `pepper_formats::model_file::{ModelFile, ModelFileError}`, `pepper_core::model::DEFAULT_CONVENTIONS` \
        (a re-export) and `pepper_core::policy::learned::model::Inputs::NAMES` (from a macro).\n";
    let bad = stale_names(&root, doc, fresh);
    assert!(bad.is_empty(), "{bad:#?}");
    let readme = "### The data path\n\n```text\n segmentation   segment/ (canny.rs, pipeline.rs)\n \
        messages       protocol/ (messages.rs, frame.rs)\n the talk       agent/src/conversation/ (agent.rs; serve.rs)\n```\n";
    let misses: Vec<String> = data_path_misses(&root, readme)
        .into_iter()
        .map(|m| m.1)
        .collect();
    assert_eq!(misses, ["pipeline.rs", "frame.rs", "agent.rs"]);
}
