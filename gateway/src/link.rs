//! One MAVLink link as a sans-IO state machine: bytes in (with their receive time), frames out
//! with what the gateway knows of them — sequence losses per source, the source's clock, the
//! decoded message. The input and forward drivers feed it live (each frame then passes the
//! link's gate and goes to the outputs, from inputs only, and to the hub, whose router forwards
//! it to the other links by sysid/compid); the field-log readers read through it too.

use crate::mavjson::{self, Catalogue, Message};
use protocols::mavlink::{FrameRef, ScanCounts, Scanner};
use std::collections::HashMap;

/// Losses counted on one link, per source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, schemars::JsonSchema)]
pub struct SourceCounts {
    /// Frames received.
    pub frames: u64,
    /// Frames missing by their sequence numbers.
    pub seq_lost: u64,
}

/// Maps a source's `time_boot_ms` to UTC from its `SYSTEM_TIME` messages.
#[derive(Debug, Clone, Copy, Default)]
struct SourceClock {
    /// `time_unix_usec * 1000 - time_boot_ms * 1e6`, ns, once a SYSTEM_TIME with a set clock
    /// arrived.
    offset_ns: Option<i128>,
}

#[derive(Debug, Default)]
struct Source {
    last_seq: Option<u8>,
    counts: SourceCounts,
    clock: SourceClock,
}

/// A frame as the link delivers it.
#[derive(Debug)]
pub struct LinkFrame<'a> {
    /// The frame as received (checked).
    pub frame: FrameRef<'a>,
    /// Receive time, ns since the Unix epoch.
    pub rx_ns: u64,
    /// The source's own time for this message, ns since the Unix epoch, when it has one
    /// (`time_boot_ms` mapped through `SYSTEM_TIME`, or `SYSTEM_TIME` itself).
    pub source_ns: Option<u64>,
    /// The message, when a dialect knows it and the payload is valid.
    pub message: Option<Message>,
    /// Why it did not decode (unknown id, invalid payload).
    pub decode_error: Option<String>,
}

impl LinkFrame<'_> {
    /// The time the sample is stamped with: the source's clock, else the receive time.
    pub fn time_ns(&self) -> u64 {
        self.source_ns.unwrap_or(self.rx_ns)
    }
}

/// The link's state.
pub struct MavlinkLink {
    scanner: Scanner,
    /// Counts of the scanners replaced by [`MavlinkLink::reset_stream`].
    carried: ScanCounts,
    sources: HashMap<(u8, u8), Source>,
    decode: bool,
    undecoded: u64,
}

const SYSTEM_TIME: u32 = 2;

fn le_u32(p: &[u8], at: usize) -> u32 {
    let mut b = [0u8; 4];
    for (i, x) in b.iter_mut().enumerate() {
        *x = p.get(at + i).copied().unwrap_or(0);
    }
    u32::from_le_bytes(b)
}

fn le_u64(p: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    for (i, x) in b.iter_mut().enumerate() {
        *x = p.get(at + i).copied().unwrap_or(0);
    }
    u64::from_le_bytes(b)
}

impl Default for MavlinkLink {
    fn default() -> Self {
        Self::new(true)
    }
}

impl MavlinkLink {
    /// A link; `decode` false keeps frames raw (no message decoding).
    pub fn new(decode: bool) -> MavlinkLink {
        MavlinkLink {
            scanner: Scanner::new(),
            carried: ScanCounts::default(),
            sources: HashMap::new(),
            decode,
            undecoded: 0,
        }
    }

    /// Feeds received bytes; `each` gets every complete frame, in order.
    pub fn push(
        &mut self,
        bytes: &[u8],
        rx_ns: u64,
        catalogue: &Catalogue,
        each: impl FnMut(LinkFrame<'_>),
    ) {
        self.scanner.push(bytes);
        self.drain(rx_ns, catalogue, each);
    }

    /// Feeds one datagram, which holds whole frames: every frame in it is delivered (a frame of
    /// an unknown id at its end too, which a stream would hold until the next start byte), and
    /// a partial rest is counted as garbage.
    pub fn push_datagram(
        &mut self,
        bytes: &[u8],
        rx_ns: u64,
        catalogue: &Catalogue,
        mut each: impl FnMut(LinkFrame<'_>),
    ) {
        self.scanner.push(bytes);
        self.scanner.finish();
        self.drain(rx_ns, catalogue, &mut each);
        self.reset_stream();
    }

    fn drain(&mut self, rx_ns: u64, catalogue: &Catalogue, mut each: impl FnMut(LinkFrame<'_>)) {
        while let Some(frame) = self.scanner.next_frame() {
            let h = frame.header();
            let src = self.sources.entry((h.sysid, h.compid)).or_default();
            if let Some(last) = src.last_seq {
                src.counts.seq_lost += u64::from(h.seq.wrapping_sub(last).wrapping_sub(1));
            }
            src.last_seq = Some(h.seq);
            src.counts.frames += 1;
            let payload = frame.payload();
            let id = frame.msgid();
            let source_ns = if id == SYSTEM_TIME {
                let unix_us = le_u64(payload, 0);
                let boot_ms = le_u32(payload, 8);
                if unix_us > 0 {
                    src.clock.offset_ns =
                        Some(i128::from(unix_us) * 1000 - i128::from(boot_ms) * 1_000_000);
                    Some(unix_us.saturating_mul(1000))
                } else {
                    None
                }
            } else {
                match (
                    src.clock.offset_ns,
                    catalogue.get(id).and_then(|m| m.time_boot_ms_at),
                ) {
                    (Some(off), Some(at)) => {
                        let t = off + i128::from(le_u32(payload, at)) * 1_000_000;
                        u64::try_from(t).ok()
                    }
                    _ => None,
                }
            };
            let (message, decode_error) = if self.decode {
                match mavjson::decode(frame) {
                    Ok(m) => (Some(m), None),
                    Err(e) => {
                        self.undecoded += 1;
                        (None, Some(e.to_string()))
                    }
                }
            } else {
                (None, None)
            };
            each(LinkFrame {
                frame,
                rx_ns,
                source_ns,
                message,
                decode_error,
            });
        }
    }

    /// Scanner counts (frames, CRC failures, garbage bytes, ...).
    pub fn scan_counts(&self) -> ScanCounts {
        self.scan_counts_of(self.scanner.counts())
    }

    /// Frames that did not decode (kept raw).
    pub fn undecoded(&self) -> u64 {
        self.undecoded
    }

    /// Counts per source `(sysid, compid)`.
    pub fn sources(&self) -> impl Iterator<Item = ((u8, u8), SourceCounts)> + '_ {
        self.sources.iter().map(|(k, s)| (*k, s.counts))
    }

    /// Forgets partial input (after the port was reopened, after a datagram): what is
    /// buffered is counted as garbage and a fresh scanner takes over (a finished scanner stays
    /// finished, so it is replaced rather than reused).
    pub fn reset_stream(&mut self) {
        let mut old = std::mem::take(&mut self.scanner);
        old.finish();
        while old.next_frame().is_some() {
            // A frame complete only at the end of a stream (unknown id): rare, counted as kept
            // by the scanner; it is not delivered after a reset.
        }
        self.carried = self.scan_counts_of(old.counts());
    }

    fn scan_counts_of(&self, b: ScanCounts) -> ScanCounts {
        let a = self.carried;
        ScanCounts {
            known: a.known + b.known,
            unknown_kept: a.unknown_kept + b.unknown_kept,
            bad_crc: a.bad_crc + b.bad_crc,
            bad_length: a.bad_length + b.bad_length,
            garbage_bytes: a.garbage_bytes + b.garbage_bytes,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::mavlink::dialect::{self, common};
    use protocols::mavlink::{Header, Version};

    fn frame(seq: u8, m: &common::MavMessage) -> Vec<u8> {
        dialect::encode(
            Version::V2,
            Header {
                seq,
                sysid: 1,
                compid: 1,
            },
            m,
        )
        .unwrap()
        .as_bytes()
        .to_vec()
    }

    #[test]
    fn counts_sequence_gaps_and_maps_boot_time_through_system_time() {
        let cat = Catalogue::load().unwrap();
        let mut link = MavlinkLink::new(true);
        let st = common::MavMessage::SYSTEM_TIME(common::SYSTEM_TIME_DATA {
            time_unix_usec: 1_700_000_000_000_000,
            time_boot_ms: 10_000,
        });
        let att = common::MavMessage::ATTITUDE(common::ATTITUDE_DATA {
            time_boot_ms: 12_500,
            ..Default::default()
        });
        let mut bytes = frame(0, &st);
        bytes.extend(frame(1, &att));
        bytes.extend([0xde, 0xad]); // garbage, skipped
        bytes.extend(frame(5, &att)); // 3 frames lost
        let mut got = Vec::new();
        link.push(&bytes, 42, &cat, |f| {
            got.push((
                f.frame.msgid(),
                f.source_ns,
                f.message.as_ref().map(|m| m.name()),
            ))
        });
        assert_eq!(
            got,
            vec![
                (2, Some(1_700_000_000_000_000_000), Some("SYSTEM_TIME")),
                (30, Some(1_700_000_002_500_000_000), Some("ATTITUDE")),
                (30, Some(1_700_000_002_500_000_000), Some("ATTITUDE")),
            ]
        );
        let s: Vec<_> = link.sources().collect();
        assert_eq!(
            s,
            vec![(
                (1, 1),
                SourceCounts {
                    frames: 3,
                    seq_lost: 3
                }
            )]
        );
        assert_eq!(link.scan_counts().garbage_bytes, 2);
    }

    #[test]
    fn a_datagram_delivers_a_frame_of_an_unknown_id_at_its_end() {
        let cat = Catalogue::load().unwrap();
        let unknown = protocols::mavlink::RawFrame::build(
            Version::V2,
            Header {
                seq: 0,
                sysid: 1,
                compid: 1,
            },
            42_424,
            &[1, 2, 3],
            0,
        )
        .unwrap();
        let mut link = MavlinkLink::new(true);
        let mut got = Vec::new();
        let mut bytes = frame(0, &common::MavMessage::HEARTBEAT(Default::default()));
        bytes.extend_from_slice(unknown.as_bytes());
        link.push_datagram(&bytes, 0, &cat, |f| got.push(f.frame.as_bytes().to_vec()));
        assert_eq!(got.len(), 2);
        assert_eq!(got[1], unknown.as_bytes());
        // A stream holds it until the next start byte.
        let mut held = 0;
        link.push(&bytes, 0, &cat, |_| held += 1);
        assert_eq!(held, 1);
    }

    #[test]
    fn frames_split_across_reads_are_all_kept() {
        let cat = Catalogue::load().unwrap();
        let mut bytes = Vec::new();
        for i in 0..2000u32 {
            let att = common::MavMessage::ATTITUDE(common::ATTITUDE_DATA {
                time_boot_ms: i,
                roll: 0.1,
                ..Default::default()
            });
            bytes.extend(frame(i as u8, &att));
        }
        for chunk in [1usize, 7, 4095, 4096, 16384] {
            let mut link = MavlinkLink::new(true);
            // As after opening a port: the fresh stream must still take frames split across
            // reads (a finished scanner would skip them).
            link.reset_stream();
            let mut n = 0;
            for c in bytes.chunks(chunk) {
                link.push(c, 0, &cat, |_| n += 1);
            }
            assert_eq!(n, 2000, "chunks of {chunk}: {:?}", link.scan_counts());
        }
    }
}
