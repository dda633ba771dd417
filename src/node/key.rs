//! The node key: the secret a camera node presents to the tracker, through Zenoh's
//! user-password authentication. The tracker's listener refuses a connection that does
//! not present it, before any of its samples is read; the node proves it knows the key by
//! an HMAC of a nonce the tracker sends, so the key never crosses the network.
//!
//! A key file holds one line, `cuetrack-node:<64 hex digits>`, which is also the
//! dictionary format Zenoh reads on the tracker's side. `serve` creates the file (mode
//! 0600) where it does not exist.

use std::path::{Path, PathBuf};

use crate::files::FileError;

/// The user name every node presents.
pub const KEY_USER: &str = "cuetrack-node";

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
            .filter(|k| k.len() >= 16 && k.chars().all(|c| c.is_ascii_graphic()))
            .ok_or_else(|| {
                FileError::content(
                    file.to_owned(),
                    format!(
                        "not a node key: its first line must be {KEY_USER}:KEY, KEY at least 16 \
                         printable characters (serve makes one where the file does not exist)"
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

    /// The password Zenoh's authentication is given.
    pub fn secret(&self) -> &str {
        &self.key
    }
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
    use rand::Rng;
    let mut rng = rand::rng();
    (0..KEY_HEX_DIGITS / 2)
        .map(|_| format!("{:02x}", rng.random::<u8>()))
        .collect()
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
}
