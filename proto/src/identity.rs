//! Who is at the other end: each agent and station has a key pair and a self-signed certificate,
//! known to others by the certificate's SHA-256 fingerprint, as SSH knows hosts and keys. An agent
//! lets in only the stations whose fingerprints its authorised-stations file lists.

use ring::digest;
use rustls::pki_types::{CertificateDer, PrivateKeyDer, PrivatePkcs8KeyDer};
use std::collections::HashSet;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The certificate's file in an identity folder (DER).
pub const CERT_FILE: &str = "cert.der";
/// The private key's file in an identity folder (PKCS#8 DER, readable by the owner only).
pub const KEY_FILE: &str = "key.der";

/// What went wrong with an identity or an authorised-stations file.
#[derive(Debug, thiserror::Error)]
pub enum IdentityError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// `keygen` would overwrite an identity that stations or agents may already trust.
    #[error(
        "{0} already holds an identity: remove it first if you mean to replace it (everyone who \
         trusts it must then be told the new fingerprint)"
    )]
    Exists(PathBuf),
    /// Key generation failed.
    #[error("cannot make a key pair: {0}")]
    Generate(String),
    /// A line of an authorised-stations file is not a fingerprint.
    #[error("{path}:{line}: not a SHA-256 fingerprint (64 hex digits): {text:?}")]
    BadFingerprint {
        /// The file.
        path: PathBuf,
        /// Line number (1-based).
        line: usize,
        /// The text found.
        text: String,
    },
}

/// A certificate's SHA-256 fingerprint.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Fingerprint(pub [u8; 32]);

impl Fingerprint {
    /// The fingerprint of a DER certificate.
    pub fn of(cert: &CertificateDer<'_>) -> Self {
        let d = digest::digest(&digest::SHA256, cert.as_ref());
        let mut bytes = [0u8; 32];
        bytes.copy_from_slice(d.as_ref());
        Self(bytes)
    }
}

impl fmt::Display for Fingerprint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for b in self.0 {
            write!(f, "{b:02x}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for Fingerprint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Fingerprint({self})")
    }
}

impl FromStr for Fingerprint {
    type Err = ();

    /// 64 hex digits, either case, with or without `:` between bytes.
    fn from_str(s: &str) -> Result<Self, ()> {
        let digits: Vec<u8> = s.bytes().filter(|&b| b != b':').collect();
        if digits.len() != 64 {
            return Err(());
        }
        let mut bytes = [0u8; 32];
        for (i, pair) in digits.chunks(2).enumerate() {
            let text = std::str::from_utf8(pair).map_err(|_| ())?;
            bytes[i] = u8::from_str_radix(text, 16).map_err(|_| ())?;
        }
        Ok(Self(bytes))
    }
}

/// A key pair and its self-signed certificate.
#[derive(Debug)]
pub struct Identity {
    /// The certificate (DER).
    pub cert: CertificateDer<'static>,
    /// The private key (PKCS#8 DER).
    pub key: PrivatePkcs8KeyDer<'static>,
}

impl Clone for Identity {
    fn clone(&self) -> Self {
        Self {
            cert: self.cert.clone(),
            key: self.key.clone_key(),
        }
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> IdentityError + '_ {
    move |source| IdentityError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl Identity {
    /// A new key pair with a certificate naming `name`.
    pub fn generate(name: &str) -> Result<Self, IdentityError> {
        let certified = rcgen::generate_simple_self_signed(vec![name.to_string()])
            .map_err(|e| IdentityError::Generate(e.to_string()))?;
        Ok(Self {
            cert: certified.cert.der().clone(),
            key: PrivatePkcs8KeyDer::from(certified.signing_key.serialize_der()),
        })
    }

    /// The certificate's fingerprint.
    pub fn fingerprint(&self) -> Fingerprint {
        Fingerprint::of(&self.cert)
    }

    /// The key in the form rustls takes.
    pub fn private_key(&self) -> PrivateKeyDer<'static> {
        PrivateKeyDer::Pkcs8(self.key.clone_key())
    }

    /// Makes a new identity named `name` and writes it into `dir` (what `keygen` does).
    pub fn create(dir: &Path, name: &str) -> Result<Self, IdentityError> {
        let identity = Self::generate(name)?;
        identity.save(dir)?;
        Ok(identity)
    }

    /// Writes the identity into `dir` (made if missing), refusing to replace one already there.
    pub fn save(&self, dir: &Path) -> Result<(), IdentityError> {
        let cert_path = dir.join(CERT_FILE);
        let key_path = dir.join(KEY_FILE);
        if cert_path.exists() || key_path.exists() {
            return Err(IdentityError::Exists(dir.to_path_buf()));
        }
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
        write_private(&key_path, self.key.secret_pkcs8_der())?;
        std::fs::write(&cert_path, self.cert.as_ref()).map_err(io_error(&cert_path))?;
        Ok(())
    }

    /// Reads the identity in `dir`.
    pub fn load(dir: &Path) -> Result<Self, IdentityError> {
        let cert_path = dir.join(CERT_FILE);
        let key_path = dir.join(KEY_FILE);
        let cert = std::fs::read(&cert_path).map_err(io_error(&cert_path))?;
        let key = std::fs::read(&key_path).map_err(io_error(&key_path))?;
        Ok(Self {
            cert: CertificateDer::from(cert),
            key: PrivatePkcs8KeyDer::from(key),
        })
    }
}

/// Writes a file only its owner may read.
fn write_private(path: &Path, bytes: &[u8]) -> Result<(), IdentityError> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let mut file = options.open(path).map_err(io_error(path))?;
    file.write_all(bytes).map_err(io_error(path))
}

/// Reads an authorised-stations file: one fingerprint per line, optionally followed by a name;
/// blank lines and `#` comments are ignored.
pub fn read_authorized(path: &Path) -> Result<HashSet<Fingerprint>, IdentityError> {
    let text = std::fs::read_to_string(path).map_err(io_error(path))?;
    let mut set = HashSet::new();
    for (i, line) in text.lines().enumerate() {
        let content = line.split('#').next().unwrap_or("").trim();
        let Some(first) = content.split_whitespace().next() else {
            continue;
        };
        let fingerprint =
            first
                .parse::<Fingerprint>()
                .map_err(|()| IdentityError::BadFingerprint {
                    path: path.to_path_buf(),
                    line: i + 1,
                    text: first.to_string(),
                })?;
        set.insert(fingerprint);
    }
    Ok(set)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_identity_saves_loads_and_is_never_overwritten() {
        let dir = std::env::temp_dir().join(format!("proto-identity-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let id = Identity::generate("agent").unwrap();
        id.save(&dir).unwrap();
        let back = Identity::load(&dir).unwrap();
        assert_eq!(back.fingerprint(), id.fingerprint());
        assert!(matches!(id.save(&dir), Err(IdentityError::Exists(_))));
        let text = id.fingerprint().to_string();
        assert_eq!(text.len(), 64);
        assert_eq!(text.parse::<Fingerprint>(), Ok(id.fingerprint()));
        let list = dir.join("authorized");
        std::fs::write(&list, format!("# stations\n\n{text} laptop\n")).unwrap();
        assert!(read_authorized(&list).unwrap().contains(&id.fingerprint()));
        std::fs::write(&list, format!("{text}\nnot-a-fingerprint\n")).unwrap();
        let err = read_authorized(&list).unwrap_err().to_string();
        assert!(
            err.contains(":2:") && err.contains("not-a-fingerprint"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
