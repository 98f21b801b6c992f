"""pymavlink side of the MAVLink interop tests (driven by tests/tests/system/interop_mavlink.rs).

  gen DIR SALVAGE_XML           generate DIR/salvage.py with pymavlink's mavgen from our dialect
                                and pymavlink's own common/standard/minimal.xml
  parse DIR IN [KEYHEX]         parse a byte stream of frames, print one JSON object per message
                                (signatures checked when a key is given); a summary line last
  emit DIR OUT [KEYHEX LINK]    write frames pymavlink builds (signed when a key is given) to OUT,
                                and print what was sent as JSON lines
  tlog PATH                     count the frames of a tlog with pymavlink's ardupilotmega dialect
"""

import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys


def load(dir_):
    spec = importlib.util.spec_from_file_location("salvage", os.path.join(dir_, "salvage.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def gen(dir_, salvage_xml):
    import pymavlink

    defs = os.path.join(dir_, "defs")
    os.makedirs(defs, exist_ok=True)
    v20 = os.path.join(os.path.dirname(pymavlink.__file__), "dialects", "v20")
    for name in ("common.xml", "standard.xml", "minimal.xml"):
        shutil.copy(os.path.join(v20, name), defs)
    shutil.copy(salvage_xml, os.path.join(defs, "salvage.xml"))
    subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavgen", "--lang=Python3",
         "--wire-protocol=2.0", "--output=" + os.path.join(dir_, "salvage.py"),
         os.path.join(defs, "salvage.xml")],
        check=True, stdout=subprocess.DEVNULL,
    )


def plain(value):
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


def parse(dir_, path, keyhex=None):
    m = load(dir_)
    mav = m.MAVLink(None)
    mav.robust_parsing = True
    if keyhex:
        mav.signing.secret_key = bytes.fromhex(keyhex)
    with open(path, "rb") as f:
        data = f.read()
    good = bad = 0
    for msg in mav.parse_buffer(data) or []:
        if msg.get_type() == "BAD_DATA":
            bad += 1
            continue
        good += 1
        hdr = msg.get_header()
        print(json.dumps({
            "name": msg.get_type(), "msgid": msg.get_msgId(), "seq": hdr.seq,
            "sysid": hdr.srcSystem, "compid": hdr.srcComponent,
            "signed": bool(getattr(msg, "_signed", False)),
            "link_id": getattr(msg, "_link_id", None),
            "fields": {k: plain(getattr(msg, k)) for k in msg.get_fieldnames()},
        }))
    print(json.dumps({"summary": True, "good": good, "bad": bad,
                      "goodsig": mav.signing.goodsig_count, "badsig": mav.signing.badsig_count}))


def emit(dir_, out, keyhex=None, link=None):
    m = load(dir_)
    mav = m.MAVLink(None, srcSystem=7, srcComponent=191)
    if keyhex:
        mav.signing.secret_key = bytes.fromhex(keyhex)
        mav.signing.link_id = int(link)
        mav.signing.sign_outgoing = True
        # Signing time: 2026-12-01 in 10 us units since 2015-01-01.
        mav.signing.timestamp = (1796083200 - 1420070400) * 100000
    msgs = [
        m.MAVLink_heartbeat_message(m.MAV_TYPE_SUBMARINE, m.MAV_AUTOPILOT_GENERIC, 0, 0,
                                    m.MAV_STATE_ACTIVE, 3),
        m.MAVLink_salvage_telemetry_message(
            987654, 12.25, -0.5, 3.0, 0.125, -0.0625, 1.75, 0.375, 0.0, -2.5,
            m.SALVAGE_ALARM_RELIEF_OPEN | m.SALVAGE_ALARM_NEAR_SURFACE, m.SALVAGE_PHASE_HOLD),
    ]
    for cmd, p1 in ((m.MAV_CMD_SALVAGE_START, 8.0), (m.MAV_CMD_SALVAGE_SET_TARGET_DEPTH, 4.5),
                    (m.MAV_CMD_SALVAGE_HOLD, 0.0), (m.MAV_CMD_SALVAGE_ABORT, 0.5)):
        msgs.append(m.MAVLink_command_long_message(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0))
    with open(out, "wb") as f:
        for msg in msgs:
            f.write(msg.pack(mav))
            mav.seq = (mav.seq + 1) % 256
            print(json.dumps({"name": msg.get_type(), "msgid": msg.get_msgId(),
                              "fields": {k: plain(getattr(msg, k)) for k in msg.get_fieldnames()}}))


def tlog(path):
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(path, dialect="ardupilotmega", robust_parsing=True)
    counts = {}
    bad = 0
    bad_ids = []
    while True:
        msg = conn.recv_msg()
        if msg is None:
            break
        if msg.get_type() == "BAD_DATA":
            bad += 1
            found = re.search(r"msgID (\d+)", msg.reason)
            bad_ids.append(int(found.group(1)) if found else None)
            continue
        counts[msg.get_msgId()] = counts.get(msg.get_msgId(), 0) + 1
    print(json.dumps({"total": sum(counts.values()), "bad": bad, "bad_ids": bad_ids,
                      "by_id": {str(k): v for k, v in sorted(counts.items())}}))


if __name__ == "__main__":
    cmd, args = sys.argv[1], sys.argv[2:]
    {"gen": gen, "parse": parse, "emit": emit, "tlog": tlog}[cmd](*args)
