//! Who may reach the dashboard and what they may do, sans-IO apart from reading the token's
//! and the TLS files: the crew's [`Token`] (never in `Debug`, an error or a log; compared in
//! constant time), the name a verified client certificate gives ([`ClientName`]), how a request
//! is authenticated ([`authenticate`]) and what that allows ([`may_acknowledge`],
//! [`may_command`]), where the page may listen ([`check_listen`]), and TLS ([`tls_config`],
//! optionally asking for a client certificate of the crew's CA).
//!
//! Rules:
//! * a listen address outside loopback needs TLS and authentication (a token, or a client CA,
//!   or both), else it is refused;
//! * commands need `--commands` and some authentication configured, and each command a request
//!   that is authenticated (a page with neither the token nor a crew certificate sees, never
//!   commands);
//! * with any authentication configured, an acknowledgement needs an authenticated request;
//!   with none (loopback only) anyone on the page may acknowledge;
//! * a client certificate is asked for only with a client CA, never required (a page without
//!   one still sees); one the CA did not sign fails the handshake, so it never reaches a
//!   handler; a verified certificate whose subject has no usable common name counts as none;
//! * a certificate's name, when there is one, is who acknowledges, whatever the page typed; it
//!   authenticates before the token (a request with both acts as the certificate's holder);
//! * a token is 16 to 256 printable ASCII characters, from a file only its owner may read;
//! * no `Debug` here prints the token, a key or a certificate's bytes.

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
    /// The listen address is outside loopback without TLS and authentication.
    #[error(
        "--http {addr}: not a loopback address, so the page needs TLS (--tls-cert and --tls-key) \
         and authentication (a token, --token-file, or the crew's client CA, --tls-client-ca); \
         missing: {missing}"
    )]
    NotLoopback {
        /// The address.
        addr: SocketAddr,
        /// What is missing, in words.
        missing: String,
    },
    /// Commands without any authentication.
    #[error(
        "--commands needs --token-file or --tls-client-ca: commands are only taken from a page \
         holding the token or a certificate of the crew's CA"
    )]
    CommandsWithoutAuth,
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

/// The crew member a verified client certificate names: its subject's common name, checked as
/// an acknowledgement's `who` ([`AlarmAck::check_who`]). Only the name is kept, never the
/// certificate.
///
/// [`AlarmAck::check_who`]: crate::watch::AlarmAck::check_who
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClientName(String);

impl ClientName {
    /// The name in the DER certificate `der` (already verified by the TLS handshake): the first
    /// common name of its subject.
    pub fn from_der(der: &[u8]) -> Result<ClientName, &'static str> {
        let (_, cert) = x509_parser::parse_x509_certificate(der)
            .map_err(|_| "the certificate does not parse as X.509")?;
        let cn = cert
            .subject()
            .iter_common_name()
            .next()
            .ok_or("the certificate's subject has no common name")?;
        let cn = cn
            .as_str()
            .map_err(|_| "the certificate's common name is not a string")?;
        let who = crate::watch::AlarmAck::check_who(cn)?;
        Ok(ClientName(who.to_owned()))
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for ClientName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The means of authentication the dashboard was started with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Auth {
    /// A token (`--token-file`).
    pub token: bool,
    /// The crew's client CA (`--tls-client-ca`).
    pub client_ca: bool,
}

impl Auth {
    /// Whether any is configured.
    pub fn any(self) -> bool {
        self.token || self.client_ca
    }
}

/// How one request is authenticated.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Authenticated {
    /// By the verified client certificate of its connection, naming this crew member.
    Certificate(ClientName),
    /// By the token in its `Authorization` header.
    Token,
}

impl Authenticated {
    /// The name an acknowledgement is made in, when the authentication gives one.
    pub fn who(&self) -> Option<&str> {
        match self {
            Authenticated::Certificate(n) => Some(n.as_str()),
            Authenticated::Token => None,
        }
    }
}

/// How a request is authenticated: by its connection's verified certificate `client` first,
/// else by the token in its `Authorization` header `header`; `None` when by neither.
pub fn authenticate(
    token: Option<&Token>,
    header: Option<&str>,
    client: Option<&ClientName>,
) -> Option<Authenticated> {
    if let Some(c) = client {
        Some(Authenticated::Certificate(c.clone()))
    } else if authorised(token, header) {
        Some(Authenticated::Token)
    } else {
        None
    }
}

/// Whether a request authenticated as `by` may acknowledge alarms: always when no
/// authentication is configured (loopback only), else only when authenticated.
pub fn may_acknowledge(auth: Auth, by: Option<&Authenticated>) -> bool {
    !auth.any() || by.is_some()
}

/// Whether a request authenticated as `by` may command: only with `--commands` and when
/// authenticated.
pub fn may_command(commands: bool, by: Option<&Authenticated>) -> bool {
    commands && by.is_some()
}

/// Where the page may listen: loopback always; any other address only with TLS and some
/// authentication (a token or a client CA).
pub fn check_listen(addr: SocketAddr, tls: bool, auth: Auth) -> Result<(), AccessError> {
    if addr.ip().is_loopback() {
        return Ok(());
    }
    let mut missing = Vec::new();
    if !tls {
        missing.push("TLS");
    }
    if !auth.any() {
        missing.push("a token or a client CA");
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

/// Commands are on only with some authentication.
pub fn check_commands(commands: bool, auth: Auth) -> Result<(), AccessError> {
    if commands && !auth.any() {
        Err(AccessError::CommandsWithoutAuth)
    } else {
        Ok(())
    }
}

/// The page's TLS: the rustls configuration and whether it asks for the crew's client
/// certificates. `Debug` shows only the latter (no key, no certificate).
#[derive(Clone)]
pub struct Tls {
    config: std::sync::Arc<tokio_rustls::rustls::ServerConfig>,
    client_ca: bool,
}

impl std::fmt::Debug for Tls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tls")
            .field("client_ca", &self.client_ca)
            .finish_non_exhaustive()
    }
}

impl Tls {
    /// The rustls configuration.
    pub fn config(&self) -> std::sync::Arc<tokio_rustls::rustls::ServerConfig> {
        self.config.clone()
    }

    /// Whether clients are asked for a certificate of the crew's CA.
    pub fn client_ca(&self) -> bool {
        self.client_ca
    }
}

/// The TLS of PEM files `cert` (the chain, leaf first) and `key`; with `client_ca` (PEM, one
/// or more CA certificates) clients are asked for a certificate, verified against those CAs by
/// rustls' `WebPkiClientVerifier`, and served without one too.
pub fn tls_config(cert: &Path, key: &Path, client_ca: Option<&Path>) -> Result<Tls, AccessError> {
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
    let builder = rustls::ServerConfig::builder_with_provider(provider.clone())
        .with_safe_default_protocol_versions()
        .map_err(|e| AccessError::Tls(format!("TLS: {e}")))?;
    let builder = match client_ca {
        None => builder.with_no_client_auth(),
        Some(ca) => {
            let err =
                |e: String| AccessError::Tls(format!("--tls-client-ca {}: {e}", ca.display()));
            let mut roots = rustls::RootCertStore::empty();
            for c in CertificateDer::pem_file_iter(ca).map_err(|e| err(e.to_string()))? {
                roots
                    .add(c.map_err(|e| err(e.to_string()))?)
                    .map_err(|e| err(e.to_string()))?;
            }
            if roots.is_empty() {
                return Err(err("no certificate in it".into()));
            }
            let verifier = rustls::server::WebPkiClientVerifier::builder_with_provider(
                std::sync::Arc::new(roots),
                provider,
            )
            .allow_unauthenticated()
            .build()
            .map_err(|e| err(e.to_string()))?;
            builder.with_client_cert_verifier(verifier)
        }
    };
    let mut config = builder
        .with_single_cert(certs, key)
        .map_err(|e| AccessError::Tls(format!("--tls-cert/--tls-key: {e}")))?;
    config.alpn_protocols = vec![b"http/1.1".to_vec()];
    Ok(Tls {
        config: std::sync::Arc::new(config),
        client_ca: client_ca.is_some(),
    })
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
    fn outside_loopback_the_page_needs_tls_and_a_token_or_a_client_ca() {
        let lo: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let lo6: SocketAddr = "[::1]:8080".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        let lan: SocketAddr = "192.168.1.5:8080".parse().unwrap();
        let none = Auth::default();
        let token = Auth {
            token: true,
            client_ca: false,
        };
        let ca = Auth {
            token: false,
            client_ca: true,
        };
        let both = Auth {
            token: true,
            client_ca: true,
        };
        assert!(check_listen(lo, false, none).is_ok());
        assert!(check_listen(lo6, false, none).is_ok());
        let e = check_listen(any, false, none).unwrap_err().to_string();
        assert!(e.contains("missing: TLS and a token or a client CA"), "{e}");
        let e = check_listen(lan, true, none).unwrap_err().to_string();
        assert!(e.contains("missing: a token or a client CA"), "{e}");
        let e = check_listen(lan, false, token).unwrap_err().to_string();
        assert!(e.ends_with("missing: TLS"), "{e}");
        let e = check_listen(lan, false, ca).unwrap_err().to_string();
        assert!(e.ends_with("missing: TLS"), "{e}");
        assert!(check_listen(lan, true, token).is_ok());
        assert!(check_listen(lan, true, ca).is_ok());
        assert!(check_listen(lan, true, both).is_ok());
        assert!(check_commands(true, none).is_err());
        assert!(check_commands(true, token).is_ok());
        assert!(check_commands(true, ca).is_ok());
        assert!(check_commands(false, none).is_ok());
    }

    /// A CA, and a certificate it signs for a client with the common name `cn` (none if
    /// `None`): (the CA's PEM, the client's DER).
    fn client_cert(cn: Option<&str>) -> (String, Vec<u8>) {
        use rcgen::{
            BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer,
            KeyPair,
        };
        let ca_key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.distinguished_name.push(DnType::CommonName, "crew CA");
        let ca = p.self_signed(&ca_key).unwrap();
        let issuer = Issuer::new(p, ca_key);
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.distinguished_name = rcgen::DistinguishedName::new();
        p.distinguished_name
            .push(DnType::OrganizationName, "salvage crew");
        if let Some(cn) = cn {
            p.distinguished_name.push(DnType::CommonName, cn);
        }
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
        let cert = p.signed_by(&key, &issuer).unwrap();
        (ca.pem(), cert.der().to_vec())
    }

    #[test]
    fn a_certificates_name_is_its_subjects_common_name_checked_as_a_who() {
        let (_, der) = client_cert(Some("bosun Ana Lima"));
        assert_eq!(
            ClientName::from_der(&der).unwrap().as_str(),
            "bosun Ana Lima"
        );
        let (_, der) = client_cert(None);
        assert_eq!(
            ClientName::from_der(&der).unwrap_err(),
            "the certificate's subject has no common name"
        );
        let (_, der) = client_cert(Some("line\nbreak"));
        assert_eq!(
            ClientName::from_der(&der).unwrap_err(),
            "the name has control characters"
        );
        let (_, der) = client_cert(Some(&"x".repeat(65)));
        assert!(ClientName::from_der(&der).is_err());
        assert!(ClientName::from_der(b"not a certificate").is_err());
        assert!(ClientName::from_der(&der[..der.len() / 2]).is_err());
    }

    #[test]
    fn a_certificate_authenticates_before_the_token_and_names_who_acknowledges() {
        let t = Token::parse(T).unwrap();
        let bearer = format!("Bearer {T}");
        let (_, der) = client_cert(Some("bosun Ana Lima"));
        let ana = ClientName::from_der(&der).unwrap();
        let by_cert = Authenticated::Certificate(ana.clone());
        // The certificate alone, with the token, or with a wrong token: its holder.
        assert_eq!(authenticate(None, None, Some(&ana)), Some(by_cert.clone()));
        assert_eq!(
            authenticate(Some(&t), Some(&bearer), Some(&ana)),
            Some(by_cert.clone())
        );
        assert_eq!(
            authenticate(Some(&t), Some("Bearer wrong-token-wrong-token"), Some(&ana)),
            Some(by_cert.clone())
        );
        assert_eq!(by_cert.who(), Some("bosun Ana Lima"));
        // No certificate: the token or nothing.
        assert_eq!(
            authenticate(Some(&t), Some(&bearer), None),
            Some(Authenticated::Token)
        );
        assert_eq!(Authenticated::Token.who(), None);
        assert_eq!(authenticate(Some(&t), None, None), None);
        assert_eq!(authenticate(None, Some(&bearer), None), None);

        let ca = Auth {
            token: false,
            client_ca: true,
        };
        let token = Auth {
            token: true,
            client_ca: false,
        };
        // Acknowledgements: open only when nothing authenticates (loopback).
        assert!(may_acknowledge(Auth::default(), None));
        assert!(!may_acknowledge(ca, None));
        assert!(!may_acknowledge(token, None));
        assert!(may_acknowledge(ca, Some(&by_cert)));
        assert!(may_acknowledge(token, Some(&Authenticated::Token)));
        // Commands: `--commands` and an authenticated request, always.
        assert!(!may_command(true, None));
        assert!(!may_command(false, Some(&by_cert)));
        assert!(may_command(true, Some(&by_cert)));
        assert!(may_command(true, Some(&Authenticated::Token)));
    }

    #[test]
    fn the_client_ca_makes_a_tls_configuration_whose_debug_shows_no_certificate() {
        use rcgen::{CertificateParams, KeyPair};
        let dir = tempfile::tempdir().unwrap();
        let key = KeyPair::generate().unwrap();
        let cert = CertificateParams::new(vec!["127.0.0.1".to_owned()])
            .unwrap()
            .self_signed(&key)
            .unwrap();
        let (cert_p, key_p) = (dir.path().join("c.pem"), dir.path().join("k.pem"));
        std::fs::write(&cert_p, cert.pem()).unwrap();
        std::fs::write(&key_p, key.serialize_pem()).unwrap();
        let (ca_pem, _) = client_cert(Some("x"));
        let ca_p = dir.path().join("ca.pem");
        std::fs::write(&ca_p, &ca_pem).unwrap();

        let tls = tls_config(&cert_p, &key_p, Some(&ca_p)).unwrap();
        assert!(tls.client_ca());
        let debug = format!("{tls:?}");
        assert_eq!(debug, "Tls { client_ca: true, .. }");
        assert!(!tls_config(&cert_p, &key_p, None).unwrap().client_ca());

        // A CA file without a certificate, or not there: refused, the file named.
        std::fs::write(&ca_p, "nothing here\n").unwrap();
        let e = tls_config(&cert_p, &key_p, Some(&ca_p))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--tls-client-ca") && e.contains("no certificate"),
            "{e}"
        );
        let e = tls_config(&cert_p, &key_p, Some(&dir.path().join("missing.pem")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("--tls-client-ca"), "{e}");
        // Errors about the key never quote it.
        let e = tls_config(&key_p, &key_p, Some(&ca_p))
            .unwrap_err()
            .to_string();
        assert!(!e.contains("PRIVATE KEY-----\n"), "{e}");
    }
}
