//! Arbitrary text as a DBC file: loading never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::dbc::Database;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Database::parse(text);
    }
});
