//! Observation payloads: decoding never panics; whatever decodes is valid and re-encodes to
//! the same bytes.
#![no_main]
use libfuzzer_sys::fuzz_target;
use protocol::wire::{decode_observation, encode};

fuzz_target!(|data: &[u8]| {
    if let Ok(obs) = decode_observation(data) {
        assert!(obs.validate().is_ok());
        assert_eq!(encode(&obs), data, "canonical re-encoding");
    }
});
