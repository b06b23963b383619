//! Lists the catalogs of `static/i18n/` (one `<tag>.json` per language) for
//! `src/domain/i18n.rs` to embed, so that adding a language is adding its file; and
//! copies the model's wire types for `src/http/model_schemas.rs` to derive their
//! OpenAPI schemas from, so that the model names no web crate.

use std::fmt::Write;
use std::path::Path;

use quote::{ToTokens, quote};
use syn::{Attribute, Fields, Item};

fn main() {
    catalogs();
    model_copies();
}

fn catalogs() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("static/i18n");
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

/// Every struct and enum of `src/model/` that derives a serde trait (the types the
/// API reads and writes), as it is written but for its derives, in a module named
/// after its file: only the doc comments and serde attributes are kept, which are
/// what utoipa's `ToSchema` derive reads, so a schema derived from a copy is the
/// one the type itself would derive (`model_copies.rs`). And `schema_of_copy!`
/// with each type's module and name (`model_schemas.rs`), for
/// `src/http/model_schemas.rs` to define.
fn model_copies() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/model");
    println!("cargo::rerun-if-changed={}", dir.display());
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("src/model is readable")
        .map(|entry| entry.expect("src/model is readable").path())
        .filter(|path| path.extension().is_some_and(|e| e == "rs"))
        .filter(|path| path.file_stem().is_some_and(|s| s != "mod"))
        .collect();
    files.sort();
    let mut modules = Vec::new();
    let mut copied = Vec::new();
    for path in files {
        let text = std::fs::read_to_string(&path).expect("a model file is readable");
        let file = syn::parse_file(&text)
            .unwrap_or_else(|e| panic!("{} does not parse: {e}", path.display()));
        let module = quote::format_ident!(
            "{}",
            path.file_stem()
                .and_then(|s| s.to_str())
                .expect("a UTF-8 file name")
        );
        // The file's own `std` imports, which its types' fields may name.
        let mut uses = Vec::new();
        let mut items = Vec::new();
        for item in file.items {
            match item {
                Item::Use(u) if u.tree.to_token_stream().to_string().starts_with("std ") => {
                    uses.push(u);
                }
                Item::Struct(mut s) if derives_serde(&s.attrs) => {
                    keep_schema_attrs(&mut s.attrs);
                    for field in s.fields.iter_mut() {
                        keep_schema_attrs(&mut field.attrs);
                    }
                    let name = &s.ident;
                    copied.push(quote!(#module::#name));
                    items.push(s.into_token_stream());
                }
                Item::Enum(mut e) if derives_serde(&e.attrs) => {
                    keep_schema_attrs(&mut e.attrs);
                    for variant in e.variants.iter_mut() {
                        keep_schema_attrs(&mut variant.attrs);
                        if let Fields::Named(fields) = &mut variant.fields {
                            for field in fields.named.iter_mut() {
                                keep_schema_attrs(&mut field.attrs);
                            }
                        }
                    }
                    let name = &e.ident;
                    copied.push(quote!(#module::#name));
                    items.push(e.into_token_stream());
                }
                _ => {}
            }
        }
        if items.is_empty() {
            continue;
        }
        modules.push(quote! {
            pub mod #module {
                use super::*;
                #(#uses)*
                #(#[derive(utoipa::ToSchema)] #items)*
            }
            pub use #module::*;
        });
    }
    write_out("model_copies.rs", &quote!(#(#modules)*).to_string());
    write_out(
        "model_schemas.rs",
        &quote!(schema_of_copy!(#(#copied),*);).to_string(),
    );
}

fn derives_serde(attrs: &[Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("derive") && {
            let derives = a.meta.to_token_stream().to_string();
            derives.contains("Serialize") || derives.contains("Deserialize")
        }
    })
}

/// Doc comments and serde attributes only: the others (other derives, `#[default]`)
/// belong to derives the copy does not have.
fn keep_schema_attrs(attrs: &mut Vec<Attribute>) {
    attrs.retain(|a| a.path().is_ident("doc") || a.path().is_ident("serde"));
}
