//! TLS for the link: TLS 1.3 with the ring provider, both sides presenting self-signed
//! certificates that the other checks by fingerprint (there is no certificate authority in a
//! collapsed building). The handshake signatures are still verified: holding a certificate is
//! not enough, the peer must hold its key.

use crate::identity::{Fingerprint, Identity, read_authorized};
use rustls::DigitallySignedStruct;
use rustls::client::danger::{HandshakeSignatureValid, ServerCertVerified, ServerCertVerifier};
use rustls::crypto::{CryptoProvider, WebPkiSupportedAlgorithms};
use rustls::pki_types::{CertificateDer, ServerName, UnixTime};
use rustls::server::danger::{ClientCertVerified, ClientCertVerifier};
use rustls::{DistinguishedName, SignatureScheme};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// The ALPN protocol name of the link.
pub const ALPN: &[u8] = b"usar-robot";

/// The crypto provider (ring: one provider only, chosen explicitly). rustls deprecates it for
/// lacking post-quantum key exchange; it builds in half the time of aws-lc-rs on the robot's
/// small computer, and the link's secrets (a mission's map) outlive no quantum computer.
#[allow(deprecated)]
pub fn provider() -> Arc<CryptoProvider> {
    Arc::new(rustls::crypto::ring::default_provider())
}

fn algorithms() -> WebPkiSupportedAlgorithms {
    provider().signature_verification_algorithms
}

enum Tls {
    V12,
    V13,
}

/// Both verifiers check the peer's handshake signature the same way: holding a certificate is
/// not enough, the peer must hold its key.
fn signature_check(
    message: &[u8],
    cert: &CertificateDer<'_>,
    dss: &DigitallySignedStruct,
    version: Tls,
) -> Result<HandshakeSignatureValid, rustls::Error> {
    match version {
        Tls::V12 => rustls::crypto::verify_tls12_signature(message, cert, dss, &algorithms()),
        Tls::V13 => rustls::crypto::verify_tls13_signature(message, cert, dss, &algorithms()),
    }
}

/// A station refused by the agent, with its fingerprint, for the operator to add if wanted.
pub type RefusalReport = Arc<dyn Fn(Fingerprint) + Send + Sync>;

/// The agent's check of stations: the certificate's fingerprint must be in the authorised file,
/// read afresh at every connection so that a line added lets the station in without a restart.
pub struct AuthorizedStations {
    file: PathBuf,
    on_refused: RefusalReport,
}

impl std::fmt::Debug for AuthorizedStations {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "AuthorizedStations({})", self.file.display())
    }
}

impl AuthorizedStations {
    /// Checks against `file`, calling `on_refused` for every station turned away.
    pub fn new(file: PathBuf, on_refused: RefusalReport) -> Self {
        Self { file, on_refused }
    }
}

impl ClientCertVerifier for AuthorizedStations {
    fn root_hint_subjects(&self) -> &[DistinguishedName] {
        &[]
    }

    fn verify_client_cert(
        &self,
        end_entity: &CertificateDer<'_>,
        _intermediates: &[CertificateDer<'_>],
        _now: UnixTime,
    ) -> Result<ClientCertVerified, rustls::Error> {
        let fingerprint = Fingerprint::of(end_entity);
        // An unreadable file lets nobody in: fail closed.
        let allowed = read_authorized(&self.file)
            .map(|set| set.contains(&fingerprint))
            .unwrap_or(false);
        if allowed {
            Ok(ClientCertVerified::assertion())
        } else {
            (self.on_refused)(fingerprint);
            Err(rustls::Error::InvalidCertificate(
                rustls::CertificateError::ApplicationVerificationFailure,
            ))
        }
    }

    fn verify_tls12_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        signature_check(message, cert, dss, Tls::V12)
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        signature_check(message, cert, dss, Tls::V13)
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        algorithms().supported_schemes()
    }
}

/// The station's check of the agent: a pinned fingerprint, or (first contact) any, remembering
/// what it saw so the station can pin it from then on.
#[derive(Debug)]
pub struct AgentPin {
    expected: Option<Fingerprint>,
    seen: Mutex<Option<Fingerprint>>,
}

impl AgentPin {
    /// Accept only `expected`, or any agent when `None`.
    pub fn new(expected: Option<Fingerprint>) -> Self {
        Self {
            expected,
            seen: Mutex::new(None),
        }
    }

    /// The fingerprint the agent presented, once it has.
    pub fn seen(&self) -> Option<Fingerprint> {
        *self.seen.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl ServerCertVerifier for AgentPin {
    fn verify_server_cert(
        &self,
        end_entity: &CertificateDer<'_>,
        _intermediates: &[CertificateDer<'_>],
        _server_name: &ServerName<'_>,
        _ocsp_response: &[u8],
        _now: UnixTime,
    ) -> Result<ServerCertVerified, rustls::Error> {
        let fingerprint = Fingerprint::of(end_entity);
        *self.seen.lock().unwrap_or_else(|e| e.into_inner()) = Some(fingerprint);
        match self.expected {
            Some(expected) if expected != fingerprint => Err(rustls::Error::InvalidCertificate(
                rustls::CertificateError::ApplicationVerificationFailure,
            )),
            _ => Ok(ServerCertVerified::assertion()),
        }
    }

    fn verify_tls12_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        signature_check(message, cert, dss, Tls::V12)
    }

    fn verify_tls13_signature(
        &self,
        message: &[u8],
        cert: &CertificateDer<'_>,
        dss: &DigitallySignedStruct,
    ) -> Result<HandshakeSignatureValid, rustls::Error> {
        signature_check(message, cert, dss, Tls::V13)
    }

    fn supported_verify_schemes(&self) -> Vec<SignatureScheme> {
        algorithms().supported_schemes()
    }
}

/// The agent's TLS configuration.
pub fn server_config(
    identity: &Identity,
    stations: Arc<AuthorizedStations>,
) -> Result<rustls::ServerConfig, rustls::Error> {
    let mut config = rustls::ServerConfig::builder_with_provider(provider())
        .with_protocol_versions(&[&rustls::version::TLS13])?
        .with_client_cert_verifier(stations)
        .with_single_cert(vec![identity.cert.clone()], identity.private_key())?;
    config.alpn_protocols = vec![ALPN.to_vec()];
    Ok(config)
}

/// A station's TLS configuration.
pub fn client_config(
    identity: &Identity,
    agent: Arc<AgentPin>,
) -> Result<rustls::ClientConfig, rustls::Error> {
    let mut config = rustls::ClientConfig::builder_with_provider(provider())
        .with_protocol_versions(&[&rustls::version::TLS13])?
        .dangerous()
        .with_custom_certificate_verifier(agent)
        .with_client_auth_cert(vec![identity.cert.clone()], identity.private_key())?;
    config.alpn_protocols = vec![ALPN.to_vec()];
    Ok(config)
}
