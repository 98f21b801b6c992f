//! Arbitrary CAN frames through the generated catalogue decoder and the run-time DBC decoder
//! loaded with the bench's catalogue: byte 0-1 pick the id, byte 2 the length, the rest is data.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use protocols::can::{CanFrame, CanId};
use protocols::catalog;
use protocols::dbc::{Database, SALVAGE_DBC};

fn database() -> &'static Database {
    static DB: OnceLock<Database> = OnceLock::new();
    DB.get_or_init(|| Database::parse(SALVAGE_DBC).expect("the catalogue loads"))
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 3 {
        return;
    }
    let id = u32::from(u16::from_le_bytes([data[0], data[1]])) & 0x7ff;
    let len = usize::from(data[2]) % 9;
    let payload = &data[3..];
    let payload = &payload[..len.min(payload.len())];
    let Ok(id) = CanId::standard(id) else { return };
    let Ok(frame) = CanFrame::new_data(id, payload) else { return };
    let _ = catalog::from_frame(&frame);
    let mut out = Vec::new();
    let _ = database().decode_into(&frame, &mut out);
});
