//! `docs/architecture.md` states every crate's microfid dependencies in its crate table ("may
//! depend on"); this test reads that table and every `Cargo.toml`, and fails when they disagree
//! or a crate has no row, so the document cannot drift from the build.

use std::collections::BTreeSet;
use std::path::Path;

use microfid_testkit::repo_root;

/// The `microfid-*` (or `microfid`) entries of a manifest's `[dependencies]` table (not dev-
/// or build-dependencies).
fn manifest_deps(manifest: &Path) -> BTreeSet<String> {
    let text = std::fs::read_to_string(manifest)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", manifest.display()));
    let mut section = String::new();
    let mut deps = BTreeSet::new();
    for line in text.lines().map(str::trim) {
        if line.starts_with('[') {
            section = line.to_owned();
            continue;
        }
        if section != "[dependencies]" {
            continue;
        }
        let name = line
            .split(['=', '.', ' '])
            .next()
            .unwrap_or_default()
            .trim();
        if name == "microfid" || name.starts_with("microfid-") {
            deps.insert(name.to_owned());
        }
    }
    deps
}

/// One row of the crate table: the manifest it describes and the dependencies it states
/// (`None` for "everything", which is not checked).
struct Row {
    manifest: String,
    stated: Option<BTreeSet<String>>,
}

fn table_rows(doc: &str) -> Vec<Row> {
    let mut rows = Vec::new();
    for line in doc.lines().filter(|l| l.starts_with("| `")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        // ["", crate, owns, may depend on, ""]
        let (Some(first), Some(last)) = (cells.get(1), cells.get(cells.len().saturating_sub(2)))
        else {
            continue;
        };
        let name = first.split('`').nth(1).unwrap_or_default();
        let manifest = match name {
            "benches/" => "benches/Cargo.toml".to_owned(),
            "python/" => "python/Cargo.toml".to_owned(),
            crate_name => format!("crates/{crate_name}/Cargo.toml"),
        };
        let stated = match *last {
            "everything" => None,
            "nothing" | "—" => Some(BTreeSet::new()),
            list => Some(
                list.split(',')
                    .map(|d| format!("microfid-{}", d.trim()))
                    .collect(),
            ),
        };
        rows.push(Row { manifest, stated });
    }
    rows
}

#[test]
fn architecture_table_matches_the_manifests() {
    let root = repo_root();
    let doc = std::fs::read_to_string(root.join("docs/architecture.md")).unwrap_or_default();
    let rows = table_rows(&doc);
    assert!(
        rows.len() >= 15,
        "crate table not found in docs/architecture.md"
    );
    let mut mismatches = Vec::new();
    for row in &rows {
        let path = root.join(&row.manifest);
        assert!(
            path.is_file(),
            "docs/architecture.md names {}, which does not exist",
            row.manifest
        );
        if let Some(stated) = &row.stated {
            let actual = manifest_deps(&path);
            if &actual != stated {
                mismatches.push(format!(
                    "{}: the table says {stated:?}, Cargo.toml has {actual:?}",
                    row.manifest
                ));
            }
        }
    }
    assert!(
        mismatches.is_empty(),
        "docs/architecture.md disagrees:\n{}",
        mismatches.join("\n")
    );
    // Every workspace crate has a row.
    let described: BTreeSet<&str> = rows.iter().map(|r| r.manifest.as_str()).collect();
    let crates = std::fs::read_dir(root.join("crates")).unwrap_or_else(|e| panic!("crates/: {e}"));
    for entry in crates.flatten() {
        let manifest = format!("crates/{}/Cargo.toml", entry.file_name().to_string_lossy());
        if root.join(&manifest).is_file() {
            assert!(
                described.contains(manifest.as_str()),
                "no row for {manifest} in docs/architecture.md"
            );
        }
    }
}
