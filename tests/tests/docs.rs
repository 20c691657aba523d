//! The documentation's shape: the README stays a front page (under 150 lines, the two commands
//! first) and every relative link in it and in `docs/` points at a file of the checkout.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The targets of the Markdown links `[text](target)` in `text`, without `#anchors`; web
/// links are left out.
fn relative_links(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("](") {
        rest = &rest[i + 2..];
        let Some(end) = rest.find(')') else { break };
        let target = rest[..end].split('#').next().unwrap_or("");
        if !target.is_empty() && !target.contains("://") {
            out.push(target.to_owned());
        }
        rest = &rest[end..];
    }
    out
}

#[test]
fn readme_is_a_front_page_with_the_two_commands_first() {
    let readme = read(&root().join("README.md"));
    let lines = readme.lines().count();
    assert!(
        lines < 150,
        "README.md has {lines} lines; the rest belongs in docs/"
    );
    let first_block = readme
        .split("```")
        .nth(1)
        .expect("README.md has no code block");
    assert!(
        first_block.contains("bash scripts/demo.sh"),
        "{first_block}"
    );
    assert!(
        first_block.contains("bash scripts/test.sh"),
        "{first_block}"
    );
    let ci = read(&root().join(".ci/run"));
    assert!(
        ci.contains("scripts/test.sh"),
        ".ci/run must run the README's test command"
    );
}

#[test]
fn every_relative_link_resolves() {
    let mut files = vec![root().join("README.md")];
    for entry in std::fs::read_dir(root().join("docs")).expect("docs/") {
        let path = entry.expect("docs/ entry").path();
        if path.extension().is_some_and(|e| e == "md") {
            files.push(path);
        }
    }
    let mut broken = Vec::new();
    for file in &files {
        let dir = file.parent().expect("a file has a folder");
        for link in relative_links(&read(file)) {
            if !dir.join(&link).exists() {
                broken.push(format!("{}: {link}", file.display()));
            }
        }
    }
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
    assert!(files.len() >= 6, "README and docs/*.md: {files:?}");
}

#[test]
fn links_are_found_in_markdown() {
    let links = relative_links("see [a](docs/a.md#x), [web](https://x.org) and [b](../b.png).");
    assert_eq!(links, ["docs/a.md", "../b.png"]);
}
