"""python-can on the far end of our CAN transports, as an independent implementation.

    can_interop.py socketcand HOST PORT CHANNEL   join our virtual bus through python-can's
                                                  socketcand interface
    can_interop.py slcan PATH                     drive our emulated slcan adapter on a pty
                                                  through python-can's slcan interface

Both modes print one JSON object per line on stdout: {"event": "ready"} once joined (socketcand
mode), {"event": "rx", ...} for every frame received, {"event": "done"} at the end. Frames are
{"id": int, "ext": bool, "rtr": bool, "data": "hex"}. The frames python sends are SENT below;
the Rust test knows them. Any failure exits non-zero with the reason on stderr.
"""

import json
import sys

import can

TIMEOUT_S = 5.0
EXPECT = 3

SENT = [
    can.Message(arbitration_id=0x321, is_extended_id=False, data=[1, 2, 3]),
    can.Message(arbitration_id=0x18FF50E5, is_extended_id=True, data=list(range(8))),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=[]),
]
SENT_SLCAN_REMOTE = can.Message(arbitration_id=0x123, is_extended_id=False, is_remote_frame=True, dlc=2)


def emit(**obj):
    print(json.dumps(obj), flush=True)


def as_json(msg):
    return {
        "id": msg.arbitration_id,
        "ext": bool(msg.is_extended_id),
        "rtr": bool(msg.is_remote_frame),
        "data": bytes(msg.data).hex() if not msg.is_remote_frame else "",
    }


def receive(bus, n):
    for _ in range(n):
        msg = bus.recv(timeout=TIMEOUT_S)
        if msg is None:
            sys.exit(f"timed out after {TIMEOUT_S} s waiting for a frame")
        emit(event="rx", **as_json(msg))


def main(argv):
    mode = argv[1] if len(argv) > 1 else ""
    if mode == "socketcand" and len(argv) == 5:
        host, port, channel = argv[2], int(argv[3]), argv[4]
        with can.Bus(interface="socketcand", host=host, port=port, channel=channel) as bus:
            emit(event="ready")
            receive(bus, EXPECT)
            for msg in SENT:
                bus.send(msg)
            emit(event="done")
    elif mode == "slcan" and len(argv) == 3:
        with can.Bus(interface="slcan", channel=argv[2], bitrate=500000, sleep_after_open=0) as bus:
            for msg in SENT + [SENT_SLCAN_REMOTE]:
                bus.send(msg)
            receive(bus, EXPECT)
            emit(event="done")
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main(sys.argv)
