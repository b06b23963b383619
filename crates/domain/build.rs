//! Lists the catalogs of `static/i18n/` (one `<tag>.json` per language) for
//! `src/i18n.rs` to embed, so that adding a language is adding its file.

use std::fmt::Write;
use std::path::Path;

fn main() {
    catalogs();
}

fn catalogs() {
    // Read when the script runs, not when it is built: a built script is reused
    // by a checkout elsewhere that shares the target directory.
    let manifest = std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR");
    let dir = Path::new(&manifest).join("../../static/i18n");
    println!("cargo::rerun-if-changed={}", dir.display());
    let mut catalogs: Vec<(String, String)> = std::fs::read_dir(&dir)
        .expect("static/i18n is readable")
        .filter_map(|entry| {
            let path = entry.ok()?.path();
            let tag = path.file_stem()?.to_str()?.to_string();
            // languages.json names the languages for the page's switch; not a catalog.
            (path.extension()? == "json" && tag != "languages")
                .then(|| (tag, path.display().to_string()))
        })
        .collect();
    catalogs.sort();
    let mut code =
        String::from("/// Each language's tag and catalog, as `static/i18n/` holds them.\n");
    code.push_str("const CATALOGS: &[(&str, &str)] = &[\n");
    for (tag, path) in &catalogs {
        writeln!(code, "    ({tag:?}, include_str!({path:?})),").expect("writing to a String");
    }
    code.push_str("];\n");
    write_out("catalogs.rs", &code);
}

fn write_out(name: &str, code: &str) {
    let out = Path::new(&std::env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join(name);
    std::fs::write(out, code).expect("OUT_DIR is writable");
}
