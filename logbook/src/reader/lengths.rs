//! The length prefixes inside a record's body, checked against the body before the `mcap` crate
//! parses it.
//!
//! A record is an opcode (u8), a length (u64) and that many bytes of body; inside the body a
//! string is a u32 length and its bytes, a map a u32 length in bytes and its entries, and byte
//! arrays a u32 or u64 length and their bytes (MCAP spec, "Serialization"). `mcap` 0.26 parses
//! strings through `binrw`, which reserves the claimed length before it reads: a 12-byte Channel
//! record claiming a 4 GiB topic makes it ask the allocator for 4 GiB. [`check`] walks the fields
//! of every record kind the crate parses and refuses a body whose lengths do not fit inside it
//! (a map's entries inside the map), so what reaches `mcap` can claim no more than it holds.
//! Fields after the last one the spec names (a later version's additions) are not looked at.

use mcap::records::op;

/// Checks the length prefixes of a record body of kind `opcode`. `Err` says which field of
/// which record claims more than is left.
pub(crate) fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields {
        record: record_name(opcode),
        rest: body,
    };
    match opcode {
        op::HEADER => {
            f.string("profile")?;
            f.string("library")?;
        }
        op::SCHEMA => {
            f.skip(2, "id")?;
            f.string("name")?;
            f.string("encoding")?;
            f.bytes32("data")?;
        }
        op::CHANNEL => {
            f.skip(2 + 2, "id and schema id")?;
            f.string("topic")?;
            f.string("message encoding")?;
            f.string_map("metadata")?;
        }
        op::CHUNK => {
            f.skip(8 + 8 + 8 + 4, "times, size and CRC")?;
            f.string("compression")?;
            f.bytes64("records")?;
        }
        op::MESSAGE_INDEX => {
            f.skip(2, "channel id")?;
            f.array("records")?;
        }
        op::CHUNK_INDEX => {
            f.skip(8 + 8 + 8 + 8, "times, offset and length")?;
            f.array("message index offsets")?;
            f.skip(8, "message index length")?;
            f.string("compression")?;
        }
        op::ATTACHMENT => {
            f.skip(8 + 8, "times")?;
            f.string("name")?;
            f.string("media type")?;
            f.bytes64("data")?;
            f.skip(4, "CRC")?;
        }
        op::ATTACHMENT_INDEX => {
            f.skip(8 * 5, "offset, length, times and size")?;
            f.string("name")?;
            f.string("media type")?;
        }
        op::STATISTICS => {
            f.skip(8 + 2 + 4 * 4 + 8 + 8, "counts and times")?;
            f.array("channel message counts")?;
        }
        op::METADATA => {
            f.string("name")?;
            f.string_map("metadata")?;
        }
        op::METADATA_INDEX => {
            f.skip(8 + 8, "offset and length")?;
            f.string("name")?;
        }
        // Fixed-size records (Footer, Message header, Summary Offset, Data End) and unknown ones:
        // nothing is allocated from a length the body claims.
        _ => {}
    }
    Ok(())
}

fn record_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        _ => "record",
    }
}

/// The fields of a record body not yet walked.
struct Fields<'a> {
    record: &'static str,
    rest: &'a [u8],
}

impl<'a> Fields<'a> {
    fn short(&self, what: &str, claimed: u64) -> String {
        format!(
            "{} record: its {what} claims {claimed} bytes, {} are left in the record",
            self.record,
            self.rest.len()
        )
    }

    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        match usize::try_from(n).ok().filter(|n| *n <= self.rest.len()) {
            Some(n) => {
                let (head, tail) = self.rest.split_at(n);
                self.rest = tail;
                Ok(head)
            }
            None => Err(self.short(what, n)),
        }
    }

    fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
        self.take(n, what).map(|_| ())
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().expect("four bytes")))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().expect("eight bytes")))
    }

    fn string(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(&format!("{what} length"))?;
        self.skip(n.into(), what)
    }

    fn bytes32(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(&format!("{what} length"))?;
        self.skip(n.into(), what)
    }

    fn bytes64(&mut self, what: &str) -> Result<(), String> {
        let n = self.u64(&format!("{what} length"))?;
        self.skip(n, what)
    }

    /// A map or array of fixed-size entries: its byte length must fit (a partial last entry is
    /// `mcap`'s to refuse; nothing is allocated from it).
    fn array(&mut self, what: &str) -> Result<(), String> {
        self.bytes32(what)
    }

    /// A map of strings to strings: its byte length must fit in the record, and every key and
    /// value in the map.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(&format!("{what} length"))?;
        let mut map = Fields {
            record: self.record,
            rest: self.take(n.into(), what)?,
        };
        while !map.rest.is_empty() {
            map.string(&format!("{what} key"))?;
            map.string(&format!("{what} value"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    fn channel(topic_len: u32, topic: &[u8]) -> Vec<u8> {
        let mut b = vec![1, 0, 0, 0];
        b.extend_from_slice(&topic_len.to_le_bytes());
        b.extend_from_slice(topic);
        b.extend(string("json"));
        b.extend(0u32.to_le_bytes());
        b
    }

    #[test]
    fn a_sound_channel_passes_and_mcap_parses_it() {
        let body = channel(4, b"/gps");
        assert_eq!(check(op::CHANNEL, &body), Ok(()));
        let mcap::records::Record::Channel(c) = mcap::parse_record(op::CHANNEL, &body).unwrap()
        else {
            panic!("not a channel");
        };
        assert_eq!(c.topic, "/gps");
    }

    #[test]
    fn a_topic_longer_than_its_record_is_refused_by_name() {
        let e = check(op::CHANNEL, &channel(u32::MAX, b"/gps")).unwrap_err();
        assert_eq!(
            e,
            "channel record: its topic claims 4294967295 bytes, 16 are left in the record"
        );
    }

    #[test]
    fn a_metadata_map_entry_past_the_map_is_refused_even_inside_the_record() {
        let mut body = string("gateway");
        let entry = [string("name"), string("gw1")].concat();
        // The map claims 4 bytes, its one entry is 15: the entry runs into what follows.
        body.extend(4u32.to_le_bytes());
        body.extend(&entry);
        let e = check(op::METADATA, &body).unwrap_err();
        assert!(e.starts_with("metadata record: its metadata key"), "{e}");
        // Claiming its true length, it passes.
        let mut sound = string("gateway");
        sound.extend((entry.len() as u32).to_le_bytes());
        sound.extend(&entry);
        assert_eq!(check(op::METADATA, &sound), Ok(()));
    }

    #[test]
    fn an_attachment_without_room_for_its_crc_is_refused() {
        let mut body = vec![0; 16];
        body.extend(string("a.dbc"));
        body.extend(string("text/plain"));
        body.extend(3u64.to_le_bytes());
        body.extend(b"abc");
        let e = check(op::ATTACHMENT, &body).unwrap_err();
        assert_eq!(
            e,
            "attachment record: its CRC claims 4 bytes, 0 are left in the record"
        );
        body.extend(0u32.to_le_bytes());
        assert_eq!(check(op::ATTACHMENT, &body), Ok(()));
    }

    #[test]
    fn every_string_of_every_summary_record_is_bounded() {
        // The last string of each record, claiming one byte more than is there.
        let cases: [(u8, Vec<u8>, &str); 4] = [
            (
                op::HEADER,
                [string(""), 9u32.to_le_bytes().to_vec()].concat(),
                "library",
            ),
            (
                op::ATTACHMENT_INDEX,
                [
                    vec![0; 40],
                    string("a"),
                    2u32.to_le_bytes().to_vec(),
                    b"x".to_vec(),
                ]
                .concat(),
                "media type",
            ),
            (
                op::METADATA_INDEX,
                [vec![0; 16], 1u32.to_le_bytes().to_vec()].concat(),
                "name",
            ),
            (
                op::CHUNK_INDEX,
                [
                    vec![0; 32],
                    0u32.to_le_bytes().to_vec(),
                    vec![0; 8],
                    5u32.to_le_bytes().to_vec(),
                    b"zstd".to_vec(),
                ]
                .concat(),
                "compression",
            ),
        ];
        for (opcode, body, field) in cases {
            let e = check(opcode, &body).unwrap_err();
            assert!(e.contains(&format!("its {field} claims")), "{e}");
        }
    }
}
