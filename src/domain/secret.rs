//! Webhook signing secrets (the Standard Webhooks specification's form) and their
//! encryption at rest.
//!
//! A secret is `whsec_` followed by the base64 of its key bytes, and the HMAC key
//! is those decoded bytes, so the official verification libraries take it as it
//! is. Stored secrets are sealed with an AEAD (XChaCha20-Poly1305) under the
//! operator's key when one is configured, and kept as given otherwise.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use chacha20poly1305::aead::{Aead, AeadCore, KeyInit, OsRng};
use chacha20poly1305::{XChaCha20Poly1305, XNonce};

const PREFIX: &str = "whsec_";
/// The key sizes a given secret may have (bytes).
pub const KEY_BYTES: std::ops::RangeInclusive<usize> = 24..=64;
/// The size of the keys the service makes.
const NEW_KEY_BYTES: usize = 32;
/// A sealed secret as stored: this, then the base64 of nonce and ciphertext.
const SEALED: &str = "enc:v1:";

/// A new secret: `whsec_` and the base64 of 32 random bytes.
pub fn new_signing_secret() -> String {
    let key: [u8; NEW_KEY_BYTES] = rand::random();
    format!("{PREFIX}{}", STANDARD.encode(key))
}

/// The HMAC key of a secret of the specification's form, `None` for any other text.
pub fn signing_key(secret: &str) -> Option<Vec<u8>> {
    let key = STANDARD.decode(secret.strip_prefix(PREFIX)?).ok()?;
    KEY_BYTES.contains(&key.len()).then_some(key)
}

/// The operator's key for secrets at rest (`CAISSON_WATCH_SECRET_KEY`).
#[derive(Clone)]
pub struct SealKey(XChaCha20Poly1305);

impl std::fmt::Debug for SealKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SealKey(…)")
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SealError {
    #[error("the secret key must be the base64 of 32 bytes (e.g. `openssl rand -base64 32`)")]
    BadKey,
    #[error("a stored secret is encrypted, and no CAISSON_WATCH_SECRET_KEY is set")]
    NoKey,
    #[error("a stored secret cannot be decrypted with this CAISSON_WATCH_SECRET_KEY")]
    WrongKey,
}

impl SealKey {
    /// From the base64 of 32 bytes.
    pub fn from_base64(text: &str) -> Result<Self, SealError> {
        let bytes = STANDARD
            .decode(text.trim())
            .map_err(|_| SealError::BadKey)?;
        let cipher = XChaCha20Poly1305::new_from_slice(&bytes).map_err(|_| SealError::BadKey)?;
        Ok(Self(cipher))
    }

    /// `secret` as it is stored under this key.
    pub fn seal(&self, secret: &str) -> String {
        let nonce = XChaCha20Poly1305::generate_nonce(&mut OsRng);
        let sealed = self
            .0
            .encrypt(&nonce, secret.as_bytes())
            .expect("XChaCha20-Poly1305 encrypts any message this short");
        let mut bytes = nonce.to_vec();
        bytes.extend(sealed);
        format!("{SEALED}{}", STANDARD.encode(bytes))
    }
}

/// The secret as given, from what is stored: sealed under `key`, or plain (stored
/// without a key, or before keys were used).
pub fn open(stored: &str, key: Option<&SealKey>) -> Result<String, SealError> {
    let Some(sealed) = stored.strip_prefix(SEALED) else {
        return Ok(stored.to_string());
    };
    let key = key.ok_or(SealError::NoKey)?;
    let bytes = STANDARD.decode(sealed).map_err(|_| SealError::WrongKey)?;
    let nonce_len = std::mem::size_of::<XNonce>();
    if bytes.len() < nonce_len {
        return Err(SealError::WrongKey);
    }
    let (nonce, ciphertext) = bytes.split_at(nonce_len);
    let plain = key
        .0
        .decrypt(XNonce::from_slice(nonce), ciphertext)
        .map_err(|_| SealError::WrongKey)?;
    String::from_utf8(plain).map_err(|_| SealError::WrongKey)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_secret_has_the_specifications_form_and_a_32_byte_key() {
        let secret = new_signing_secret();
        assert!(secret.starts_with("whsec_"));
        assert_eq!(signing_key(&secret).map(|k| k.len()), Some(32));
        assert_ne!(secret, new_signing_secret());
    }

    #[test]
    fn only_whsec_and_the_base64_of_24_to_64_bytes_is_a_secret() {
        let of = |n: usize| format!("whsec_{}", STANDARD.encode(vec![7u8; n]));
        assert_eq!(signing_key(&of(23)), None);
        assert_eq!(signing_key(&of(24)), Some(vec![7; 24]));
        assert_eq!(signing_key(&of(64)), Some(vec![7; 64]));
        assert_eq!(signing_key(&of(65)), None);
        assert_eq!(signing_key(&STANDARD.encode([7u8; 32])), None, "no prefix");
        assert_eq!(signing_key("whsec_not base64!"), None);
    }

    #[test]
    fn a_sealed_secret_opens_only_with_its_key() {
        let key = SealKey::from_base64(&STANDARD.encode([1u8; 32])).unwrap();
        let other = SealKey::from_base64(&STANDARD.encode([2u8; 32])).unwrap();
        let secret = new_signing_secret();
        let sealed = key.seal(&secret);
        assert!(sealed.starts_with("enc:v1:") && !sealed.contains(&secret[6..]));
        assert_ne!(sealed, key.seal(&secret), "a fresh nonce each time");
        assert_eq!(open(&sealed, Some(&key)), Ok(secret.clone()));
        assert_eq!(open(&sealed, Some(&other)), Err(SealError::WrongKey));
        assert_eq!(open(&sealed, None), Err(SealError::NoKey));
        assert_eq!(
            open(&secret, Some(&key)),
            Ok(secret),
            "plain rows still read"
        );
        assert_eq!(
            SealKey::from_base64("c2hvcnQ=").map(|_| ()),
            Err(SealError::BadKey)
        );
    }
}
