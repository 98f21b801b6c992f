//! Bit layouts and linear scaling of DBC signals, shared by the code generated from
//! `can/salvage.dbc` and by the run-time [`Database`](super::Database), so the two cannot
//! disagree on where a signal's bits are.
//!
//! A classic frame's payload is read as two 64-bit words ([`Payload`]): little-endian for Intel
//! signals (`@1`), big-endian for Motorola signals (`@0`). DBC numbers bits byte by byte, bit 0
//! being the least significant bit of byte 0. An Intel signal's start bit is its least
//! significant bit; a Motorola signal's start bit is its *most* significant bit and the signal
//! continues toward the less significant bits and then into the next byte. In the big-endian
//! word, DBC bit `8 k + j` (byte `k`, bit `j`) sits at position `8 (7 - k) + j`, so a Motorola
//! signal is a contiguous run of that word too.

/// Bit order of a signal in the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ByteOrder {
    /// Intel (`@1`): start bit is the least significant bit.
    LittleEndian,
    /// Motorola (`@0`): start bit is the most significant bit.
    BigEndian,
}

/// Where a signal's bits are and whether they are two's complement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BitLayout {
    /// DBC start bit (0..=63).
    pub start: u16,
    /// Width in bits (1..=64).
    pub size: u8,
    /// Intel or Motorola.
    pub order: ByteOrder,
    /// Two's complement (`-`) or unsigned (`+`).
    pub signed: bool,
}

/// Why a layout cannot be used with a classic (8-byte) frame of a given length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    /// Width 0 or above 64 bits.
    #[error("signal width {0} is not in 1..=64")]
    BadSize(u64),
    /// The bits run past the end of an 8-byte payload.
    #[error("signal bits run outside the 8-byte payload")]
    OutsidePayload,
    /// The bits run past the message's declared length.
    #[error("signal needs {needed} bytes but the message has {len}")]
    BeyondLength {
        /// Bytes the signal reaches into.
        needed: usize,
        /// Declared message length.
        len: usize,
    },
}

/// A classic frame's payload (zero-padded to 8 bytes) as the two words signals are cut from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Payload {
    le: u64,
    be: u64,
}

impl Payload {
    /// Reads up to the first 8 bytes of `data`; missing bytes are zero.
    #[inline]
    pub fn new(data: &[u8]) -> Self {
        let mut b = [0u8; 8];
        let n = data.len().min(8);
        b[..n].copy_from_slice(&data[..n]);
        Payload::from_bytes(b)
    }

    /// From exactly 8 bytes.
    #[inline]
    pub const fn from_bytes(b: [u8; 8]) -> Self {
        Payload {
            le: u64::from_le_bytes(b),
            be: u64::from_be_bytes(b),
        }
    }
}

/// A mask of the `size` low bits (`size` in 1..=64).
#[inline]
const fn mask(size: u8) -> u64 {
    if size >= 64 {
        u64::MAX
    } else {
        (1u64 << size) - 1
    }
}

impl BitLayout {
    /// A layout; check it with [`BitLayout::check`] before use (the generator and the run-time
    /// loader both do).
    pub const fn new(start: u16, size: u8, order: ByteOrder, signed: bool) -> Self {
        BitLayout {
            start,
            size,
            order,
            signed,
        }
    }

    /// Position of the signal's least significant bit in its word (little- or big-endian),
    /// or `None` if the signal does not fit in 8 bytes.
    const fn lsb_position(&self) -> Option<u32> {
        let start = self.start as u32;
        let size = self.size as u32;
        if size == 0 || size > 64 || start > 63 {
            return None;
        }
        match self.order {
            ByteOrder::LittleEndian => {
                if start + size > 64 {
                    None
                } else {
                    Some(start)
                }
            }
            ByteOrder::BigEndian => {
                let msb = 8 * (7 - start / 8) + start % 8;
                if msb + 1 < size {
                    None
                } else {
                    Some(msb + 1 - size)
                }
            }
        }
    }

    /// Number of payload bytes the signal reaches into (1..=8), if it fits in 8 bytes.
    pub const fn bytes_needed(&self) -> Option<usize> {
        match self.lsb_position() {
            None => None,
            Some(lsb) => match self.order {
                ByteOrder::LittleEndian => Some(((lsb + self.size as u32 - 1) / 8 + 1) as usize),
                // The least significant bit is the one in the highest-numbered byte.
                ByteOrder::BigEndian => Some((7 - lsb / 8 + 1) as usize),
            },
        }
    }

    /// Whether the layout is usable in a message of `len` bytes.
    pub fn check(&self, len: usize) -> Result<(), LayoutError> {
        if self.size == 0 || self.size > 64 {
            return Err(LayoutError::BadSize(u64::from(self.size)));
        }
        let needed = self.bytes_needed().ok_or(LayoutError::OutsidePayload)?;
        if needed > len {
            return Err(LayoutError::BeyondLength { needed, len });
        }
        Ok(())
    }

    /// The payload bits this signal occupies, as a mask over the little-endian word.
    pub fn occupied(&self) -> u64 {
        let Some(lsb) = self.lsb_position() else {
            return 0;
        };
        let run = mask(self.size) << lsb;
        match self.order {
            ByteOrder::LittleEndian => run,
            // Positions in the big-endian word map to the little-endian word by a byte swap.
            ByteOrder::BigEndian => run.swap_bytes(),
        }
    }

    /// The raw bits, zero-extended. A layout that does not fit gives 0.
    #[inline]
    pub fn extract(&self, p: &Payload) -> u64 {
        let Some(lsb) = self.lsb_position() else {
            return 0;
        };
        let word = match self.order {
            ByteOrder::LittleEndian => p.le,
            ByteOrder::BigEndian => p.be,
        };
        (word >> lsb) & mask(self.size)
    }

    /// The raw value: sign-extended if the signal is signed.
    #[inline]
    pub fn extract_int(&self, p: &Payload) -> i128 {
        let bits = self.extract(p);
        if self.signed && self.size > 0 && self.size <= 64 {
            let shift = 64 - u32::from(self.size);
            i128::from(((bits << shift) as i64) >> shift)
        } else {
            i128::from(bits)
        }
    }

    /// Writes the low `size` bits of `raw` into `buf`. A layout that does not fit writes nothing.
    #[inline]
    pub fn insert(&self, buf: &mut [u8; 8], raw: u64) {
        let Some(lsb) = self.lsb_position() else {
            return;
        };
        let m = mask(self.size) << lsb;
        let v = (raw << lsb) & m;
        match self.order {
            ByteOrder::LittleEndian => {
                let w = (u64::from_le_bytes(*buf) & !m) | v;
                *buf = w.to_le_bytes();
            }
            ByteOrder::BigEndian => {
                let w = (u64::from_be_bytes(*buf) & !m) | v;
                *buf = w.to_be_bytes();
            }
        }
    }

    /// Smallest and largest raw value the bits can hold.
    pub fn raw_range(&self) -> (i128, i128) {
        let size = u32::from(self.size.clamp(1, 64));
        if self.signed {
            (-(1i128 << (size - 1)), (1i128 << (size - 1)) - 1)
        } else {
            (0, (1i128 << size) - 1)
        }
    }
}

/// A layout with its position and mask worked out once, for the run-time decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Cut {
    lsb: u32,
    mask: u64,
    big_endian: bool,
    /// `64 - size` for signed signals (the sign-extension shift); 0 for unsigned ones.
    sext: u32,
}

impl Cut {
    /// `None` if the layout does not fit in 8 bytes.
    pub(crate) fn new(l: &BitLayout) -> Option<Cut> {
        Some(Cut {
            lsb: l.lsb_position()?,
            mask: mask(l.size),
            big_endian: l.order == ByteOrder::BigEndian,
            sext: if l.signed { 64 - u32::from(l.size) } else { 0 },
        })
    }

    /// The raw bits, zero-extended.
    #[inline]
    pub(crate) fn bits(&self, p: &Payload) -> u64 {
        let word = if self.big_endian { p.be } else { p.le };
        (word >> self.lsb) & self.mask
    }

    /// The raw integer, sign-extended when signed.
    #[inline]
    pub(crate) fn int(&self, p: &Payload) -> i128 {
        let bits = self.bits(p);
        if self.sext > 0 {
            i128::from(((bits << self.sext) as i64) >> self.sext)
        } else {
            i128::from(bits)
        }
    }
}

/// A linearly scaled integer signal: `physical = raw * factor + offset`, limited to
/// `[min, max]` when the DBC gives a range (`[0|0]` means none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linear {
    /// Bit layout.
    pub layout: BitLayout,
    /// Scale factor (non-zero).
    pub factor: f64,
    /// Offset.
    pub offset: f64,
    /// Smallest physical value.
    pub min: f64,
    /// Largest physical value.
    pub max: f64,
}

impl Linear {
    /// The physical value in the payload.
    #[inline]
    pub fn decode(&self, p: &Payload) -> f64 {
        self.layout.extract_int(p) as f64 * self.factor + self.offset
    }

    /// The physical values the encoder accepts without saturating: the DBC range, narrowed to
    /// what the raw bits can represent.
    pub fn bounds(&self) -> (f64, f64) {
        let (rmin, rmax) = self.layout.raw_range();
        let a = rmin as f64 * self.factor + self.offset;
        let b = rmax as f64 * self.factor + self.offset;
        let (mut lo, mut hi) = if a <= b { (a, b) } else { (b, a) };
        if self.min < self.max {
            lo = lo.max(self.min);
            hi = hi.min(self.max);
        }
        (lo, hi)
    }

    /// Encodes `value` into `buf`, rounding to the nearest step. Values outside
    /// [`Linear::bounds`] saturate to the nearer bound; NaN encodes the in-range value nearest
    /// zero. Returns whether the value had to be changed beyond rounding.
    #[inline]
    pub fn encode(&self, value: f64, buf: &mut [u8; 8]) -> bool {
        let (lo, hi) = self.bounds();
        // A decoded extreme can differ from the DBC's bound by round-off; that is not
        // saturation.
        let slack = self.factor.abs() * 1e-6;
        let (v, saturated) = if value.is_nan() {
            (0f64.clamp(lo, hi), true)
        } else if value < lo {
            (lo, value < lo - slack)
        } else if value > hi {
            (hi, value > hi + slack)
        } else {
            (value, false)
        };
        let (rmin, rmax) = self.layout.raw_range();
        let raw = ((v - self.offset) / self.factor).round();
        // The bounds are themselves raw steps, so this only guards against round-off.
        let raw = raw.clamp(rmin as f64, rmax as f64) as i128;
        self.layout.insert(buf, raw as u64);
        saturated
    }

    /// Encodes an integer raw value (for signals with factor 1 and offset 0), saturating to the
    /// DBC range and the bits. Returns whether it saturated.
    #[inline]
    pub fn encode_int(&self, value: i128, buf: &mut [u8; 8]) -> bool {
        let (mut lo, mut hi) = self.layout.raw_range();
        if self.min < self.max {
            lo = lo.max(self.min.ceil() as i128);
            hi = hi.min(self.max.floor() as i128);
        }
        let v = value.clamp(lo, hi);
        self.layout.insert(buf, v as u64);
        v != value
    }

    /// The raw integer in the payload (for signals with factor 1 and offset 0).
    #[inline]
    pub fn decode_int(&self, p: &Payload) -> i128 {
        self.layout.extract_int(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intel_layout() {
        let l = BitLayout::new(4, 12, ByteOrder::LittleEndian, false);
        let mut buf = [0u8; 8];
        l.insert(&mut buf, 0xABC);
        assert_eq!(buf[..2], [0xC0, 0xAB]);
        assert_eq!(l.extract(&Payload::from_bytes(buf)), 0xABC);
        assert_eq!(l.bytes_needed(), Some(2));
        assert_eq!(l.occupied(), 0xFFF0);
    }

    #[test]
    fn motorola_layout() {
        // Start bit 7 = MSB of byte 0, 16 bits: bytes 0 and 1 as a big-endian u16.
        let l = BitLayout::new(7, 16, ByteOrder::BigEndian, false);
        let mut buf = [0u8; 8];
        l.insert(&mut buf, 0x1234);
        assert_eq!(buf[..2], [0x12, 0x34]);
        assert_eq!(l.extract(&Payload::from_bytes(buf)), 0x1234);
        assert_eq!(l.bytes_needed(), Some(2));
        assert_eq!(l.occupied(), 0xFFFF);
        // Start bit 3, 8 bits: low nibble of byte 0 then high nibble of byte 1.
        let l = BitLayout::new(3, 8, ByteOrder::BigEndian, false);
        let p = Payload::from_bytes([0x0A, 0xB0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(l.extract(&p), 0xAB);
        assert_eq!(l.occupied(), 0xF00F);
        // Running off the end of the payload.
        assert!(
            BitLayout::new(60, 8, ByteOrder::BigEndian, false)
                .check(8)
                .is_err()
        );
        assert!(
            BitLayout::new(60, 8, ByteOrder::LittleEndian, false)
                .check(8)
                .is_err()
        );
        assert!(
            BitLayout::new(56, 8, ByteOrder::LittleEndian, false)
                .check(8)
                .is_ok()
        );
        assert!(
            BitLayout::new(56, 8, ByteOrder::LittleEndian, false)
                .check(7)
                .is_err()
        );
    }

    #[test]
    fn signed_and_64_bit() {
        let l = BitLayout::new(0, 4, ByteOrder::LittleEndian, true);
        assert_eq!(l.extract_int(&Payload::new(&[0x0F])), -1);
        assert_eq!(l.raw_range(), (-8, 7));
        let l = BitLayout::new(0, 64, ByteOrder::LittleEndian, false);
        assert_eq!(l.extract(&Payload::new(&[0xFF; 8])), u64::MAX);
        assert_eq!(l.raw_range(), (0, u64::MAX as i128));
    }

    #[test]
    fn saturation_is_reported_and_never_wraps() {
        let s = Linear {
            layout: BitLayout::new(0, 8, ByteOrder::LittleEndian, true),
            factor: 0.5,
            offset: 0.0,
            min: -10.0,
            max: 10.0,
        };
        let mut buf = [0u8; 8];
        assert!(!s.encode(3.3, &mut buf));
        assert_eq!(s.decode(&Payload::from_bytes(buf)), 3.5);
        assert!(s.encode(1e9, &mut buf));
        assert_eq!(s.decode(&Payload::from_bytes(buf)), 10.0);
        assert!(s.encode(f64::NEG_INFINITY, &mut buf));
        assert_eq!(s.decode(&Payload::from_bytes(buf)), -10.0);
        assert!(s.encode(f64::NAN, &mut buf));
        assert_eq!(s.decode(&Payload::from_bytes(buf)), 0.0);
        assert!(s.encode_int(300, &mut buf));
        assert_eq!(s.decode_int(&Payload::from_bytes(buf)), 10);
    }
}
