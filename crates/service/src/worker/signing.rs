//! Standard Webhooks signatures, keyed as the specification says: the HMAC key is
//! the base64-decoded part of a `whsec_` secret, so the official libraries verify
//! them (a secret of another form: `SigningSecret::key`).

use standardwebhooks::Webhook;

use caisson_domain::secret::SigningSecret;

/// `v1,<base64 HMAC-SHA256 of "{id}.{timestamp}.{body}">`.
pub fn sign(secret: &SigningSecret, id: &str, timestamp: i64, body: &str) -> String {
    Webhook::from_bytes(secret.key())
        .and_then(|w| w.sign(id, timestamp, body.as_bytes()))
        // Neither fails: any bytes are a key, and a `&str` is UTF-8.
        .expect("raw key bytes and a UTF-8 body always sign")
}

#[cfg(test)]
mod tests {
    use super::*;

    use caisson_domain::secret::StoredSecret;

    const BODY: &str = r#"{"id":"evt_1","value":1.31}"#;

    /// `text` as a row stored without a key holds it, opened to sign.
    fn secret(text: &str) -> SigningSecret {
        StoredSecret::new(text.into()).open(None).unwrap()
    }

    // Computed independently:
    // python3 -c 'import hmac,hashlib,base64; print(base64.b64encode(hmac.new(
    //   KEY, b"evt_1.1767225600.{\"id\":\"evt_1\",\"value\":1.31}",
    //   hashlib.sha256).digest()).decode())'
    // with KEY = base64.b64decode("MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw") (24 bytes).
    #[test]
    fn a_whsec_secret_is_keyed_by_its_base64_decoded_bytes() {
        assert_eq!(
            sign(
                &secret("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw"),
                "evt_1",
                1_767_225_600,
                BODY
            ),
            "v1,8R1fEIqz51MN54nU3oqL2YaVXrF8pqLKl3qUxr9gGTA="
        );
    }

    // As above with KEY = "s3cr3t ü".encode(): a secret stored before they had to
    // be of the specification's form.
    #[test]
    fn a_secret_of_another_form_keeps_its_utf8_bytes_as_its_key() {
        assert_eq!(
            sign(&secret("s3cr3t ü"), "evt_1", 1_767_225_600, BODY),
            "v1,2xjP3aTcn6eF2lpTaqzATutqRE1EXUEIrraCyuuPjtQ="
        );
    }
}
