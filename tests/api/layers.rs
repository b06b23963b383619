//! The layers of `src/`: every module names only layers below its own, and only
//! the external crates its layer may use. The checker is a pure function over a
//! file's path and text, so synthetic files test it too.
//!
//! | folder         | layer   | rank | may name                        |
//! |----------------|---------|------|---------------------------------|
//! | `src/model/`   | model   | 0    | nothing of the crate            |
//! | `src/domain/`  | domain  | 1    | model                           |
//! | `src/store/`   | store   | 2    | domain, model                   |
//! | `src/service/` | service | 3    | store, domain, model            |
//! | `src/worker/`  | worker  | 3    | store, domain, model (no service) |
//! | `src/http/`    | http    | 4    | service, domain, model          |
//!
//! `src/lib.rs`, `main.rs`, `startup.rs` and `config.rs` are the top: they may
//! name anything, and nothing below names them. Any other file has no layer and
//! fails, so a new module is placed deliberately. `src/<layer>.rs`, the module
//! file of a layer's folder, belongs to that layer.
//!
//! Detection is rough on purpose: comments and string literals are blanked, then
//! paths are read from the tokens: `crate::x`, `caisson_watch::x`, groups
//! `crate::{x, y::{..}}`, `super::` chains resolved against the module path (the
//! file's, plus any inline `mod name { .. }` around them), and external crates at
//! an identifier boundary (`sqlx::`, `use sqlx`, `extern crate sqlx`).

use std::fmt;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Layer {
    Model,
    Domain,
    Store,
    Service,
    Worker,
    Http,
    /// `lib.rs`, `main.rs`, `startup.rs`, `config.rs`, and whatever the crate root
    /// declares besides the layers.
    Top,
}

use Layer::*;

impl Layer {
    fn of_module(name: &str) -> Self {
        match name {
            "model" => Model,
            "domain" => Domain,
            "store" => Store,
            "service" => Service,
            "worker" => Worker,
            "http" => Http,
            _ => Top,
        }
    }

    /// The layer of a file under `src/`, by its path from the crate's folder.
    fn of_file(path: &str) -> Option<Self> {
        let path = path.strip_prefix("src/")?;
        match path {
            "lib.rs" | "main.rs" | "startup.rs" | "config.rs" => return Some(Top),
            _ => {}
        }
        let first = match path.split_once('/') {
            Some((folder, _)) => folder,
            None => path.strip_suffix(".rs")?,
        };
        match Self::of_module(first) {
            Top => None,
            layer => Some(layer),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Model => "model",
            Domain => "domain",
            Store => "store",
            Service => "service",
            Worker => "worker",
            Http => "http",
            Top => "top",
        }
    }

    fn rank(self) -> u8 {
        match self {
            Model => 0,
            Domain => 1,
            Store => 2,
            Service | Worker => 3,
            Http => 4,
            Top => 5,
        }
    }

    /// The layers whose modules this layer's modules may name.
    fn may_name(self) -> &'static [Layer] {
        match self {
            Model => &[Model],
            Domain => &[Domain, Model],
            Store => &[Store, Domain, Model],
            Service => &[Service, Store, Domain, Model],
            Worker => &[Worker, Store, Domain, Model],
            Http => &[Http, Service, Domain, Model],
            Top => &[Model, Domain, Store, Service, Worker, Http, Top],
        }
    }

    /// The external crates this layer may not use.
    fn banned_crates(self) -> &'static [&'static str] {
        // The model's; the domain's is all but the first: the domain derives its
        // types' OpenAPI schemas, the model leaves its to http/model_schemas.rs.
        const NO_WEB: &[&str] = &[
            "utoipa",
            "tokio",
            "axum",
            "sqlx",
            "libsqlite3_sys",
            "reqwest",
            "tower",
            "tower_http",
            "hyper",
            "utoipa_axum",
        ];
        match self {
            Model => NO_WEB,
            Domain => &NO_WEB[1..],
            Store => &[
                "axum",
                "tower",
                "tower_http",
                "hyper",
                "reqwest",
                "utoipa_axum",
            ],
            Service => &[
                "sqlx",
                "libsqlite3_sys",
                "axum",
                "tower",
                "tower_http",
                "hyper",
                "utoipa_axum",
            ],
            Worker => &[
                "sqlx",
                "libsqlite3_sys",
                "axum",
                "tower",
                "tower_http",
                "utoipa_axum",
            ],
            Http => &["sqlx", "libsqlite3_sys"],
            Top => &[],
        }
    }
}

impl fmt::Display for Layer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} (rank {})", self.name(), self.rank())
    }
}

#[derive(Debug, PartialEq)]
struct Violation {
    file: String,
    line: usize,
    /// The path as written, say `crate::{domain, http}`.
    import: String,
    why: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.import.is_empty() {
            write!(f, "{}: {}", self.file, self.why)
        } else {
            write!(
                f,
                "{}:{}: `{}`: {}",
                self.file, self.line, self.import, self.why
            )
        }
    }
}

/// Every back-edge in the file at `path` (from the crate's folder, `src/...`)
/// whose source is `text`.
fn check(path: &str, text: &str) -> Vec<Violation> {
    let Some(layer) = Layer::of_file(path) else {
        return vec![Violation {
            file: path.into(),
            line: 0,
            import: String::new(),
            why: "has no layer (place it in a layer's folder, or in lib.rs, main.rs, startup.rs \
                  or config.rs)"
                .into(),
        }];
    };
    let code = blank_comments_and_strings(text);
    let toks = tokens(&code);
    let file_module = module_path(path);
    let mut found = Vec::new();
    let mut violation = |at: usize, end: usize, why: String| {
        found.push(Violation {
            file: path.into(),
            line: code[..toks[at].start].matches('\n').count() + 1,
            import: code[toks[at].start..toks[end].end]
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" "),
            why,
        });
    };
    // Inline `mod name {` blocks around the current token, with the depth of their braces.
    let mut inline: Vec<(&str, usize)> = Vec::new();
    let mut depth = 0;
    for i in 0..toks.len() {
        let t = toks[i].text;
        match t {
            "{" => {
                depth += 1;
                if i >= 2 && toks[i - 2].text == "mod" && toks[i - 1].is_ident() {
                    inline.push((toks[i - 1].text, depth));
                }
                continue;
            }
            "}" => {
                if inline.last().is_some_and(|&(_, d)| d == depth) {
                    inline.pop();
                }
                depth = depth.saturating_sub(1);
                continue;
            }
            _ => {}
        }
        if !toks[i].is_ident() || continues_a_path(&toks, i) {
            continue;
        }
        let next_is_path = toks.get(i + 1).is_some_and(|n| n.text == "::");
        let end = path_end(&toks, i);
        match t {
            "crate" | "caisson_watch" if next_is_path => {
                for named in named_modules(&toks, i + 2) {
                    let to = Layer::of_module(named);
                    if !layer.may_name().contains(&to) {
                        violation(i, end, names(layer, named, to));
                    }
                }
            }
            "super" if next_is_path => {
                let mut module: Vec<&str> = file_module.clone();
                module.extend(inline.iter().map(|&(name, _)| name));
                let mut j = i;
                while toks.get(j).is_some_and(|t| t.text == "super")
                    && toks.get(j + 1).is_some_and(|t| t.text == "::")
                {
                    module.pop();
                    j += 2;
                }
                let named = match module.first() {
                    Some(&first) => vec![first],
                    // `pub(in super::super)`: a visibility, not a name.
                    None if toks.get(j).is_some_and(|t| t.text == "super") => continue,
                    None => named_modules(&toks, j),
                };
                for named in named {
                    let to = Layer::of_module(named);
                    if !layer.may_name().contains(&to) {
                        violation(i, end, names(layer, named, to));
                    }
                }
            }
            _ if layer.banned_crates().contains(&t) => {
                let prev = i.checked_sub(1).map(|p| toks[p].text);
                let used = next_is_path
                    || prev == Some("use")
                    || (prev == Some("crate") && i >= 2 && toks[i - 2].text == "extern");
                if used {
                    violation(i, end, format!("{} may not use {t}", layer.name()));
                }
            }
            _ => {}
        }
    }
    found
}

fn names(from: Layer, module: &str, to: Layer) -> String {
    let allowed: Vec<&str> = from
        .may_name()
        .iter()
        .filter(|&&l| l != from)
        .map(|l| l.name())
        .collect();
    let allowed = if allowed.is_empty() {
        "nothing of the crate".to_string()
    } else {
        allowed.join(", ")
    };
    let module = if module == ROOT {
        "the crate root".to_string()
    } else {
        format!("crate::{module}")
    };
    format!("{from} names {module}, of layer {to}; it may name {allowed}")
}

/// The module path of a file: `src/store/sqlite/readings.rs` is
/// `store::sqlite::readings`, `src/http/mod.rs` is `http`, `src/lib.rs` the root.
fn module_path(path: &str) -> Vec<&str> {
    let path = path.strip_prefix("src/").unwrap_or(path);
    let path = path.strip_suffix(".rs").unwrap_or(path);
    let mut parts: Vec<&str> = path.split('/').collect();
    if matches!(parts.last(), Some(&("mod" | "lib" | "main"))) {
        parts.pop();
    }
    parts
}

/// What `crate::self` and `crate::*` name.
const ROOT: &str = "(the crate root)";

/// The modules of the crate root that the rest of a path starting at token `at`
/// (just past `crate::`) names: `x` of `x::..`, each `x` of a group `{x, y::{..}}`;
/// `self` or `*` name the root itself.
fn named_modules<'a>(toks: &[Tok<'a>], at: usize) -> Vec<&'a str> {
    match toks.get(at).map(|t| t.text) {
        Some("{") => {
            let mut named = Vec::new();
            let mut depth = 0;
            let mut item_start = true;
            for t in &toks[at..] {
                match t.text {
                    "{" => {
                        depth += 1;
                        continue;
                    }
                    "}" => {
                        depth -= 1;
                        if depth == 0 {
                            break;
                        }
                        continue;
                    }
                    "," if depth == 1 => {
                        item_start = true;
                        continue;
                    }
                    _ => {}
                }
                if depth == 1 && item_start {
                    named.push(if t.text == "self" { ROOT } else { t.text });
                    item_start = false;
                }
            }
            named
        }
        Some("self" | "*") => vec![ROOT],
        Some(name) => vec![name],
        None => Vec::new(),
    }
}

/// Whether the identifier at `i` is a later segment of a path (`a::sqlx`), not
/// the start of one; a leading `::sqlx` starts one.
fn continues_a_path(toks: &[Tok], i: usize) -> bool {
    if i == 0 || toks[i - 1].text != "::" {
        return false;
    }
    match i.checked_sub(2).map(|p| &toks[p]) {
        Some(before) => (before.is_ident() && before.text != "use") || before.text == ">",
        None => false,
    }
}

/// The last token of the path starting at `i`: through segments, a group and a
/// macro's `!`.
fn path_end(toks: &[Tok], i: usize) -> usize {
    let mut j = i;
    while toks.get(j + 1).is_some_and(|t| t.text == "::") {
        match toks.get(j + 2) {
            Some(t) if t.text == "{" => {
                let mut depth = 0;
                let mut k = j + 2;
                while k < toks.len() {
                    match toks[k].text {
                        "{" => depth += 1,
                        "}" => {
                            depth -= 1;
                            if depth == 0 {
                                break;
                            }
                        }
                        _ => {}
                    }
                    k += 1;
                }
                return k.min(toks.len() - 1);
            }
            Some(t) if t.is_ident() || t.text == "*" => j += 2,
            _ => break,
        }
    }
    if toks.get(j + 1).is_some_and(|t| t.text == "!") {
        j += 1;
    }
    j
}

#[derive(Debug, Clone, Copy)]
struct Tok<'a> {
    text: &'a str,
    start: usize,
    end: usize,
}

impl Tok<'_> {
    fn is_ident(&self) -> bool {
        self.text
            .chars()
            .next()
            .is_some_and(|c| c.is_alphabetic() || c == '_')
    }
}

/// Identifiers, `::`, and every other character on its own.
fn tokens(code: &str) -> Vec<Tok<'_>> {
    let mut toks = Vec::new();
    let mut chars = code.char_indices().peekable();
    while let Some((start, c)) = chars.next() {
        if c.is_whitespace() {
            continue;
        }
        let mut end = start + c.len_utf8();
        if c.is_alphanumeric() || c == '_' {
            while let Some(&(i, d)) = chars.peek() {
                if !(d.is_alphanumeric() || d == '_') {
                    break;
                }
                end = i + d.len_utf8();
                chars.next();
            }
        } else if c == ':' && chars.peek().is_some_and(|&(_, d)| d == ':') {
            chars.next();
            end += 1;
        }
        toks.push(Tok {
            text: &code[start..end],
            start,
            end,
        });
    }
    toks
}

/// `text` with comments (doc comments too), string and char literals replaced by
/// spaces, newlines kept, so lines still count right.
fn blank_comments_and_strings(text: &str) -> String {
    let s: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let ident = |c: char| c.is_alphanumeric() || c == '_';
    let blank = |out: &mut String, chars: &[char]| {
        for &c in chars {
            out.push(if c == '\n' { '\n' } else { ' ' });
        }
    };
    let mut i = 0;
    while i < s.len() {
        let c = s[i];
        let next = s.get(i + 1).copied();
        // Line comments, doc comments included.
        if c == '/' && next == Some('/') {
            let end = (i..s.len()).find(|&k| s[k] == '\n').unwrap_or(s.len());
            blank(&mut out, &s[i..end]);
            i = end;
            continue;
        }
        // Block comments, nested.
        if c == '/' && next == Some('*') {
            let (mut k, mut depth) = (i + 2, 1);
            while k < s.len() && depth > 0 {
                if s[k] == '/' && s.get(k + 1) == Some(&'*') {
                    depth += 1;
                    k += 2;
                } else if s[k] == '*' && s.get(k + 1) == Some(&'/') {
                    depth -= 1;
                    k += 2;
                } else {
                    k += 1;
                }
            }
            let k = k.min(s.len());
            blank(&mut out, &s[i..k]);
            i = k;
            continue;
        }
        // Raw strings: r"..", r#".."#, br"..", cr"..".
        let starts_word = i == 0 || !ident(s[i - 1]);
        let prefixed = i >= 1 && matches!(s[i - 1], 'b' | 'c') && (i == 1 || !ident(s[i - 2]));
        if c == 'r' && (starts_word || prefixed) {
            let hashes = s[i + 1..].iter().take_while(|&&h| h == '#').count();
            if s.get(i + 1 + hashes) == Some(&'"') {
                let body = i + 2 + hashes;
                let mut k = body;
                let end = loop {
                    if k >= s.len() {
                        break s.len();
                    }
                    if s[k] == '"'
                        && s[k + 1..]
                            .iter()
                            .take(hashes)
                            .filter(|&&h| h == '#')
                            .count()
                            == hashes
                    {
                        break k + 1 + hashes;
                    }
                    k += 1;
                };
                blank(&mut out, &s[i..end]);
                i = end;
                continue;
            }
        }
        // Strings, with escapes.
        if c == '"' {
            let mut k = i + 1;
            while k < s.len() && s[k] != '"' {
                k += if s[k] == '\\' { 2 } else { 1 };
            }
            let end = (k + 1).min(s.len());
            blank(&mut out, &s[i..end]);
            i = end;
            continue;
        }
        // Char literals ('x', '\n', '\u{..}'), not lifetimes ('a).
        if c == '\'' {
            let end = if next == Some('\\') {
                (i + 2..s.len()).find(|&k| s[k] == '\'').map(|k| k + 1)
            } else if s.get(i + 2) == Some(&'\'') {
                Some(i + 3)
            } else {
                None
            };
            if let Some(end) = end {
                blank(&mut out, &s[i..end]);
                i = end;
                continue;
            }
        }
        out.push(c);
        i += 1;
    }
    out
}

fn rust_files(dir: &Path, found: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, found);
        } else if path.extension().is_some_and(|e| e == "rs") {
            found.push(path);
        }
    }
}

#[test]
fn no_module_names_a_layer_above_its_own() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    files.sort();
    assert!(!files.is_empty(), "no files under src/");
    let mut violations = Vec::new();
    for file in files {
        let path = file
            .strip_prefix(root)
            .unwrap()
            .to_str()
            .unwrap()
            .replace('\\', "/");
        let text = std::fs::read_to_string(&file).unwrap();
        violations.extend(check(&path, &text));
    }
    let report: Vec<String> = violations.iter().map(|v| v.to_string()).collect();
    assert!(
        report.is_empty(),
        "{} back-edges or unplaced files:\n{}",
        report.len(),
        report.join("\n")
    );
}

/// The imports `check` flags in `text` at `path`, as written.
fn flagged(path: &str, text: &str) -> Vec<String> {
    check(path, text).into_iter().map(|v| v.import).collect()
}

#[test]
fn a_back_edge_from_http_to_store_is_caught() {
    let found = check(
        "src/http/x.rs",
        "use axum::Json;\n\nuse crate::store::Store;\n",
    );
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0].line, 3);
    assert_eq!(found[0].import, "crate::store::Store");
    assert_eq!(
        found[0].to_string(),
        "src/http/x.rs:3: `crate::store::Store`: http (rank 4) names crate::store, of layer \
         store (rank 2); it may name service, domain, model"
    );
}

#[test]
fn axum_in_the_service_layer_is_caught() {
    assert_eq!(
        flagged("src/service/x.rs", "fn f() -> axum::Json<u8> { todo!() }"),
        ["axum::Json"]
    );
}

#[test]
fn the_model_naming_the_domain_is_caught() {
    assert_eq!(
        flagged("src/model/x.rs", "use crate::domain::Site;"),
        ["crate::domain::Site"]
    );
    assert_eq!(
        flagged("src/model/x.rs", "use caisson_watch::domain;"),
        ["caisson_watch::domain"]
    );
}

#[test]
fn a_grouped_import_naming_a_layer_above_is_caught() {
    let found = check(
        "src/store/x.rs",
        "use crate::{\n    domain::{Site, Reading},\n    http,\n};\n",
    );
    assert_eq!(found.len(), 1, "{found:?}");
    assert_eq!(found[0].line, 1);
    assert_eq!(found[0].import, "crate::{ domain::{Site, Reading}, http, }");
    assert!(found[0].why.contains("crate::http"), "{}", found[0].why);
}

#[test]
fn super_chains_resolve_against_the_module_path() {
    // src/http/mod.rs is `http`: its `super::store` is `crate::store`.
    assert_eq!(
        flagged("src/http/mod.rs", "use super::store;"),
        ["super::store"]
    );
    // src/store/sqlite/mod.rs is `store::sqlite`: `super::super::http` is `crate::http`.
    assert_eq!(
        flagged("src/store/sqlite/mod.rs", "use super::super::http::Router;"),
        ["super::super::http::Router"]
    );
    // src/store/sqlite/x.rs is `store::sqlite::x`: it takes three to reach the root.
    assert_eq!(
        flagged(
            "src/store/sqlite/x.rs",
            "use super::super::super::{domain, http};"
        ),
        ["super::super::super::{domain, http}"]
    );
    assert!(flagged("src/store/sqlite/x.rs", "use super::super::super::domain;").is_empty());
    // Two only climb to `store`, whatever follows.
    assert!(flagged("src/store/sqlite/x.rs", "use super::super::http;").is_empty());
}

#[test]
fn a_test_module_s_super_is_its_file() {
    let text = "use axum::Router;\n#[cfg(test)]\nmod tests {\n    use super::*;\n    \
                mod deeper { use super::super::Router; }\n}\nuse super::store;\n";
    assert_eq!(flagged("src/http/mod.rs", text), ["super::store"]);
}

#[test]
fn service_and_worker_may_not_name_each_other() {
    assert_eq!(
        flagged("src/service/x.rs", "use crate::worker::Worker;"),
        ["crate::worker::Worker"]
    );
    assert_eq!(
        flagged("src/worker/x.rs", "fn f(s: &crate::service::Sites) {}"),
        ["crate::service::Sites"]
    );
}

#[test]
fn only_the_store_uses_sqlx() {
    let text = "use sqlx;\nextern crate libsqlite3_sys;\nfn f() { sqlx::query!(\"SELECT 1\"); }";
    assert_eq!(
        flagged("src/service/x.rs", text),
        ["sqlx", "libsqlite3_sys", "sqlx::query!"]
    );
    assert!(flagged("src/store/x.rs", text).is_empty());
    assert_eq!(flagged("src/http/x.rs", "use ::sqlx::Row;"), ["sqlx::Row"]);
}

#[test]
fn openapi_schemas_in_the_model_are_caught() {
    assert_eq!(
        flagged("src/model/x.rs", "use utoipa::ToSchema;"),
        ["utoipa::ToSchema"]
    );
    let gated = "#[cfg_attr(feature = \"openapi\", derive(utoipa::ToSchema))]\nstruct A;";
    assert_eq!(flagged("src/model/x.rs", gated), ["utoipa::ToSchema"]);
    assert!(flagged("src/domain/x.rs", "use utoipa::ToSchema;").is_empty());
    assert!(flagged("src/http/model_schemas.rs", "use utoipa::ToSchema;").is_empty());
}

#[test]
fn nothing_below_names_the_top() {
    assert_eq!(
        flagged("src/service/x.rs", "use crate::config::Config;"),
        ["crate::config::Config"]
    );
    assert_eq!(
        flagged("src/http/mod.rs", "use super::AppState;"),
        ["super::AppState"]
    );
    assert_eq!(flagged("src/domain/x.rs", "use crate::*;"), ["crate::*"]);
}

#[test]
fn comments_strings_and_other_crates_with_similar_names_are_not_flagged() {
    let text = r##"
//! Unlike `crate::http`, this uses no sqlx::Pool.
/// See [`crate::store::Store`] and axum::Json.
/* crate::http /* nested: tokio::spawn */ still a comment: crate::store */
const A: &str = "crate::store::Store and sqlx::query";
const B: &str = r#"axum::Json "quoted" crate::http"#;
const C: char = '"';
const D: &[u8] = b"tokio::spawn";
fn f<'a>(x: &'a str) -> &'a str { my_sqlx::run(); foo::tokio::x(); x }
use serde::Serialize;
"##;
    assert!(
        flagged("src/model/x.rs", text).is_empty(),
        "{:?}",
        check("src/model/x.rs", text)
    );
    assert_eq!(
        flagged("src/model/x.rs", &format!("{text}\nuse crate::http;")),
        ["crate::http"]
    );
}

#[test]
fn a_file_outside_the_layers_has_no_layer() {
    for path in ["src/db.rs", "src/routes/sites.rs", "src/bin/tool.rs"] {
        let found = check(path, "");
        assert_eq!(found.len(), 1, "{path}");
        assert!(
            found[0]
                .to_string()
                .starts_with(&format!("{path}: has no layer"))
        );
    }
    for path in [
        "src/lib.rs",
        "src/main.rs",
        "src/startup.rs",
        "src/config.rs",
        "src/store.rs",
    ] {
        assert!(check(path, "").is_empty(), "{path}");
    }
}

#[test]
fn the_planned_layout_passes() {
    let files = [
        (
            "src/lib.rs",
            "pub mod config;\npub mod http;\npub use crate::startup::run;",
        ),
        (
            "src/startup.rs",
            "use crate::{config::Config, http, service, store::sqlite, worker::Webhooks};\n\
             use sqlx::SqlitePool;\nuse tokio::net::TcpListener;",
        ),
        (
            "src/model/mod.rs",
            "pub mod soil;\nuse crate::model::soil::Layer;\nuse serde::Serialize;\n\
             #[cfg(test)]\nmod tests { use super::*; use super::soil::Layer; }",
        ),
        (
            "src/model/soil.rs",
            "use super::config::SiteConfig;\nuse nalgebra::Vector2;",
        ),
        (
            "src/domain/site.rs",
            "use crate::model::{Model, SiteConfig};\nuse utoipa::ToSchema;",
        ),
        (
            "src/store/mod.rs",
            "pub mod sqlite;\nuse crate::{domain::Site, model::State};\nuse tokio::sync::Mutex;",
        ),
        (
            "src/store/sqlite/readings.rs",
            "use super::super::super::domain::Reading;\nuse super::super::Store;\n\
             use sqlx::{Row, SqlitePool};\nuse libsqlite3_sys::sqlite3;\n\
             fn f() { let _ = sqlx::query!(\"SELECT 1\"); }",
        ),
        (
            "src/service/mod.rs",
            "use crate::store::Store;\nuse crate::domain::Site;\nuse tokio::task;\n\
             mod tests { use super::*; }",
        ),
        (
            "src/worker/webhooks.rs",
            "use crate::{store::Store, domain::Event, model::Model};\nuse reqwest::Client;\n\
             use hyper::StatusCode;",
        ),
        (
            "src/http/mod.rs",
            "use axum::{Json, Router};\nuse tower_http::trace::TraceLayer;\nuse tower::ServiceBuilder;\n\
             use utoipa_axum::router::OpenApiRouter;\nuse super::service::Sites;\n\
             use crate::{domain::Site, model::Model, http::error::Error};",
        ),
        (
            "src/main.rs",
            "use caisson_watch::{config::Config, startup};\nuse sqlx::SqlitePool;",
        ),
    ];
    for (path, text) in files {
        let found = check(path, text);
        assert!(found.is_empty(), "{path}: {found:?}");
    }
}
