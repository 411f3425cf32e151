//! Any text given to the config reader gives a validated config or an error, never a panic;
//! an accepted config writes to TOML that reads back to the same config, and every system
//! it names has a plant, a rule and a link.
#![no_main]

use libfuzzer_sys::fuzz_target;
use slk_train::config::Config;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(cfg) = Config::from_toml(text, "fuzz") {
        let again = Config::from_toml(&cfg.to_toml(), "again").expect("a config's own TOML reads back");
        assert_eq!(again, cfg);
        for (i, id) in cfg.system_ids().into_iter().enumerate() {
            let scenario = cfg.scenario(id).expect("a validated config's systems have plants");
            let _ = cfg.rule_of(id, &scenario);
            let _ = cfg.link_of(id, cfg.snr_db[i % cfg.snr_db.len()]);
        }
    }
});
