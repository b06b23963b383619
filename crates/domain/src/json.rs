//! JSON decoding that names the field at fault, shared by the CLI and the HTTP API.

use serde::de::DeserializeOwned;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JsonError {
    /// Not JSON at all (HTTP 400).
    #[error("malformed JSON: {0}")]
    Syntax(String),
    /// JSON of the wrong shape: a missing field, a wrong type (HTTP 422).
    #[error("{field}: {message}")]
    Data { field: String, message: String },
}

pub fn parse<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, JsonError> {
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let value: T = serde_path_to_error::deserialize(&mut *de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if inner.is_syntax() || inner.is_eof() {
            JsonError::Syntax(inner.to_string())
        } else {
            let message = strip_position(&inner.to_string());
            let parent = if path == "." { String::new() } else { path };
            JsonError::Data {
                field: match named_field(&message) {
                    Some(name) if parent.is_empty() => name.to_string(),
                    Some(name) => format!("{parent}.{name}"),
                    None => parent,
                },
                message,
            }
        }
    })?;
    // Bytes after the value (`{…}xyz`, a second object) make the body malformed,
    // not a value to store with the rest ignored.
    de.end().map_err(|e| JsonError::Syntax(e.to_string()))?;
    Ok(value)
}

/// A missing field is reported at its parent's path; the field itself is only in
/// serde's message ("missing field `taken_at`"). (An unknown one is in the path.)
fn named_field(message: &str) -> Option<&str> {
    message.strip_prefix("missing field `")?.split('`').next()
}

/// serde_json appends " at line 1 column 42", which means nothing to a tablet user.
fn strip_position(msg: &str) -> String {
    match msg.rfind(" at line ") {
        Some(i) => msg[..i].to_string(),
        None => msg.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use caisson_model::SimulationRequest;

    #[test]
    fn a_missing_nested_field_is_named_by_its_path() {
        let body = br#"{"site": {"name": "x", "caisson": {}}, "state": {}, "plan": {"steps": []}}"#;
        match parse::<SimulationRequest>(body) {
            Err(JsonError::Data { field, message }) => {
                assert_eq!(field, "site.caisson.weight_kn");
                assert!(message.contains("weight_kn"), "{message}");
            }
            other => panic!("expected a data error, got {other:?}"),
        }
    }

    #[test]
    fn a_missing_or_unknown_top_level_field_is_named() {
        let missing = parse::<caisson_model::Plan>(b"{}");
        assert!(matches!(missing, Err(JsonError::Data { field, .. }) if field == "steps"));
        let unknown = parse::<caisson_model::Plan>(br#"{"steps": [], "stpes": 1}"#);
        assert!(matches!(unknown, Err(JsonError::Data { field, .. }) if field == "stpes"));
    }

    #[test]
    fn bytes_after_the_value_are_a_syntax_error() {
        for body in [
            &br#"{"steps": []}xyz"#[..],
            br#"{"steps": []}{"steps": []}"#,
        ] {
            assert!(matches!(
                parse::<caisson_model::Plan>(body),
                Err(JsonError::Syntax(_))
            ));
        }
        let plan = parse::<caisson_model::Plan>(b"{\"steps\": []} \n");
        assert_eq!(plan.unwrap().steps, []);
    }

    #[test]
    fn broken_json_is_a_syntax_error() {
        assert!(matches!(
            parse::<SimulationRequest>(b"{\"site\": "),
            Err(JsonError::Syntax(_))
        ));
    }
}
