//! Mobile-camera pose samples: decoded, then validated as the edge node does.
#![no_main]
use libfuzzer_sys::fuzz_target;
use protocol::pose::PoseSample;

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = protocol::wire::decode::<PoseSample>(data) {
        let _ = p.validate();
    }
});
