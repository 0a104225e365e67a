//! The config loaders: a run config (`configs/*.toml`, parsed by the binary's own
//! `src/config.rs`, compiled in here from the same file) when the first byte is even, the
//! buffer server's TOML (`ServerConfig`) when it is odd.
#![no_main]

#[allow(dead_code)]
#[path = "../../src/config.rs"]
mod run_config;

use headstart_buffer_server::config::ServerConfig;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    // The loaders read files with `read_to_string`, which refuses bad UTF-8 first.
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    if mode % 2 == 0 {
        if let Ok(config) = run_config::RunConfig::parse(text) {
            // What `headstart train` does next with a config it accepted.
            let _ = toml::to_string(&config);
        }
    } else {
        let _ = ServerConfig::parse(text);
    }
});
