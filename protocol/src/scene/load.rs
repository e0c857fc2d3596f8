//! Reading a scene file, applying `--set path=value` overrides, and turning every problem into an
//! error that names the file, the field, the offending value and what is allowed.

use std::path::Path;

use super::model::Scene;
use super::validate::validate;

/// Everything that can be wrong with a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{file}: cannot read the scene file: {source}")]
    Io {
        /// The scene file.
        file: String,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{file}: not valid TOML: {message}")]
    Syntax {
        /// The scene file.
        file: String,
        /// The parser's message (with line and column).
        message: String,
    },
    /// A field is missing, unknown or of the wrong type.
    #[error("{file}: field `{field}`: {message}")]
    Field {
        /// The scene file.
        file: String,
        /// Dotted path of the field.
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// A field has a value outside what the physics or the code allows.
    #[error("{file}: field `{field}` = {value}: {allowed}")]
    Invalid {
        /// The scene file.
        file: String,
        /// Dotted path of the field.
        field: String,
        /// The offending value.
        value: String,
        /// What is allowed, and how to fix it.
        allowed: String,
    },
    /// A `--set` argument is malformed.
    #[error("--set {argument}: {message}")]
    Override {
        /// The argument as given.
        argument: String,
        /// What is wrong and how to write it.
        message: String,
    },
}

/// A field-level problem before the file name is attached (used by validation).
#[derive(Debug, Clone, PartialEq)]
pub struct FieldProblem {
    /// Dotted path of the field.
    pub field: String,
    /// The offending value, as text.
    pub value: String,
    /// What is allowed, and how to fix it.
    pub allowed: String,
}

/// Reads, overrides and validates a scene file.
///
/// `overrides` are `path.to.field=value` strings; each value is parsed as a TOML value
/// (`1.5`, `"trt"`, `[0, 0, 2e-6]`, `true`), a bare word is taken as a string.
pub fn load_scene(path: &Path, overrides: &[String]) -> Result<Scene, SceneError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io {
        file: file.clone(),
        source,
    })?;
    let default_name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".to_owned());
    parse_scene(&text, &file, &default_name, overrides)
}

/// Parses, overrides and validates scene text; `file` names its origin in error messages.
pub fn parse_scene(
    text: &str,
    file: &str,
    default_name: &str,
    overrides: &[String],
) -> Result<Scene, SceneError> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| SceneError::Syntax {
            file: file.to_owned(),
            message: e.to_string(),
        })?;
    for argument in overrides {
        apply_override(&mut table, argument)?;
    }
    let file_label = if overrides.is_empty() {
        file.to_owned()
    } else {
        format!("{file} (with --set {})", overrides.join(", --set "))
    };
    let mut scene: Scene = serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(
        |e: serde_path_to_error::Error<toml::de::Error>| {
            let field = e.path().to_string();
            SceneError::Field {
                file: file_label.clone(),
                field: if field == "." {
                    "(top level)".into()
                } else {
                    field
                },
                message: e.into_inner().message().to_owned(),
            }
        },
    )?;
    if scene.name.is_empty() {
        scene.name = default_name.to_owned();
    }
    validate(&scene).map_err(|p| SceneError::Invalid {
        file: file_label,
        field: p.field,
        value: p.value,
        allowed: p.allowed,
    })?;
    Ok(scene)
}

/// Applies one `path.to.field=value` override to a parsed TOML table.
fn apply_override(table: &mut toml::Table, argument: &str) -> Result<(), SceneError> {
    let bad = |message: &str| SceneError::Override {
        argument: argument.to_owned(),
        message: message.to_owned(),
    };
    let (path, raw) = argument
        .split_once('=')
        .ok_or_else(|| bad("expected path.to.field=value, e.g. --set fluid.tau=0.8"))?;
    let path = path.trim();
    let keys: Vec<&str> = path.split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err(bad("empty key in the field path; write e.g. fluid.tau=0.8"));
    }
    let value = parse_value(raw.trim());
    let (last, parents) = keys.split_last().ok_or_else(|| bad("empty field path"))?;
    let mut cursor = table;
    for (depth, key) in parents.iter().enumerate() {
        let entry = cursor
            .entry((*key).to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cursor = entry.as_table_mut().ok_or_else(|| SceneError::Override {
            argument: argument.to_owned(),
            message: format!(
                "`{}` is a value, not a table, so it has no field `{}`",
                keys[..=depth].join("."),
                keys[depth + 1]
            ),
        })?;
    }
    cursor.insert((*last).to_owned(), value);
    Ok(())
}

/// Parses the right-hand side of an override as a TOML value, or as a bare string.
fn parse_value(raw: &str) -> toml::Value {
    let probe = format!("v = {raw}");
    match probe.parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| toml::Value::String(raw.to_owned())),
        Err(_) => toml::Value::String(raw.to_owned()),
    }
}

/// Renders a scene as TOML: this is the effective scene handed to participants and recorded
/// in the output.
pub fn scene_to_toml(scene: &Scene) -> String {
    // Serialising plain data structures with only strings, numbers, arrays and tables cannot fail.
    toml::to_string(scene).unwrap_or_else(|e| format!("# scene could not be rendered: {e}\n"))
}
