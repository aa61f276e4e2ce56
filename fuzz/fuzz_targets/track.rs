//! Track payloads (what a consumer of `tiltfuse/<site>/track` decodes).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = protocol::wire::decode_track(data);
});
