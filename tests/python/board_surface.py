"""pymavlink as the surface station of the controller board (driven by bench/tests/it/board.rs).

  board_surface.py DIR SALVAGE_XML PORT [KEYHEX]

Generates the salvage dialect with pymavlink's mavgen into DIR (as mavlink_interop.py does),
opens PORT (a serial port; a pty in the test) at 57600 baud with pyserial, reads the board's
frames until HEARTBEAT, SALVAGE_TELEMETRY, ATTITUDE and SCALED_PRESSURE have arrived, sends
MAV_CMD_SALVAGE_START (target 12 m) as COMMAND_LONG and waits for its COMMAND_ACK. With a key,
incoming signatures are checked. Prints one JSON object: message counts, the ACK's result, the
last telemetry fields and the signing counters.
"""

import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import mavlink_interop  # noqa: E402  (the dialect generator)


def main():
    dir_, xml, port = sys.argv[1:4]
    keyhex = sys.argv[4] if len(sys.argv) > 4 else None
    mavlink_interop.gen(dir_, xml)
    m = mavlink_interop.load(dir_)
    import serial

    ser = serial.Serial(port, 57600, timeout=0.1)
    mav = m.MAVLink(ser, srcSystem=255, srcComponent=190)
    mav.robust_parsing = True
    if keyhex:
        mav.signing.secret_key = bytes.fromhex(keyhex)
        # The board acts only on signed frames when it has a key: sign the command.
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
    counts = {}
    telemetry = None
    ack = None
    sent = False
    bad = 0
    deadline = time.time() + 20
    wanted = ("HEARTBEAT", "SALVAGE_TELEMETRY", "ATTITUDE", "SCALED_PRESSURE")
    while time.time() < deadline and ack is None:
        data = ser.read(512)
        for msg in mav.parse_buffer(data) or []:
            name = msg.get_type()
            if name == "BAD_DATA":
                bad += 1
                continue
            counts[name] = counts.get(name, 0) + 1
            if name == "SALVAGE_TELEMETRY":
                telemetry = {k: getattr(msg, k) for k in msg.get_fieldnames()}
            if name == "COMMAND_ACK":
                ack = {"command": msg.command, "result": msg.result,
                       "target_system": msg.target_system,
                       "target_component": msg.target_component}
        if not sent and all(counts.get(w, 0) > 0 for w in wanted):
            mav.command_long_send(1, 1, m.MAV_CMD_SALVAGE_START, 0, 12.0, 0, 0, 0, 0, 0, 0)
            sent = True
    print(json.dumps({
        "counts": counts, "bad": bad, "ack": ack, "telemetry": telemetry,
        "goodsig": mav.signing.goodsig_count, "badsig": mav.signing.badsig_count,
        "result_accepted": m.MAV_RESULT_ACCEPTED,
    }))


if __name__ == "__main__":
    main()
