//! Helpers shared by the ASCII codecs: hex digits and a line buffer for streaming decoders.

pub(crate) const HEX_UPPER: &[u8; 16] = b"0123456789ABCDEF";

/// Value of each byte as a hex digit (either case), 0xFF where the byte is not one.
const HEX_VALUE: [u8; 256] = {
    let mut t = [0xFFu8; 256];
    let mut i = 0;
    while i < 10 {
        t[b'0' as usize + i] = i as u8;
        i += 1;
    }
    let mut i = 0;
    while i < 6 {
        t[b'a' as usize + i] = 10 + i as u8;
        t[b'A' as usize + i] = 10 + i as u8;
        i += 1;
    }
    t
};

/// The value of one hex digit, either case.
#[inline]
pub(crate) fn hex_digit(b: u8) -> Option<u8> {
    let v = HEX_VALUE[usize::from(b)];
    (v != 0xFF).then_some(v)
}

/// Parses 1..=8 hex digits into a `u32`; `None` on an empty, longer or non-hex input.
#[inline]
pub(crate) fn hex_u32(s: &[u8]) -> Option<u32> {
    if s.is_empty() || s.len() > 8 {
        return None;
    }
    let mut v = 0u32;
    for &b in s {
        v = (v << 4) | u32::from(hex_digit(b)?);
    }
    Some(v)
}

/// Decodes contiguous hex pairs into `out`; returns the byte count, `None` if `s` has an odd
/// length, a non-hex byte, or more bytes than `out` holds.
#[inline]
pub(crate) fn hex_bytes(s: &[u8], out: &mut [u8]) -> Option<usize> {
    if !s.len().is_multiple_of(2) || s.len() / 2 > out.len() {
        return None;
    }
    for (o, pair) in out.iter_mut().zip(s.chunks_exact(2)) {
        *o = (hex_digit(pair[0])? << 4) | hex_digit(pair[1])?;
    }
    Some(s.len() / 2)
}

/// Where encoders write: a growable `Vec<u8>` or a fixed `&mut [u8]` ([`SliceOut`]).
pub(crate) trait Out {
    fn push(&mut self, b: u8);
    fn extend_from_slice(&mut self, s: &[u8]);
}

impl Out for Vec<u8> {
    #[inline]
    fn push(&mut self, b: u8) {
        Vec::push(self, b);
    }
    #[inline]
    fn extend_from_slice(&mut self, s: &[u8]) {
        Vec::extend_from_slice(self, s);
    }
}

/// Writes into a caller's slice; remembers whether anything did not fit.
pub(crate) struct SliceOut<'a> {
    pub(crate) buf: &'a mut [u8],
    pub(crate) len: usize,
    pub(crate) overflow: bool,
}

impl<'a> SliceOut<'a> {
    pub(crate) fn new(buf: &'a mut [u8]) -> Self {
        SliceOut {
            buf,
            len: 0,
            overflow: false,
        }
    }

    /// The written length, or `None` if the slice was too small.
    pub(crate) fn finish(self) -> Option<usize> {
        (!self.overflow).then_some(self.len)
    }
}

impl Out for SliceOut<'_> {
    #[inline]
    fn push(&mut self, b: u8) {
        match self.buf.get_mut(self.len) {
            Some(slot) => {
                *slot = b;
                self.len += 1;
            }
            None => self.overflow = true,
        }
    }
    #[inline]
    fn extend_from_slice(&mut self, s: &[u8]) {
        for &b in s {
            self.push(b);
        }
    }
}

/// Appends `byte` as two upper-case hex digits.
#[inline]
pub(crate) fn push_hex_byte(out: &mut impl Out, byte: u8) {
    out.push(HEX_UPPER[usize::from(byte >> 4)]);
    out.push(HEX_UPPER[usize::from(byte & 0xF)]);
}

/// Appends the low `digits` nibbles of `v` as upper-case hex, most significant first.
#[inline]
pub(crate) fn push_hex_u32(out: &mut impl Out, v: u32, digits: u32) {
    for i in (0..digits).rev() {
        out.push(HEX_UPPER[((v >> (4 * i)) & 0xF) as usize]);
    }
}

/// Parses a run of ASCII decimal digits into a `u64`; `None` if empty, not digits or too large.
#[inline]
pub(crate) fn dec_u64(s: &[u8]) -> Option<u64> {
    if s.is_empty() {
        return None;
    }
    let mut v = 0u64;
    for &b in s {
        if !b.is_ascii_digit() {
            return None;
        }
        v = v.checked_mul(10)?.checked_add(u64::from(b - b'0'))?;
    }
    Some(v)
}

/// What [`LineBuf::next_line`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LineEvent {
    /// A complete line `buf[start..end]`, ended by the byte `term` (not included).
    Line { start: usize, end: usize, term: u8 },
    /// A line longer than the limit was dropped (reported once per such line).
    Overlong,
}

/// Accumulates bytes and hands out terminated lines; lines longer than `max` are dropped up to
/// their terminator, so a stream without terminators keeps at most `max` bytes buffered.
#[derive(Debug, Clone)]
pub(crate) struct LineBuf {
    buf: Vec<u8>,
    start: usize,
    discarding: bool,
    max: usize,
}

impl LineBuf {
    pub(crate) fn new(max: usize) -> Self {
        LineBuf {
            buf: Vec::new(),
            start: 0,
            discarding: false,
            max,
        }
    }

    /// Appends input bytes, first dropping consumed bytes from the front.
    pub(crate) fn push(&mut self, bytes: &[u8]) {
        if self.start > 0 {
            self.buf.drain(..self.start);
            self.start = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes received but not yet handed out as a line.
    pub(crate) fn pending(&self) -> usize {
        self.buf.len() - self.start
    }

    pub(crate) fn get(&self, start: usize, end: usize) -> &[u8] {
        &self.buf[start..end]
    }

    /// The next complete line, `None` when more input is needed (never an error).
    pub(crate) fn next_line(&mut self, is_term: impl Fn(u8) -> bool) -> Option<LineEvent> {
        loop {
            let rest = &self.buf[self.start..];
            match rest.iter().position(|&b| is_term(b)) {
                Some(i) => {
                    let (start, end) = (self.start, self.start + i);
                    let term = self.buf[end];
                    self.start = end + 1;
                    if self.discarding {
                        self.discarding = false;
                        continue;
                    }
                    if end - start > self.max {
                        return Some(LineEvent::Overlong);
                    }
                    return Some(LineEvent::Line { start, end, term });
                }
                None => {
                    if rest.len() > self.max {
                        self.buf.clear();
                        self.start = 0;
                        if !self.discarding {
                            self.discarding = true;
                            return Some(LineEvent::Overlong);
                        }
                    }
                    return None;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_helpers() {
        assert_eq!(hex_u32(b"1fFf"), Some(0x1FFF));
        assert_eq!(hex_u32(b""), None);
        assert_eq!(hex_u32(b"123456789"), None);
        assert_eq!(hex_u32(b"12g"), None);
        let mut out = [0u8; 2];
        assert_eq!(hex_bytes(b"a0B1", &mut out), Some(2));
        assert_eq!(out, [0xA0, 0xB1]);
        assert_eq!(hex_bytes(b"a0B", &mut out), None);
        assert_eq!(hex_bytes(b"a0B1c2", &mut out), None);
        let mut v = Vec::new();
        push_hex_byte(&mut v, 0x0F);
        push_hex_u32(&mut v, 0x1AB, 3);
        assert_eq!(v, b"0F1AB");
        assert_eq!(dec_u64(b"0012"), Some(12));
        assert_eq!(dec_u64(b"1a"), None);
        assert_eq!(dec_u64(b"18446744073709551615"), Some(u64::MAX));
        assert_eq!(dec_u64(b"18446744073709551616"), None);
        assert_eq!(dec_u64(b"000000000000000000000001"), Some(1));
        let mut small = [0u8; 3];
        let mut so = SliceOut::new(&mut small);
        push_hex_byte(&mut so, 0xAB);
        assert_eq!(so.finish(), Some(2));
        let mut so = SliceOut::new(&mut small);
        push_hex_u32(&mut so, 0xABCD, 4);
        assert_eq!(so.finish(), None);
    }

    #[test]
    fn line_buffer_drops_overlong_lines_once() {
        let mut lb = LineBuf::new(4);
        lb.push(b"ab\rtoolong");
        assert_eq!(
            lb.next_line(|b| b == b'\r'),
            Some(LineEvent::Line {
                start: 0,
                end: 2,
                term: b'\r'
            })
        );
        assert_eq!(lb.next_line(|b| b == b'\r'), Some(LineEvent::Overlong));
        assert_eq!(lb.next_line(|b| b == b'\r'), None);
        lb.push(b"still\rok\r");
        match lb.next_line(|b| b == b'\r') {
            Some(LineEvent::Line { start, end, .. }) => assert_eq!(lb.get(start, end), b"ok"),
            other => panic!("unexpected {other:?}"),
        }
        assert_eq!(lb.pending(), 0);
    }
}
