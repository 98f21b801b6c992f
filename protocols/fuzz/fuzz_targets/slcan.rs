//! Both slcan stream decoders and the line parsers on arbitrary bytes, fed in two pieces.
#![no_main]

use libfuzzer_sys::fuzz_target;
use protocols::slcan::{Command, CommandDecoder, Response, ResponseDecoder, parse_frame};

fuzz_target!(|data: &[u8]| {
    let split = data.first().map_or(0, |&b| b as usize % (data.len() + 1));
    let (a, b) = data.split_at(split);
    let mut cmd = CommandDecoder::new();
    let mut rsp = ResponseDecoder::new();
    for part in [a, b] {
        cmd.push(part);
        rsp.push(part);
        while cmd.next_command().is_some() {}
        while rsp.next_response().is_some() {}
    }
    let _ = parse_frame(data);
    let _ = Command::parse(data);
    let _ = Response::parse(data);
});
