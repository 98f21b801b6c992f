//! MAVLink 2 message signing, sans-IO (time is an argument).
//!
//! A signed frame has bit 0 of its incompatibility flags set and ends with 13 bytes:
//!
//! ```text
//! link_id (1) | timestamp (6, little-endian, 10 us units since 2015-01-01 00:00 UTC) | signature (6)
//! ```
//!
//! `signature` is the first 6 bytes of SHA-256 over the 32-byte secret key, the frame from its
//! start byte through its checksum, the link id and the timestamp.
//!
//! [`Signer`] signs outgoing frames and keeps its timestamps strictly increasing. [`Verifier`]
//! checks incoming ones: the signature, then the timestamp against a replay window per stream
//! (sysid, compid, link id): a stream's timestamps must increase, and a stream seen for the first
//! time must not be more than a minute behind the newest timestamp the verifier knows. It counts
//! what it accepts and rejects, unsigned frames included, since a signed link should carry none.

use super::frame::{FrameRef, RawFrame, SIGNATURE_LEN, Version};
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use thiserror::Error;

/// The signing epoch, 2015-01-01T00:00:00Z, in UNIX microseconds.
pub const EPOCH_UNIX_MICROS: u64 = 1_420_070_400_000_000;
/// Largest timestamp (48 bits).
pub const MAX_TIMESTAMP: u64 = (1 << 48) - 1;
/// How far (in timestamp units, one minute) a new stream may lag the newest known timestamp.
pub const NEW_STREAM_WINDOW: u64 = 60 * 100_000;

/// A 32-byte secret key shared by the two ends of a link.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl std::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

/// A signing timestamp: 10 us units since 2015-01-01T00:00:00Z, 48 bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(u64);

impl Timestamp {
    /// From a raw 48-bit value (higher bits are dropped).
    pub const fn from_raw(raw: u64) -> Timestamp {
        Timestamp(raw & MAX_TIMESTAMP)
    }

    /// From UNIX time in microseconds (0 before 2015).
    pub const fn from_unix_micros(us: u64) -> Timestamp {
        Timestamp::from_raw(us.saturating_sub(EPOCH_UNIX_MICROS) / 10)
    }

    /// The raw value.
    pub const fn raw(self) -> u64 {
        self.0
    }

    /// UNIX time in microseconds.
    pub const fn to_unix_micros(self) -> u64 {
        self.0 * 10 + EPOCH_UNIX_MICROS
    }
}

/// The signature block of a signed frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SignatureBlock {
    /// Link the frame was signed for.
    pub link_id: u8,
    /// When it was signed.
    pub timestamp: Timestamp,
    /// First 6 bytes of the SHA-256.
    pub signature: [u8; 6],
}

impl SignatureBlock {
    /// Splits the 13 bytes.
    pub fn from_bytes(b: &[u8; SIGNATURE_LEN]) -> SignatureBlock {
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&b[1..7]);
        let mut signature = [0u8; 6];
        signature.copy_from_slice(&b[7..13]);
        SignatureBlock {
            link_id: b[0],
            timestamp: Timestamp(u64::from_le_bytes(ts)),
            signature,
        }
    }

    /// The signature block of a signed frame.
    pub fn of(frame: FrameRef<'_>) -> Option<SignatureBlock> {
        frame.signature().map(SignatureBlock::from_bytes)
    }
}

/// The 6-byte signature of `covered` (a frame from its start byte through its checksum).
///
/// The message hashed (key, frame, link id, timestamp) is at most 32 + 277 + 7 bytes, so it is
/// padded on the stack and fed to the SHA-256 compression function directly, without the
/// buffering of the streaming `Digest` interface.
pub fn compute_signature(
    key: &SigningKey,
    covered: &[u8],
    link_id: u8,
    timestamp: Timestamp,
) -> [u8; 6] {
    const INITIAL: [u32; 8] = [
        0x6a09_e667,
        0xbb67_ae85,
        0x3c6e_f372,
        0xa54f_f53a,
        0x510e_527f,
        0x9b05_688c,
        0x1f83_d9ab,
        0x5be0_cd19,
    ];
    let len = 32 + covered.len() + 7;
    if len > 6 * 64 - 9 {
        // Longer than any frame: take the general path.
        let ts = timestamp.0.to_le_bytes();
        let mut h = Sha256::new();
        h.update(key.0);
        h.update(covered);
        h.update([link_id]);
        h.update(&ts[..6]);
        let mut out = [0u8; 6];
        out.copy_from_slice(&h.finalize()[..6]);
        return out;
    }
    let mut buf = [0u8; 6 * 64];
    buf[..32].copy_from_slice(&key.0);
    buf[32..32 + covered.len()].copy_from_slice(covered);
    let at = 32 + covered.len();
    buf[at] = link_id;
    buf[at + 1..at + 7].copy_from_slice(&timestamp.0.to_le_bytes()[..6]);
    buf[len] = 0x80;
    let blocks = (len + 9).div_ceil(64);
    let end = blocks * 64;
    buf[end - 8..end].copy_from_slice(&((len as u64) * 8).to_be_bytes());
    type Block = sha2::digest::generic_array::GenericArray<u8, sha2::digest::consts::U64>;
    let n = end / 64;
    let mut blocks: [Block; 6] = core::array::from_fn(|_| Block::default());
    for (i, block) in blocks[..n].iter_mut().enumerate() {
        block.copy_from_slice(&buf[i * 64..(i + 1) * 64]);
    }
    let mut state = INITIAL;
    sha2::compress256(&mut state, &blocks[..n]);
    let mut out = [0u8; 6];
    out[..4].copy_from_slice(&state[0].to_be_bytes());
    out[4..].copy_from_slice(&state[1].to_be_bytes()[..2]);
    out
}

/// Why a frame could not be signed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum SignError {
    /// MAVLink 1 has no signatures.
    #[error("MAVLink 1 frames cannot be signed")]
    Version1,
    /// The frame is signed already (re-signing someone else's frame would vouch for it).
    #[error("frame is already signed")]
    AlreadySigned,
}

/// Signs outgoing frames for one link.
#[derive(Debug, Clone)]
pub struct Signer {
    key: SigningKey,
    link_id: u8,
    last: Option<Timestamp>,
}

impl Signer {
    /// A signer for `link_id` with `key`.
    pub fn new(key: SigningKey, link_id: u8) -> Signer {
        Signer {
            key,
            link_id,
            last: None,
        }
    }

    /// The link id it signs for.
    pub fn link_id(&self) -> u8 {
        self.link_id
    }

    /// A signed copy of an unsigned MAVLink 2 frame (of any message id: the checksum is adjusted
    /// for the signed flag without CRC_EXTRA), stamped `now` or, if that is not after the last
    /// timestamp used, one unit after it.
    pub fn sign(&mut self, frame: FrameRef<'_>, now: Timestamp) -> Result<RawFrame, SignError> {
        if frame.version() == Version::V1 {
            return Err(SignError::Version1);
        }
        if frame.is_signed() {
            return Err(SignError::AlreadySigned);
        }
        let ts = match self.last {
            Some(last) if now <= last => Timestamp::from_raw(last.0 + 1),
            _ => now,
        };
        self.last = Some(ts);
        let mut out = frame.to_owned();
        let (key, link_id) = (&self.key, self.link_id);
        let signed = out.append_signature(|covered| {
            let mut block = [0u8; SIGNATURE_LEN];
            block[0] = link_id;
            block[1..7].copy_from_slice(&ts.0.to_le_bytes()[..6]);
            block[7..].copy_from_slice(&compute_signature(key, covered, link_id, ts));
            block
        });
        debug_assert!(signed);
        Ok(out)
    }
}

/// What the verifier made of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Signed with the key, timestamp in the window: accept.
    Accepted,
    /// No signature (MAVLink 1, or MAVLink 2 without the flag).
    Unsigned,
    /// The signature does not match (wrong key, or the frame was altered).
    BadSignature,
    /// Good signature, but the timestamp is not after the stream's last one, or a new stream's
    /// is more than a minute old.
    Replayed,
}

/// Counts of a [`Verifier`], one per [`Verdict`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct VerifyCounts {
    /// Frames accepted.
    pub accepted: u64,
    /// Unsigned frames seen.
    pub unsigned: u64,
    /// Frames whose signature did not match.
    pub bad_signature: u64,
    /// Frames with a good signature but an old timestamp.
    pub replayed: u64,
}

/// Hashes a stream key (three bytes) with one multiplication: SipHash's protection against
/// chosen keys buys nothing for a key space of 2^24, and it costs as much as the rest of a
/// lookup.
#[derive(Default)]
struct StreamHasher(u64);

impl Hasher for StreamHasher {
    fn finish(&self) -> u64 {
        self.0.wrapping_mul(0x9E37_79B9_7F4A_7C15)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 << 8) | u64::from(b);
        }
    }
}

type Streams = HashMap<(u8, u8, u8), Timestamp, BuildHasherDefault<StreamHasher>>;

/// Checks incoming frames on a signed link.
#[derive(Debug, Clone)]
pub struct Verifier {
    key: SigningKey,
    streams: Streams,
    newest: Timestamp,
    counts: VerifyCounts,
}

impl Verifier {
    /// A verifier with `key` and no stream seen yet.
    pub fn new(key: SigningKey) -> Verifier {
        Verifier {
            key,
            streams: Streams::default(),
            newest: Timestamp(0),
            counts: VerifyCounts::default(),
        }
    }

    /// Tells the verifier the time (from a clock it does not have): new streams more than a
    /// minute older than this are rejected as replays.
    pub fn observe_time(&mut self, now: Timestamp) {
        self.newest = self.newest.max(now);
    }

    /// Counts so far.
    pub fn counts(&self) -> VerifyCounts {
        self.counts
    }

    /// Checks one frame and counts the verdict. Only an accepted frame moves its stream's window.
    pub fn verify(&mut self, frame: FrameRef<'_>) -> Verdict {
        let verdict = self.judge(frame);
        let c = &mut self.counts;
        match verdict {
            Verdict::Accepted => c.accepted += 1,
            Verdict::Unsigned => c.unsigned += 1,
            Verdict::BadSignature => c.bad_signature += 1,
            Verdict::Replayed => c.replayed += 1,
        }
        verdict
    }

    fn judge(&mut self, frame: FrameRef<'_>) -> Verdict {
        let Some(block) = SignatureBlock::of(frame) else {
            return Verdict::Unsigned;
        };
        let expected = compute_signature(
            &self.key,
            frame.unsigned_part(),
            block.link_id,
            block.timestamp,
        );
        // Compare without an early exit.
        let diff = expected
            .iter()
            .zip(block.signature)
            .fold(0u8, |acc, (a, b)| acc | (a ^ b));
        if diff != 0 {
            return Verdict::BadSignature;
        }
        let h = frame.header();
        let key = (h.sysid, h.compid, block.link_id);
        let fresh = match self.streams.get(&key) {
            Some(&last) => block.timestamp > last,
            None => block.timestamp.0 + NEW_STREAM_WINDOW >= self.newest.0,
        };
        if !fresh {
            return Verdict::Replayed;
        }
        self.streams.insert(key, block.timestamp);
        self.newest = self.newest.max(block.timestamp);
        Verdict::Accepted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direct_compression_equals_digest() {
        let key = SigningKey(core::array::from_fn(|i| i as u8));
        for len in 0..=267 {
            let covered: Vec<u8> = (0..len).map(|i| (i * 7) as u8).collect();
            let ts = Timestamp::from_raw(0x1234_5678_9ABC);
            let mut h = Sha256::new();
            h.update(key.0);
            h.update(&covered);
            h.update([9]);
            h.update(&ts.raw().to_le_bytes()[..6]);
            let expected: [u8; 6] = h.finalize()[..6].try_into().unwrap();
            assert_eq!(
                compute_signature(&key, &covered, 9, ts),
                expected,
                "len {len}"
            );
        }
    }
}
