//! `cargo test --release` and `cargo run --release` (the README's two commands) share one build
//! of the dependencies: every package the normal build uses resolves to the same features
//! whether or not the dev-dependencies are in the graph. When they differ, cargo compiles the
//! package (and everything above it: `either` reaches rayon and so all of burn) a second time,
//! ~7.5 minutes on 2 cores. Cargo.toml lists the direct dependencies that close the gap; this
//! test names the package and features to add there when a dependency update opens a new one.

use std::collections::{BTreeMap, BTreeSet};
use std::process::Command;

/// Features of every package in `cargo tree`, with the given dependency kinds.
fn resolved_features(edges: &str) -> BTreeMap<String, BTreeSet<String>> {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "--offline", "--locked", "--prefix", "none"])
        .args(["--edges", edges, "--format", "{p}|{f}", "--manifest-path"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"))
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree --edges {edges} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    parse_tree(&String::from_utf8_lossy(&out.stdout))
}

/// `name vX.Y.Z (path)|feat,feat (*)` lines into package → features (a package listed twice
/// contributes the union, which is what one build unit gets).
fn parse_tree(text: &str) -> BTreeMap<String, BTreeSet<String>> {
    let mut packages: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let (package, features) = line.split_once('|').unwrap_or((line, ""));
        let features = features.trim_end_matches(" (*)").trim();
        packages
            .entry(package.trim().to_string())
            .or_default()
            .extend(
                features
                    .split(',')
                    .filter(|f| !f.is_empty())
                    .map(String::from),
            );
    }
    packages
}

/// What the dev-dependencies add to the normal packages' features, package by package.
fn features_dev_dependencies_add(
    normal: &BTreeMap<String, BTreeSet<String>>,
    with_dev: &BTreeMap<String, BTreeSet<String>>,
) -> Vec<String> {
    normal
        .iter()
        .filter_map(|(package, features)| {
            let added: Vec<&String> = with_dev.get(package)?.difference(features).collect();
            (!added.is_empty()).then(|| format!("{package}: {added:?}"))
        })
        .collect()
}

#[test]
fn dev_dependencies_add_no_features_to_the_normal_build() {
    let normal = resolved_features("normal");
    let with_dev = resolved_features("normal,dev");
    assert!(
        normal.keys().any(|p| p.starts_with("burn-flex ")),
        "cargo tree listed no burn-flex: {normal:?}"
    );
    let added = features_dev_dependencies_add(&normal, &with_dev);
    assert!(
        added.is_empty(),
        "the dev-dependencies turn on features the normal build lacks, so `cargo run --release` \
         after `cargo test --release` recompiles them and all above them; enable them through \
         the direct dependencies in Cargo.toml: {added:#?}"
    );
}

#[test]
fn a_feature_only_the_dev_build_turns_on_is_reported() {
    let normal = parse_tree("either v1.19.0|std\nrayon v1.12.0|\n");
    let with_dev = parse_tree("either v1.19.0|std,use_std (*)\nrayon v1.12.0|\nproptest v1|std\n");
    assert_eq!(
        features_dev_dependencies_add(&normal, &with_dev),
        vec![r#"either v1.19.0: ["use_std"]"#.to_string()]
    );
    assert!(features_dev_dependencies_add(&normal, &normal).is_empty());
}
