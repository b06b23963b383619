//! Webhook signing secrets (the Standard Webhooks specification's form) and their
//! encryption at rest.
//!
//! A secret is `whsec_` followed by the base64 of its key bytes, and the HMAC key
//! is those decoded bytes, so the official verification libraries take it as it
//! is. Stored secrets are sealed with an AEAD (XChaCha20-Poly1305) under the
//! operator's key when one is configured, and kept as given otherwise. The two
//! are types apart, `SigningSecret` and `StoredSecret`, so that one cannot be
//! passed for the other: a stored one signs only once opened.

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use chacha20poly1305::aead::{Aead, AeadCore, KeyInit, OsRng};
use chacha20poly1305::{XChaCha20Poly1305, XNonce};
use serde::Deserialize;

const PREFIX: &str = "whsec_";
/// The key sizes a given secret may have (bytes).
pub const KEY_BYTES: std::ops::RangeInclusive<usize> = 24..=64;
/// The size of the keys the service makes.
const NEW_KEY_BYTES: usize = 32;
/// A sealed secret as stored: this, then the base64 of nonce and ciphertext.
const SEALED: &str = "enc:v1:";

/// A webhook's secret as it signs: the text its receiver was given, from a
/// registration or a stored secret opened. It is written out only in the
/// registration's answer (`reveal`), never serialised, and its `Debug` is
/// redacted, so it cannot reach a log.
#[derive(Clone, Deserialize)]
#[serde(transparent)]
pub struct SigningSecret(String);

impl std::fmt::Debug for SigningSecret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningSecret(…)")
    }
}

impl SigningSecret {
    /// A new secret: `whsec_` and the base64 of 32 random bytes.
    pub fn generate() -> Self {
        let key: [u8; NEW_KEY_BYTES] = rand::random();
        Self(format!("{PREFIX}{}", STANDARD.encode(key)))
    }

    /// Whether it has the specification's form, as a given secret must.
    pub fn is_standard(&self) -> bool {
        signing_key(&self.0).is_some()
    }

    /// The HMAC key. A secret of another form can only have been stored before
    /// secrets had to have this one; it keeps being keyed by its UTF-8 bytes, as it
    /// was then, so the receivers set up with it keep verifying.
    pub fn key(&self) -> Vec<u8> {
        signing_key(&self.0).unwrap_or_else(|| self.0.as_bytes().to_vec())
    }

    /// The secret as it is stored: sealed under `key`, or as it is without one.
    pub fn stored(&self, key: Option<&SealKey>) -> StoredSecret {
        StoredSecret(match key {
            Some(key) => key.seal(&self.0),
            None => self.0.clone(),
        })
    }

    /// Its text, for the one answer that shows it: a registration's.
    pub fn reveal(self) -> String {
        self.0
    }
}

/// The HMAC key of a secret of the specification's form, `None` for any other text.
fn signing_key(secret: &str) -> Option<Vec<u8>> {
    let key = STANDARD.decode(secret.strip_prefix(PREFIX)?).ok()?;
    KEY_BYTES.contains(&key.len()).then_some(key)
}

/// A webhook's secret as stored: sealed (`enc:v1:`…) under the operator's key, or
/// plain (stored without a key, or before keys were used). It signs nothing until
/// opened; its `Debug` is redacted, as a plain one is the secret itself.
#[derive(Clone)]
pub struct StoredSecret(String);

impl std::fmt::Debug for StoredSecret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("StoredSecret(…)")
    }
}

impl StoredSecret {
    /// What a stored row holds.
    pub fn new(stored: String) -> Self {
        Self(stored)
    }

    /// The text to store.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The secret that signs: opened with `key` when sealed, as it is when plain.
    pub fn open(&self, key: Option<&SealKey>) -> Result<SigningSecret, SealError> {
        let Some(sealed) = self.0.strip_prefix(SEALED) else {
            return Ok(SigningSecret(self.0.clone()));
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
        String::from_utf8(plain)
            .map(SigningSecret)
            .map_err(|_| SealError::WrongKey)
    }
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

    /// `secret` sealed under this key, as it is stored.
    fn seal(&self, secret: &str) -> String {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_secret_has_the_specifications_form_and_a_32_byte_key() {
        let secret = SigningSecret::generate();
        assert!(secret.is_standard());
        assert_eq!(secret.key().len(), 32);
        let secret = secret.reveal();
        assert!(secret.starts_with("whsec_"));
        assert_ne!(secret, SigningSecret::generate().reveal());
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
        let secret = SigningSecret::generate();
        let text = secret.clone().reveal();
        let sealed = secret.stored(Some(&key));
        assert!(sealed.as_str().starts_with("enc:v1:") && !sealed.as_str().contains(&text[6..]));
        assert_ne!(
            sealed.as_str(),
            secret.stored(Some(&key)).as_str(),
            "a fresh nonce each time"
        );
        let opened = |stored: &StoredSecret, key| stored.open(key).map(SigningSecret::reveal);
        assert_eq!(opened(&sealed, Some(&key)), Ok(text.clone()));
        assert_eq!(opened(&sealed, Some(&other)), Err(SealError::WrongKey));
        assert_eq!(opened(&sealed, None), Err(SealError::NoKey));
        let plain = secret.stored(None);
        assert_eq!(plain.as_str(), text, "stored as given without a key");
        assert_eq!(
            opened(&plain, Some(&key)),
            Ok(text),
            "plain rows still read"
        );
        assert_eq!(
            SealKey::from_base64("c2hvcnQ=").map(|_| ()),
            Err(SealError::BadKey)
        );
    }

    #[test]
    fn neither_secret_shows_in_debug() {
        let stored = StoredSecret::new("whsec_MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw".into());
        let secret = stored.open(None).unwrap();
        for shown in [format!("{secret:?}"), format!("{stored:?}")] {
            assert!(!shown.contains("MfKQ"), "{shown}");
        }
    }
}
