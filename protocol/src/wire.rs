//! Payload encoding: one schema-version byte followed by the postcard encoding of the value.
//!
//! Bumping rule: any change to a serialised struct's fields, their order or their types bumps
//! [`SCHEMA_VERSION`]; a decoder rejects every version it was not built for.

use crate::observation::{Observation, ValidationError};
use crate::track::TrackEstimate;
use serde::{de::DeserializeOwned, Serialize};
use thiserror::Error;

/// Current schema version of every tiltfuse payload.
pub const SCHEMA_VERSION: u8 = 6;

/// The kinds of payload tiltfuse publishes. Each names its Zenoh encoding, so a subscriber
/// that is not Rust, or a router log, can tell what a sample holds and in which version.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Payload {
    /// A [`Observation`] on `tiltfuse/<site>/obs/<camera>`.
    Observation,
    /// An observation followed by its 64-byte Ed25519 signature (`crate::signing`).
    SignedObservation,
    /// A [`TrackEstimate`] on `tiltfuse/<site>/track`.
    Track,
    /// A [`crate::TrackList`] on `tiltfuse/<site>/tracks` (multi-target tracking).
    TrackList,
    /// A fusion center's `crate::status::FusionStatus` on `tiltfuse/<site>/status/<node>`.
    FusionStatus,
    /// An edge node's `crate::status::EdgeStatus` on the same key space.
    EdgeStatus,
}

/// The MIME type of every postcard payload ([`encode`]'s version byte, then postcard).
pub const POSTCARD_MIME: &str = "application/x-postcard";

impl Payload {
    /// The schema's name, after the Rust type.
    pub fn schema_name(self) -> &'static str {
        match self {
            Payload::Observation => "tiltfuse.Observation",
            Payload::SignedObservation => "tiltfuse.SignedObservation",
            Payload::Track => "tiltfuse.TrackEstimate",
            Payload::TrackList => "tiltfuse.TrackList",
            Payload::FusionStatus => "tiltfuse.FusionStatus",
            Payload::EdgeStatus => "tiltfuse.EdgeStatus",
        }
    }

    /// The Zenoh encoding string: `application/x-postcard;<schema>/v<SCHEMA_VERSION>`, e.g.
    /// `application/x-postcard;tiltfuse.TrackEstimate/v6`.
    pub fn encoding(self) -> String {
        format!("{POSTCARD_MIME};{}/v{SCHEMA_VERSION}", self.schema_name())
    }

    /// The kind an encoding string names, if it is one of this build's (same version).
    pub fn from_encoding(encoding: &str) -> Option<Payload> {
        [
            Payload::Observation,
            Payload::SignedObservation,
            Payload::Track,
            Payload::TrackList,
            Payload::FusionStatus,
            Payload::EdgeStatus,
        ]
        .into_iter()
        .find(|p| p.encoding() == encoding)
    }
}

/// Why a payload could not be decoded.
#[derive(Debug, Error)]
pub enum DecodeError {
    /// The payload is empty.
    #[error("empty payload")]
    Empty,
    /// The leading version byte is not one this build understands.
    #[error("unknown schema version {0} (this build reads {SCHEMA_VERSION})")]
    UnknownVersion(u8),
    /// The bytes are not a valid encoding.
    #[error("malformed payload: {0}")]
    Malformed(#[from] postcard::Error),
    /// Trailing bytes after a complete value.
    #[error("{0} trailing bytes after the payload")]
    Trailing(usize),
    /// The value decoded but failed validation.
    #[error("invalid observation: {0}")]
    Invalid(#[from] ValidationError),
}

/// Why a value could not be encoded (a value postcard cannot represent, e.g. a sequence of
/// unknown length, or a `Serialize` impl that fails). Never turned into a shorter payload.
#[derive(Debug, Error)]
#[error("encoding the payload: {0}")]
pub struct EncodeError(#[from] postcard::Error);

/// Encodes any payload with the version byte in front.
pub fn encode<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>, EncodeError> {
    Ok(postcard::to_extend(value, vec![SCHEMA_VERSION])?)
}

/// Decodes a payload produced by [`encode`].
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let (&version, body) = bytes.split_first().ok_or(DecodeError::Empty)?;
    if version != SCHEMA_VERSION {
        return Err(DecodeError::UnknownVersion(version));
    }
    let (value, rest) = postcard::take_from_bytes(body)?;
    if !rest.is_empty() {
        return Err(DecodeError::Trailing(rest.len()));
    }
    Ok(value)
}

/// Decodes and validates an observation.
pub fn decode_observation(bytes: &[u8]) -> Result<Observation, DecodeError> {
    let obs: Observation = decode(bytes)?;
    obs.validate()?;
    Ok(obs)
}

/// Decodes a track estimate.
pub fn decode_track(bytes: &[u8]) -> Result<TrackEstimate, DecodeError> {
    decode(bytes)
}

/// Decodes a multi-target track list.
pub fn decode_track_list(bytes: &[u8]) -> Result<crate::TrackList, DecodeError> {
    decode(bytes)
}

#[cfg(test)]
mod tests {
    #[test]
    fn encodings_name_format_schema_and_version_and_parse_back() {
        use super::Payload;
        assert_eq!(
            Payload::Track.encoding(),
            format!(
                "application/x-postcard;tiltfuse.TrackEstimate/v{}",
                super::SCHEMA_VERSION
            )
        );
        for p in [
            Payload::Observation,
            Payload::SignedObservation,
            Payload::Track,
            Payload::TrackList,
            Payload::FusionStatus,
            Payload::EdgeStatus,
        ] {
            assert_eq!(Payload::from_encoding(&p.encoding()), Some(p));
        }
        assert_eq!(Payload::from_encoding("zenoh/bytes"), None);
        assert_eq!(
            Payload::from_encoding("application/x-postcard;tiltfuse.TrackEstimate/v1"),
            None
        );
    }

    use super::*;
    use crate::observation::{Detection, Measured};
    use crate::{CameraId, CaptureTime, Seq};
    use proptest::prelude::*;

    fn sample() -> Observation {
        Observation {
            camera: CameraId::new("cam2"),
            seq: Seq(42),
            t_capture: CaptureTime(1_700_000_000_123_456_789),
            cam_position: [10.0, -20.0, -2.0],
            world_from_cam: [0.0, 0.0, 0.0, 1.0],
            detections: vec![Detection {
                az: Measured::new(0.1, 0.001),
                el: Measured::new(0.02, 0.001),
                range: Some(Measured::new(120.0, 3.0)),
                roll: Some(Measured::new(-0.3, 0.035)),
                pitch: Some(Measured::new(0.1, 0.035)),
                pitch_abs: None,
                confidence: 0.8,
                class: crate::ObjectClass::Uav,
            }],
        }
    }

    #[test]
    fn observation_round_trip_and_size() {
        let obs = sample();
        let bytes = encode(&obs).unwrap();
        assert_eq!(bytes[0], SCHEMA_VERSION);
        assert!(
            bytes.len() < 200,
            "one-detection observation is {} bytes",
            bytes.len()
        );
        assert_eq!(decode_observation(&bytes).unwrap(), obs);
    }

    #[test]
    fn wrong_version_empty_and_trailing_are_rejected() {
        let mut bytes = encode(&sample()).unwrap();
        bytes[0] = 99;
        assert!(matches!(
            decode_observation(&bytes),
            Err(DecodeError::UnknownVersion(99))
        ));
        assert!(matches!(decode_observation(&[]), Err(DecodeError::Empty)));
        let mut bytes = encode(&sample()).unwrap();
        bytes.push(0);
        assert!(matches!(
            decode_observation(&bytes),
            Err(DecodeError::Trailing(1))
        ));
    }

    #[test]
    fn invalid_values_are_rejected_after_decoding() {
        let mut obs = sample();
        obs.detections[0].el.value = f64::NAN;
        let bytes = encode(&obs).unwrap();
        assert!(matches!(
            decode_observation(&bytes),
            Err(DecodeError::Invalid(_))
        ));
    }

    /// A value whose `Serialize` fails: its encoding is an error, not a version byte alone.
    struct Unencodable;

    impl Serialize for Unencodable {
        fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            use serde::ser::SerializeSeq as _;
            // postcard needs sequence lengths up front.
            s.serialize_seq(None)?.end()
        }
    }

    #[test]
    fn an_encoding_failure_is_an_error() {
        let err = encode(&Unencodable).unwrap_err();
        assert!(err.to_string().contains("encoding the payload"), "{err}");
    }

    proptest! {
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = decode_observation(&bytes);
            let _ = decode_track(&bytes);
        }

        #[test]
        fn truncated_payloads_are_errors(cut in 0usize..60) {
            let bytes = encode(&sample()).unwrap();
            let cut = cut.min(bytes.len() - 1);
            prop_assert!(decode_observation(&bytes[..cut]).is_err());
        }
    }
}
