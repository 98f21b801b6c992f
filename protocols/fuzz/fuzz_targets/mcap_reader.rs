//! Arbitrary bytes as an MCAP file through logbook's streaming reader: opening (summary, or the
//! forward scan of a file without one), metadata, attachments, every message, and a seek's
//! latest values. Errors are fine; a panic, a hang or unbounded memory is not.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use logbook::{McapFile, ReadOptions};

/// The reader opens files: one per fuzzing process, rewritten for every input.
fn path() -> &'static PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(|| {
        std::env::temp_dir().join(format!("logbook-fuzz-{}.mcap", std::process::id()))
    })
}

fuzz_target!(|data: &[u8]| {
    std::fs::write(path(), data).expect("writing the input file");
    let Ok(file) = McapFile::open(path()) else {
        return;
    };
    let _ = file.metadata();
    let _ = file.attachments();
    if let Ok(messages) = file.messages(&ReadOptions::default()) {
        for m in messages {
            if m.is_err() {
                break;
            }
        }
    }
    if let Some((first, last)) = file.time_range() {
        let _ = file.latest_before(first / 2 + last / 2, None);
    }
});
