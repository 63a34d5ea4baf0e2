//! Error types for user input: every message names the file and the field, and maps to exit
//! code 2 at the command line. JSON files are read strictly (`dosverify_check::json`): a key
//! twice in one object is an error naming its path.

use std::fmt;

/// Bad user input (a file that is missing, malformed or inconsistent).
#[derive(Clone, Debug, PartialEq)]
pub struct InputError {
    pub file: String,
    /// JSON path of the offending field, e.g. `dynamics[1]` or `training.n_traj`.
    pub field: String,
    pub message: String,
}

impl InputError {
    pub fn new(
        file: impl Into<String>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        InputError {
            file: file.into(),
            field: field.into(),
            message: message.into(),
        }
    }
}

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.field.is_empty() {
            write!(f, "{}: {}", self.file, self.message)
        } else {
            write!(f, "{}: field `{}`: {}", self.file, self.field, self.message)
        }
    }
}

impl std::error::Error for InputError {}

/// Errors of a command: bad input (exit 2), a failure while running (exit 1), or a sharded
/// certification that needs another round of shard jobs (exit 3: `dosverify merge` wrote the
/// next plan instead of a certificate; not a failure).
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error("{0}")]
    Input(#[from] InputError),
    #[error("{0}")]
    Failed(String),
    #[error("{0}")]
    NextRound(String),
}

/// The exit code of `dosverify merge` when a level must shrink and the next plan was written.
pub const EXIT_NEXT_ROUND: i32 = 3;

impl CliError {
    pub fn exit_code(&self) -> i32 {
        match self {
            CliError::Input(_) => 2,
            CliError::Failed(_) => 1,
            CliError::NextRound(_) => EXIT_NEXT_ROUND,
        }
    }
}

/// Write `bytes` to `path` atomically: into a temporary file beside it, then renamed over it, so
/// a run that is killed or fails never leaves a truncated file or loses the previous one.
pub fn write_atomic(path: &std::path::Path, bytes: impl AsRef<[u8]>) -> Result<(), CliError> {
    write_atomic_with(path, |w| w.write_all(bytes.as_ref())).map(|_| ())
}

/// As `write_atomic`, with the contents written by `body` to a buffered writer (so a large file
/// is never held in memory). Returns the bytes written.
pub fn write_atomic_with(
    path: &std::path::Path,
    body: impl FnOnce(&mut dyn std::io::Write) -> std::io::Result<()>,
) -> Result<u64, CliError> {
    use std::io::Write;
    let name = path
        .file_name()
        .map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    let fail =
        |e: std::io::Error| CliError::Failed(format!("cannot write {}: {e}", path.display()));
    let written = (|| {
        let mut w = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        body(&mut w)?;
        w.flush()?;
        Ok(w.get_ref().metadata()?.len())
    })();
    let len = match written {
        Ok(n) => n,
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            return Err(fail(e));
        }
    };
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        fail(e)
    })?;
    Ok(len)
}

/// Read a JSON file into `T`, naming the file and the failing field on error.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T, InputError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError::new(&file, "", format!("cannot read: {e}")))?;
    parse_json(&text, &file)
}

/// Parse JSON text into `T`; serde's message names the unknown or missing field and the line.
/// A key that occurs twice in one object is an error naming its JSON path (as the field) and
/// the key: a file must mean one thing.
pub fn parse_json<T: serde::de::DeserializeOwned>(text: &str, file: &str) -> Result<T, InputError> {
    use dosverify_check::json::JsonError;
    dosverify_check::json::from_str_strict(text).map_err(|e| match e {
        JsonError::DuplicateKey {
            path,
            key,
            line,
            column,
        } => InputError::new(
            file,
            path,
            format!(
                "duplicate key `{key}` (line {line}, column {column}): a key may occur only \
                 once per object"
            ),
        ),
        JsonError::Serde(e) => {
            // A partition node that does not read (a certificate's): name its path, which
            // serde's message (line and column only) does not.
            if let Some((field, msg)) = serde_json::from_str::<serde_json::Value>(text)
                .ok()
                .and_then(|v| dosverify_check::nodes::locate(&v))
            {
                return InputError::new(file, field, msg);
            }
            let msg = e.to_string();
            let field = field_from_serde(&msg);
            InputError::new(file, field, msg)
        }
    })
}

/// Parse an optional settings section (`"training"`, `"baseline"`, `"certification"`) of a
/// system file: absent means defaults; an unknown or ill-typed key is an error naming
/// `section.key`.
pub fn parse_section<T: serde::de::DeserializeOwned + Default>(
    value: Option<&serde_json::Value>,
    file: &str,
    section: &str,
) -> Result<T, InputError> {
    match value {
        None => Ok(T::default()),
        Some(v) => serde_json::from_value(v.clone()).map_err(|e| {
            let msg = e.to_string();
            let key = field_from_serde(&msg);
            let field = if key.is_empty() {
                section.to_string()
            } else {
                format!("{section}.{key}")
            };
            InputError::new(file, field, msg)
        }),
    }
}

fn field_from_serde(msg: &str) -> String {
    // serde messages look like "unknown field `foo`, expected ..." or "missing field `bar`".
    for key in ["unknown field `", "missing field `"] {
        if let Some(i) = msg.find(key) {
            let rest = &msg[i + key.len()..];
            if let Some(j) = rest.find('`') {
                return rest[..j].to_string();
            }
        }
    }
    String::new()
}
