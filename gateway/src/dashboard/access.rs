//! Who may reach the dashboard and what they may do, sans-IO apart from reading the token's
//! file: the crew's [`Token`] (never in `Debug`, an error or a log; compared in constant time),
//! the request's authorisation, and where the page may listen ([`check_listen`]).
//!
//! Rules:
//! * a listen address outside loopback needs TLS and a token, else it is refused;
//! * commands need `--commands` and a token (a page without the token sees, never commands);
//! * a token is 16 to 256 printable ASCII characters, from a file only its owner may read.

use std::net::SocketAddr;
use std::path::Path;
use subtle::ConstantTimeEq;
use thiserror::Error;

/// The crew's token. `Debug` prints `Token(<redacted>)`; nothing else prints it.
#[derive(Clone)]
pub struct Token(String);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(<redacted>)")
    }
}

/// Why the dashboard refuses to start.
#[derive(Debug, Error)]
pub enum AccessError {
    /// The token's file could not be read.
    #[error("--token-file {path}: {reason}")]
    TokenFile {
        /// The file.
        path: String,
        /// Why (never the token itself).
        reason: String,
    },
    /// The listen address is outside loopback without TLS and a token.
    #[error(
        "--http {addr}: not a loopback address, so the page needs TLS (--tls-cert and --tls-key) \
         and a token (--token-file); missing: {missing}"
    )]
    NotLoopback {
        /// The address.
        addr: SocketAddr,
        /// What is missing, in words.
        missing: String,
    },
    /// Commands without a token.
    #[error("--commands needs --token-file: commands are only taken from a page holding the token")]
    CommandsWithoutToken,
    /// The TLS files could not be read or do not make a configuration.
    #[error("{0}")]
    Tls(String),
}

impl Token {
    /// The token in `text` (surrounding whitespace trimmed), checked: 16 to 256 printable ASCII
    /// characters (no spaces), so it travels in an `Authorization` header unchanged.
    pub fn parse(text: &str) -> Result<Token, &'static str> {
        let t = text.trim();
        if t.len() < 16 {
            return Err("the token is shorter than 16 characters");
        }
        if t.len() > 256 {
            return Err("the token is longer than 256 characters");
        }
        if !t.bytes().all(|b| b.is_ascii_graphic()) {
            return Err("the token must be printable ASCII without spaces");
        }
        Ok(Token(t.to_owned()))
    }

    /// The token in file `path`, refused if group or others may read it.
    pub fn load(path: &Path) -> Result<Token, AccessError> {
        use std::os::unix::fs::PermissionsExt;
        let err = |reason: String| AccessError::TokenFile {
            path: path.display().to_string(),
            reason,
        };
        let meta = std::fs::metadata(path).map_err(|e| err(e.to_string()))?;
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(err(format!(
                "mode {mode:04o} lets others read it; make it 0600 (chmod 600)"
            )));
        }
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        Token::parse(&text).map_err(|r| err(r.to_owned()))
    }

    /// Whether `given` is the token, in time independent of where they differ.
    pub fn matches(&self, given: &str) -> bool {
        self.0.as_bytes().ct_eq(given.as_bytes()).into()
    }
}

/// Whether a request carrying the `Authorization` header `header` holds the token
/// (`Bearer TOKEN`). With no token configured nothing is authorised.
pub fn authorised(token: Option<&Token>, header: Option<&str>) -> bool {
    match (token, header.and_then(|h| h.strip_prefix("Bearer "))) {
        (Some(t), Some(given)) => t.matches(given.trim()),
        _ => false,
    }
}

/// Where the page may listen: loopback always; any other address only with TLS and a token.
pub fn check_listen(addr: SocketAddr, tls: bool, token: bool) -> Result<(), AccessError> {
    if addr.ip().is_loopback() {
        return Ok(());
    }
    let mut missing = Vec::new();
    if !tls {
        missing.push("TLS");
    }
    if !token {
        missing.push("a token");
    }
    if missing.is_empty() {
        Ok(())
    } else {
        Err(AccessError::NotLoopback {
            addr,
            missing: missing.join(" and "),
        })
    }
}

/// Commands are on only with a token.
pub fn check_commands(commands: bool, token: bool) -> Result<(), AccessError> {
    if commands && !token {
        Err(AccessError::CommandsWithoutToken)
    } else {
        Ok(())
    }
}

/// The rustls configuration of PEM files `cert` (the chain, leaf first) and `key`.
pub fn tls_config(
    cert: &Path,
    key: &Path,
) -> Result<std::sync::Arc<tokio_rustls::rustls::ServerConfig>, AccessError> {
    use tokio_rustls::rustls;
    use tokio_rustls::rustls::pki_types::pem::PemObject;
    use tokio_rustls::rustls::pki_types::{CertificateDer, PrivateKeyDer};
    let certs: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(cert)
        .and_then(|i| i.collect::<Result<_, _>>())
        .map_err(|e| AccessError::Tls(format!("--tls-cert {}: {e}", cert.display())))?;
    if certs.is_empty() {
        return Err(AccessError::Tls(format!(
            "--tls-cert {}: no certificate in it",
            cert.display()
        )));
    }
    // The error of a key file never quotes its content.
    let key = PrivateKeyDer::from_pem_file(key)
        .map_err(|e| AccessError::Tls(format!("--tls-key {}: {e}", key.display())))?;
    // ring, as Zenoh's TLS in this build (aws-lc-rs, which rustls now prefers for its
    // post-quantum key exchange, is not built here).
    #[allow(deprecated)]
    let provider = std::sync::Arc::new(rustls::crypto::ring::default_provider());
    let mut config = rustls::ServerConfig::builder_with_provider(provider)
        .with_safe_default_protocol_versions()
        .map_err(|e| AccessError::Tls(format!("TLS: {e}")))?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| AccessError::Tls(format!("--tls-cert/--tls-key: {e}")))?;
    config.alpn_protocols = vec![b"http/1.1".to_vec()];
    Ok(std::sync::Arc::new(config))
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: &str = "correct-horse-battery-staple";

    #[test]
    fn the_token_is_never_in_debug_and_matches_only_itself() {
        let t = Token::parse(&format!("  {T}\n")).unwrap();
        assert_eq!(format!("{t:?}"), "Token(<redacted>)");
        assert!(!format!("{:?}", Some(&t)).contains(T));
        assert!(t.matches(T));
        assert!(!t.matches("correct-horse-battery-stapl"));
        assert!(!t.matches("correct-horse-battery-staplf"));
        assert!(!t.matches(""));
        assert!(authorised(Some(&t), Some(&format!("Bearer {T}"))));
        assert!(!authorised(Some(&t), Some(T)), "without the scheme");
        assert!(!authorised(Some(&t), None));
        assert!(!authorised(None, Some(&format!("Bearer {T}"))));
        assert!(Token::parse("short").is_err());
        assert!(Token::parse("has a space in it, long enough").is_err());
        assert!(Token::parse(&"x".repeat(257)).is_err());
    }

    #[test]
    fn a_token_file_others_may_read_is_refused_and_the_error_never_quotes_it() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("token");
        std::fs::write(&p, T).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = Token::load(&p).unwrap_err().to_string();
        assert!(e.contains("0644"), "{e}");
        assert!(!e.contains(T), "{e}");
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(Token::load(&p).unwrap().matches(T));
        std::fs::write(&p, "short").unwrap();
        let e = Token::load(&p).unwrap_err().to_string();
        assert!(e.contains("shorter"), "{e}");
    }

    #[test]
    fn outside_loopback_the_page_needs_tls_and_a_token() {
        let lo: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let lo6: SocketAddr = "[::1]:8080".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        let lan: SocketAddr = "192.168.1.5:8080".parse().unwrap();
        assert!(check_listen(lo, false, false).is_ok());
        assert!(check_listen(lo6, false, false).is_ok());
        let e = check_listen(any, false, false).unwrap_err().to_string();
        assert!(e.contains("missing: TLS and a token"), "{e}");
        let e = check_listen(lan, true, false).unwrap_err().to_string();
        assert!(e.contains("missing: a token"), "{e}");
        let e = check_listen(lan, false, true).unwrap_err().to_string();
        assert!(e.contains("missing: TLS"), "{e}");
        assert!(check_listen(lan, true, true).is_ok());
        assert!(check_commands(true, false).is_err());
        assert!(check_commands(true, true).is_ok());
        assert!(check_commands(false, false).is_ok());
    }
}
