//! The controller board as the gateway tests play it, on a pty or a socket.

use protocols::mavlink::dialect::{self, salvage};
use protocols::mavlink::{
    Header, RawFrame, Scanner, Signer, SigningKey, Timestamp, Verdict, Verifier, Version,
};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;

/// `custom_mode` of the board's marker heartbeat: sent on demand, after which anything the
/// gateway routed earlier has already been written.
pub const MARKER: u32 = 0x4d41_524b;

pub fn now_us() -> u64 {
    gateway::now_ns() / 1000
}

pub fn encode(seq: u8, sysid: u8, compid: u8, m: &salvage::MavMessage) -> RawFrame {
    dialect::encode(Version::V2, Header { seq, sysid, compid }, m).unwrap()
}

pub fn heartbeat(seq: u8, sysid: u8, compid: u8, custom_mode: u32) -> RawFrame {
    encode(
        seq,
        sysid,
        compid,
        &salvage::MavMessage::HEARTBEAT(salvage::HEARTBEAT_DATA {
            custom_mode,
            ..Default::default()
        }),
    )
}

/// The board's `COMMAND_ACK` accepting `command`, addressed to the gateway (245/190).
pub fn ack(seq: u8, command: salvage::MavCmd) -> RawFrame {
    encode(
        seq,
        1,
        1,
        &salvage::MavMessage::COMMAND_ACK(salvage::COMMAND_ACK_DATA {
            command,
            result: salvage::MavResult::MAV_RESULT_ACCEPTED,
            target_system: 245,
            target_component: 190,
            ..Default::default()
        }),
    )
}

/// A ground station's (255/190) `COMMAND_LONG` arming the board.
pub fn arm_command(seq: u8) -> RawFrame {
    encode(
        seq,
        255,
        190,
        &salvage::MavMessage::COMMAND_LONG(salvage::COMMAND_LONG_DATA {
            command: salvage::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    )
}

/// The board as the test plays it: heartbeats (sysid 1, compid 1) every 50 ms, signed with
/// `key` when it has one; frames given to `send` written as they are; every frame received
/// kept with the verdict of the board's own verifier (with a key). A `MAV_CMD_SALVAGE_START`
/// is answered with an ACK (signed with the key) when `answer` is set and, with a key, only
/// when the command's signature checks out, as a real signed board does.
/// What the board received, with its verifier's verdict (when it has a key).
pub type Received = Arc<Mutex<Vec<(RawFrame, Option<Verdict>)>>>;

pub struct Board {
    pub got: Received,
    pub send: mpsc::UnboundedSender<RawFrame>,
    task: tokio::task::JoinHandle<()>,
}

impl Board {
    /// The board on `port`: a pty, or a TCP connection.
    pub fn start<S>(port: S, key: Option<[u8; 32]>, answer: bool) -> Board
    where
        S: AsyncRead + tokio::io::AsyncWrite + Send + 'static,
    {
        let got = Arc::new(Mutex::new(Vec::new()));
        let (send, mut extra) = mpsc::unbounded_channel::<RawFrame>();
        let g = got.clone();
        let task = tokio::spawn(async move {
            let (mut rd, mut wr) = tokio::io::split(port);
            let mut signer = key.map(|k| Signer::new(SigningKey(k), 1));
            let mut verifier = key.map(|k| Verifier::new(SigningKey(k)));
            let mut scanner = Scanner::new();
            let mut buf = vec![0u8; 4096];
            let mut seq = 0u8;
            let mut tick = tokio::time::interval(Duration::from_millis(50));
            let mut sign = |f: RawFrame| match signer.as_mut() {
                Some(s) => s
                    .sign(f.as_frame(), Timestamp::from_unix_micros(now_us()))
                    .unwrap(),
                None => f,
            };
            loop {
                tokio::select! {
                    _ = tick.tick() => {
                        seq = seq.wrapping_add(1);
                        let f = sign(heartbeat(seq, 1, 1, u32::from(seq)));
                        let _ = wr.write_all(f.as_bytes()).await;
                    }
                    Some(f) = extra.recv() => {
                        let _ = wr.write_all(f.as_bytes()).await;
                    }
                    r = rd.read(&mut buf) => {
                        let Ok(n) = r else { continue };
                        if n == 0 {
                            // The far end went away (a pty keeps its own end open, so only a
                            // socket ends here): the board is unplugged.
                            return;
                        }
                        scanner.push(&buf[..n]);
                        let mut replies = Vec::new();
                        while let Some(f) = scanner.next_frame() {
                            let verdict = verifier.as_mut().map(|v| {
                                v.observe_time(Timestamp::from_unix_micros(now_us()));
                                v.verify(f)
                            });
                            if let Ok(salvage::MavMessage::COMMAND_LONG(c)) = dialect::decode_salvage(f)
                                && answer
                                && c.command == salvage::MavCmd::MAV_CMD_SALVAGE_START
                                && verdict.is_none_or(|v| v == Verdict::Accepted)
                            {
                                seq = seq.wrapping_add(1);
                                replies.push(sign(ack(seq, c.command)));
                            }
                            g.lock().unwrap().push((f.to_owned(), verdict));
                        }
                        for r in replies {
                            let _ = wr.write_all(r.as_bytes()).await;
                        }
                    }
                }
            }
        });
        Board { got, send, task }
    }

    /// Whether the board received exactly these bytes.
    pub fn received(&self, bytes: &[u8]) -> Option<Option<Verdict>> {
        self.got
            .lock()
            .unwrap()
            .iter()
            .find(|(f, _)| f.as_bytes() == bytes)
            .map(|(_, v)| *v)
    }

    /// The `COMMAND_LONG`s the board received, in order.
    pub fn commands(&self) -> Vec<salvage::COMMAND_LONG_DATA> {
        self.got
            .lock()
            .unwrap()
            .iter()
            .filter_map(|(f, _)| match dialect::decode_salvage(f.as_frame()) {
                Ok(salvage::MavMessage::COMMAND_LONG(c)) => Some(c),
                _ => None,
            })
            .collect()
    }

    /// Unplugs the board: its task ends, and its pty closes (taking its path with it).
    pub async fn unplug(mut self) {
        self.task.abort();
        let _ = (&mut self.task).await;
    }

    pub fn marker(&self, seq: u8) -> RawFrame {
        let f = heartbeat(seq, 1, 1, MARKER);
        self.send.send(f.clone()).unwrap();
        f
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        self.task.abort();
    }
}
