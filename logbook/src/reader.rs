//! Streaming reads of MCAP files, whatever their size: memory stays bounded by a few chunks.
//!
//! [`McapFile::open`] reads only the summary of a complete file (its chunk indexes, channels,
//! statistics, attachment and metadata indexes). A file without a usable summary (a writer
//! killed by a power loss, a disk that filled, a writer that keeps no index) is read once by a
//! forward scan that rebuilds the same summary in memory: every chunk is decompressed and
//! checked, a chunk that fails its check is left out and said so, and the scan stops at the
//! first record it cannot frame (a truncated file), saying at which byte offset and how many
//! messages it kept. From then on both kinds of file read alike.
//!
//! [`McapFile::messages`] streams in log-time order through the `mcap` crate's sans-IO
//! [`IndexedReader`]: a start time skips every chunk that ends before it without reading it.
//! [`McapFile::latest_before`] finds the latest message of each channel before a time from the
//! chunk indexes (which chunks hold which channel), decompressing only the chunks that can hold
//! an answer. [`Recording`] merges several files (a gateway's rotated files, or a folder) into
//! one recording in log-time order.
//!
//! No record reaches `mcap`'s parser before its length prefixes (strings, maps, byte arrays) are
//! checked against the record's own length (module `lengths`): the summary section before the
//! summary reader reads it, every record of the forward scan, and every record inside a chunk,
//! whose records this module walks itself (`chunk_records`). A record that fails is damage like
//! any other (a summary that fails is not used: the file is scanned).

mod lengths;

use crate::error::LogError;
use crate::logfile::TopicSchema;
use mcap::records::{self, Record, op};
use mcap::sans_io::indexed_reader::ReadOrder;
use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, LinearReadEvent, LinearReader,
    LinearReaderOptions, SummaryReadEvent, SummaryReader, SummaryReaderOptions,
};
use std::cmp::Reverse;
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

/// An MCAP file open for reading (only its summary in memory).
pub struct McapFile {
    path: PathBuf,
    len: u64,
    summary: mcap::Summary,
    layout: Layout,
    channels: BTreeMap<u16, Arc<ChannelInfo>>,
    damage: Vec<Damage>,
    messages: u64,
    /// For `Linear` files: where reading stops (the first damage), so later reads do not
    /// report it again as an error.
    linear_end: Option<u64>,
}

impl std::fmt::Debug for McapFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapFile")
            .field("path", &self.path)
            .field("layout", &self.layout)
            .field("messages", &self.messages)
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
        let summary = match read_summary(&mut file, len) {
            Ok(Some(s)) if summary_fits(&s, len) => Some(s),
            // No summary, a summary that does not parse or points outside the file: scan.
            _ => None,
        };
        let mut f = match summary {
            Some(s) if !s.chunk_indexes.is_empty() || total_messages(&s) == 0 => {
                let messages = total_messages(&s);
                McapFile {
                    path: path.to_owned(),
                    len,
                    summary: s,
                    layout: Layout::Indexed,
                    channels: BTreeMap::new(),
                    damage: Vec::new(),
                    messages,
                    linear_end: None,
                }
            }
            _ => scan(path, file, len)?,
        };
        f.channels = f
            .summary
            .channels
            .iter()
            .map(|(id, c)| (*id, Arc::new(channel_info(c))))
            .collect();
        Ok(f)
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
        self.messages == 0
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
        self.messages
    }

    /// Log time of the first and the last message, ns (`None` without messages).
    pub fn time_range(&self) -> Option<(u64, u64)> {
        match &self.summary.stats {
            Some(s) if self.messages > 0 => Some((s.message_start_time, s.message_end_time)),
            _ => None,
        }
    }

    /// Messages per channel id, when known (from the statistics or the scan).
    pub fn channel_message_counts(&self) -> BTreeMap<u16, u64> {
        self.summary
            .stats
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
        self.summary.chunk_indexes.len()
    }

    /// The attachments (name, media type, data), read from the file one at a time.
    pub fn attachments(&self) -> Result<Vec<(String, String, Vec<u8>)>, LogError> {
        let mut file = File::open(&self.path).map_err(io_err(&self.path))?;
        let mut out = Vec::new();
        for a in &self.summary.attachment_indexes {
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
        for m in &self.summary.metadata_indexes {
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

    /// Streams the messages chosen by `opts` in log-time order (file order for a
    /// [`Layout::Linear`] file). Chunks outside the time range are not read.
    pub fn messages(&self, opts: &ReadOptions) -> Result<Messages, LogError> {
        let file = File::open(&self.path).map_err(io_err(&self.path))?;
        let mode = match self.layout {
            Layout::Indexed | Layout::Scanned => {
                let mut o = IndexedReaderOptions::new()
                    .with_order(ReadOrder::LogTime)
                    .with_record_length_limit(MAX_RECORD_BYTES);
                if let Some(s) = opts.start {
                    o = o.starting_at(s);
                }
                if let Some(e) = opts.end {
                    o = o.ending_before(e);
                }
                if let Some(t) = &opts.topics {
                    o = o.include_topics(t.iter().cloned());
                }
                let reader = IndexedReader::new_with_options(&self.summary, o)
                    .map_err(mcap_err(&self.path))?;
                Mode::Indexed { reader, file }
            }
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
        let mut chunks: Vec<&records::ChunkIndex> = self
            .summary
            .chunk_indexes
            .iter()
            .filter(|c| c.message_start_time < t)
            .collect();
        // Newest end first: once a channel's best is at or after the end of every chunk left,
        // nothing left can beat it.
        chunks.sort_by_key(|c| Reverse((c.message_end_time, c.chunk_start_offset)));
        let mut pending = wanted.clone();
        let mut file = File::open(&self.path).map_err(io_err(&self.path))?;
        let mut buf = Vec::new();
        for chunk in chunks {
            pending.retain(|id| {
                best.get(id)
                    .is_none_or(|m| m.log_time < chunk.message_end_time.min(t))
            });
            if pending.is_empty() {
                break;
            }
            let may_hold = chunk.message_index_offsets.is_empty()
                || pending
                    .iter()
                    .any(|id| chunk.message_index_offsets.contains_key(id));
            if !may_hold {
                continue;
            }
            let body = read_chunk(&mut file, chunk, &mut buf, &self.path)?;
            chunk_records(body, |opcode, data| {
                if let Record::Message { header, data } =
                    mcap::parse_record(opcode, data).map_err(|e| e.to_string())?
                    && header.log_time < t
                    && pending.contains(&header.channel_id)
                    && best
                        .get(&header.channel_id)
                        .is_none_or(|m| m.log_time <= header.log_time)
                    && let Some(channel) = self.channels.get(&header.channel_id)
                {
                    best.insert(
                        header.channel_id,
                        Message {
                            channel: channel.clone(),
                            sequence: header.sequence,
                            log_time: header.log_time,
                            publish_time: header.publish_time,
                            data: data.into_owned(),
                        },
                    );
                }
                Ok(())
            })
            .map_err(|reason| LogError::Damaged {
                path: self.path.clone(),
                offset: chunk.chunk_start_offset,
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

fn total_messages(s: &mcap::Summary) -> u64 {
    s.stats.as_ref().map(|s| s.message_count).unwrap_or(0)
}

fn summary_fits(s: &mcap::Summary, len: u64) -> bool {
    let fits = |off: u64, l: u64| off.checked_add(l).is_some_and(|end| end <= len);
    s.chunk_indexes
        .iter()
        .all(|c| fits(c.chunk_start_offset, c.chunk_length))
        && s.attachment_indexes
            .iter()
            .all(|a| fits(a.offset, a.length))
        && s.metadata_indexes.iter().all(|m| fits(m.offset, m.length))
        && (s.stats.is_some() || s.chunk_indexes.is_empty())
}

fn channel_info(c: &mcap::Channel<'static>) -> ChannelInfo {
    ChannelInfo {
        id: c.id,
        topic: c.topic.clone(),
        message_encoding: c.message_encoding.clone(),
        metadata: c.metadata.clone(),
        schema: c.schema.as_ref().map(|s| {
            Arc::new(TopicSchema {
                name: s.name.clone(),
                encoding: s.encoding.clone(),
                data: s.data.to_vec(),
            })
        }),
    }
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

fn read_summary(file: &mut File, len: u64) -> Result<Option<mcap::Summary>, mcap::McapError> {
    if !summary_lengths_fit(file, len)? {
        return Ok(None);
    }
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(len)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let got = file.read(reader.insert(n))?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

/// Whether every record of the summary section passes [`lengths::check`], so that `mcap`'s
/// summary reader can parse them: the records are framed from the footer's summary start as that
/// reader frames them, up to the footer. A file too short for a footer, without a summary, or
/// with a record that cannot be framed (too long, past the end) passes: the summary reader
/// refuses those itself without parsing them.
fn summary_lengths_fit(file: &mut File, len: u64) -> std::io::Result<bool> {
    // Footer record (opcode, length, summary start, summary offset start, CRC), end magic.
    const FOOTER_AND_MAGIC: u64 = 1 + 8 + 8 + 8 + 4 + 8;
    if len < FOOTER_AND_MAGIC + MAGIC.len() as u64 {
        return Ok(true);
    }
    let mut footer = [0u8; 17];
    file.seek(SeekFrom::Start(len - FOOTER_AND_MAGIC))?;
    file.read_exact(&mut footer)?;
    let summary_start = u64::from_le_bytes(footer[9..17].try_into().expect("eight bytes"));
    if footer[0] != op::FOOTER || summary_start == 0 || summary_start > len {
        return Ok(true);
    }
    let mut pos = summary_start;
    file.seek(SeekFrom::Start(pos))?;
    let mut file = BufReader::with_capacity(READ_BUFFER, file);
    let mut body = Vec::new();
    loop {
        let mut head = [0u8; 9];
        if pos.checked_add(9).is_none_or(|end| end > len) {
            return Ok(true);
        }
        file.read_exact(&mut head)?;
        let opcode = head[0];
        let body_len = u64::from_le_bytes(head[1..].try_into().expect("eight bytes"));
        let fits = pos
            .checked_add(9)
            .and_then(|p| p.checked_add(body_len))
            .is_some_and(|end| end <= len);
        if opcode == op::FOOTER || !fits || body_len > MAX_RECORD_BYTES as u64 {
            return Ok(true);
        }
        if opcode == op::CHUNK {
            // The summary reader would parse the records inside; a summary holds no chunks.
            return Ok(false);
        }
        body.resize(body_len as usize, 0);
        file.read_exact(&mut body)?;
        if lengths::check(opcode, &body).is_err() {
            return Ok(false);
        }
        pos += 9 + body_len;
    }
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

/// Reads the chunk record `index` points at; returns its body.
fn read_chunk<'b>(
    file: &mut File,
    index: &records::ChunkIndex,
    buf: &'b mut Vec<u8>,
    path: &Path,
) -> Result<&'b [u8], LogError> {
    let Some(len) = usize::try_from(index.chunk_length)
        .ok()
        .filter(|l| *l >= 9 && *l <= MAX_RECORD_BYTES + 9)
    else {
        return Err(LogError::Mcap {
            path: path.to_owned(),
            source: mcap::McapError::ChunkTooLarge(index.chunk_length),
        });
    };
    buf.resize(len, 0);
    file.seek(SeekFrom::Start(index.chunk_start_offset))
        .map_err(io_err(path))?;
    file.read_exact(buf).map_err(io_err(path))?;
    Ok(&buf[9..])
}

/// Walks the records of a chunk (`body`, the chunk record's body as in the file): decompressed
/// and checked against its CRC by `mcap`'s sans-IO reader, each record's length prefixes
/// checked ([`lengths::check`]) before `f` gets it (opcode, body) to parse. The first error, of
/// the chunk or of `f`, ends the walk. Returns the chunk's header.
fn chunk_records(
    body: &[u8],
    mut f: impl FnMut(u8, &[u8]) -> Result<(), String>,
) -> Result<records::ChunkHeader, String> {
    lengths::check(op::CHUNK, body)?;
    let (header, compressed) = match mcap::parse_record(op::CHUNK, body) {
        Ok(Record::Chunk { header, data }) => (header, data.len()),
        Ok(_) => return Err("not a chunk".into()),
        Err(e) => return Err(e.to_string()),
    };
    // The header and the compressed records, without what pads the record after them: a
    // record inside the chunk that claims more than the chunk holds meets the end of the input.
    let used = 8 + 8 + 8 + 4 + 4 + header.compression.len() + 8 + compressed;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD_BYTES),
    );
    let input = reader.insert(9 + used);
    input[0] = op::CHUNK;
    input[1..9].copy_from_slice(&(used as u64).to_le_bytes());
    input[9..].copy_from_slice(&body[..used]);
    reader.notify_read(9 + used);
    loop {
        let mut at_end = false;
        match reader.next_event() {
            None => return Ok(header),
            Some(Err(e)) => return Err(e.to_string()),
            Some(Ok(LinearReadEvent::ReadRequest(_))) => at_end = true,
            Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                lengths::check(opcode, data)?;
                f(opcode, data)?;
            }
        }
        if at_end {
            reader.notify_read(0);
        }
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
    schemas: HashMap<u16, Arc<mcap::Schema<'static>>>,
    channels: HashMap<u16, Arc<mcap::Channel<'static>>>,
    stats: records::Statistics,
    chunks: Vec<records::ChunkIndex>,
    attachments: Vec<records::AttachmentIndex>,
    metadata: Vec<records::MetadataIndex>,
    damage: Vec<Damage>,
    messages_outside_chunks: bool,
    time: Option<(u64, u64)>,
    /// Where the data section ends (its data end record, or a footer without one).
    end: Option<u64>,
}

impl Scan {
    fn add_schema(&mut self, header: records::SchemaHeader, data: &[u8]) {
        if header.id == 0 {
            return;
        }
        self.schemas.entry(header.id).or_insert_with(|| {
            Arc::new(mcap::Schema {
                id: header.id,
                name: header.name,
                encoding: header.encoding,
                data: std::borrow::Cow::Owned(data.to_vec()),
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
            Arc::new(mcap::Channel {
                id: c.id,
                topic: c.topic,
                schema,
                message_encoding: c.message_encoding,
                metadata: c.metadata,
            })
        });
        true
    }

    fn count(&mut self, channel: u16, t: u64) {
        self.stats.message_count += 1;
        *self
            .stats
            .channel_message_counts
            .entry(channel)
            .or_insert(0) += 1;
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
        let header = chunk_records(body, |opcode, data| {
            match mcap::parse_record(opcode, data).map_err(|e| e.to_string())? {
                Record::Schema { header, data } => schemas.push((header, data.into_owned())),
                Record::Channel(c) => channels.push(c),
                Record::Message { header, .. } => {
                    messages.push((header.channel_id, header.log_time))
                }
                _ => {}
            }
            Ok(())
        })?;
        for (h, d) in schemas {
            self.add_schema(h, &d);
        }
        for c in channels {
            let id = c.id;
            if !self.add_channel(c) {
                return Err(format!("channel {id} names a schema not in the file"));
            }
        }
        if let Some((id, _)) = messages
            .iter()
            .find(|(id, _)| !self.channels.contains_key(id))
        {
            return Err(format!(
                "a message of channel {id}, which is not in the file"
            ));
        }
        let mut offsets = BTreeMap::new();
        for (id, t) in &messages {
            self.count(*id, *t);
            // Keys only: which channels the chunk holds (the offsets of its message index
            // records are not needed to read it).
            offsets.insert(*id, 0);
        }
        if !messages.is_empty() {
            self.chunks.push(records::ChunkIndex {
                message_start_time: header.message_start_time,
                message_end_time: header.message_end_time,
                chunk_start_offset: offset,
                chunk_length: length,
                message_index_offsets: offsets,
                message_index_length: 0,
                compression: header.compression,
                compressed_size: header.compressed_size,
                uncompressed_size: header.uncompressed_size,
            });
        }
        Ok(())
    }

    fn into_file(self, path: &Path, len: u64) -> McapFile {
        let mut stats = self.stats;
        if let Some((a, b)) = self.time {
            stats.message_start_time = a;
            stats.message_end_time = b;
        }
        stats.chunk_count = self.chunks.len() as u32;
        stats.channel_count = self.channels.len() as u32;
        stats.schema_count = self.schemas.len() as u16;
        let messages = stats.message_count;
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
        McapFile {
            path: path.to_owned(),
            len,
            summary: mcap::Summary {
                stats: Some(stats),
                channels: self.channels,
                schemas: self.schemas,
                chunk_indexes: self.chunks,
                attachment_indexes: self.attachments,
                metadata_indexes: self.metadata,
            },
            layout,
            channels: BTreeMap::new(),
            damage: self.damage,
            messages,
            linear_end,
        }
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
                    Record::Schema { header, data } => scan.add_schema(header, &data),
                    Record::Channel(c) => {
                        let id = c.id;
                        if !scan.add_channel(c) {
                            scan.damage.push(Damage {
                                offset: at,
                                reason: format!("channel {id} names a schema not in the file"),
                                stopped: true,
                            });
                            break;
                        }
                    }
                    Record::Message { header, .. } => {
                        if !scan.channels.contains_key(&header.channel_id) {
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
                        scan.attachments.push(records::AttachmentIndex {
                            offset: at,
                            length,
                            log_time: header.log_time,
                            create_time: header.create_time,
                            data_size: data.len() as u64,
                            name: header.name,
                            media_type: header.media_type,
                        });
                        scan.stats.attachment_count += 1;
                    }
                    Record::Metadata(m) => {
                        scan.metadata.push(records::MetadataIndex {
                            offset: at,
                            length,
                            name: m.name,
                        });
                        scan.stats.metadata_count += 1;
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

enum Mode {
    Indexed {
        reader: IndexedReader,
        file: File,
    },
    /// Top-level records in file order: messages, and chunks walked by [`chunk_records`] (the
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

    /// Damage met while reading (a chunk that the index points at but that does not read);
    /// reading stops there.
    pub fn damage(&self) -> Option<&Damage> {
        self.damage.as_ref()
    }

    fn next_message(&mut self) -> Result<Option<Message>, LogError> {
        loop {
            match &mut self.mode {
                Mode::Done => return Ok(None),
                Mode::Indexed { reader, file } => {
                    let request = match reader.next_event() {
                        None => return Ok(None),
                        Some(Err(e)) => {
                            self.damage = Some(Damage {
                                offset: self.last_chunk,
                                reason: e.to_string(),
                                stopped: true,
                            });
                            self.mode = Mode::Done;
                            return Ok(None);
                        }
                        Some(Ok(IndexedReadEvent::Message { header, data })) => {
                            let Some(channel) = self.channels.get(header.channel_id) else {
                                continue;
                            };
                            return Ok(Some(Message {
                                channel: channel.clone(),
                                sequence: header.sequence,
                                log_time: header.log_time,
                                publish_time: header.publish_time,
                                data: data.to_vec(),
                            }));
                        }
                        Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => {
                            (offset, length)
                        }
                    };
                    let (offset, length) = request;
                    self.last_chunk = offset;
                    self.buf.resize(length, 0);
                    file.seek(SeekFrom::Start(offset))
                        .map_err(io_err(&self.path))?;
                    file.read_exact(&mut self.buf).map_err(io_err(&self.path))?;
                    self.bytes_read += length as u64;
                    if let Err(e) = reader.insert_chunk_record_data(offset, &self.buf) {
                        self.damage = Some(Damage {
                            offset,
                            reason: e.to_string(),
                            stopped: true,
                        });
                        self.mode = Mode::Done;
                        return Ok(None);
                    }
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
                            let mut take = |header: records::MessageHeader, data: &[u8]| {
                                if let Some(channel) = channels.get(header.channel_id)
                                    && opts.wants(&channel.topic, header.log_time)
                                {
                                    queue.push_back(Message {
                                        channel: channel.clone(),
                                        sequence: header.sequence,
                                        log_time: header.log_time,
                                        publish_time: header.publish_time,
                                        data: data.to_vec(),
                                    });
                                }
                            };
                            match opcode {
                                op::MESSAGE => match mcap::parse_record(opcode, data) {
                                    Ok(Record::Message { header, data }) => {
                                        take(header, &data);
                                        None
                                    }
                                    Ok(_) => None,
                                    Err(e) => Some((at, e.to_string())),
                                },
                                op::CHUNK if !skipped.contains(&at) => {
                                    chunk_records(data, |opcode, data| {
                                        if opcode == op::MESSAGE
                                            && let Record::Message { header, data } =
                                                mcap::parse_record(opcode, data)
                                                    .map_err(|e| e.to_string())?
                                        {
                                            take(header, &data);
                                        }
                                        Ok(())
                                    })
                                    .err()
                                    .map(|reason| (at, reason))
                                }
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
