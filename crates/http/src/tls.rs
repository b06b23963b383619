//! HTTPS served directly (`--tls-cert`, `--tls-key`): rustls on each accepted TCP
//! stream, before hyper sees it, so the serve loop's limits hold for both.

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use tokio::net::TcpStream;
use tokio_rustls::TlsAcceptor;
use tokio_rustls::rustls::pki_types::pem::PemObject;
use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
use tokio_rustls::rustls::{ServerConfig, crypto};
use tokio_rustls::server::TlsStream;
use tokio_util::either::Either;

/// A connection's stream: plain, or after its TLS handshake.
pub type Stream = Either<TcpStream, TlsStream<TcpStream>>;

/// The acceptor for the certificate chain in `cert` and the private key in `key`
/// (both PEM); an error names the flag whose file is at fault.
pub fn acceptor(cert: &Path, key: &Path) -> anyhow::Result<TlsAcceptor> {
    let chain = CertificateDer::pem_file_iter(cert)
        .and_then(Iterator::collect::<Result<Vec<_>, _>>)
        .with_context(|| format!("--tls-cert {}: not a PEM certificate file", cert.display()))?;
    if chain.is_empty() {
        bail!(
            "--tls-cert {}: no certificate in it (a PEM `BEGIN CERTIFICATE` block)",
            cert.display()
        );
    }
    let private = PrivateKeyDer::from_pem_file(key)
        .with_context(|| format!("--tls-key {}: not a PEM private key file", key.display()))?;
    // The provider reqwest already builds, named so that no process-wide default
    // is needed.
    let mut config =
        ServerConfig::builder_with_provider(Arc::new(crypto::aws_lc_rs::default_provider()))
            .with_safe_default_protocol_versions()?
            .with_no_client_auth()
            .with_single_cert(chain, private)
            .map_err(|e| anyhow!("--tls-cert and --tls-key do not make a pair: {e}"))?;
    // As the plain server: HTTP/2 when the client offers it, else HTTP/1.1.
    config.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
    Ok(TlsAcceptor::from(Arc::new(config)))
}

/// `stream` as accepted, or, with `tls`, once its handshake is done; `None` for
/// a client that fails the handshake or takes longer than `timeout` over it (as
/// one that trickles its headers is dropped).
pub async fn wrap(
    stream: TcpStream,
    tls: Option<&TlsAcceptor>,
    timeout: Duration,
) -> Option<Stream> {
    let Some(tls) = tls else {
        return Some(Either::Left(stream));
    };
    match tokio::time::timeout(timeout, tls.accept(stream)).await {
        Ok(Ok(stream)) => Some(Either::Right(stream)),
        Ok(Err(e)) => {
            tracing::debug!(error = %e, "TLS handshake failed");
            None
        }
        Err(_) => {
            tracing::debug!("TLS handshake timed out");
            None
        }
    }
}
