//! Shared helpers for the workspace-level behaviour tests.

use std::path::PathBuf;

/// Path of a file in the repository's `config/` folder.
pub fn config_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("config")
        .join(name)
}
