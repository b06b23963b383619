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
    let value: T = serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if inner.is_syntax() || inner.is_eof() {
            JsonError::Syntax(inner.to_string())
        } else {
            JsonError::Data {
                field: if path == "." { String::new() } else { path },
                message: strip_position(&inner.to_string()),
            }
        }
    })?;
    Ok(value)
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
    use crate::model::SimulationRequest;

    #[test]
    fn a_missing_nested_field_is_named_by_its_path() {
        let body = br#"{"site": {"name": "x", "caisson": {}}, "state": {}, "plan": {"steps": []}}"#;
        match parse::<SimulationRequest>(body) {
            Err(JsonError::Data { field, message }) => {
                assert_eq!(field, "site.caisson");
                assert!(message.contains("weight_kn"), "{message}");
            }
            other => panic!("expected a data error, got {other:?}"),
        }
    }

    #[test]
    fn broken_json_is_a_syntax_error() {
        assert!(matches!(
            parse::<SimulationRequest>(b"{\"site\": "),
            Err(JsonError::Syntax(_))
        ));
    }
}
