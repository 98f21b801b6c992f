//! The candump log-line decoder and parsers on arbitrary bytes, fed in two pieces.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::candump::{Decoder, LogEntry, parse_frame};

fuzz_target!(|data: &[u8]| {
    let split = data.first().map_or(0, |&b| b as usize % (data.len() + 1));
    let (a, b) = data.split_at(split);
    let mut d = Decoder::new();
    for part in [a, b] {
        d.push(part);
        while d.next_entry().is_some() {}
    }
    let _ = parse_frame(data);
    let _ = LogEntry::parse(data);
});
