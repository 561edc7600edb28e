//! TOML reading and writing shared by [`crate::config`] and [`crate::calibration`] (host, `std`).
//!
//! Both files are read the same way: the path is read to a string (an I/O error names the path),
//! the text is parsed with serde (the parser's message names the key and line, prefixed by the
//! origin), then each type checks its own values. [`TomlErrors`] lets each type keep its own
//! error enum while the plumbing lives here once.

use std::string::{String, ToString};

/// How a type's error enum carries the two failures every TOML file shares.
pub(crate) trait TomlErrors: Sized {
    /// The file at `path` could not be read.
    fn io(path: String, source: std::io::Error) -> Self;
    /// The text from `origin` is not valid TOML or does not match the schema.
    fn parse(origin: String, message: String) -> Self;
}

/// Parses `text` (from `origin`, a path or `<string>`) into `T`, without further checks.
pub(crate) fn parse<T, E>(text: &str, origin: &str) -> Result<T, E>
where
    T: serde::de::DeserializeOwned,
    E: TomlErrors,
{
    toml::from_str(text).map_err(|e| E::parse(origin.into(), e.to_string()))
}

/// Reads the file at `path` and hands its text and display name to `from_str`.
pub(crate) fn load<T, E>(
    path: &std::path::Path,
    from_str: impl FnOnce(&str, &str) -> Result<T, E>,
) -> Result<T, E>
where
    E: TomlErrors,
{
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| E::io(name.clone(), source))?;
    from_str(&text, &name)
}

/// A value could not be written as TOML.
#[derive(Debug, thiserror::Error)]
#[error("cannot write the {what} as TOML: {message}")]
pub struct TomlWriteError {
    /// What was being written (`configuration`, `calibration`).
    pub what: &'static str,
    /// The serialiser's message.
    pub message: String,
}

/// Serialises `value` (named `what` in the error) to TOML text.
pub(crate) fn to_string<T: serde::Serialize>(
    value: &T,
    what: &'static str,
) -> Result<String, TomlWriteError> {
    toml::to_string(value).map_err(|e| TomlWriteError {
        what,
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn write_error_is_typed_not_empty() {
        // A bare number is not a TOML document: the serialiser must refuse it, and the error
        // must say what was being written (it used to come back as an empty string).
        let err = to_string(&42u32, "configuration").unwrap_err();
        assert_eq!(err.what, "configuration");
        assert!(!err.message.is_empty());
        assert!(
            err.to_string()
                .starts_with("cannot write the configuration as TOML")
        );
    }

    #[test]
    fn calibration_and_config_round_trip() {
        let cfg = crate::Config::paper_default();
        let text = cfg.to_toml_string().unwrap();
        assert_eq!(crate::Config::from_toml_str(&text, "<rt>").unwrap(), cfg);
        let cal =
            crate::Calibration::from_model_grid(&cfg.beacon, &cfg.receiver, cfg.height_m, 1.0)
                .unwrap();
        let text = cal.to_toml_string().unwrap();
        let back = crate::Calibration::from_toml_str(&text, "<rt>").unwrap();
        assert_eq!(back.k, cal.k);
        assert_eq!(back.b, cal.b);
    }

    #[test]
    fn io_and_parse_errors_name_their_origin() {
        let err = crate::Calibration::load("/nonexistent/cal.toml").unwrap_err();
        assert!(matches!(
            err,
            crate::calibration::CalibrationError::Io { .. }
        ));
        assert!(
            err.to_string().starts_with("/nonexistent/cal.toml: "),
            "{err}"
        );
        let err = crate::Calibration::from_toml_str("k = 1", "cal.toml").unwrap_err();
        assert!(matches!(
            err,
            crate::calibration::CalibrationError::Parse { .. }
        ));
        assert!(err.to_string().starts_with("cal.toml: "), "{err}");
    }
}
