"""cantools as the independent oracle for the Rust DBC code (tests/tests/system/interop_dbc.rs).

Usage: dbc_interop.py DBC_FILE < requests.jsonl > responses.jsonl

Each request line is a JSON object; each gets exactly one response line, in order:

  {"op": "describe"}
      -> {"bitrate": int|null, "messages": [{"name", "id", "extended", "length", "cycle_time",
          "signals": [{"name", "start", "length", "byte_order", "signed", "float", "scale",
          "offset", "minimum", "maximum", "unit", "multiplexer", "multiplexer_ids",
          "choices": {raw: label}}]}]}
  {"op": "decode", "id": int, "extended": bool, "data": "hex"}
      -> {"name": str, "raw": {signal: str}, "phys": {signal: str}}
  {"op": "encode", "message": str, "signals": {signal: number}}
      -> {"id": int, "extended": bool, "data": "hex"}

Numbers in "raw" and "phys" are strings (Python's repr) so that 64-bit integers stay exact and
NaN or infinities survive JSON. A request cantools rejects gets {"error": str}.
"""

import json
import sys

import cantools


def describe(db):
    messages = []
    for m in db.messages:
        signals = []
        for s in m.signals:
            signals.append(
                {
                    "name": s.name,
                    "start": s.start,
                    "length": s.length,
                    "byte_order": s.byte_order,
                    "signed": s.is_signed,
                    "float": s.is_float,
                    "scale": s.scale,
                    "offset": s.offset,
                    "minimum": s.minimum,
                    "maximum": s.maximum,
                    "unit": s.unit,
                    "multiplexer": s.is_multiplexer,
                    "multiplexer_ids": s.multiplexer_ids,
                    "choices": {str(int(k)): str(v) for k, v in (s.choices or {}).items()},
                }
            )
        messages.append(
            {
                "name": m.name,
                "id": m.frame_id,
                "extended": m.is_extended_frame,
                "length": m.length,
                "cycle_time": m.cycle_time,
                "signals": signals,
            }
        )
    bitrate = db.buses[0].baudrate if db.buses else None
    return {"bitrate": bitrate, "messages": messages}


def number(v):
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def decode(db, req):
    m = db.get_message_by_frame_id(req["id"])
    if m.is_extended_frame != req["extended"]:
        raise KeyError(f"no {'extended' if req['extended'] else 'standard'} frame {req['id']:#x}")
    data = bytes.fromhex(req["data"])
    raw = m.decode(data, decode_choices=False, scaling=False)
    phys = m.decode(data, decode_choices=False, scaling=True)
    return {
        "name": m.name,
        "raw": {k: number(v) for k, v in raw.items()},
        "phys": {k: number(v) for k, v in phys.items()},
    }


def encode(db, req):
    m = db.get_message_by_name(req["message"])
    data = m.encode(req["signals"], scaling=True, strict=True)
    return {"id": m.frame_id, "extended": m.is_extended_frame, "data": data.hex()}


def main():
    db = cantools.database.load_file(sys.argv[1], strict=True)
    out = sys.stdout
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        req = json.loads(line)
        try:
            op = req["op"]
            if op == "describe":
                resp = describe(db)
            elif op == "decode":
                resp = decode(db, req)
            elif op == "encode":
                resp = encode(db, req)
            else:
                resp = {"error": f"unknown op {op!r}"}
        except Exception as e:  # cantools' own errors, and KeyError for unknown frames
            resp = {"error": f"{type(e).__name__}: {e}"}
        out.write(json.dumps(resp) + "\n")
    out.flush()


if __name__ == "__main__":
    main()
