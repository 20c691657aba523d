//! Where the shipped models are, so that the binaries run from any working directory.
//!
//! Search order ([`models_dir`]): the folder the caller names (`--models`), else the
//! `PLAN8_MODELS` environment variable, else `onnx/models` under the working directory (a
//! checkout), else the `onnx/models` folder of the checkout the binary was built from. When
//! none holds a folder, the error says where it looked.

use std::path::{Path, PathBuf};

/// The environment variable that names the models folder.
pub const MODELS_ENV: &str = "PLAN8_MODELS";

/// The models folder of the checkout this crate was built from.
pub fn built_from_checkout() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
}

/// The models folder, by the search order of this module; `explicit` (a command-line option)
/// comes first and must exist if given.
pub fn models_dir(explicit: Option<&Path>) -> Result<PathBuf, String> {
    if let Some(p) = explicit {
        return if p.is_dir() {
            Ok(p.to_path_buf())
        } else {
            Err(format!("{}: no such models folder", p.display()))
        };
    }
    let env = std::env::var_os(MODELS_ENV).map(PathBuf::from);
    if let Some(p) = &env {
        return if p.is_dir() {
            Ok(p.clone())
        } else {
            Err(format!(
                "{MODELS_ENV}={}: no such models folder",
                p.display()
            ))
        };
    }
    let candidates = [PathBuf::from("onnx/models"), built_from_checkout()];
    candidates
        .iter()
        .find(|p| p.is_dir())
        .cloned()
        .ok_or_else(|| {
            format!(
                "no models folder: {MODELS_ENV} is unset, and neither {} (under the working \
             directory) nor {} (the checkout this binary was built from) exists; pass --models \
             or set {MODELS_ENV}",
                candidates[0].display(),
                candidates[1].display()
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_explicit_folder_must_exist_and_the_checkout_is_found() {
        let missing = Path::new("no/such/folder");
        assert!(
            models_dir(Some(missing))
                .unwrap_err()
                .contains("no/such/folder")
        );
        assert!(
            built_from_checkout()
                .join("world_model_8tok.onnx")
                .is_file()
        );
        if std::env::var_os(MODELS_ENV).is_none() {
            assert!(models_dir(None).is_ok());
        }
    }
}
