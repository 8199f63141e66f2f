//! The scene parser never panics: random bytes, and valid scenes with random edits.

use optistep::scene::{Scene, BUILTIN};
use proptest::prelude::*;

/// Parse, and if that succeeds build the simulation (which validates further).
fn parse_and_build(bytes: &[u8]) {
    if let Ok(scene) = Scene::from_bytes(bytes) {
        let _ = scene.simulation();
    }
}

/// Cloth resolutions up to 1024 are legal but slow to build; keep mutated scenes small.
fn bounded(text: &str) -> bool {
    !text.lines().any(|l| {
        l.trim_start().starts_with("resolution")
            && l.split('=')
                .nth(1)
                .and_then(|v| v.trim().parse::<i64>().ok())
                .is_some_and(|r| r > 64)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        parse_and_build(&bytes);
    }

    #[test]
    fn mutated_valid_scenes_never_panic(
        which in 0..BUILTIN.len(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), 0u8..4, any::<char>(), 0usize..6), 1..6),
    ) {
        let mut text: Vec<char> = BUILTIN[which].1.chars().collect();
        let tokens = ["-1", "nan", "0", "1e308", "\"x\"", "[]"];
        for (at, kind, c, token) in edits {
            if text.is_empty() { break; }
            let i = at.index(text.len());
            match kind {
                0 => { text.remove(i); }
                1 => text.insert(i, c),
                2 => text[i] = c,
                _ => {
                    // Replace the value after the next `=` with a hostile token.
                    if let Some(eq) = text[i..].iter().position(|&ch| ch == '=') {
                        let start = i + eq + 1;
                        let end = text[start..].iter().position(|&ch| ch == '\n').map_or(text.len(), |p| start + p);
                        text.splice(start..end, format!(" {}", tokens[token]).chars());
                    }
                }
            }
        }
        let text: String = text.into_iter().collect();
        prop_assume!(bounded(&text));
        parse_and_build(text.as_bytes());
    }
}
