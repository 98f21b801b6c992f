//! Streaming reads of MCAP files, whatever their size: memory stays bounded by a few chunks.
//!
//! [`McapFile::open`] reads only the summary of a complete file (its chunk indexes, channels,
//! statistics, attachment and metadata indexes), record by record, into an [`Index`] that keeps
//! of each chunk only what reading needs: its place, its time span and which channels it holds,
//! as a set shared by every chunk with the same channels (about 40 bytes a chunk, where
//! `mcap::Summary` keeps a map of message index offsets in each: a 1 GB recording of 137 000
//! chunks would hold 130 MB of index). A file without a usable summary (a writer killed by a
//! power loss, a disk that filled, a writer that keeps no index) is read once by a forward scan
//! that builds the same index: every chunk is decompressed and checked, a chunk that fails its
//! check is left out and said so, and the scan stops at the first record it cannot frame (a
//! truncated file), saying at which byte offset and how many messages it kept. From then on both
//! kinds of file read alike.
//!
//! [`McapFile::messages`] streams in log-time order from that index: chunks in order of their
//! first message, each decompressed (by `mcap`'s sans-IO reader) only when the stream reaches
//! its start, chunks that overlap in time merged message by message, ties in file order. A time
//! range or a topic filter skips every chunk that cannot hold a message it wants without reading
//! it. [`McapFile::latest_before`] finds the latest message of each channel before a time from
//! the same index, decompressing only the chunks that can hold an answer. [`Recording`] merges
//! several files (a gateway's rotated files, or a folder) into one recording in log-time order.
//!
//! No record reaches `mcap`'s parser before its length prefixes (strings, maps, byte arrays) are
//! checked against the record's own length (module `lengths`): every record of the summary
//! section, of the forward scan, and inside a chunk, whose records this module walks itself
//! (`ChunkDecoder`). A record that fails is damage like any other (a summary that fails is not
//! used: the file is scanned).

mod lengths;

use crate::error::LogError;
use crate::logfile::TopicSchema;
use mcap::records::{self, Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::cmp::{Ordering, Reverse};
use std::collections::binary_heap::PeekMut;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap, HashMap, VecDeque};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The MCAP magic that starts (and ends) every file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The longest record read: a longer one is taken for damage (a corrupted length field would
/// otherwise make the reader buffer the rest of the file).
pub const MAX_RECORD_BYTES: usize = 64 << 20;

/// Buffer of the forward scan and of linear reads.
const READ_BUFFER: usize = 64 * 1024;

/// A channel of a file being read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// The channel id in its file.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding (`json`, `mavlink`, `candump`, ...).
    pub message_encoding: String,
    /// The channel's metadata.
    pub metadata: BTreeMap<String, String>,
    /// Its schema, if it has one.
    pub schema: Option<Arc<TopicSchema>>,
}

/// One message read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Its channel.
    pub channel: Arc<ChannelInfo>,
    /// The writer's sequence number.
    pub sequence: u32,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// Payload.
    pub data: Vec<u8>,
}

impl Message {
    /// The message a record of `channel` holds (its header and payload), owned.
    fn of(channel: &Arc<ChannelInfo>, header: &records::MessageHeader, data: &[u8]) -> Message {
        Message {
            channel: channel.clone(),
            sequence: header.sequence,
            log_time: header.log_time,
            publish_time: header.publish_time,
            data: data.to_vec(),
        }
    }
}

/// Damage found in a file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset of the record that could not be read.
    pub offset: u64,
    /// What was wrong.
    pub reason: String,
    /// Whether reading stopped there (everything after is lost), rather than one chunk being
    /// skipped.
    pub stopped: bool,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.stopped {
            write!(
                f,
                "reading stopped at byte {}: {}; the rest of the file is lost",
                self.offset, self.reason
            )
        } else {
            write!(f, "chunk at byte {} skipped: {}", self.offset, self.reason)
        }
    }
}

/// What to read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadOptions {
    /// Messages logged at or after this time (ns).
    pub start: Option<u64>,
    /// Messages logged before this time (ns).
    pub end: Option<u64>,
    /// Only these topics (all when `None`).
    pub topics: Option<BTreeSet<String>>,
}

impl ReadOptions {
    fn wants(&self, topic: &str, log_time: u64) -> bool {
        self.start.is_none_or(|s| log_time >= s)
            && self.end.is_none_or(|e| log_time < e)
            && self.topics.as_ref().is_none_or(|t| t.contains(topic))
    }
}

/// How a file's messages are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// A complete file whose own summary indexes its chunks.
    Indexed,
    /// Chunks without a usable summary: indexed in memory by a forward scan at open.
    Scanned,
    /// Messages outside chunks: read in file order by a forward scan, filtered on the way.
    Linear,
}

/// A chunk as the index keeps it: what reading it needs and what choosing it needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ChunkEntry {
    /// Log time of its first and its last message, ns.
    start_time: u64,
    end_time: u64,
    /// Where its record starts in the file, and its length (opcode and length included).
    offset: u64,
    length: u64,
    /// Which channels it holds: an index into [`Chunks::sets`], or [`ANY_CHANNEL`].
    set: u32,
}

/// The set of a chunk whose index does not say which channels it holds (a summary's chunk index
/// without message index offsets): it may hold any.
const ANY_CHANNEL: u32 = u32::MAX;

/// A file's chunks, in order of their first message (ties in file order), and the distinct
/// channel sets they hold.
#[derive(Debug, Default)]
struct Chunks {
    entries: Vec<ChunkEntry>,
    sets: Vec<Box<[u16]>>,
}

impl Chunks {
    /// Whether `chunk` may hold a message of a channel for which `wanted` says yes.
    fn may_hold(&self, chunk: &ChunkEntry, mut wanted: impl FnMut(u16) -> bool) -> bool {
        match self.sets.get(chunk.set as usize) {
            Some(ids) => ids.iter().any(|id| wanted(*id)),
            None => true,
        }
    }
}

/// What a file's messages are found by, built from its summary's records or by the forward
/// scan: channels, statistics, the chunks and the attachment and metadata indexes.
#[derive(Default)]
struct Index {
    schemas: HashMap<u16, Arc<TopicSchema>>,
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
    stats: Option<records::Statistics>,
    chunks: Chunks,
    /// Each distinct channel set of `chunks.sets`, to its index there.
    set_ids: HashMap<Box<[u16]>, u32>,
    attachments: Vec<records::AttachmentIndex>,
    metadata: Vec<records::MetadataIndex>,
}

impl Index {
    fn add_schema(&mut self, header: records::SchemaHeader, data: &[u8]) {
        if header.id == 0 {
            return;
        }
        self.schemas.entry(header.id).or_insert_with(|| {
            Arc::new(TopicSchema {
                name: header.name,
                encoding: header.encoding,
                data: data.to_vec(),
            })
        });
    }

    /// Adds a channel; `false` if it names a schema not seen.
    fn add_channel(&mut self, c: records::Channel) -> bool {
        let schema = match c.schema_id {
            0 => None,
            id => match self.schemas.get(&id) {
                Some(s) => Some(s.clone()),
                None => return false,
            },
        };
        self.channels.entry(c.id).or_insert_with(|| {
            Arc::new(ChannelInfo {
                id: c.id,
                topic: c.topic,
                message_encoding: c.message_encoding,
                metadata: c.metadata,
                schema,
            })
        });
        true
    }

    /// Adds a chunk holding the channels `ids` (sorted, each once), or any channel (`None`).
    fn add_chunk(&mut self, mut chunk: ChunkEntry, ids: Option<Vec<u16>>) {
        chunk.set = match ids {
            None => ANY_CHANNEL,
            Some(ids) => {
                let ids = ids.into_boxed_slice();
                match self.set_ids.get(&ids) {
                    Some(set) => *set,
                    None => {
                        let set = self.chunks.sets.len() as u32;
                        self.chunks.sets.push(ids.clone());
                        self.set_ids.insert(ids, set);
                        set
                    }
                }
            }
        };
        self.chunks.entries.push(chunk);
    }

    /// Takes one record of a summary section; `false` if the summary cannot be used (a record
    /// that fails its length check or does not parse, a chunk, a channel whose schema is not
    /// before it).
    fn add_summary_record(&mut self, opcode: u8, body: &[u8]) -> bool {
        if opcode == op::CHUNK || lengths::check(opcode, body).is_err() {
            return false;
        }
        match mcap::parse_record(opcode, body) {
            Ok(Record::ChunkIndex(c)) => {
                let ids = (!c.message_index_offsets.is_empty())
                    .then(|| c.message_index_offsets.keys().copied().collect());
                self.add_chunk(
                    ChunkEntry {
                        start_time: c.message_start_time,
                        end_time: c.message_end_time,
                        offset: c.chunk_start_offset,
                        length: c.chunk_length,
                        set: ANY_CHANNEL,
                    },
                    ids,
                );
            }
            Ok(Record::Schema { header, data }) => self.add_schema(header, &data),
            Ok(Record::Channel(c)) => return self.add_channel(c),
            Ok(Record::Statistics(s)) => self.stats = Some(s),
            Ok(Record::AttachmentIndex(a)) => self.attachments.push(a),
            Ok(Record::MetadataIndex(m)) => self.metadata.push(m),
            Ok(_) => {}
            Err(_) => return false,
        }
        true
    }

    fn message_count(&self) -> u64 {
        self.stats.as_ref().map_or(0, |s| s.message_count)
    }

    /// Whether every index points inside a file of `len` bytes, and statistics come with
    /// chunks.
    fn fits(&self, len: u64) -> bool {
        let fits = |off: u64, l: u64| off.checked_add(l).is_some_and(|end| end <= len);
        self.chunks.entries.iter().all(|c| fits(c.offset, c.length))
            && self.attachments.iter().all(|a| fits(a.offset, a.length))
            && self.metadata.iter().all(|m| fits(m.offset, m.length))
            && (self.stats.is_some() || self.chunks.entries.is_empty())
    }

    fn into_file(
        mut self,
        path: &Path,
        len: u64,
        layout: Layout,
        damage: Vec<Damage>,
        linear_end: Option<u64>,
    ) -> McapFile {
        self.chunks
            .entries
            .sort_by_key(|c| (c.start_time, c.offset));
        self.chunks.entries.shrink_to_fit();
        McapFile {
            path: path.to_owned(),
            len,
            layout,
            stats: self.stats,
            channels: self.channels,
            chunks: Arc::new(self.chunks),
            attachments: self.attachments,
            metadata: self.metadata,
            damage,
            linear_end,
        }
    }
}

/// An MCAP file open for reading (only its index in memory).
pub struct McapFile {
    path: PathBuf,
    len: u64,
    layout: Layout,
    stats: Option<records::Statistics>,
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
    chunks: Arc<Chunks>,
    attachments: Vec<records::AttachmentIndex>,
    metadata: Vec<records::MetadataIndex>,
    damage: Vec<Damage>,
    /// For `Linear` files: where reading stops (the first damage), so later reads do not
    /// report it again as an error.
    linear_end: Option<u64>,
}

impl std::fmt::Debug for McapFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapFile")
            .field("path", &self.path)
            .field("layout", &self.layout)
            .field("messages", &self.message_count())
            .field("damage", &self.damage)
            .finish_non_exhaustive()
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> LogError + '_ {
    move |source| LogError::Io {
        path: path.to_owned(),
        source,
    }
}

fn mcap_err(path: &Path) -> impl FnOnce(mcap::McapError) -> LogError + '_ {
    move |source| LogError::Mcap {
        path: path.to_owned(),
        source,
    }
}

/// Whether `bytes` (the start of a file) are the MCAP magic.
pub fn is_mcap(bytes: &[u8]) -> bool {
    bytes.starts_with(MAGIC)
}

impl McapFile {
    /// Opens `path`: its summary if it is complete, else a forward scan up to the damage.
    pub fn open(path: &Path) -> Result<McapFile, LogError> {
        let mut file = File::open(path).map_err(io_err(path))?;
        let len = file.metadata().map_err(io_err(path))?.len();
        let mut head = [0u8; 8];
        let n = read_up_to(&mut file, &mut head).map_err(io_err(path))?;
        if !is_mcap(&head[..n]) {
            return Err(LogError::NotMcap {
                path: path.to_owned(),
            });
        }
        // No summary, or one that does not parse or points outside the file: scan. So is a
        // summary without chunk indexes that counts messages (they lie outside chunks).
        match read_summary(&mut file, len).map_err(io_err(path))? {
            Some(index) if !index.chunks.entries.is_empty() || index.message_count() == 0 => {
                Ok(index.into_file(path, len, Layout::Indexed, Vec::new(), None))
            }
            _ => scan(path, file, len),
        }
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its size in bytes.
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether the file has no messages.
    pub fn is_empty(&self) -> bool {
        self.message_count() == 0
    }

    /// How its messages are found.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Damage found (empty for a sound file).
    pub fn damage(&self) -> &[Damage] {
        &self.damage
    }

    /// Messages that can be read.
    pub fn message_count(&self) -> u64 {
        self.stats.as_ref().map_or(0, |s| s.message_count)
    }

    /// Log time of the first and the last message, ns (`None` without messages).
    pub fn time_range(&self) -> Option<(u64, u64)> {
        match &self.stats {
            Some(s) if s.message_count > 0 => Some((s.message_start_time, s.message_end_time)),
            _ => None,
        }
    }

    /// Messages per channel id, when known (from the statistics or the scan).
    pub fn channel_message_counts(&self) -> BTreeMap<u16, u64> {
        self.stats
            .as_ref()
            .map(|s| s.channel_message_counts.clone())
            .unwrap_or_default()
    }

    /// The channels, by id.
    pub fn channels(&self) -> &BTreeMap<u16, Arc<ChannelInfo>> {
        &self.channels
    }

    /// Number of chunks indexed.
    pub fn chunk_count(&self) -> usize {
        self.chunks.entries.len()
    }

    /// The attachments (name, media type, data), read from the file one at a time.
    pub fn attachments(&self) -> Result<Vec<(String, String, Vec<u8>)>, LogError> {
        let mut file = File::open(&self.path).map_err(io_err(&self.path))?;
        let mut out = Vec::new();
        for a in &self.attachments {
            match read_record(&mut file, a.offset, a.length, &self.path)? {
                Record::Attachment { header, data, .. } => {
                    out.push((header.name, header.media_type, data.into_owned()))
                }
                _ => {
                    return Err(LogError::Mcap {
                        path: self.path.clone(),
                        source: mcap::McapError::BadIndex,
                    });
                }
            }
        }
        Ok(out)
    }

    /// The metadata records, by name.
    pub fn metadata(&self) -> Result<BTreeMap<String, BTreeMap<String, String>>, LogError> {
        let mut file = File::open(&self.path).map_err(io_err(&self.path))?;
        let mut out = BTreeMap::new();
        for m in &self.metadata {
            match read_record(&mut file, m.offset, m.length, &self.path)? {
                Record::Metadata(m) => {
                    out.insert(m.name, m.metadata);
                }
                _ => {
                    return Err(LogError::Mcap {
                        path: self.path.clone(),
                        source: mcap::McapError::BadIndex,
                    });
                }
            }
        }
        Ok(out)
    }

    /// Streams the messages chosen by `opts` in log-time order, ties in file order (file order
    /// for a [`Layout::Linear`] file). Chunks outside the time range, or holding none of the
    /// topics, are not read.
    pub fn messages(&self, opts: &ReadOptions) -> Result<Messages, LogError> {
        let file = File::open(&self.path).map_err(io_err(&self.path))?;
        let mode = match self.layout {
            Layout::Indexed | Layout::Scanned => Mode::Indexed(Indexed::new(Indexed {
                file,
                chunks: self.chunks.clone(),
                next: 0,
                wanted: opts.topics.as_ref().map(|topics| {
                    let mut wanted = self
                        .channels
                        .keys()
                        .next_back()
                        .map_or(Vec::new(), |id| vec![false; usize::from(*id) + 1]);
                    for c in self.channels.values() {
                        wanted[usize::from(c.id)] = topics.contains(&c.topic);
                    }
                    wanted
                }),
                start: opts.start.unwrap_or(0),
                end: opts.end,
                loaded: BinaryHeap::new(),
                spare: Vec::new(),
            })),
            Layout::Linear => Mode::Linear {
                reader: Box::new(LinearReader::new_with_options(
                    LinearReaderOptions::default()
                        .with_emit_chunks(true)
                        .with_skip_end_magic(true)
                        .with_record_length_limit(MAX_RECORD_BYTES),
                )),
                file: BufReader::with_capacity(READ_BUFFER, file),
                opts: opts.clone(),
                pos: 0,
                record: MAGIC.len() as u64,
                end: self.linear_end.unwrap_or(self.len),
                skipped: self
                    .damage
                    .iter()
                    .filter(|d| !d.stopped)
                    .map(|d| d.offset)
                    .collect(),
                queue: VecDeque::new(),
            },
        };
        Ok(Messages {
            path: self.path.clone(),
            channels: ChannelTable::new(&self.channels),
            mode,
            buf: Vec::new(),
            decoder: ChunkDecoder::default(),
            bytes_read: 0,
            damage: None,
            last_chunk: 0,
        })
    }

    /// The latest message of each channel (among `topics`, or all) logged before `t`: what a
    /// seek to `t` must deliver first so that slow topics show their state at once. Found from
    /// the chunk indexes: only chunks that can hold an answer are read, newest first.
    pub fn latest_before(
        &self,
        t: u64,
        topics: Option<&BTreeSet<String>>,
    ) -> Result<Vec<Message>, LogError> {
        let wanted: BTreeSet<u16> = self
            .channels
            .values()
            .filter(|c| topics.is_none_or(|t| t.contains(&c.topic)))
            .map(|c| c.id)
            .collect();
        let mut best: BTreeMap<u16, Message> = BTreeMap::new();
        if self.layout == Layout::Linear {
            // No chunks to skip: one forward read up to `t`.
            let opts = ReadOptions {
                start: None,
                end: Some(t),
                topics: topics.cloned(),
            };
            for m in self.messages(&opts)? {
                let m = m?;
                best.insert(m.channel.id, m);
            }
            return Ok(sorted(best));
        }
        let mut chunks: Vec<&ChunkEntry> = self
            .chunks
            .entries
            .iter()
            .filter(|c| c.start_time < t)
            .collect();
        // Newest end first: once a channel's best is at or after the end of every chunk left,
        // nothing left can beat it.
        chunks.sort_by_key(|c| Reverse((c.end_time, c.offset)));
        let mut pending = wanted.clone();
        let mut file = File::open(&self.path).map_err(io_err(&self.path))?;
        let mut buf = Vec::new();
        let mut decoder = ChunkDecoder::default();
        for chunk in chunks {
            pending.retain(|id| {
                best.get(id)
                    .is_none_or(|m| m.log_time < chunk.end_time.min(t))
            });
            if pending.is_empty() {
                break;
            }
            if !self.chunks.may_hold(chunk, |id| pending.contains(&id)) {
                continue;
            }
            let body = read_chunk(&mut file, chunk, &mut buf, &self.path)?;
            decoder
                .records(body, |opcode, data| {
                    if opcode != op::MESSAGE {
                        return Ok(());
                    }
                    let (header, data) = message(data)?;
                    if header.log_time < t
                        && pending.contains(&header.channel_id)
                        && best
                            .get(&header.channel_id)
                            .is_none_or(|m| m.log_time <= header.log_time)
                        && let Some(channel) = self.channels.get(&header.channel_id)
                    {
                        best.insert(header.channel_id, Message::of(channel, &header, data));
                    }
                    Ok(())
                })
                .map_err(|reason| LogError::Damaged {
                    path: self.path.clone(),
                    offset: chunk.offset,
                    reason,
                })?;
        }
        Ok(sorted(best))
    }
}

fn sorted(best: BTreeMap<u16, Message>) -> Vec<Message> {
    let mut v: Vec<Message> = best.into_values().collect();
    v.sort_by_key(|m| m.log_time);
    v
}

fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match file.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}

/// Reads the summary section of a complete file, record by record, into an [`Index`]. `None`
/// when the file has no footer or no summary, or a summary that cannot be used: a record that
/// cannot be framed between the summary start and the footer, or that [`Index::add_summary_record`]
/// refuses, or an index pointing outside the file. Such a file is scanned instead.
fn read_summary(file: &mut File, len: u64) -> std::io::Result<Option<Index>> {
    // Footer record (opcode, length, summary start, summary offset start, CRC), end magic.
    const FOOTER_AND_MAGIC: u64 = 1 + 8 + 8 + 8 + 4 + 8;
    if len < FOOTER_AND_MAGIC + MAGIC.len() as u64 {
        return Ok(None);
    }
    let footer_at = len - FOOTER_AND_MAGIC;
    let mut footer = [0u8; FOOTER_AND_MAGIC as usize];
    file.seek(SeekFrom::Start(footer_at))?;
    file.read_exact(&mut footer)?;
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().expect("eight bytes"));
    if footer[0] != op::FOOTER
        || footer[29..] != MAGIC[..]
        || summary_start < MAGIC.len() as u64
        || summary_start > footer_at
    {
        return Ok(None);
    }
    file.seek(SeekFrom::Start(summary_start))?;
    let mut reader = BufReader::with_capacity(READ_BUFFER, &mut *file);
    let mut index = Index::default();
    let mut body = Vec::new();
    let mut pos = summary_start;
    while pos < footer_at {
        let mut head = [0u8; 9];
        if footer_at - pos < 9 {
            return Ok(None);
        }
        reader.read_exact(&mut head)?;
        let body_len = u64::from_le_bytes(head[1..].try_into().expect("eight bytes"));
        if body_len > MAX_RECORD_BYTES as u64 || body_len > footer_at - pos - 9 {
            return Ok(None);
        }
        body.resize(body_len as usize, 0);
        reader.read_exact(&mut body)?;
        pos += 9 + body_len;
        if !index.add_summary_record(head[0], &body) {
            return Ok(None);
        }
    }
    Ok(index.fits(len).then_some(index))
}

/// Reads the record (opcode, length, body) at `offset`, `length` bytes in all.
fn read_record(
    file: &mut File,
    offset: u64,
    length: u64,
    path: &Path,
) -> Result<Record<'static>, LogError> {
    let Some(body_len) = length
        .checked_sub(9)
        .and_then(|l| usize::try_from(l).ok())
        .filter(|l| *l <= MAX_RECORD_BYTES)
    else {
        return Err(LogError::Mcap {
            path: path.to_owned(),
            source: mcap::McapError::BadIndex,
        });
    };
    let mut buf = vec![0u8; 9 + body_len];
    file.seek(SeekFrom::Start(offset)).map_err(io_err(path))?;
    file.read_exact(&mut buf).map_err(io_err(path))?;
    let opcode = buf[0];
    lengths::check(opcode, &buf[9..]).map_err(|reason| LogError::Damaged {
        path: path.to_owned(),
        offset,
        reason,
    })?;
    let record = mcap::parse_record(opcode, &buf[9..]).map_err(mcap_err(path))?;
    Ok(into_owned(record))
}

/// Reads the chunk record `chunk` points at; returns its body.
fn read_chunk<'b>(
    file: &mut File,
    chunk: &ChunkEntry,
    buf: &'b mut Vec<u8>,
    path: &Path,
) -> Result<&'b [u8], LogError> {
    let Some(len) = usize::try_from(chunk.length)
        .ok()
        .filter(|l| *l >= 9 && *l <= MAX_RECORD_BYTES + 9)
    else {
        return Err(LogError::Mcap {
            path: path.to_owned(),
            source: mcap::McapError::ChunkTooLarge(chunk.length),
        });
    };
    buf.resize(len, 0);
    file.seek(SeekFrom::Start(chunk.offset))
        .map_err(io_err(path))?;
    file.read_exact(buf).map_err(io_err(path))?;
    Ok(&buf[9..])
}

/// A Message record's body: its header (channel id u16, sequence u32, log and publish times
/// u64, little-endian: 22 bytes), then the payload to the end. Read here rather than by
/// `mcap::parse_record`, whose parser costs as much as the rest of reading a message.
fn message(body: &[u8]) -> Result<(records::MessageHeader, &[u8]), String> {
    let Some((head, data)) = body.split_first_chunk::<22>() else {
        return Err(format!(
            "message record: {} bytes, shorter than its 22-byte header",
            body.len()
        ));
    };
    let u64_at = |i: usize| u64::from_le_bytes(head[i..i + 8].try_into().expect("eight bytes"));
    let header = records::MessageHeader {
        channel_id: u16::from_le_bytes([head[0], head[1]]),
        sequence: u32::from_le_bytes(head[2..6].try_into().expect("four bytes")),
        log_time: u64_at(6),
        publish_time: u64_at(14),
    };
    Ok((header, data))
}

/// Decodes chunks held whole in memory, keeping one decompression context across chunks (a
/// zstd context costs more to create than a recorder's 500 ms chunk costs to decompress) and
/// one buffer for what a chunk decompresses to.
#[derive(Default)]
struct ChunkDecoder {
    zstd: Option<zstd::bulk::Decompressor<'static>>,
    records: Vec<u8>,
}

impl ChunkDecoder {
    /// Walks the records of a chunk (`body`, the chunk record's body as in the file): the whole
    /// chunk is decompressed and checked against its size and CRC before the first record, each
    /// record framed inside what the chunk holds and its length prefixes checked
    /// ([`lengths::check`]) before `f` gets it (opcode, body) to parse. The first error, of the
    /// chunk or of `f`, ends the walk. Returns the chunk's header.
    fn records(
        &mut self,
        body: &[u8],
        mut f: impl FnMut(u8, &[u8]) -> Result<(), String>,
    ) -> Result<records::ChunkHeader, String> {
        lengths::check(op::CHUNK, body)?;
        let (header, data) = match mcap::parse_record(op::CHUNK, body) {
            Ok(Record::Chunk { header, data }) => (header, data),
            Ok(_) => return Err("not a chunk".into()),
            Err(e) => return Err(e.to_string()),
        };
        let size = usize::try_from(header.uncompressed_size)
            .ok()
            .filter(|n| *n <= MAX_RECORD_BYTES)
            .ok_or_else(|| {
                format!(
                    "chunk: its records claim {} bytes uncompressed, more than {MAX_RECORD_BYTES}",
                    header.uncompressed_size
                )
            })?;
        let records: &[u8] = match header.compression.as_str() {
            "" => &data,
            "zstd" => {
                let zstd = match &mut self.zstd {
                    Some(z) => z,
                    None => self
                        .zstd
                        .insert(zstd::bulk::Decompressor::new().map_err(|e| e.to_string())?),
                };
                self.records.clear();
                self.records.reserve(size);
                zstd.decompress_to_buffer(&data, &mut self.records)
                    .map_err(|e| format!("chunk: zstd: {e}"))?;
                &self.records
            }
            "lz4" => {
                self.records.clear();
                lz4::Decoder::new(&data[..])
                    .and_then(|d| d.take(size as u64 + 1).read_to_end(&mut self.records))
                    .map_err(|e| format!("chunk: lz4: {e}"))?;
                &self.records
            }
            other => return Err(format!("chunk: compression {other:?} is not supported")),
        };
        if records.len() != size {
            return Err(format!(
                "chunk: its records are {} bytes uncompressed, its header says {size}",
                records.len()
            ));
        }
        if header.uncompressed_crc != 0 {
            let calculated = crc32fast::hash(records);
            if calculated != header.uncompressed_crc {
                return Err(format!(
                    "chunk: CRC {calculated:#010x} of its records, its header says {:#010x}",
                    header.uncompressed_crc
                ));
            }
        }
        let mut rest = records;
        while let Some((head, after)) = rest.split_first_chunk::<9>() {
            let len = u64::from_le_bytes(head[1..].try_into().expect("eight bytes"));
            let Some(record) = usize::try_from(len).ok().and_then(|l| after.get(..l)) else {
                return Err(format!(
                    "chunk: a record inside claims {len} bytes, {} are left in the chunk",
                    after.len()
                ));
            };
            lengths::check(head[0], record)?;
            f(head[0], record)?;
            rest = &after[record.len()..];
        }
        if !rest.is_empty() {
            return Err(format!(
                "chunk: {} bytes after its last record are not a record",
                rest.len()
            ));
        }
        Ok(header)
    }
}

fn into_owned(r: Record<'_>) -> Record<'static> {
    match r {
        Record::Attachment { header, data, crc } => Record::Attachment {
            header,
            data: std::borrow::Cow::Owned(data.into_owned()),
            crc,
        },
        Record::Metadata(m) => Record::Metadata(m),
        Record::Schema { header, data } => Record::Schema {
            header,
            data: std::borrow::Cow::Owned(data.into_owned()),
        },
        Record::Channel(c) => Record::Channel(c),
        other => Record::Unknown {
            opcode: other.opcode(),
            data: std::borrow::Cow::Owned(Vec::new()),
        },
    }
}

/// What the forward scan collects.
#[derive(Default)]
struct Scan {
    index: Index,
    decoder: ChunkDecoder,
    damage: Vec<Damage>,
    messages_outside_chunks: bool,
    time: Option<(u64, u64)>,
    /// Where the data section ends (its data end record, or a footer without one).
    end: Option<u64>,
}

impl Scan {
    fn count(&mut self, channel: u16, t: u64) {
        let stats = self.index.stats.get_or_insert_default();
        stats.message_count += 1;
        *stats.channel_message_counts.entry(channel).or_insert(0) += 1;
        self.time = Some(match self.time {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
    }

    /// Checks a whole chunk (decompression, CRC, channels known) before taking anything from
    /// it, so a bad chunk is left out whole.
    fn chunk(&mut self, offset: u64, length: u64, body: &[u8]) -> Result<(), String> {
        let mut schemas = Vec::new();
        let mut channels = Vec::new();
        let mut messages: Vec<(u16, u64)> = Vec::new();
        let header = self.decoder.records(body, |opcode, data| {
            if opcode == op::MESSAGE {
                let (header, _) = message(data)?;
                messages.push((header.channel_id, header.log_time));
                return Ok(());
            }
            match mcap::parse_record(opcode, data).map_err(|e| e.to_string())? {
                Record::Schema { header, data } => schemas.push((header, data.into_owned())),
                Record::Channel(c) => channels.push(c),
                _ => {}
            }
            Ok(())
        })?;
        for (h, d) in schemas {
            self.index.add_schema(h, &d);
        }
        for c in channels {
            let id = c.id;
            if !self.index.add_channel(c) {
                return Err(format!("channel {id} names a schema not in the file"));
            }
        }
        if let Some((id, _)) = messages
            .iter()
            .find(|(id, _)| !self.index.channels.contains_key(id))
        {
            return Err(format!(
                "a message of channel {id}, which is not in the file"
            ));
        }
        for (id, t) in &messages {
            self.count(*id, *t);
        }
        if !messages.is_empty() {
            let mut ids: Vec<u16> = messages.iter().map(|(id, _)| *id).collect();
            ids.sort_unstable();
            ids.dedup();
            self.index.add_chunk(
                ChunkEntry {
                    start_time: header.message_start_time,
                    end_time: header.message_end_time,
                    offset,
                    length,
                    set: ANY_CHANNEL,
                },
                Some(ids),
            );
        }
        Ok(())
    }

    fn into_file(mut self, path: &Path, len: u64) -> McapFile {
        let stats = self.index.stats.get_or_insert_default();
        if let Some((a, b)) = self.time {
            stats.message_start_time = a;
            stats.message_end_time = b;
        }
        stats.chunk_count = self.index.chunks.entries.len() as u32;
        stats.channel_count = self.index.channels.len() as u32;
        stats.schema_count = self.index.schemas.len() as u16;
        let layout = if self.messages_outside_chunks {
            Layout::Linear
        } else {
            Layout::Scanned
        };
        let linear_end = self
            .damage
            .iter()
            .find(|d| d.stopped)
            .map(|d| d.offset)
            .or(self.end);
        self.index
            .into_file(path, len, layout, self.damage, linear_end)
    }
}

/// Reads the file from the start, indexing its chunks, up to the first record it cannot frame.
fn scan(path: &Path, mut file: File, len: u64) -> Result<McapFile, LogError> {
    file.seek(SeekFrom::Start(0)).map_err(io_err(path))?;
    let mut file = BufReader::with_capacity(READ_BUFFER, file);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_emit_chunks(true)
            .with_skip_end_magic(true)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    let mut scan = Scan::default();
    // Offset of the next record: the magic, then records of 1 + 8 + body bytes.
    let mut pos = MAGIC.len() as u64;
    let mut finished = false;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) => {
                let reason = match e {
                    mcap::McapError::UnexpectedEof => {
                        "the file ends inside a record (truncated)".to_string()
                    }
                    other => other.to_string(),
                };
                scan.damage.push(Damage {
                    offset: pos,
                    reason,
                    stopped: true,
                });
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(n) => {
                let got = file.read(reader.insert(n)).map_err(io_err(path))?;
                reader.notify_read(got);
            }
            LinearReadEvent::Record { opcode, data } => {
                let at = pos;
                let length = 9 + data.len() as u64;
                pos += length;
                if opcode == op::CHUNK {
                    if let Err(reason) = scan.chunk(at, length, data) {
                        scan.damage.push(Damage {
                            offset: at,
                            reason,
                            stopped: false,
                        });
                    }
                    continue;
                }
                if opcode == op::DATA_END {
                    // The data section is whole; the summary after it is not needed.
                    finished = true;
                    scan.end = Some(at);
                    break;
                }
                let record = match lengths::check(opcode, data)
                    .and_then(|()| mcap::parse_record(opcode, data).map_err(|e| e.to_string()))
                {
                    Ok(r) => r,
                    Err(reason) => {
                        scan.damage.push(Damage {
                            offset: at,
                            reason,
                            stopped: true,
                        });
                        break;
                    }
                };
                match record {
                    Record::Schema { header, data } => scan.index.add_schema(header, &data),
                    Record::Channel(c) => {
                        let id = c.id;
                        if !scan.index.add_channel(c) {
                            scan.damage.push(Damage {
                                offset: at,
                                reason: format!("channel {id} names a schema not in the file"),
                                stopped: true,
                            });
                            break;
                        }
                    }
                    Record::Message { header, .. } => {
                        if !scan.index.channels.contains_key(&header.channel_id) {
                            scan.damage.push(Damage {
                                offset: at,
                                reason: format!(
                                    "a message of channel {}, which is not in the file",
                                    header.channel_id
                                ),
                                stopped: true,
                            });
                            break;
                        }
                        scan.messages_outside_chunks = true;
                        scan.count(header.channel_id, header.log_time);
                    }
                    Record::Attachment { header, data, .. } => {
                        scan.index.attachments.push(records::AttachmentIndex {
                            offset: at,
                            length,
                            log_time: header.log_time,
                            create_time: header.create_time,
                            data_size: data.len() as u64,
                            name: header.name,
                            media_type: header.media_type,
                        });
                        scan.index.stats.get_or_insert_default().attachment_count += 1;
                    }
                    Record::Metadata(m) => {
                        scan.index.metadata.push(records::MetadataIndex {
                            offset: at,
                            length,
                            name: m.name,
                        });
                        scan.index.stats.get_or_insert_default().metadata_count += 1;
                    }
                    Record::Footer(_) => {
                        finished = true;
                        scan.end = Some(at);
                        break;
                    }
                    _ => {}
                }
            }
        }
    }
    if !finished && !scan.damage.iter().any(|d| d.stopped) {
        // Cut between two records: what the writer wrote after is lost all the same.
        scan.damage.push(Damage {
            offset: pos,
            reason: "the file ends without its data end record (truncated)".into(),
            stopped: true,
        });
    }
    Ok(scan.into_file(path, len))
}

/// A read in log-time order from a file's index (see [`McapFile::messages`]).
struct Indexed {
    file: File,
    chunks: Arc<Chunks>,
    /// The next chunk of `chunks.entries` to read: one that can hold a wanted message, those
    /// before it that cannot passed over once (or the end).
    next: usize,
    /// By channel id, whether its messages are wanted (all are when `None`).
    wanted: Option<Vec<bool>>,
    start: u64,
    end: Option<u64>,
    /// The chunks read whose messages are not all delivered, the earliest next message on top.
    loaded: BinaryHeap<Loaded>,
    /// The emptied list of the chunk delivered last, kept for the next chunk's messages.
    spare: Vec<Message>,
}

impl Indexed {
    /// `ix` with `next` on the first chunk to read.
    fn new(ix: Indexed) -> Box<Indexed> {
        let mut ix = Box::new(ix);
        ix.pass_from(0);
        ix
    }

    fn wants(&self, channel: u16) -> bool {
        self.wanted
            .as_ref()
            .is_none_or(|w| w.get(usize::from(channel)).is_some_and(|w| *w))
    }

    fn in_range(&self, t: u64) -> bool {
        t >= self.start && self.end.is_none_or(|e| t < e)
    }

    /// Sets `next` to the first chunk from `from` on that can hold a wanted message.
    fn pass_from(&mut self, from: usize) {
        self.next = from;
        while let Some(c) = self.chunks.entries.get(self.next) {
            if self.end.is_some_and(|e| c.start_time >= e) {
                // Chunks are in order of their first message: none after can be in range.
                self.next = self.chunks.entries.len();
                return;
            }
            if c.end_time >= self.start && self.chunks.may_hold(c, |id| self.wants(id)) {
                return;
            }
            self.next += 1;
        }
    }
}

/// The messages of a chunk still to deliver, the next one last.
struct Loaded {
    /// Where the chunk lies in the file: ties in log time go to the first.
    offset: u64,
    rest: Vec<Message>,
}

impl Loaded {
    fn head(&self) -> (u64, u64) {
        let t = self.rest.last().map_or(u64::MAX, |m| m.log_time);
        (t, self.offset)
    }
}

impl PartialEq for Loaded {
    fn eq(&self, other: &Self) -> bool {
        self.head() == other.head()
    }
}

impl Eq for Loaded {}

impl PartialOrd for Loaded {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Loaded {
    /// Reversed: the heap's top is the chunk with the earliest next message.
    fn cmp(&self, other: &Self) -> Ordering {
        other.head().cmp(&self.head())
    }
}

enum Mode {
    Indexed(Box<Indexed>),
    /// Top-level records in file order: messages, and chunks walked by [`ChunkDecoder`] (the
    /// scan at open checked every record before `end`; nothing but messages is parsed again).
    Linear {
        reader: Box<LinearReader>,
        file: BufReader<File>,
        opts: ReadOptions,
        /// Bytes given to the reader so far.
        pos: u64,
        /// Offset of the next record.
        record: u64,
        /// Where the scan stopped (the damage, or the end of the data section): no bytes past it
        /// are read.
        end: u64,
        /// Chunks the scan left out (damaged).
        skipped: BTreeSet<u64>,
        /// Messages of the chunk read last, not yet returned.
        queue: VecDeque<Message>,
    },
    Done,
}

/// A file's channels by id, for the lookup of every message read: a table indexed by the id.
struct ChannelTable(Vec<Option<Arc<ChannelInfo>>>);

impl ChannelTable {
    fn new(channels: &BTreeMap<u16, Arc<ChannelInfo>>) -> ChannelTable {
        let len = channels
            .keys()
            .next_back()
            .map_or(0, |id| usize::from(*id) + 1);
        let mut table = vec![None; len];
        for (id, c) in channels {
            table[usize::from(*id)] = Some(c.clone());
        }
        ChannelTable(table)
    }

    fn get(&self, id: u16) -> Option<&Arc<ChannelInfo>> {
        self.0.get(usize::from(id))?.as_ref()
    }
}

/// The messages of one file, streamed (see [`McapFile::messages`]).
pub struct Messages {
    path: PathBuf,
    channels: ChannelTable,
    mode: Mode,
    buf: Vec<u8>,
    decoder: ChunkDecoder,
    bytes_read: u64,
    damage: Option<Damage>,
    /// Offset of the chunk data read last (where damage met while reading lies).
    last_chunk: u64,
}

impl Messages {
    /// Bytes read from the file so far (a seek reads only from the chunks it needs).
    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    /// Damage met while reading (a chunk that the index points at but that does not read, at
    /// the chunk's offset): no chunk after it is read; what was read before it is delivered.
    pub fn damage(&self) -> Option<&Damage> {
        self.damage.as_ref()
    }

    fn next_message(&mut self) -> Result<Option<Message>, LogError> {
        loop {
            match &mut self.mode {
                Mode::Done => return Ok(None),
                Mode::Indexed(ix) => {
                    let next = ix.chunks.entries.get(ix.next).copied();
                    let head = ix.loaded.peek().map(|l| l.head().0);
                    // A chunk is read once the stream reaches its first message, so that one
                    // that overlaps the chunks before it merges with them in log-time order.
                    if let Some(chunk) = next.filter(|c| head.is_none_or(|t| c.start_time <= t)) {
                        ix.pass_from(ix.next + 1);
                        self.last_chunk = chunk.offset;
                        let body = read_chunk(&mut ix.file, &chunk, &mut self.buf, &self.path)?;
                        self.bytes_read += chunk.length;
                        let channels = &self.channels;
                        let mut rest = std::mem::take(&mut ix.spare);
                        let read = self.decoder.records(body, |opcode, data| {
                            if opcode != op::MESSAGE {
                                return Ok(());
                            }
                            let (header, data) = message(data)?;
                            if ix.in_range(header.log_time)
                                && ix.wants(header.channel_id)
                                && let Some(channel) = channels.get(header.channel_id)
                            {
                                rest.push(Message::of(channel, &header, data));
                            }
                            Ok(())
                        });
                        match read {
                            Ok(_) if !rest.is_empty() => {
                                // Stable: messages logged at the same time stay in file order.
                                if !rest.is_sorted_by_key(|m| m.log_time) {
                                    rest.sort_by_key(|m| m.log_time);
                                }
                                rest.reverse();
                                ix.loaded.push(Loaded {
                                    offset: chunk.offset,
                                    rest,
                                });
                            }
                            Ok(_) => {}
                            Err(reason) => {
                                // What was read before it is still delivered; no chunk after.
                                self.damage = Some(Damage {
                                    offset: chunk.offset,
                                    reason,
                                    stopped: true,
                                });
                                ix.next = ix.chunks.entries.len();
                            }
                        }
                        continue;
                    }
                    let Some(mut top) = ix.loaded.peek_mut() else {
                        self.mode = Mode::Done;
                        return Ok(None);
                    };
                    let m = top.rest.pop();
                    if top.rest.is_empty() {
                        ix.spare = PeekMut::pop(top).rest;
                    }
                    return Ok(m);
                }
                Mode::Linear {
                    reader,
                    file,
                    opts,
                    pos,
                    record,
                    end,
                    skipped,
                    queue,
                } => {
                    if let Some(m) = queue.pop_front() {
                        return Ok(Some(m));
                    }
                    let failed = match reader.next_event() {
                        None => return Ok(None),
                        Some(Err(e)) => Some((*record, e.to_string())),
                        Some(Ok(LinearReadEvent::ReadRequest(n))) => {
                            let n = n
                                .min(READ_BUFFER)
                                .min(usize::try_from(end.saturating_sub(*pos)).unwrap_or(n));
                            let got = if n == 0 {
                                0
                            } else {
                                file.read(reader.insert(n)).map_err(io_err(&self.path))?
                            };
                            reader.notify_read(got);
                            *pos += got as u64;
                            self.bytes_read += got as u64;
                            None
                        }
                        Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                            let at = *record;
                            *record += 9 + data.len() as u64;
                            let channels = &self.channels;
                            let decoder = &mut self.decoder;
                            let mut take = |header: records::MessageHeader, data: &[u8]| {
                                if let Some(channel) = channels.get(header.channel_id)
                                    && opts.wants(&channel.topic, header.log_time)
                                {
                                    queue.push_back(Message::of(channel, &header, data));
                                }
                            };
                            match opcode {
                                op::MESSAGE => match message(data) {
                                    Ok((header, data)) => {
                                        take(header, data);
                                        None
                                    }
                                    Err(reason) => Some((at, reason)),
                                },
                                op::CHUNK if !skipped.contains(&at) => decoder
                                    .records(data, |opcode, data| {
                                        if opcode == op::MESSAGE {
                                            let (header, data) = message(data)?;
                                            take(header, data);
                                        }
                                        Ok(())
                                    })
                                    .err()
                                    .map(|reason| (at, reason)),
                                _ => None,
                            }
                        }
                    };
                    if let Some((offset, reason)) = failed {
                        // Damage the scan at open did not see (the file changed since?).
                        self.damage = Some(Damage {
                            offset,
                            reason,
                            stopped: true,
                        });
                        self.mode = Mode::Done;
                        return Ok(None);
                    }
                }
            }
        }
    }
}

impl Iterator for Messages {
    type Item = Result<Message, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self.next_message() {
            Ok(Some(m)) => Some(Ok(m)),
            Ok(None) => None,
            Err(e) => {
                self.mode = Mode::Done;
                Some(Err(e))
            }
        }
    }
}

/// Several files read as one recording: a gateway's rotated files, or every MCAP file of a
/// folder, merged in log-time order.
#[derive(Debug)]
pub struct Recording {
    files: Vec<McapFile>,
}

impl Recording {
    /// Opens every file named; a folder stands for every MCAP file in it (recognised by its
    /// magic, not its name), in name order.
    pub fn open(paths: &[PathBuf]) -> Result<Recording, LogError> {
        let mut files = Vec::new();
        for p in expand(paths)? {
            files.push(McapFile::open(&p)?);
        }
        if files.is_empty() {
            return Err(LogError::NoLogs {
                paths: paths.to_vec(),
            });
        }
        // By first message: the merge opens a file only when the recording reaches it.
        files.sort_by_key(|f| f.time_range().map(|r| r.0).unwrap_or(u64::MAX));
        Ok(Recording { files })
    }

    /// One recording of already opened files.
    pub fn from_files(mut files: Vec<McapFile>) -> Recording {
        files.sort_by_key(|f| f.time_range().map(|r| r.0).unwrap_or(u64::MAX));
        Recording { files }
    }

    /// The files, by first message.
    pub fn files(&self) -> &[McapFile] {
        &self.files
    }

    /// Messages in all files.
    pub fn message_count(&self) -> u64 {
        self.files.iter().map(|f| f.message_count()).sum()
    }

    /// First and last log time over all files.
    pub fn time_range(&self) -> Option<(u64, u64)> {
        self.files
            .iter()
            .filter_map(|f| f.time_range())
            .reduce(|a, b| (a.0.min(b.0), a.1.max(b.1)))
    }

    /// Every topic of every file.
    pub fn topics(&self) -> BTreeSet<String> {
        self.files
            .iter()
            .flat_map(|f| f.channels().values().map(|c| c.topic.clone()))
            .collect()
    }

    /// The messages chosen by `opts`, merged across files in log-time order (ties in file
    /// order).
    pub fn messages(&self, opts: &ReadOptions) -> Result<Merged<'_>, LogError> {
        Ok(Merged {
            recording: self,
            opts: opts.clone(),
            next_file: 0,
            streams: Vec::new(),
            heap: BinaryHeap::new(),
            damage: Vec::new(),
        })
    }

    /// The latest message of each topic before `t` over all files (see
    /// [`McapFile::latest_before`]), in log-time order.
    pub fn latest_before(
        &self,
        t: u64,
        topics: Option<&BTreeSet<String>>,
    ) -> Result<Vec<Message>, LogError> {
        let mut best: BTreeMap<String, Message> = BTreeMap::new();
        for f in &self.files {
            if f.time_range().is_none_or(|(start, _)| start >= t) {
                continue;
            }
            for m in f.latest_before(t, topics)? {
                match best.get(&m.channel.topic) {
                    Some(b) if b.log_time > m.log_time => {}
                    _ => {
                        best.insert(m.channel.topic.clone(), m);
                    }
                }
            }
        }
        let mut v: Vec<Message> = best.into_values().collect();
        v.sort_by_key(|m| m.log_time);
        Ok(v)
    }
}

/// The files named, folders expanded to the MCAP files in them (by content), in name order.
pub fn expand(paths: &[PathBuf]) -> Result<Vec<PathBuf>, LogError> {
    let mut out = Vec::new();
    for p in paths {
        let meta = std::fs::metadata(p).map_err(io_err(p))?;
        if meta.is_dir() {
            let mut inside = Vec::new();
            for e in std::fs::read_dir(p).map_err(io_err(p))? {
                let e = e.map_err(io_err(p))?;
                let path = e.path();
                if path.is_file() && starts_with_magic(&path) {
                    inside.push(path);
                }
            }
            inside.sort();
            out.extend(inside);
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}

fn starts_with_magic(path: &Path) -> bool {
    let mut head = [0u8; 8];
    File::open(path)
        .and_then(|mut f| read_up_to(&mut f, &mut head))
        .is_ok_and(|n| is_mcap(&head[..n]))
}

/// The messages of a [`Recording`], merged.
pub struct Merged<'r> {
    recording: &'r Recording,
    opts: ReadOptions,
    next_file: usize,
    /// Each open file's stream and the message at its head.
    streams: Vec<(Messages, Option<Message>)>,
    /// (log time of the head, stream): one entry per stream with a head.
    heap: BinaryHeap<Reverse<(u64, usize)>>,
    damage: Vec<(PathBuf, Damage)>,
}

impl Merged<'_> {
    /// Damage met while reading, by file.
    pub fn damage(&self) -> &[(PathBuf, Damage)] {
        &self.damage
    }

    /// Bytes read from all files so far.
    pub fn bytes_read(&self) -> u64 {
        self.streams.iter().map(|(s, _)| s.bytes_read()).sum()
    }

    /// Opens the files whose first message is not after the earliest head.
    fn open_due(&mut self) -> Result<(), LogError> {
        let files = self.recording.files();
        while let Some(f) = files.get(self.next_file) {
            let Some((first, last)) = f.time_range() else {
                // Files without messages are sorted last.
                self.next_file = files.len();
                break;
            };
            let due = match self.heap.peek() {
                None => true,
                Some(Reverse((t, _))) => first <= *t,
            };
            if !due {
                break;
            }
            self.next_file += 1;
            if self.opts.end.is_some_and(|e| first >= e)
                || self.opts.start.is_some_and(|s| last < s)
            {
                continue;
            }
            let mut s = f.messages(&self.opts)?;
            let head = s.next().transpose()?;
            let idx = self.streams.len();
            if let Some(m) = &head {
                self.heap.push(Reverse((m.log_time, idx)));
            } else if let Some(d) = s.damage() {
                self.damage.push((f.path().to_owned(), d.clone()));
            }
            self.streams.push((s, head));
        }
        Ok(())
    }

    fn next_message(&mut self) -> Result<Option<Message>, LogError> {
        self.open_due()?;
        let Some(Reverse((_, idx))) = self.heap.pop() else {
            return Ok(None);
        };
        let (stream, head) = &mut self.streams[idx];
        let next = stream.next().transpose()?;
        let m = std::mem::replace(head, next);
        match head {
            Some(n) => self.heap.push(Reverse((n.log_time, idx))),
            None => {
                if let Some(d) = stream.damage() {
                    self.damage.push((stream.path.clone(), d.clone()));
                }
            }
        }
        Ok(m)
    }
}

impl Iterator for Merged<'_> {
    type Item = Result<Message, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_message().transpose()
    }
}

/// What [`copy`] wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Copied {
    /// Messages written.
    pub messages: u64,
    /// Channels written.
    pub channels: usize,
    /// Attachments written (the same attachment in several files once).
    pub attachments: usize,
    /// Metadata records written (by name, the first of each).
    pub metadata: usize,
}

/// Writes the messages of `rec` chosen by `opts` to a new MCAP file at `out` (complete, with
/// summary and indexes), with the channels and schemas they use, every attachment and metadata
/// record once. Channels of several files with the same topic, encoding and schema become one.
pub fn copy(rec: &Recording, opts: &ReadOptions, out: &Path) -> Result<Copied, LogError> {
    let out_err = |source| LogError::Mcap {
        path: out.to_owned(),
        source,
    };
    let file = File::create(out).map_err(io_err(out))?;
    let mut w = mcap::WriteOptions::new()
        .profile("")
        .library(concat!("salvage-hil/", env!("CARGO_PKG_VERSION")))
        .chunk_size(Some(crate::writer::CHUNK_SIZE))
        .create(std::io::BufWriter::new(file))
        .map_err(out_err)?;
    let mut got = Copied::default();
    let mut seen_attachments = BTreeSet::new();
    let mut seen_metadata = BTreeSet::new();
    for f in rec.files() {
        for (name, media_type, data) in f.attachments()? {
            if seen_attachments.insert((name.clone(), media_type.clone(), data.clone())) {
                w.attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name,
                    media_type,
                    data: std::borrow::Cow::Owned(data),
                })
                .map_err(out_err)?;
                got.attachments += 1;
            }
        }
        for (name, entries) in f.metadata()? {
            if seen_metadata.insert(name.clone()) {
                w.write_metadata(&records::Metadata {
                    name,
                    metadata: entries,
                })
                .map_err(out_err)?;
                got.metadata += 1;
            }
        }
    }
    type Key = (String, String, Option<(String, String, Vec<u8>)>);
    let mut ids: HashMap<Key, u16> = HashMap::new();
    let mut by_ptr: HashMap<*const ChannelInfo, u16> = HashMap::new();
    let mut seq: HashMap<u16, u32> = HashMap::new();
    let mut stream = rec.messages(opts)?;
    for m in stream.by_ref() {
        let m = m?;
        let ptr = Arc::as_ptr(&m.channel);
        let id = match by_ptr.get(&ptr) {
            Some(id) => *id,
            None => {
                let c = &m.channel;
                let key: Key = (
                    c.topic.clone(),
                    c.message_encoding.clone(),
                    c.schema
                        .as_ref()
                        .map(|s| (s.name.clone(), s.encoding.clone(), s.data.clone())),
                );
                let id = match ids.get(&key) {
                    Some(id) => *id,
                    None => {
                        let schema_id = match &c.schema {
                            Some(s) => w
                                .add_schema(&s.name, &s.encoding, &s.data)
                                .map_err(out_err)?,
                            None => 0,
                        };
                        let id = w
                            .add_channel(schema_id, &c.topic, &c.message_encoding, &c.metadata)
                            .map_err(out_err)?;
                        ids.insert(key, id);
                        got.channels += 1;
                        id
                    }
                };
                by_ptr.insert(ptr, id);
                id
            }
        };
        let s = seq.entry(id).or_insert(0);
        *s = s.wrapping_add(1);
        w.write_to_known_channel(
            &records::MessageHeader {
                channel_id: id,
                sequence: *s,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &m.data,
        )
        .map_err(out_err)?;
        got.messages += 1;
    }
    w.finish().map_err(out_err)?;
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::JsonLog;

    /// The index costs one entry a chunk whatever its channels: chunks with the same channels
    /// share one set, from a summary as from the scan of a file without one.
    #[test]
    fn chunks_with_the_same_channels_share_one_set() {
        assert_eq!(std::mem::size_of::<ChunkEntry>(), 40);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("many.mcap");
        let mut log = JsonLog::create(&path).unwrap();
        let ids: Vec<_> = (0..14)
            .map(|k| {
                log.raw_channel(&format!("/c{k}"), "bytes", BTreeMap::new())
                    .unwrap()
            })
            .collect();
        for chunk in 0..500u64 {
            // Every chunk holds all 14 channels but every tenth, which holds the first only.
            let on = if chunk % 10 == 9 { &ids[..1] } else { &ids[..] };
            for (k, ch) in on.iter().enumerate() {
                let t = chunk * 1_000_000 + k as u64;
                log.write_bytes(*ch, t, t, b"x").unwrap();
            }
            log.flush().unwrap();
        }
        log.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() - 64]).unwrap();
        for (file, layout) in [(&path, Layout::Indexed), (&cut, Layout::Scanned)] {
            let f = McapFile::open(file).unwrap();
            assert_eq!(f.layout(), layout);
            assert_eq!(f.chunks.entries.len(), 500, "{layout:?}");
            let mut sets: Vec<usize> = f.chunks.sets.iter().map(|s| s.len()).collect();
            sets.sort();
            assert_eq!(sets, [1, 14], "{layout:?}");
        }
    }
}
