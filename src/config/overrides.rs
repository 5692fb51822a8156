//! `--set KEY=VALUE`: overriding one key of a config file from the command line.

/// value to give it. VALUE is read as a TOML value (`0`, `3e-4`, `true`, `[120.0, 150.0]`,
/// `"text"`); anything that is not one is taken as a string, so `--set
/// policy.bayes.eval_weights=mc:4` needs no quotes.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyOverride {
    pub key: String,
    pub value: toml::Value,
}

impl std::str::FromStr for KeyOverride {
    type Err = String;

    fn from_str(flag: &str) -> Result<KeyOverride, String> {
        let (key, value) = flag
            .split_once('=')
            .ok_or_else(|| format!("`{flag}`: expected KEY=VALUE, e.g. train.blink_envs=0"))?;
        let key = key.trim();
        let valid_segment =
            |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !key.split('.').all(valid_segment) {
            return Err(format!(
                "`{flag}`: `{key}` is not a config key; expected dotted names such as \
                 train.blink_envs or sensor.fov_deg"
            ));
        }
        let value = value.trim();
        let value = format!("v = {value}")
            .parse::<toml::Table>()
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.to_string()));
        Ok(KeyOverride {
            key: key.to_string(),
            value,
        })
    }
}

impl KeyOverride {
    /// The flag as the user would write it, for error messages.
    pub fn flag(&self) -> String {
        format!("--set {}={}", self.key, self.value)
    }

    /// Writes the value into `document`, creating the tables on its path that the file omits.
    pub(super) fn apply(&self, document: &mut toml::Table) -> Result<(), String> {
        let mut segments: Vec<&str> = self.key.split('.').collect();
        let leaf = segments.pop().expect("a key has at least one segment");
        let mut table = document;
        let mut path = String::new();
        for segment in segments {
            if !path.is_empty() {
                path.push('.');
            }
            path.push_str(segment);
            let entry = table
                .entry(segment.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            table = match entry {
                toml::Value::Table(t) => t,
                other => {
                    return Err(format!(
                        "`{path}` is a {}, not a table, so it has no key `{leaf}`",
                        other.type_str()
                    ));
                }
            };
        }
        table.insert(leaf.to_string(), self.value.clone());
        Ok(())
    }
}
