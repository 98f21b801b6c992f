"""Independent peers of the gateway for its interop tests (tests/tests/gateway/python.rs).

    gateway_interop.py subscribe ENDPOINT GATEWAY COUNT
        an eclipse-zenoh peer connected to ENDPOINT (tcp/127.0.0.1:PORT, no scouting) that
        subscribes to mavlink_raw/out and mavlink/out, prints {"event": "ready"} once the
        gateway's liveliness token is visible, then {"event": "done", "raw": [hex...],
        "json": [...], "encodings": [...]} once COUNT raw frames and COUNT messages arrived
    gateway_interop.py send PORT COUNT
        pymavlink writes COUNT frames (HEARTBEAT and SYS_STATUS in turn, system 42) into the
        serial port PORT; prints {"event": "sent", "frames": [hex...]}
    gateway_interop.py mcap FILE
        the reference mcap reader reads FILE; prints {"topics": {topic: count}, "raw": {topic:
        [hex...]}, "attachments": [name...], "schemas": {topic: [name, encoding]}}
    gateway_interop.py can HOST PORT CHANNEL DBC
        python-can (socketcand interface) sends one frame of every message cantools can
        decode in DBC (seeded random payloads); prints {"event": "sent", "frames": [{"name",
        "id", "data", "signals"}]}; signals as cantools decodes them (no choices)
    gateway_interop.py collect ENDPOINT KEYEXPRS COUNT
        an eclipse-zenoh client connected to ENDPOINT subscribes to each of the
        comma-separated KEYEXPRS, then to probe/**; prints {"event": "ready"} once a probe
        sample came (so the subscriptions reached the peer), then {"event": "done", "samples": [[key, hex, arrival_ns]...]} once COUNT
        samples arrived (arrival on the monotonic clock)

Any failure exits non-zero with the reason on stderr.
"""

import json
import random
import sys
import threading
import time


def emit(**kw):
    print(json.dumps(kw), flush=True)


def subscribe(endpoint, gateway, count):
    import zenoh

    conf = zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "peer",
                "connect": {"endpoints": [endpoint]},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            }
        )
    )
    raw, js, encodings = [], [], []
    lock = threading.Lock()
    done = threading.Event()

    def check():
        if len(raw) >= count and len(js) >= count:
            done.set()

    def on_raw(sample):
        with lock:
            raw.append(sample.payload.to_bytes().hex())
            encodings.append(str(sample.encoding))
            check()

    def on_json(sample):
        with lock:
            js.append(json.loads(sample.payload.to_bytes()))
            check()

    with zenoh.open(conf) as session:
        session.declare_subscriber("mavlink_raw/out", on_raw)
        session.declare_subscriber("mavlink/out", on_json)
        deadline = time.time() + 30
        while True:
            replies = list(session.liveliness().get(f"gateway/{gateway}/alive"))
            if any(r.ok is not None for r in replies):
                break
            if time.time() > deadline:
                sys.exit("the gateway's liveliness token never appeared")
            time.sleep(0.05)
        emit(event="ready")
        if not done.wait(90):
            sys.exit(f"timed out: {len(raw)} raw frames, {len(js)} messages of {count}")
        time.sleep(0.3)  # anything beyond COUNT would show up as extra frames
        with lock:
            emit(event="done", raw=raw, json=js, encodings=encodings)


def send(port, count):
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(port, baud=115200, source_system=42, source_component=1)
    frames = []
    mav = conn.mav
    for i in range(count):
        if i % 2 == 0:
            msg = mav.heartbeat_encode(
                mavutil.mavlink.MAV_TYPE_SUBMARINE,
                mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                0,
                i,
                mavutil.mavlink.MAV_STATE_ACTIVE,
            )
        else:
            msg = mav.sys_status_encode(0, 0, 0, i % 1000, 12000 + i, -1, 50, 0, 0, 0, 0, 0, 0)
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        conn.write(buf)
        frames.append(bytes(buf).hex())
    time.sleep(0.2)
    conn.close()
    emit(event="sent", frames=frames)


def read_mcap(path):
    from mcap.reader import make_reader

    topics, raw, schemas = {}, {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if channel.message_encoding == "mavlink":
                raw.setdefault(channel.topic, []).append(message.data.hex())
            elif channel.message_encoding == "json":
                json.loads(message.data)
                if schema is not None:
                    schemas[channel.topic] = [schema.name, schema.encoding]
        attachments = [a.name for a in reader.iter_attachments()]
    emit(topics=topics, raw=raw, attachments=attachments, schemas=schemas)


def send_can(host, port, channel, dbc):
    import can
    import cantools

    db = cantools.database.load_file(dbc)
    rng = random.Random(5)
    sent = []
    with can.Bus(interface="socketcand", host=host, port=port, channel=channel) as bus:
        for m in db.messages:
            if m.is_multiplexed() or m.length > 8:
                continue
            data = bytes(rng.randrange(256) for _ in range(m.length))
            try:
                signals = m.decode(data, decode_choices=False, scaling=True)
            except Exception:  # a payload cantools refuses: try the next message
                continue
            bus.send(can.Message(arbitration_id=m.frame_id, is_extended_id=m.is_extended_frame, data=data))
            sent.append(
                {
                    "name": m.name,
                    "id": m.frame_id,
                    "data": data.hex(),
                    "signals": {k: float(v) for k, v in signals.items()},
                }
            )
        time.sleep(0.2)
    emit(event="sent", frames=sent)


def collect(endpoint, keyexpr, count):
    import zenoh

    conf = zenoh.Config.from_json5(
        json.dumps(
            {
                "mode": "client",
                "connect": {"endpoints": [endpoint]},
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            }
        )
    )
    got = []
    lock = threading.Lock()
    done = threading.Event()
    probed = threading.Event()

    def on_sample(sample):
        t = time.monotonic_ns()
        with lock:
            got.append([str(sample.key_expr), sample.payload.to_bytes().hex(), t])
            if len(got) >= count:
                done.set()

    with zenoh.open(conf) as session:
        for k in keyexpr.split(","):
            session.declare_subscriber(k, on_sample)
        session.declare_subscriber("probe/**", lambda _s: probed.set())
        if not probed.wait(60):
            sys.exit("no probe came")
        emit(event="ready")
        if not done.wait(90):
            sys.exit(f"timed out: {len(got)} samples of {count}")
        time.sleep(0.3)  # anything beyond COUNT would show up as extra samples
        with lock:
            emit(event="done", samples=got)


def main(argv):
    if len(argv) == 5 and argv[1] == "subscribe":
        subscribe(argv[2], argv[3], int(argv[4]))
    elif len(argv) == 4 and argv[1] == "send":
        send(argv[2], int(argv[3]))
    elif len(argv) == 3 and argv[1] == "mcap":
        read_mcap(argv[2])
    elif len(argv) == 5 and argv[1] == "collect":
        collect(argv[2], argv[3], int(argv[4]))
    elif len(argv) == 6 and argv[1] == "can":
        send_can(argv[2], int(argv[3]), argv[4], argv[5])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv)
