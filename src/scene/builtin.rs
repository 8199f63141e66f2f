//! The built-in scenes, compiled into the binary.

/// The built-in scenes: `(name, TOML source)`.
pub const BUILTIN: [(&str, &str); 14] = [
    ("cloth", include_str!("../../scenes/cloth.toml")),
    ("chain", include_str!("../../scenes/chain.toml")),
    (
        "smooth-chain",
        include_str!("../../scenes/smooth-chain.toml"),
    ),
    (
        "cloth-ground",
        include_str!("../../scenes/cloth-ground.toml"),
    ),
    (
        "cloth-sphere",
        include_str!("../../scenes/cloth-sphere.toml"),
    ),
    (
        "shell-sphere",
        include_str!("../../scenes/shell-sphere.toml"),
    ),
    ("stiff-cloth", include_str!("../../scenes/stiff-cloth.toml")),
    (
        "stiff-cloth-1000",
        include_str!("../../scenes/stiff-cloth-1000.toml"),
    ),
    (
        "stiff-cloth-springs",
        include_str!("../../scenes/stiff-cloth-springs.toml"),
    ),
    ("bench-cloth", include_str!("../../scenes/bench-cloth.toml")),
    ("cloth-pile", include_str!("../../scenes/cloth-pile.toml")),
    ("drape", include_str!("../../scenes/drape.toml")),
    ("tablecloth", include_str!("../../scenes/tablecloth.toml")),
    ("slack-sheet", include_str!("../../scenes/slack-sheet.toml")),
];

/// The files the built-in scenes name, by name: `(name, contents)`.
pub(crate) const FILES: [(&str, &[u8]); 2] = [
    (
        "mannequin.obj",
        include_bytes!("../../scenes/mannequin.obj"),
    ),
    (
        "tablecloth.obj",
        include_bytes!("../../scenes/tablecloth.obj"),
    ),
];

/// The TOML source of a built-in scene.
pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, s)| *s)
}
