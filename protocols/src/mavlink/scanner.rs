//! The stream scanner: finds MAVLink 1 and 2 frames in a byte stream (a serial port, a TCP
//! connection), sans-IO.
//!
//! Push bytes with [`Scanner::push`], take frames with [`Scanner::next_frame`] until it returns
//! `None` ("incomplete": push more), and call [`Scanner::finish`] at the end of the input.
//!
//! * Known message ids (salvage and `ardupilotmega` dialects) must have the right checksum (with
//!   CRC_EXTRA) and a payload length the message can have.
//! * Frames of unknown ids cannot be checked (their CRC_EXTRA is unknown) but are kept: a gateway
//!   forwards what it cannot decode. So that a false start byte in garbage does not swallow the
//!   frames after it, an unknown frame is accepted only when the next byte is a start byte too
//!   (or the input ended there): the scanner waits for that byte.
//! * After a rejected candidate the scanner moves one byte on and looks for the next start byte,
//!   so it resynchronises on the first good frame after garbage.
//!
//! The output depends only on the bytes, not on how they were split into pushes.

use super::frame::{self, Check, FrameRef, Peek, STX_V1, STX_V2};

/// What the scanner accepted and dropped, by kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScanCounts {
    /// Frames of known ids returned (checksum and length right).
    pub known: u64,
    /// Frames of unknown ids returned unchecked.
    pub unknown_kept: u64,
    /// Candidates of known ids dropped for a wrong checksum.
    pub bad_crc: u64,
    /// Frames of known ids with a right checksum but a payload length the message cannot have,
    /// dropped whole.
    pub bad_length: u64,
    /// Bytes skipped outside any frame: noise, false start bytes, the start byte of each
    /// rejected candidate, a truncated frame at the end of the input.
    pub garbage_bytes: u64,
}

impl ScanCounts {
    /// Frames returned.
    pub fn frames(&self) -> u64 {
        self.known + self.unknown_kept
    }

    /// Whether anything at all was dropped.
    pub fn dropped_any(&self) -> bool {
        self.bad_crc + self.bad_length + self.garbage_bytes > 0
    }
}

/// A streaming MAVLink frame scanner. See the [module docs](self).
#[derive(Debug, Default, Clone)]
pub struct Scanner {
    buf: Vec<u8>,
    pos: usize,
    ended: bool,
    counts: ScanCounts,
}

fn is_stx(b: u8) -> bool {
    b == STX_V1 || b == STX_V2
}

impl Scanner {
    /// A scanner with an empty buffer.
    pub fn new() -> Scanner {
        Scanner::default()
    }

    /// Appends input. Bytes already scanned are dropped from the buffer first, so frames returned
    /// earlier must not be held across this call (the borrow checker sees to it).
    pub fn push(&mut self, bytes: &[u8]) {
        if self.pos > 0 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// Marks the end of the input: an unknown-id frame that ends exactly there is kept, and
    /// what cannot become a frame any more is skipped as garbage by the next calls of
    /// [`Scanner::next_frame`].
    pub fn finish(&mut self) {
        self.ended = true;
    }

    /// Counts so far.
    pub fn counts(&self) -> ScanCounts {
        self.counts
    }

    /// Bytes buffered and not yet consumed.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// The next frame, or `None` when more input is needed.
    pub fn next_frame(&mut self) -> Option<FrameRef<'_>> {
        loop {
            let rest = &self.buf[self.pos..];
            let Some(skip) = rest.iter().position(|&b| is_stx(b)) else {
                self.counts.garbage_bytes += rest.len() as u64;
                self.pos = self.buf.len();
                return None;
            };
            self.counts.garbage_bytes += skip as u64;
            self.pos += skip;
            let rest = &self.buf[self.pos..];
            let n = match frame::peek(rest) {
                Peek::Invalid => {
                    self.skip_start_byte();
                    continue;
                }
                Peek::Frame(n) if n <= rest.len() => n,
                Peek::Incomplete | Peek::Frame(_) => {
                    if self.ended {
                        self.skip_start_byte();
                        continue;
                    }
                    return None;
                }
            };
            match frame::check(&rest[..n]) {
                Check::Known => {
                    self.counts.known += 1;
                    return Some(self.take(n));
                }
                Check::Unknown => match rest.get(n) {
                    Some(&b) if is_stx(b) => {
                        self.counts.unknown_kept += 1;
                        return Some(self.take(n));
                    }
                    None if self.ended => {
                        self.counts.unknown_kept += 1;
                        return Some(self.take(n));
                    }
                    None => return None,
                    Some(_) => self.skip_start_byte(),
                },
                Check::BadCrc { .. } => {
                    self.counts.bad_crc += 1;
                    self.skip_start_byte();
                }
                Check::BadLength => {
                    self.counts.bad_length += 1;
                    self.pos += n;
                }
            }
        }
    }

    fn skip_start_byte(&mut self) {
        self.counts.garbage_bytes += 1;
        self.pos += 1;
    }

    fn take(&mut self, n: usize) -> FrameRef<'_> {
        let start = self.pos;
        self.pos += n;
        FrameRef::new_unchecked(&self.buf[start..start + n])
    }
}

/// Scans a whole input at once (pushed, finished and drained): the frames and the counts.
pub fn scan_all(bytes: &[u8]) -> (Vec<frame::RawFrame>, ScanCounts) {
    let mut scanner = Scanner::new();
    scanner.push(bytes);
    scanner.finish();
    let mut frames = Vec::new();
    while let Some(f) = scanner.next_frame() {
        frames.push(f.to_owned());
    }
    (frames, scanner.counts())
}
