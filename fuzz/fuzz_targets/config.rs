//! `fusion.toml` text: parsed, validated, and turned into a fusion center (keys parsed).
#![no_main]
use fusion_center::config::FusionConfig;
use fusion_center::service::Fusion;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(cfg) = toml::from_str::<FusionConfig>(text) else {
        return;
    };
    if cfg.filter.validate().is_ok() {
        let _ = Fusion::new(&cfg, "fuzz", 2.0);
    }
});
