//! The checker every section uses: it knows the file, its text (for line numbers) and its
//! folder (for relative paths), and turns a bad value into a [`ConfigError`] that names the
//! file, the line and the dotted key.

use std::path::{Path, PathBuf};

use super::ConfigError;

/// Checks values of one file.
pub(super) struct Checker<'a> {
    file: String,
    text: &'a str,
    base: &'a Path,
}

impl<'a> Checker<'a> {
    pub(super) fn new(path: &'a Path, text: &'a str) -> Self {
        Checker {
            file: path.display().to_string(),
            text,
            base: path.parent().unwrap_or(Path::new(".")),
        }
    }

    /// The error for `section.key`, at the key's line (the section's for a missing key).
    pub(super) fn err(&self, section: &str, key: &str, reason: impl Into<String>) -> ConfigError {
        ConfigError {
            file: self.file.clone(),
            line: line_of(self.text, section, key),
            key: if section.is_empty() {
                key.to_string()
            } else {
                format!("{section}.{key}")
            },
            reason: reason.into(),
        }
    }

    /// The error for a file that does not parse as TOML or as the config's shape.
    pub(super) fn syntax(&self, e: &toml::de::Error) -> ConfigError {
        let line = e.span().map_or(0, |s| {
            self.text[..s.start.min(self.text.len())]
                .matches('\n')
                .count()
                + 1
        });
        let msg = e.message().replace('\n', " ");
        // serde names the unknown or mistyped key in its message; keep it first.
        let key = msg.split('`').nth(1).unwrap_or("-").to_string();
        ConfigError {
            file: self.file.clone(),
            line,
            key,
            reason: msg,
        }
    }

    /// A path relative to the config file's folder.
    pub(super) fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.base.join(p)
        }
    }

    /// A path that must exist.
    pub(super) fn existing(
        &self,
        section: &str,
        key: &str,
        p: &Path,
    ) -> Result<PathBuf, ConfigError> {
        let full = self.resolve(p);
        if full.exists() {
            Ok(full)
        } else {
            Err(self.err(section, key, format!("{} does not exist", full.display())))
        }
    }

    /// The text of a file that holds a secret (passwords), relative paths resolved; refused
    /// when others than its owner may read it (as ssh refuses such a key).
    pub(super) fn secret(&self, section: &str, key: &str, p: &Path) -> Result<String, ConfigError> {
        use std::os::unix::fs::PermissionsExt;
        let path = self.resolve(p);
        let shown = path.display();
        let fail = |reason: String| self.err(section, key, reason);
        let meta = std::fs::metadata(&path).map_err(|e| fail(format!("{shown}: {e}")))?;
        let mode = meta.permissions().mode() & 0o777;
        if mode & 0o077 != 0 {
            return Err(fail(format!(
                "{shown} holds passwords and is readable by others (mode {mode:03o}): chmod 600 it"
            )));
        }
        std::fs::read_to_string(&path).map_err(|e| fail(format!("{shown}: {e}")))
    }

    /// A finite number within `lo..=hi`.
    pub(super) fn in_range(
        &self,
        section: &str,
        key: &str,
        v: f64,
        lo: f64,
        hi: f64,
    ) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(v)
        } else {
            Err(self.err(section, key, format!("{v} is outside {lo}..={hi}")))
        }
    }

    /// `section.key` as a vector of finite numbers (TOML takes `nan` and `inf`).
    pub(super) fn finite(
        &self,
        section: &str,
        key: &str,
        v: [f64; 3],
    ) -> Result<nalgebra::Vector3<f64>, ConfigError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(nalgebra::Vector3::from(v))
        } else {
            Err(self.err(section, key, "must be [x, y, z] of finite numbers"))
        }
    }

    /// One of a few words (`None`: the first).
    pub(super) fn choice<'v>(
        &self,
        section: &str,
        key: &str,
        v: Option<&'v str>,
        words: &[&'v str],
    ) -> Result<&'v str, ConfigError> {
        match v {
            None => Ok(words[0]),
            Some(w) if words.contains(&w) => Ok(w),
            Some(other) => {
                Err(self.err(section, key, format!("{other:?} is not {}", or_list(words))))
            }
        }
    }
}

/// "a, b or c".
fn or_list(words: &[&str]) -> String {
    match words {
        [] => String::new(),
        [one] => (*one).to_string(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// The line (1-based) of `key` in `[section]`; for a key that is missing, the section's
/// header line (0 when the section is missing too).
fn line_of(text: &str, section: &str, key: &str) -> usize {
    let found = key_line(text, section, key);
    if found == 0 && !key.is_empty() {
        return key_line(text, section, "");
    }
    found
}

fn key_line(text: &str, section: &str, key: &str) -> usize {
    let mut in_section = section.is_empty();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.starts_with('[') {
            in_section = t.trim_matches(|c| c == '[' || c == ']').trim() == section;
            if key.is_empty() && in_section {
                return i + 1;
            }
            continue;
        }
        if in_section && !key.is_empty() {
            let name = t.split('=').next().unwrap_or("").trim();
            if name == key {
                return i + 1;
            }
        }
    }
    0
}
