//! Reading config TOML ([`parse_config`], shared by the env and train configs): syntax and field
//! errors naming the field, and every number finite. TOML can spell `nan` and `inf`, and `1e53` in
//! an `f32` field reads as `inf` (found by fuzzing, `docs/reliability.md`). No unidex setting means
//! either, and a run folder's saved `config.toml` holding one would not read back (nor compare equal).

/// The dotted path (`ppo.lr`, `env.hand_start[2]`) of the first non-finite float in a parsed
/// TOML document.
pub fn first_non_finite(document: &toml::Table) -> Option<String> {
    fn walk(v: &toml::Value, path: &mut String) -> bool {
        match v {
            toml::Value::Float(x) => !x.is_finite(),
            toml::Value::Table(t) => t.iter().any(|(k, v)| {
                let len = path.len();
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(k);
                let found = walk(v, path);
                if !found {
                    path.truncate(len);
                }
                found
            }),
            toml::Value::Array(a) => a.iter().enumerate().any(|(i, v)| {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                let found = walk(v, path);
                if !found {
                    path.truncate(len);
                }
                found
            }),
            _ => false,
        }
    }
    let mut path = String::new();
    let found = document.iter().any(|(key, v)| {
        path.clear();
        path.push_str(key);
        walk(v, &mut path)
    });
    found.then_some(path)
}

/// The dotted path of the first non-finite number of a parsed config, as its TOML would spell it
/// (`None` when all are finite, or when the value does not serialise to a TOML table).
pub fn first_non_finite_field<T: serde::Serialize>(cfg: &T) -> Option<String> {
    toml::Table::try_from(cfg)
        .ok()
        .and_then(|t| first_non_finite(&t))
}

/// A config field at fault: its dotted path (or the TOML text at fault) and what was expected.
#[derive(Clone, Debug, PartialEq)]
pub struct FieldError {
    /// Dotted path (`ppo.lr_min`) or the offending TOML text.
    pub field: String,
    /// What was wrong or expected.
    pub message: String,
}

/// Parses config TOML into `T`. TOML syntax, unknown or mistyped fields, and a non-finite number in
/// any field (checked on the parsed values, so a number too large for its `f32` field, read as
/// `inf`, is caught too) are errors naming the field. Range checks are the config's own `validate`.
pub fn parse_config<T>(text: &str) -> Result<T, FieldError>
where
    T: serde::de::DeserializeOwned + serde::Serialize,
{
    let cfg: T = toml::from_str(text).map_err(|e| FieldError {
        field: e
            .span()
            .and_then(|s| text.get(s))
            .map(|s| s.trim().to_string())
            .unwrap_or_default(),
        message: e.message().to_string(),
    })?;
    if let Some(field) = first_non_finite_field(&cfg) {
        return Err(FieldError {
            field,
            message: "expected a finite number within the field's range (nan, inf and values \
                      beyond f32's ±3.4e38 are not settings)"
                .into(),
        });
    }
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(text: &str) -> Option<String> {
        first_non_finite(&toml::from_str::<toml::Table>(text).unwrap())
    }

    #[test]
    fn names_the_first_non_finite_number_by_its_dotted_path() {
        assert_eq!(
            check("a = 1.0\n[b]\nc = [0.0, 2.0, nan]\n"),
            Some("b.c[2]".into())
        );
        assert_eq!(check("[x.y]\nz = -inf\n"), Some("x.y.z".into()));
        assert_eq!(check("a = 1.5\nb = [1, 2]\n[c]\nd = \"nan\"\n"), None);
    }

    #[test]
    fn an_f32_field_overflowed_by_its_toml_number_is_named() {
        #[derive(serde::Serialize, serde::Deserialize)]
        struct Inner {
            rate: f32,
        }
        #[derive(serde::Serialize, serde::Deserialize)]
        struct Cfg {
            inner: Inner,
        }
        let cfg: Cfg = toml::from_str("[inner]\nrate = 1e53\n").unwrap();
        assert_eq!(first_non_finite_field(&cfg), Some("inner.rate".into()));
        let cfg: Cfg = toml::from_str("[inner]\nrate = 3e38\n").unwrap();
        assert_eq!(first_non_finite_field(&cfg), None);
    }
}
