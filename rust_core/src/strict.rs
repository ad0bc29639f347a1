//! Files read by serde with the strict reader's errors (those of [`crate::model`]'s planar
//! files): every error names the file, the JSON path (`controller.kp`, `arms[1].hand`) and the
//! value found there; an unknown key names the nearest valid one.

use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::error::{Error, Result};

/// `"unknown key; did you mean "<nearest>"?"` for `key` when a key of `allowed` is within
/// `max(3, len / 3)` edits of it, else `"unknown key; expected one of ..."`: the hint of every
/// strict reader.
pub fn unknown_key(key: &str, allowed: &[&str]) -> String {
    let best = allowed
        .iter()
        .map(|a| (strsim::levenshtein(key, a), *a))
        .min()
        .filter(|(d, a)| *d <= 3.max(a.len() / 3));
    match best {
        Some((_, a)) => format!("unknown key; did you mean \"{a}\"?"),
        None => format!("unknown key; expected one of {}", allowed.join(", ")),
    }
}

/// Parse `text` (the contents of `file`) as a `T`: malformed JSON is [`Error::Json`]; a key,
/// type or value serde refuses is [`Error::Model`] with the JSON path, the value there and the
/// reason (for an unknown key, [`unknown_key`]'s hint).
pub fn from_json<T: DeserializeOwned>(text: &str, file: &str) -> Result<T> {
    let mut de = serde_json::Deserializer::from_str(text);
    let err = match serde_path_to_error::deserialize::<_, T>(&mut de) {
        Ok(v) => return de.end().map(|()| v).map_err(|e| json_error(file, &e)),
        Err(e) => e,
    };
    let mut path = err.path().to_string();
    if path == "." {
        path.clear();
    }
    let inner = err.into_inner();
    if !inner.is_data() {
        return Err(json_error(file, &inner));
    }
    let text_of = inner.to_string();
    let reason = without_position(&text_of);
    let doc: Value = serde_json::from_str(text).unwrap_or(Value::Null);
    let (path, reason) = match unknown_field(reason) {
        Some((key, allowed)) => {
            // an internally tagged enum's content is buffered: its path stops above the key
            if !(path == key || path.ends_with(&format!(".{key}"))) {
                path = if path.is_empty() {
                    key.clone()
                } else {
                    format!("{path}.{key}")
                };
            }
            let allowed: Vec<&str> = allowed.iter().map(String::as_str).collect();
            (path, unknown_key(&key, &allowed))
        }
        None => (path, reason.to_string()),
    };
    let value = lookup(&doc, &path).map_or_else(|| "<missing>".to_string(), |v| v.to_string());
    Err(Error::Model {
        file: file.into(),
        path: if path.is_empty() {
            "<root>".into()
        } else {
            path
        },
        value,
        reason,
    })
}

/// A serde_json error on `file`'s text as [`Error::Json`] (its line and column, the reason
/// without serde's own copy of them): every JSON reader's malformed-text error.
pub fn json_error(file: &str, e: &serde_json::Error) -> Error {
    Error::Json {
        file: file.into(),
        line: e.line(),
        column: e.column(),
        reason: without_position(&e.to_string()).to_string(),
    }
}

/// serde_json's message without its trailing `" at line L column C"`.
fn without_position(text: &str) -> &str {
    match text.rfind(" at line ") {
        Some(k) => &text[..k],
        None => text,
    }
}

/// The key and the valid keys of serde's ``unknown field `k`, expected one of `a`, `b` `` (or
/// ``expected `a` or `b` ``, ``there are no fields``).
fn unknown_field(reason: &str) -> Option<(String, Vec<String>)> {
    let rest = reason.strip_prefix("unknown field `")?;
    let (key, rest) = rest.split_once('`')?;
    let allowed = rest
        .split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect();
    Some((key.to_string(), allowed))
}

/// The value at `path` (`a.b[2].c`) of `doc`, if there is one.
fn lookup<'v>(doc: &'v Value, path: &str) -> Option<&'v Value> {
    let mut v = doc;
    for part in path.split('.').filter(|p| !p.is_empty()) {
        let (key, indices) = match part.find('[') {
            Some(k) => (&part[..k], &part[k..]),
            None => (part, ""),
        };
        if !key.is_empty() {
            v = v.get(key)?;
        }
        for ix in indices.split(['[', ']']).filter(|s| !s.is_empty()) {
            v = v.get(ix.parse::<usize>().ok()?)?;
        }
    }
    Some(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        #[allow(dead_code)]
        kp: f64,
        #[allow(dead_code)]
        kd: f64,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Outer {
        #[allow(dead_code)]
        duration: f64,
        #[allow(dead_code)]
        gains: Vec<Inner>,
    }

    fn msg(text: &str) -> String {
        from_json::<Outer>(text, "f.json").unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_path_the_value_and_the_nearest_key() {
        let ok = r#"{"duration": 1, "gains": [{"kp": 1, "kd": 2}]}"#;
        assert!(from_json::<Outer>(ok, "f.json").is_ok());
        let typo = r#"{"duration": 1, "gains": [{"kp": 1, "kd": 2}, {"kp": 1, "kdd": 3}]}"#;
        assert_eq!(
            msg(typo),
            "f.json: gains[1].kdd = 3: unknown key; did you mean \"kd\"?"
        );
        let far = r#"{"duration": 1, "gains": [], "zzzzzzzzz": 0}"#;
        assert_eq!(
            msg(far),
            "f.json: zzzzzzzzz = 0: unknown key; expected one of duration, gains"
        );
        let ty = r#"{"duration": "long", "gains": []}"#;
        assert!(
            msg(ty).starts_with("f.json: duration = \"long\": invalid type: string"),
            "{}",
            msg(ty)
        );
        let missing = r#"{"gains": []}"#;
        assert_eq!(
            msg(missing),
            "f.json: <root> = {\"gains\":[]}: missing field `duration`"
        );
        assert!(matches!(
            from_json::<Outer>("{\"duration\": 1,", "f.json"),
            Err(Error::Json { line: 1, .. })
        ));
        assert!(matches!(
            from_json::<Outer>("{\"duration\": 1, \"gains\": []} x", "f.json"),
            Err(Error::Json { .. })
        ));
    }
}
