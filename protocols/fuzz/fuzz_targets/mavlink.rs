//! The MAVLink scanner (fed in two pieces), the dialect decoder and the signature verifier on
//! every frame found, and the tlog reader on the same bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::mavlink::{Scanner, SigningKey, TlogReader, Verifier, dialect};

fuzz_target!(|data: &[u8]| {
    let split = data.first().map_or(0, |&b| b as usize % (data.len() + 1));
    let (a, b) = data.split_at(split);
    let mut scanner = Scanner::new();
    let mut verifier = Verifier::new(SigningKey([7; 32]));
    for part in [a, b] {
        scanner.push(part);
        while let Some(frame) = scanner.next_frame() {
            let _ = dialect::decode(frame);
            let _ = verifier.verify(frame);
        }
    }
    scanner.finish();
    while let Some(frame) = scanner.next_frame() {
        let _ = dialect::decode(frame);
    }

    let mut tlog = TlogReader::new();
    for part in [a, b] {
        tlog.push(part);
        while tlog.next_record().is_some() {}
    }
    tlog.finish();
    while tlog.next_record().is_some() {}
});
