//! Both socketcand token decoders on arbitrary bytes, fed in two pieces.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::socketcand::{ClientDecoder, ServerDecoder};

fuzz_target!(|data: &[u8]| {
    let split = data.first().map_or(0, |&b| b as usize % (data.len() + 1));
    let (a, b) = data.split_at(split);
    let mut server = ServerDecoder::new();
    let mut client = ClientDecoder::new();
    for part in [a, b] {
        server.push(part);
        client.push(part);
        while server.next_message().is_some() {}
        while client.next_message().is_some() {}
    }
});
