//! The MAVLink checksum: CRC-16/MCRF4XX (the X.25 polynomial 0x1021, reflected, initial value
//! 0xFFFF, no final XOR), computed over the frame after its start byte and then over the
//! message's CRC_EXTRA byte.

/// Initial value of the checksum.
pub const INIT: u16 = 0xFFFF;

/// Byte-at-a-time lookup table of the reflected polynomial 0x8408.
const TABLE: [u16; 256] = {
    let mut table = [0u16; 256];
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
        table[i] = crc;
        i += 1;
    }
    table
};

/// Continues a checksum over `bytes`.
#[inline]
pub fn update(mut crc: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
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
