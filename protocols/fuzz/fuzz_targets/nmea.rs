//! The NMEA 0183 stream decoder and the typed XDR and MTW parsers on arbitrary bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::nmea::{Decoder, Mtw, Sentence, Xdr};

fuzz_target!(|data: &[u8]| {
    let split = data.first().map_or(0, |&b| b as usize % (data.len() + 1));
    let (a, b) = data.split_at(split);
    let mut d = Decoder::new();
    for part in [a, b] {
        d.push(part);
        while let Some(s) = d.next_sentence() {
            let _ = Xdr::parse(&s);
            let _ = Mtw::parse(&s);
        }
    }
    if let Ok(s) = Sentence::parse(data) {
        let _ = Xdr::parse(&s);
        let _ = Mtw::parse(&s);
    }
});
