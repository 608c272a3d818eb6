//! The README documents the recording: every entity path the viz module defines is listed there.

use taxposed::viz::entity_paths::{TABLE, TIMELINE_EPISODE, TIMELINE_SAMPLE};

#[test]
fn readme_lists_every_entity_path_and_timeline() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .expect("README.md at the crate root");
    // Markdown tables escape `|` inside cells.
    let readme = readme.replace("\\|", "|");
    let missing: Vec<&str> = TABLE
        .iter()
        .map(|(path, _)| *path)
        .filter(|path| !readme.contains(&format!("`{path}`")))
        .collect();
    assert!(missing.is_empty(), "README.md does not list: {missing:?}");
    for timeline in [TIMELINE_EPISODE, TIMELINE_SAMPLE] {
        assert!(
            readme.contains(&format!("`{timeline}`")),
            "timeline {timeline}"
        );
    }
}
