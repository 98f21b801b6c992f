//! The streaming reader: truncation at every offset, damaged chunks, seeks that read only what
//! they need, the latest values before a time, several files merged in time order.

use logbook::{Channel, JsonLog, Layout, McapFile, Message, ReadOptions, Recording};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Writes `n` messages on three raw channels, message `i` at `i * 1000` ns (`/slow` every 50th,
/// then `/fast` and `/other` in turn), ending the chunk every `per_chunk` messages.
fn write_log(path: &Path, n: u64, per_chunk: u64) {
    let mut log = JsonLog::create(path).unwrap();
    log.attach("salvage.dbc", "text/plain", 0, b"VERSION \"\"")
        .unwrap();
    log.metadata("gateway", BTreeMap::from([("name".into(), "gw1".into())]))
        .unwrap();
    let fast = log.raw_channel("/fast", "bytes", BTreeMap::new()).unwrap();
    let other = log.raw_channel("/other", "bytes", BTreeMap::new()).unwrap();
    let slow = log.raw_channel("/slow", "bytes", BTreeMap::new()).unwrap();
    for i in 0..n {
        let ch = if i % 50 == 0 {
            slow
        } else if i % 2 == 0 {
            fast
        } else {
            other
        };
        log.write_bytes(ch, i * 1000, i * 1000 + 1, &i.to_le_bytes())
            .unwrap();
        if i % per_chunk == per_chunk - 1 {
            log.flush().unwrap();
        }
    }
    log.finish().unwrap();
}

fn value(m: &Message) -> u64 {
    u64::from_le_bytes(m.data[..8].try_into().unwrap())
}

fn all(f: &McapFile, opts: &ReadOptions) -> Vec<Message> {
    f.messages(opts).unwrap().map(Result::unwrap).collect()
}

/// (offset, length, messages) of each chunk of a complete file, from its own summary, read by
/// the mcap crate (message `i` is logged at `i * 1000`, so a chunk's times give its count).
fn chunk_layout(bytes: &[u8]) -> Vec<(u64, u64, u64)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let mut v: Vec<_> = summary
        .chunk_indexes
        .iter()
        .map(|c| {
            (
                c.chunk_start_offset,
                c.chunk_length,
                (c.message_end_time - c.message_start_time) / 1000 + 1,
            )
        })
        .collect();
    v.sort();
    v
}

/// How many messages lie in chunks that end at or before `cut`.
fn kept_before(chunks: &[(u64, u64, u64)], cut: u64) -> u64 {
    chunks
        .iter()
        .filter(|(off, len, _)| off + len <= cut)
        .map(|(_, _, n)| n)
        .sum()
}

#[test]
fn a_log_cut_at_every_offset_never_fails_and_keeps_every_chunk_before_the_cut() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    write_log(&full, 120, 10);
    let bytes = std::fs::read(&full).unwrap();
    let chunks = chunk_layout(&bytes);
    assert_eq!(chunks.len(), 12);
    let last_chunk_end = chunks.last().map(|(o, l, _)| o + l).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut partial = 0;
    for cut in 0..=bytes.len() {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let f = match McapFile::open(&cut_path) {
            Ok(f) => f,
            Err(e) => {
                // Only a file too short to hold the magic is refused.
                assert!(cut < 8, "cut at {cut}: {e}");
                assert!(e.to_string().contains("not an MCAP file"), "{e}");
                continue;
            }
        };
        let expected = if cut == bytes.len() {
            120
        } else {
            kept_before(&chunks, cut as u64)
        };
        assert_eq!(f.message_count(), expected, "cut at {cut}");
        let got = all(&f, &ReadOptions::default());
        let values: Vec<u64> = got.iter().map(value).collect();
        assert_eq!(values, (0..expected).collect::<Vec<_>>(), "cut at {cut}");
        for m in &got {
            assert_eq!(m.log_time, value(m) * 1000);
            assert_eq!(m.publish_time, value(m) * 1000 + 1);
        }
        if (cut as u64) < last_chunk_end {
            // Cut in the data: said, with where reading stopped (at or before the cut).
            let d = f.damage().iter().find(|d| d.stopped).expect("damage said");
            assert!(d.offset <= cut as u64, "cut at {cut}: {d:?}");
            assert!(d.to_string().contains("stopped at byte"), "{d}");
            assert_eq!(f.layout(), Layout::Scanned);
            if expected > 0 {
                partial += 1;
            }
        }
        if cut == bytes.len() {
            assert_eq!(f.layout(), Layout::Indexed);
            assert!(f.damage().is_empty(), "{:?}", f.damage());
        }
        // The attachment and metadata, written before the first chunk, survive any cut after it.
        if expected > 0 {
            assert_eq!(f.attachments().unwrap()[0].0, "salvage.dbc");
            assert_eq!(f.metadata().unwrap()["gateway"]["name"], "gw1");
        }
    }
    assert!(partial > 500, "{partial}");
}

#[test]
fn a_damaged_chunk_in_a_file_without_summary_is_skipped_and_said() {
    let dir = tempfile::tempdir().unwrap();
    let full = dir.path().join("full.mcap");
    write_log(&full, 100, 10);
    let mut bytes = std::fs::read(&full).unwrap();
    let chunks = chunk_layout(&bytes);
    // Corrupt the end of the fourth chunk's compressed data, and lose the summary.
    let (off, len, n) = chunks[3];
    bytes[(off + len - 4) as usize] ^= 0xff;
    let end = (chunks[9].0 + chunks[9].1) as usize;
    let path = dir.path().join("bad.mcap");
    std::fs::write(&path, &bytes[..end]).unwrap();
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.message_count(), 100 - n);
    let skipped: Vec<_> = f.damage().iter().filter(|d| !d.stopped).collect();
    assert_eq!(skipped.len(), 1, "{:?}", f.damage());
    assert_eq!(skipped[0].offset, off);
    let values: Vec<u64> = all(&f, &ReadOptions::default()).iter().map(value).collect();
    let expected: Vec<u64> = (0..30).chain(30 + n..100).collect();
    assert_eq!(values, expected);
}

#[test]
fn a_seek_reads_only_the_chunks_after_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.mcap");
    write_log(&path, 20_000, 100);
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Indexed);
    assert_eq!(f.chunk_count(), 200);
    let start = 18_000 * 1000;
    let mut s = f
        .messages(&ReadOptions {
            start: Some(start),
            ..Default::default()
        })
        .unwrap();
    let first = s.next().unwrap().unwrap();
    assert_eq!(first.log_time, start);
    // The first message needed one chunk of the 200.
    assert!(
        s.bytes_read() < f.len() / 100,
        "{} of {}",
        s.bytes_read(),
        f.len()
    );
    let rest = s.by_ref().map(Result::unwrap).count();
    assert_eq!(rest, 1999);
    assert!(
        s.bytes_read() < f.len() / 8,
        "{} of {}",
        s.bytes_read(),
        f.len()
    );
    // A time range and a topic together.
    let got = all(
        &f,
        &ReadOptions {
            start: Some(1000 * 1000),
            end: Some(2000 * 1000),
            topics: Some(BTreeSet::from(["/slow".to_string()])),
        },
    );
    let values: Vec<u64> = got.iter().map(value).collect();
    assert_eq!(values, (1000..2000).step_by(50).collect::<Vec<_>>());
}

/// The latest message of each topic before `t`, by a forward read of everything.
fn latest_by_forward_read(msgs: &[Message], t: u64) -> BTreeMap<String, u64> {
    let mut out = BTreeMap::new();
    for m in msgs.iter().filter(|m| m.log_time < t) {
        out.insert(m.channel.topic.clone(), value(m));
    }
    out
}

fn latest(f: &McapFile, t: u64) -> BTreeMap<String, u64> {
    f.latest_before(t, None)
        .unwrap()
        .iter()
        .map(|m| (m.channel.topic.clone(), value(m)))
        .collect()
}

#[test]
fn latest_before_a_time_matches_a_forward_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("l.mcap");
    // A slow topic written once at the start, then silent; one that starts late.
    let mut log = JsonLog::create(&path).unwrap();
    let once = log.raw_channel("/once", "bytes", BTreeMap::new()).unwrap();
    let late = log.raw_channel("/late", "bytes", BTreeMap::new()).unwrap();
    let fast = log.raw_channel("/fast", "bytes", BTreeMap::new()).unwrap();
    log.write_bytes(once, 0, 0, &7u64.to_le_bytes()).unwrap();
    for i in 1..5000u64 {
        let ch = if i > 4000 && i % 10 == 0 { late } else { fast };
        log.write_bytes(ch, i * 1000, i * 1000, &i.to_le_bytes())
            .unwrap();
        if i % 64 == 0 {
            log.flush().unwrap();
        }
    }
    log.finish().unwrap();
    let f = McapFile::open(&path).unwrap();
    let everything = all(&f, &ReadOptions::default());
    for t in [
        0, 1, 1000, 1001, 64_000, 64_001, 2_500_000, 4_000_000, 4_010_001, 9_000_000,
    ] {
        assert_eq!(
            latest(&f, t),
            latest_by_forward_read(&everything, t),
            "t = {t}"
        );
    }
    let only = BTreeSet::from(["/once".to_string()]);
    let got = f.latest_before(3_000_000, Some(&only)).unwrap();
    assert_eq!(got.len(), 1);
    assert_eq!(
        (got[0].channel.topic.as_str(), value(&got[0])),
        ("/once", 7)
    );
    // The same from a file without summary (the scan's own index).
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 9 / 10]).unwrap();
    let c = McapFile::open(&cut).unwrap();
    assert_eq!(c.layout(), Layout::Scanned);
    let kept = all(&c, &ReadOptions::default());
    assert!(kept.len() > 4010, "{}", kept.len());
    for t in [1001, 2_500_000, 4_010_001, 9_000_000] {
        assert_eq!(latest(&c, t), latest_by_forward_read(&kept, t), "t = {t}");
    }
}

#[test]
fn chunks_that_overlap_in_time_and_unsorted_chunks_read_in_log_time_order_ties_in_file_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("overlap.mcap");
    // Two writers' worth of chunks interleaved in time, a chunk written backwards, many messages
    // logged at the same time, and a chunk that starts before chunks earlier in the file:
    // (time, value, channel) in file order.
    let mut log = JsonLog::create(&path).unwrap();
    let a = log.raw_channel("/a", "bytes", BTreeMap::new()).unwrap();
    let b = log.raw_channel("/b", "bytes", BTreeMap::new()).unwrap();
    let mut written = Vec::new();
    let mut next = 0u64;
    let mut put = |log: &mut JsonLog, ch: Channel, t: u64, written: &mut Vec<_>| {
        log.write_bytes(ch, t, t, &next.to_le_bytes()).unwrap();
        written.push((t, next, ch));
        next += 1;
    };
    for round in 0..20u64 {
        let base = 10_000 + round * 100_000;
        for k in 0..30 {
            put(&mut log, a, base + k * 3_000, &mut written);
        }
        log.flush().unwrap();
        for k in (0..30).rev() {
            put(&mut log, b, base + 1_000 + k * 3_000, &mut written);
        }
        log.flush().unwrap();
        for _ in 0..5 {
            put(&mut log, a, base + 30_000, &mut written);
            put(&mut log, b, base + 30_000, &mut written);
        }
        log.flush().unwrap();
        // Later in the file but starting before the three above: its tie still comes last.
        put(&mut log, b, base + 30_000, &mut written);
        put(&mut log, a, base - 500, &mut written);
        log.flush().unwrap();
    }
    log.finish().unwrap();
    // What a reader must give: by log time, ties in file order (a stable sort of file order).
    let mut expected = written.clone();
    expected.sort_by_key(|(t, _, _)| *t);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("no-summary.mcap");
    // Without the summary, the data end and what follows: the scan's own index.
    std::fs::write(
        &cut,
        &bytes[..chunk_layout(&bytes).last().map(|(o, l, _)| o + l).unwrap() as usize],
    )
    .unwrap();
    for (file, layout) in [(&path, Layout::Indexed), (&cut, Layout::Scanned)] {
        let f = McapFile::open(file).unwrap();
        assert_eq!(f.layout(), layout);
        let got: Vec<(u64, u64)> = all(&f, &ReadOptions::default())
            .iter()
            .map(|m| (m.log_time, value(m)))
            .collect();
        let want: Vec<(u64, u64)> = expected.iter().map(|(t, v, _)| (*t, *v)).collect();
        assert_eq!(got, want, "{layout:?}");
        // A time range and one topic: the same messages a filter of the whole gives.
        let (start, end) = (450_000, 1_230_000);
        let got: Vec<u64> = all(
            &f,
            &ReadOptions {
                start: Some(start),
                end: Some(end),
                topics: Some(BTreeSet::from(["/b".to_string()])),
            },
        )
        .iter()
        .map(value)
        .collect();
        let want: Vec<u64> = expected
            .iter()
            .filter(|(t, _, ch)| *t >= start && *t < end && *ch == b)
            .map(|(_, v, _)| *v)
            .collect();
        assert!(!want.is_empty());
        assert_eq!(got, want, "{layout:?}");
    }
}

/// Writes messages `range` (every `step`th) on `/a`, message `i` at `i * 1000` ns.
fn write_part(path: &Path, range: std::ops::Range<u64>, step: usize) {
    let mut log = JsonLog::create(path).unwrap();
    let a = log.raw_channel("/a", "bytes", BTreeMap::new()).unwrap();
    for i in range.step_by(step) {
        log.write_bytes(a, i * 1000, i * 1000, &i.to_le_bytes())
            .unwrap();
        if i % 16 == 0 {
            log.flush().unwrap();
        }
    }
    log.finish().unwrap();
}

fn values_of(r: &Recording, opts: &ReadOptions) -> Vec<u64> {
    r.messages(opts)
        .unwrap()
        .map(|m| value(&m.unwrap()))
        .collect()
}

#[test]
fn rotated_files_and_a_folder_play_as_one_recording_in_time_order() {
    let dir = tempfile::tempdir().unwrap();
    let parts: Vec<PathBuf> = (0..3)
        .map(|k| dir.path().join(format!("gw-{k}.mcap")))
        .collect();
    for (k, p) in parts.iter().enumerate() {
        let k = k as u64;
        write_part(p, k * 100..(k + 1) * 100, 1);
    }
    // Named out of order: played in time order all the same.
    let named = vec![parts[2].clone(), parts[0].clone(), parts[1].clone()];
    let r = Recording::open(&named).unwrap();
    assert_eq!(r.message_count(), 300);
    assert_eq!(r.time_range(), Some((0, 299_000)));
    assert_eq!(
        values_of(&r, &ReadOptions::default()),
        (0..300).collect::<Vec<_>>()
    );
    // A folder (a file in it that is not MCAP is left out).
    std::fs::write(dir.path().join("notes.txt"), "not a log").unwrap();
    let r = Recording::open(&[dir.path().to_owned()]).unwrap();
    assert_eq!(r.files().len(), 3);
    let opts = ReadOptions {
        start: Some(150_000),
        end: Some(210_000),
        topics: None,
    };
    assert_eq!(values_of(&r, &opts), (150..210).collect::<Vec<_>>());
    let latest = r.latest_before(250_500, None).unwrap();
    assert_eq!(value(&latest[0]), 250);
    // Files whose times interleave (two recorders at once) merge message by message.
    let odd = dir.path().join("odd");
    std::fs::create_dir(&odd).unwrap();
    write_part(&odd.join("x.mcap"), 0..200, 2);
    write_part(&odd.join("y.mcap"), 1..200, 2);
    let r = Recording::open(&[odd]).unwrap();
    assert_eq!(
        values_of(&r, &ReadOptions::default()),
        (0..200).collect::<Vec<_>>()
    );
}

#[test]
fn an_unchunked_file_is_read_in_file_order_up_to_its_damage() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flat.mcap");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        let mut w = mcap::WriteOptions::new()
            .use_chunks(false)
            .create(file)
            .unwrap();
        let ch = w
            .add_channel(0, "/flat", "bytes", &BTreeMap::new())
            .unwrap();
        for i in 0..100u64 {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: i * 1000,
                publish_time: i * 1000,
            };
            w.write_to_known_channel(&h, &i.to_le_bytes()).unwrap();
        }
        w.finish().unwrap();
    }
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Linear);
    assert_eq!(f.message_count(), 100);
    let got = all(
        &f,
        &ReadOptions {
            start: Some(10_000),
            end: Some(20_000),
            topics: None,
        },
    );
    assert_eq!(
        got.iter().map(value).collect::<Vec<_>>(),
        (10..20).collect::<Vec<_>>()
    );
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let c = McapFile::open(&cut).unwrap();
    let got = all(&c, &ReadOptions::default());
    assert_eq!(got.len() as u64, c.message_count());
    assert!(got.len() > 20 && got.len() < 100, "{}", got.len());
    assert!(c.damage()[0].stopped);
    let latest = c.latest_before(15_500, None).unwrap();
    assert_eq!(value(&latest[0]), 15);
}

#[test]
fn what_is_not_a_log_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("x.bin");
    std::fs::write(&p, b"hello, this is not MCAP").unwrap();
    let e = McapFile::open(&p).unwrap_err().to_string();
    assert!(e.contains("x.bin") && e.contains("not an MCAP file"), "{e}");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = Recording::open(&[empty]).unwrap_err().to_string();
    assert!(e.contains("no MCAP file in") && e.contains("empty"), "{e}");
    let e = McapFile::open(&dir.path().join("missing.mcap"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.mcap"), "{e}");
}

#[test]
fn a_damaged_chunk_in_an_indexed_file_ends_the_read_there_and_says_where() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    write_log(&path, 100, 10);
    let mut bytes = std::fs::read(&path).unwrap();
    let chunks = chunk_layout(&bytes);
    let (off, len, _) = chunks[3];
    bytes[(off + len - 4) as usize] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Indexed);
    let mut s = f.messages(&ReadOptions::default()).unwrap();
    let values: Vec<u64> = s.by_ref().map(|m| value(&m.unwrap())).collect();
    assert_eq!(values, (0..30).collect::<Vec<_>>());
    let d = s.damage().expect("damage said");
    assert!(d.stopped && d.offset == off, "{d:?}");
}

/// A record as in a file: opcode, body length, body.
fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
    [&[opcode][..], &(body.len() as u64).to_le_bytes(), body].concat()
}

/// An MCAP string: u32 length, bytes.
fn string(s: &str) -> Vec<u8> {
    [&(s.len() as u32).to_le_bytes()[..], s.as_bytes()].concat()
}

/// A Channel record (no schema, no metadata) whose topic length field says `topic_len`.
fn channel(id: u16, topic_len: u32, topic: &str) -> Vec<u8> {
    let body = [
        &id.to_le_bytes()[..],
        &0u16.to_le_bytes(),
        &topic_len.to_le_bytes(),
        topic.as_bytes(),
        &string("bytes"),
        &0u32.to_le_bytes(),
    ]
    .concat();
    record(0x04, &body)
}

/// A Message record of channel `id` carrying `i`, logged at `i * 1000`.
fn message(id: u16, i: u64) -> Vec<u8> {
    let body = [
        &id.to_le_bytes()[..],
        &(i as u32).to_le_bytes(),
        &(i * 1000).to_le_bytes(),
        &(i * 1000 + 1).to_le_bytes(),
        &i.to_le_bytes(),
    ]
    .concat();
    record(0x05, &body)
}

/// An uncompressed Chunk record holding `records` (CRC 0: not checked).
fn chunk(start: u64, end: u64, records: &[u8]) -> Vec<u8> {
    let body = [
        &start.to_le_bytes()[..],
        &end.to_le_bytes(),
        &(records.len() as u64).to_le_bytes(),
        &0u32.to_le_bytes(),
        &string(""),
        &(records.len() as u64).to_le_bytes(),
        records,
    ]
    .concat();
    record(0x06, &body)
}

fn header() -> Vec<u8> {
    [
        &logbook::reader::MAGIC[..],
        &record(0x01, &[string(""), string("hand-built")].concat()),
    ]
    .concat()
}

#[test]
fn a_channel_claiming_a_4_gib_topic_is_damage_where_it_lies_and_what_came_before_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad-topic.mcap");
    let mut bytes = header();
    bytes.extend(channel(1, 2, "/a"));
    for i in 0..5 {
        bytes.extend(message(1, i));
    }
    let bad_at = bytes.len() as u64;
    // The record holds 15 bytes after the topic length field; the topic claims 4 GiB.
    bytes.extend(channel(2, u32::MAX, "/b"));
    bytes.extend(message(1, 5));
    std::fs::write(&path, &bytes).unwrap();
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Linear);
    assert_eq!(f.message_count(), 5);
    assert_eq!(f.damage().len(), 1, "{:?}", f.damage());
    let d = &f.damage()[0];
    assert!(d.stopped);
    assert_eq!(d.offset, bad_at);
    assert_eq!(
        d.reason,
        "channel record: its topic claims 4294967295 bytes, 15 are left in the record"
    );
    let mut s = f.messages(&ReadOptions::default()).unwrap();
    let values: Vec<u64> = s.by_ref().map(|m| value(&m.unwrap())).collect();
    assert_eq!(values, (0..5).collect::<Vec<_>>());
    assert_eq!(s.damage(), None, "the scan said it already");
    assert_eq!(value(&f.latest_before(3500, None).unwrap()[0]), 3);
}

#[test]
fn a_chunk_holding_a_channel_claiming_a_4_gib_topic_is_skipped_and_the_others_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad-chunk.mcap");
    let mut bytes = header();
    let first: Vec<u8> = [channel(1, 2, "/a"), message(1, 0), message(1, 1)].concat();
    bytes.extend(chunk(0, 1000, &first));
    let bad_at = bytes.len() as u64;
    let bad: Vec<u8> = [channel(2, u32::MAX, "/b"), message(2, 2)].concat();
    bytes.extend(chunk(2000, 2000, &bad));
    bytes.extend(chunk(3000, 4000, &[message(1, 3), message(1, 4)].concat()));
    bytes.extend(record(0x0f, &0u32.to_le_bytes()));
    std::fs::write(&path, &bytes).unwrap();
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Scanned);
    assert_eq!(f.chunk_count(), 2);
    assert_eq!(f.damage().len(), 1, "{:?}", f.damage());
    let d = &f.damage()[0];
    assert!(!d.stopped);
    assert_eq!(d.offset, bad_at);
    assert!(
        d.reason.contains("its topic claims 4294967295 bytes"),
        "{d}"
    );
    let values: Vec<u64> = all(&f, &ReadOptions::default()).iter().map(value).collect();
    assert_eq!(values, vec![0, 1, 3, 4]);
    assert_eq!(value(&f.latest_before(3500, None).unwrap()[0]), 3);
}

#[test]
fn an_unchunked_file_reads_past_a_chunk_the_scan_left_out() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mixed.mcap");
    let mut bytes = header();
    bytes.extend(channel(1, 2, "/a"));
    bytes.extend(message(1, 0));
    let bad = [channel(2, u32::MAX, "/b"), message(2, 1)].concat();
    bytes.extend(chunk(1000, 1000, &bad));
    bytes.extend(chunk(2000, 2000, &message(1, 2)));
    bytes.extend(message(1, 3));
    bytes.extend(record(0x0f, &0u32.to_le_bytes()));
    std::fs::write(&path, &bytes).unwrap();
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Linear);
    assert_eq!(f.message_count(), 3);
    let mut s = f.messages(&ReadOptions::default()).unwrap();
    let values: Vec<u64> = s.by_ref().map(|m| value(&m.unwrap())).collect();
    assert_eq!(values, vec![0, 2, 3]);
    assert_eq!(s.damage(), None);
}

/// Where `needle` starts in `hay`, searching from `from`.
fn find(hay: &[u8], needle: &[u8], from: usize) -> usize {
    from + hay[from..]
        .windows(needle.len())
        .position(|w| w == needle)
        .expect("found")
}

#[test]
fn a_summary_channel_claiming_a_4_gib_topic_is_not_used_and_the_file_is_scanned() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    write_log(&path, 100, 10);
    let mut bytes = std::fs::read(&path).unwrap();
    let footer = bytes.len() - 8 - 29;
    let summary_start = u64::from_le_bytes(bytes[footer + 9..footer + 17].try_into().unwrap());
    // The topic length of the summary's Channel record of /other.
    let topic = find(&bytes, b"/other", summary_start as usize) - 4;
    assert_eq!(bytes[topic..topic + 4], 6u32.to_le_bytes());
    bytes[topic..topic + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Scanned);
    assert!(f.damage().is_empty(), "{:?}", f.damage());
    let values: Vec<u64> = all(&f, &ReadOptions::default()).iter().map(value).collect();
    assert_eq!(values, (0..100).collect::<Vec<_>>());
}

#[test]
fn a_metadata_record_claiming_more_than_it_holds_is_an_error_with_its_offset() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    write_log(&path, 20, 10);
    let mut bytes = std::fs::read(&path).unwrap();
    // The Metadata record in the data section: opcode, length, then its name "gateway".
    let name = find(&bytes, b"gateway", 0) - 4;
    let at = name - 9;
    assert_eq!(bytes[at], 0x0c);
    bytes[name..name + 4].copy_from_slice(&u32::MAX.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let f = McapFile::open(&path).unwrap();
    assert_eq!(f.layout(), Layout::Indexed);
    match f.metadata() {
        Err(logbook::LogError::Damaged { offset, reason, .. }) => {
            assert_eq!(offset, at as u64);
            assert!(reason.starts_with("metadata record: its name claims 4294967295 bytes"));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(all(&f, &ReadOptions::default()).len(), 20);
}
