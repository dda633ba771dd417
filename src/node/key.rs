//! The node key: the secret that tracker and camera nodes share. Their Zenoh traffic runs
//! over QUIC (TLS 1.3 inside) with mutual authentication, and both sides' certificates
//! come from the key ([`NodeKey::tls`]): an Ed25519 key derived from it, in a self-signed
//! certificate that each side also takes as its only authority of its own. A peer without the key
//! cannot show such a certificate, so the tracker's listener refuses it inside the
//! handshake, before any of its samples is read, and a node refuses a tracker without
//! it. The key itself never crosses the network.
//!
//! Zenoh's QUIC client also trusts the public web authorities and does not check the
//! tracker's name (nodes reach it by address); so a node further asks the tracker, as it
//! joins, to prove the key ([`NodeKey::welcome_proof`]) before it sends a feed.
//!
//! A key file holds one line, `cuetrack-node:<64 hex digits>`. `serve` creates the file
//! (mode 0600) where it does not exist.

use std::path::{Path, PathBuf};

use crate::files::FileError;

/// What the line of a key file begins with.
pub const KEY_USER: &str = "cuetrack-node";

/// The shortest key taken: a peer that reaches the listener sees the key's certificate,
/// so a short key could be guessed offline.
const MIN_KEY_CHARS: usize = 32;

/// Hex digits of a key made here.
const KEY_HEX_DIGITS: usize = 64;

/// A node key and the file it came from.
#[derive(Clone, PartialEq, Eq)]
pub struct NodeKey {
    pub file: PathBuf,
    key: String,
}

impl std::fmt::Debug for NodeKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "NodeKey({})", self.file.display())
    }
}

impl NodeKey {
    /// Reads the key of `file`.
    pub fn load(file: &Path) -> Result<NodeKey, FileError> {
        let text = std::fs::read_to_string(file).map_err(FileError::read(file))?;
        let line = text.lines().next().unwrap_or("").trim();
        let key = line
            .strip_prefix(KEY_USER)
            .and_then(|rest| rest.strip_prefix(':'))
            .filter(|k| k.len() >= MIN_KEY_CHARS && k.chars().all(|c| c.is_ascii_graphic()))
            .ok_or_else(|| {
                FileError::content(
                    file.to_owned(),
                    format!(
                        "not a node key: its first line must be {KEY_USER}:KEY, KEY at least \
                         {MIN_KEY_CHARS} printable characters (serve makes one where the file \
                         does not exist)"
                    ),
                )
            })?;
        Ok(NodeKey {
            file: file.to_owned(),
            key: key.to_owned(),
        })
    }

    /// Reads the key of `file`, first making one there (mode 0600, its folder too) where
    /// the file does not exist; `true` with a key made now.
    pub fn load_or_create(file: &Path) -> Result<(NodeKey, bool), FileError> {
        if file.exists() {
            return NodeKey::load(file).map(|k| (k, false));
        }
        if let Some(dir) = file.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(FileError::write(dir))?;
        }
        let key = random_key();
        write_private(file, &format!("{KEY_USER}:{key}\n")).map_err(FileError::write(file))?;
        Ok((
            NodeKey {
                file: file.to_owned(),
                key,
            },
            true,
        ))
    }

    /// The key itself.
    pub fn secret(&self) -> &str {
        &self.key
    }

    /// The TLS identity every holder of this key derives alike: an Ed25519 key made from
    /// `SHA-256(domain, key)`, and a self-signed certificate of it for both ends of a
    /// connection (no CA bit, server and client use, valid 1975 to 4096).
    pub fn tls(&self) -> Result<TlsIdentity, String> {
        use sha2::Digest;
        let seed = sha2::Sha256::new()
            .chain_update(b"cuetrack node key, tls identity\0")
            .chain_update(self.key.as_bytes())
            .finalize();
        // PKCS#8 v1 of an Ed25519 private key (RFC 8410): a fixed prefix, then the seed.
        let mut pkcs8 = vec![
            0x30, 0x2e, 0x02, 0x01, 0x00, 0x30, 0x05, 0x06, 0x03, 0x2b, 0x65, 0x70, 0x04, 0x22,
            0x04, 0x20,
        ];
        pkcs8.extend_from_slice(&seed);
        let key =
            rcgen::KeyPair::try_from(pkcs8).map_err(|e| format!("deriving the TLS key: {e}"))?;
        let mut params = rcgen::CertificateParams::default();
        let common_name = self.common_name();
        let mut name = rcgen::DistinguishedName::new();
        name.push(rcgen::DnType::CommonName, common_name.as_str());
        params.distinguished_name = name;
        params.key_usages = vec![rcgen::KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = vec![
            rcgen::ExtendedKeyUsagePurpose::ServerAuth,
            rcgen::ExtendedKeyUsagePurpose::ClientAuth,
        ];
        let certificate = params
            .self_signed(&key)
            .map_err(|e| format!("making the TLS certificate: {e}"))?;
        Ok(TlsIdentity {
            certificate: certificate.pem(),
            private_key: key.serialize_pem(),
            common_name,
        })
    }

    /// The common name of the key's certificate: `cuetrack node key` and a fingerprint.
    /// No public authority issues a certificate of such a name (it is not a domain), so
    /// a peer whose certificate carries it holds the key.
    pub fn common_name(&self) -> String {
        use sha2::Digest;
        let print = sha2::Sha256::new()
            .chain_update(b"cuetrack node key, name\0")
            .chain_update(self.key.as_bytes())
            .finalize();
        format!("cuetrack node key {}", super::hex(&print[..8]))
    }

    /// What a tracker answers a joining node with, to show it holds this key: an
    /// HMAC-SHA-256 of the node's fresh ID, in hex.
    pub fn welcome_proof(&self, node: &str) -> String {
        use hmac::Mac;
        let mut mac = hmac::Hmac::<sha2::Sha256>::new_from_slice(self.key.as_bytes())
            .expect("HMAC takes a key of any length");
        mac.update(b"cuetrack welcome\0");
        mac.update(node.as_bytes());
        super::hex(&mac.finalize().into_bytes())
    }

    /// Whether `proof` is [`NodeKey::welcome_proof`] of `node`, compared in constant time.
    pub fn proves(&self, node: &str, proof: &str) -> bool {
        let ours = self.welcome_proof(node);
        ours.len() == proof.len()
            && ours
                .bytes()
                .zip(proof.bytes())
                .fold(0u8, |d, (a, b)| d | (a ^ b))
                == 0
    }
}

/// A node key's TLS identity, as PEM ([`NodeKey::tls`]).
#[derive(Clone)]
pub struct TlsIdentity {
    pub certificate: String,
    pub private_key: String,
    /// The certificate's common name ([`NodeKey::common_name`]).
    pub common_name: String,
}

/// Where `serve` keeps its node key when given none: `$XDG_STATE_HOME/cuetrack/node.key`,
/// else `~/.local/state/cuetrack/node.key`, else `cuetrack-node.key` here.
pub fn default_key_file() -> PathBuf {
    let state = std::env::var_os("XDG_STATE_HOME")
        .filter(|s| !s.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|h| !h.is_empty())
                .map(|h| PathBuf::from(h).join(".local/state"))
        });
    match state {
        Some(dir) => dir.join("cuetrack").join("node.key"),
        None => PathBuf::from("cuetrack-node.key"),
    }
}

fn random_key() -> String {
    super::hex(&rand::random::<[u8; KEY_HEX_DIGITS / 2]>())
}

/// Creates `path` (it must not exist) readable by its owner only, holding `text`.
fn write_private(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let mut file = options.open(path)?;
    file.write_all(text.as_bytes())?;
    file.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_is_made_private_once_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state/node.key");
        let (made, fresh) = NodeKey::load_or_create(&path).unwrap();
        assert!(fresh);
        assert_eq!(made.secret().len(), KEY_HEX_DIGITS);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o600);
        }
        let (again, fresh) = NodeKey::load_or_create(&path).unwrap();
        assert!(!fresh);
        assert_eq!(again, made);
        std::fs::write(&path, "just-a-key\n").unwrap();
        let e = NodeKey::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("node.key") && e.contains("cuetrack-node:KEY"),
            "{e}"
        );
        assert!(
            !format!("{made:?}").contains(made.secret()),
            "Debug hides the key"
        );
    }

    #[test]
    fn a_keys_tls_identity_and_proof_are_the_same_wherever_derived_and_its_own() {
        let dir = tempfile::tempdir().unwrap();
        let (a, _) = NodeKey::load_or_create(&dir.path().join("a.key")).unwrap();
        let (b, _) = NodeKey::load_or_create(&dir.path().join("b.key")).unwrap();
        let again = NodeKey::load(&a.file).unwrap();
        let (ta, tb, tagain) = (a.tls().unwrap(), b.tls().unwrap(), again.tls().unwrap());
        assert_eq!(ta.certificate, tagain.certificate);
        assert_eq!(ta.private_key, tagain.private_key);
        assert_ne!(ta.certificate, tb.certificate);
        assert!(ta.certificate.starts_with("-----BEGIN CERTIFICATE-----"));
        assert!(ta.private_key.starts_with("-----BEGIN PRIVATE KEY-----"));
        let proof = a.welcome_proof("00ff");
        assert!(again.proves("00ff", &proof));
        assert!(!b.proves("00ff", &proof), "another key");
        assert!(!a.proves("00fe", &proof), "another node");
        assert!(!a.proves("00ff", &proof[1..]), "a shorter proof");
    }
}
