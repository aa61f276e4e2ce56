//! `fusion.toml` text: parsed, validated, and turned into a fusion center (keys parsed). What
//! validation accepts (`fusion-center config`) the fusion center accepts (`run`).
//! Seeds: `seeds/config/`, dictionary: `config.dict` (see README.md).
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
    let valid = cfg.validate().is_ok();
    let started = Fusion::new(&cfg, "fuzz", 2.0).is_ok();
    assert!(
        !valid || started,
        "a validated config refused by the fusion center"
    );
});
