//! The MAVLink checksum: CRC-16/MCRF4XX (the X.25 polynomial 0x1021, reflected, initial value
//! 0xFFFF, no final XOR), computed over the frame after its start byte and then over the
//! message's CRC_EXTRA byte.

/// Initial value of the checksum.
pub const INIT: u16 = 0xFFFF;

/// Slicing-by-8 lookup tables of the reflected polynomial 0x8408: `TABLES[0]` is the classic
/// byte-at-a-time table, `TABLES[k][b]` the CRC state after byte `b` followed by `k` zero bytes.
const TABLES: [[u16; 256]; 8] = {
    let mut t = [[0u16; 256]; 8];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u16;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0x8408
            } else {
                crc >> 1
            };
            bit += 1;
        }
        t[0][i] = crc;
        i += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
};
const TABLE: [u16; 256] = TABLES[0];

/// Continues a checksum over `bytes`, eight bytes at a time.
#[inline]
pub fn update(mut crc: u16, bytes: &[u8]) -> u16 {
    let mut chunks = bytes.chunks_exact(8);
    for c in &mut chunks {
        let [lo, hi] = crc.to_le_bytes();
        crc = TABLES[7][usize::from(c[0] ^ lo)]
            ^ TABLES[6][usize::from(c[1] ^ hi)]
            ^ TABLES[5][usize::from(c[2])]
            ^ TABLES[4][usize::from(c[3])]
            ^ TABLES[3][usize::from(c[4])]
            ^ TABLES[2][usize::from(c[5])]
            ^ TABLES[1][usize::from(c[6])]
            ^ TABLES[0][usize::from(c[7])];
    }
    for &b in chunks.remainder() {
        crc = (crc >> 8) ^ TABLE[usize::from((crc as u8) ^ b)];
    }
    crc
}

/// The checksum of a frame body (everything after the start byte, before the checksum) with the
/// message's CRC_EXTRA.
#[inline]
pub fn frame_crc(body: &[u8], crc_extra: u8) -> u16 {
    update(update(INIT, body), &[crc_extra])
}

/// How the checksum of a MAVLink 2 frame changes when bit 0 of its incompatibility flags (the
/// second byte of the checksummed body) is toggled, for a body of `body_len` bytes.
///
/// The CRC is affine over GF(2): for inputs of equal length, `crc(a ^ d) = crc(a) ^ lin(d)`
/// where `lin` is the same CRC started from zero. `d` here is `0x01` at index 1 and zero
/// elsewhere (CRC_EXTRA included), so the delta does not depend on the message and an unknown
/// message can be signed without knowing its CRC_EXTRA.
pub fn signed_flag_delta(body_len: usize) -> u16 {
    // Body plus the CRC_EXTRA byte; the leading zero byte leaves a zero state unchanged.
    let total = body_len + 1;
    let mut crc = update(0, &[0x01]);
    for _ in 2..total {
        crc = (crc >> 8) ^ TABLE[usize::from(crc as u8)];
    }
    crc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        // The catalogue check value of CRC-16/MCRF4XX.
        assert_eq!(update(INIT, b"123456789"), 0x6F91);
    }

    #[test]
    fn sliced_equals_bytewise() {
        let data: Vec<u8> = (0..300u32).map(|i| (i * 131 + 7) as u8).collect();
        for len in 0..data.len() {
            let bytewise = data[..len].iter().fold(INIT, |crc, &b| {
                (crc >> 8) ^ TABLE[usize::from((crc as u8) ^ b)]
            });
            assert_eq!(update(INIT, &data[..len]), bytewise, "len {len}");
        }
    }

    #[test]
    fn flag_delta_matches_recomputation() {
        for len in [9usize, 10, 20, 264] {
            let mut body: Vec<u8> = (0..len).map(|i| (i * 37 + 11) as u8).collect();
            let before = frame_crc(&body, 0x5A);
            body[1] ^= 0x01;
            let after = frame_crc(&body, 0x5A);
            assert_eq!(before ^ after, signed_flag_delta(len), "len {len}");
        }
    }
}
