//! Standard Webhooks signatures, keyed as API.md says: with the UTF-8 bytes of the
//! secret as given (not base64-decoded; a `whsec_` prefix is part of the key).

use standardwebhooks::Webhook;

/// `v1,<base64 HMAC-SHA256 of "{id}.{timestamp}.{body}">`.
pub fn sign(secret: &str, id: &str, timestamp: i64, body: &str) -> String {
    Webhook::from_bytes(secret.as_bytes().to_vec())
        .and_then(|w| w.sign(id, timestamp, body.as_bytes()))
        // Neither fails: any bytes are a key, and a `&str` is UTF-8.
        .expect("raw key bytes and a UTF-8 body always sign")
}

#[cfg(test)]
mod tests {
    use super::*;

    const BODY: &str = r#"{"id":"evt_1","value":1.31}"#;

    // Computed independently:
    // python3 -c 'import hmac,hashlib,base64; print(base64.b64encode(hmac.new(
    //   KEY.encode(), b"evt_1.1767225600.{\"id\":\"evt_1\",\"value\":1.31}",
    //   hashlib.sha256).digest()).decode())'
    #[test]
    fn a_whsec_prefix_is_part_of_the_key_and_is_not_base64_decoded() {
        assert_eq!(
            sign(
                "whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw",
                "evt_1",
                1_767_225_600,
                BODY
            ),
            "v1,Q4pYZmjOUWGZpqPP3w99/gtfmZMXOCWjmcpoknZqGKU="
        );
    }

    #[test]
    fn a_secret_is_keyed_by_its_utf8_bytes() {
        assert_eq!(
            sign("s3cr3t ü", "evt_1", 1_767_225_600, BODY),
            "v1,2xjP3aTcn6eF2lpTaqzATutqRE1EXUEIrraCyuuPjtQ="
        );
    }
}
