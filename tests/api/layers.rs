//! The layers are crates (docs/ARCHITECTURE.md, "The crates"), so cargo keeps their
//! walls: a crate can only name what its manifest lists. What is checked here is
//! that the manifests say what the architecture draws: each crate's crates of ours,
//! and the external crates its layer may not use, read from `cargo metadata`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde_json::Value;

/// Each row of the architecture's table of crates: the crate, the crates of ours
/// it names, and the external crates it may not.
struct Drawn {
    ours: BTreeSet<String>,
    never: BTreeSet<String>,
}

/// The table under "## The crates" of docs/ARCHITECTURE.md: `| crate | names | never |`,
/// each cell's crates in backticks.
fn drawn() -> BTreeMap<String, Drawn> {
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/ARCHITECTURE.md"))
            .unwrap();
    let section = doc
        .split("\n## The crates\n")
        .nth(1)
        .expect("docs/ARCHITECTURE.md has a section \"The crates\"");
    let ticked = |cell: &str| -> BTreeSet<String> {
        cell.split('`')
            .skip(1)
            .step_by(2)
            .map(str::to_string)
            .collect()
    };
    section
        .lines()
        .take_while(|l| !l.starts_with("## "))
        .filter(|l| l.starts_with("| `"))
        .map(|row| {
            let cells: Vec<&str> = row.split('|').collect();
            assert!(cells.len() >= 5, "a row of three cells: {row}");
            let name = ticked(cells[1]).into_iter().next().unwrap();
            (
                name,
                Drawn {
                    ours: ticked(cells[2]),
                    never: ticked(cells[3]),
                },
            )
        })
        .collect()
}

/// Each package of the workspace and the crates it depends on to build (not its
/// tests' or build script's; an optional one only with its feature, so apart).
fn built() -> BTreeMap<String, (BTreeSet<String>, BTreeSet<String>)> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
            "--manifest-path",
        ])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let metadata: Value = serde_json::from_slice(&out.stdout).unwrap();
    metadata["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|package| {
            let (mut always, mut optional) = (BTreeSet::new(), BTreeSet::new());
            for dep in package["dependencies"].as_array().unwrap() {
                if dep["kind"].is_null() {
                    let name = dep["name"].as_str().unwrap().to_string();
                    if dep["optional"] == true {
                        optional.insert(name);
                    } else {
                        always.insert(name);
                    }
                }
            }
            (
                package["name"].as_str().unwrap().to_string(),
                (always, optional),
            )
        })
        .collect()
}

#[test]
fn each_crate_names_the_crates_of_ours_the_architecture_draws_and_no_other() {
    let drawn = drawn();
    let built = built();
    assert_eq!(
        drawn.keys().collect::<Vec<_>>(),
        built.keys().collect::<Vec<_>>(),
        "the table of crates lists the workspace's packages"
    );
    for (name, (always, optional)) in &built {
        let ours: BTreeSet<String> = always
            .iter()
            .chain(optional)
            .filter(|dep| built.contains_key(*dep))
            .cloned()
            .collect();
        assert_eq!(ours, drawn[name].ours, "the crates of ours {name} names");
    }
}

#[test]
fn no_crate_depends_on_an_external_crate_its_layer_may_not_use() {
    let drawn = drawn();
    for (name, (always, _)) in built() {
        let forbidden: Vec<_> = always.intersection(&drawn[&name].never).collect();
        assert!(forbidden.is_empty(), "{name} depends on {forbidden:?}");
    }
}

#[test]
fn the_model_names_utoipa_only_for_its_openapi_feature() {
    let (always, optional) = &built()["caisson-model"];
    assert!(!always.contains("utoipa") && optional.contains("utoipa"));
}
