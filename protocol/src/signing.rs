//! Per-camera Ed25519 signatures of observation payloads: defence in depth when the transport
//! is shared (a valid TLS client, a compromised router, a replayed capture). A signed payload
//! is the ordinary payload (version byte + postcard) followed by the 64-byte Ed25519
//! signature of those bytes; the fusion center checks it against the camera's configured
//! public key before decoding anything.
//!
//! Keys are files of hex text: a camera's secret seed (32 bytes, 64 hex digits) in `NAME.key`,
//! its public key (32 bytes) in `NAME.pub`, both made by `fusion-center keygen`.

use ed25519_dalek::{Signature, Signer, SigningKey, Verifier, VerifyingKey};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Bytes appended to a signed payload.
pub const SIGNATURE_LEN: usize = 64;

/// A key that cannot be used.
#[derive(Debug, Error)]
pub enum KeyError {
    /// The key file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not 32 bytes of hex (see [`crate::hex`]).
    #[error("{what}: {source}")]
    Hex {
        /// The file or config entry.
        what: String,
        /// What is wrong with the text.
        source: crate::hex::HexError,
    },
    /// 32 bytes, but not a valid Ed25519 public key.
    #[error("{what}: {message}")]
    Bad {
        /// The file or config entry.
        what: String,
        /// What is wrong.
        message: String,
    },
    /// The system's random source failed.
    #[error("no random seed: {0}")]
    Random(String),
}

/// Why a signed payload was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SignatureError {
    /// No signature: the payload is a plain observation.
    #[error("unsigned observation from a camera that must sign")]
    Unsigned,
    /// A signature that does not verify with the camera's key.
    #[error("signature does not verify with the camera's key")]
    Forged,
}

/// 32 bytes from hex text (surrounding whitespace, e.g. a key file's newline, is ignored).
fn parse_hex32(text: &str, what: &str) -> Result<[u8; 32], KeyError> {
    crate::hex::decode_array::<32>(text.trim()).map_err(|source| KeyError::Hex {
        what: what.to_string(),
        source,
    })
}

fn hex(bytes: &[u8]) -> String {
    crate::hex::encode(bytes)
}

fn read(path: &Path) -> Result<String, KeyError> {
    std::fs::read_to_string(path).map_err(|source| KeyError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A camera's signing key.
pub struct CameraSigner {
    key: SigningKey,
}

impl std::fmt::Debug for CameraSigner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CameraSigner(public {})", self.public_hex())
    }
}

impl CameraSigner {
    /// From a 32-byte seed.
    pub fn from_seed(seed: &[u8; 32]) -> Self {
        Self {
            key: SigningKey::from_bytes(seed),
        }
    }

    /// A fresh key from the system's random source.
    pub fn generate() -> Result<Self, KeyError> {
        let mut seed = [0u8; 32];
        getrandom::fill(&mut seed).map_err(|e| KeyError::Random(e.to_string()))?;
        Ok(Self::from_seed(&seed))
    }

    /// Reads a `NAME.key` file (64 hex digits).
    pub fn load(path: &Path) -> Result<Self, KeyError> {
        let seed = parse_hex32(&read(path)?, &path.display().to_string())?;
        Ok(Self::from_seed(&seed))
    }

    /// The secret seed as hex (the `.key` file's content).
    pub fn seed_hex(&self) -> String {
        hex(&self.key.to_bytes())
    }

    /// The public key as hex (the `.pub` file's content, and `fusion.toml`'s entry).
    pub fn public_hex(&self) -> String {
        hex(self.key.verifying_key().as_bytes())
    }

    /// Appends the signature of `payload` to it.
    pub fn sign(&self, mut payload: Vec<u8>) -> Vec<u8> {
        let sig = self.key.sign(&payload);
        payload.extend_from_slice(&sig.to_bytes());
        payload
    }
}

/// A camera's public key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraKey(VerifyingKey);

impl CameraKey {
    /// From hex text (`what` names the source in errors).
    pub fn from_hex(text: &str, what: &str) -> Result<Self, KeyError> {
        let bytes = parse_hex32(text, what)?;
        VerifyingKey::from_bytes(&bytes)
            .map(Self)
            .map_err(|e| KeyError::Bad {
                what: what.to_string(),
                message: format!("not an Ed25519 public key ({e})"),
            })
    }

    /// The signed body of `payload` when its trailing signature verifies.
    pub fn verify<'a>(&self, payload: &'a [u8]) -> Result<&'a [u8], SignatureError> {
        if payload.len() <= SIGNATURE_LEN {
            return Err(SignatureError::Unsigned);
        }
        let (body, sig) = payload.split_at(payload.len() - SIGNATURE_LEN);
        let ok = Signature::from_slice(sig)
            .map(|s| self.0.verify(body, &s).is_ok())
            .unwrap_or(false);
        if ok {
            Ok(body)
        } else if crate::wire::decode_observation(payload).is_ok() {
            Err(SignatureError::Unsigned)
        } else {
            Err(SignatureError::Forged)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{decode_observation, encode};
    use crate::{CameraId, CaptureTime, Observation, Seq};

    fn obs() -> Observation {
        Observation {
            camera: CameraId::new("cam1"),
            seq: Seq(7),
            t_capture: CaptureTime(1_800_000_000_000_000_000),
            cam_position: [0.0, 0.0, -2.0],
            world_from_cam: [1.0, 0.0, 0.0, 0.0],
            detections: vec![],
        }
    }

    /// RFC 8032 test 1: the empty message under the all-`9d61…` seed.
    #[test]
    fn signatures_match_the_rfc_8032_vector() {
        let seed = parse_hex32(
            "9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60",
            "rfc",
        )
        .unwrap();
        let s = CameraSigner::from_seed(&seed);
        assert_eq!(
            s.public_hex(),
            "d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a"
        );
        let signed = s.sign(Vec::new());
        assert_eq!(
            hex(&signed[..8]),
            "e5564300c360ac72",
            "first bytes of the RFC signature"
        );
    }

    #[test]
    fn signed_payloads_verify_and_anything_else_is_refused() {
        let signer = CameraSigner::generate().unwrap();
        let key = CameraKey::from_hex(&signer.public_hex(), "test").unwrap();
        let plain = encode(&obs()).unwrap();
        let signed = signer.sign(plain.clone());
        assert_eq!(signed.len(), plain.len() + SIGNATURE_LEN);
        let body = key.verify(&signed).unwrap();
        assert_eq!(decode_observation(body).unwrap(), obs());
        assert_eq!(key.verify(&plain), Err(SignatureError::Unsigned));
        let mut flipped = signed.clone();
        flipped[3] ^= 1;
        assert_eq!(key.verify(&flipped), Err(SignatureError::Forged));
        let other = CameraSigner::generate().unwrap().sign(plain);
        assert_eq!(key.verify(&other), Err(SignatureError::Forged));
        assert_eq!(key.verify(&[]), Err(SignatureError::Unsigned));
        // Seeds round-trip through their hex files.
        let again = CameraSigner::from_seed(&parse_hex32(&signer.seed_hex(), "seed").unwrap());
        assert_eq!(again.public_hex(), signer.public_hex());
        assert!(CameraKey::from_hex("abc", "cfg")
            .unwrap_err()
            .to_string()
            .contains("cfg"));
        assert!(CameraKey::from_hex(&"zz".repeat(32), "cfg").is_err());
    }

    /// Issue 13: 64 bytes that are not 64 hex digits (multi-byte characters, signs) are
    /// errors naming the problem, never a panic or a silently accepted key.
    #[test]
    fn non_ascii_and_signed_keys_are_errors_not_panics() {
        let accented = format!("a{}a", "é".repeat(31));
        assert_eq!(accented.len(), 64);
        let err = CameraKey::from_hex(&accented, "signing.public_keys.cam1").unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("signing.public_keys.cam1") && msg.contains('é'),
            "{msg}"
        );
        let signer = CameraSigner::from_seed(&[7; 32]);
        let public = signer.public_hex();
        // `u8::from_str_radix` takes "+f" as 15: a leading sign must not be accepted.
        let plus = format!("+{}", &public[1..]);
        let err = CameraKey::from_hex(&plus, "cfg").unwrap_err().to_string();
        assert!(err.contains('+'), "{err}");
        assert!(parse_hex32(&format!("+{}", &signer.seed_hex()[1..]), "seed").is_err());
    }
}
