//! Fusion-center and edge-node status payloads.
#![no_main]
use libfuzzer_sys::fuzz_target;
use protocol::status::{EdgeStatus, FusionStatus};
use protocol::wire::decode;

fuzz_target!(|data: &[u8]| {
    let _ = decode::<FusionStatus>(data);
    let _ = decode::<EdgeStatus>(data);
});
