"""One Zenoh node of the multi-host test (tests/tests/gateway/netns.rs), run inside a network
namespace with `ip netns exec`: the boat's router, the surface console or a stranger.

    zenoh_node.py CONFIG.json5 router
        opens the session (a router), prints "ready", runs until its stdin closes.
    zenoh_node.py CONFIG.json5 get SELECTOR TIMEOUT_S
        one query; prints {"ok": payload} or {"err": payload} per reply, then {"done": n}.
    zenoh_node.py CONFIG.json5 put KEY VALUE
        one put, then waits a second so it leaves before the session closes; prints {"put": KEY}.
    zenoh_node.py CONFIG.json5 count KEY N TIMEOUT_S
        subscribes, prints {"count": n} once N samples arrived or the time is up.
"""

import json
import sys
import threading
import time

import zenoh


def main() -> int:
    conf = zenoh.Config.from_file(sys.argv[1])
    what = sys.argv[2]
    with zenoh.open(conf) as session:
        if what == "router":
            print("ready", flush=True)
            sys.stdin.read()
        elif what == "get":
            n = 0
            for reply in session.get(sys.argv[3], timeout=float(sys.argv[4])):
                n += 1
                if reply.ok is not None:
                    print(json.dumps({"ok": reply.ok.payload.to_bytes().decode()}), flush=True)
                else:
                    print(json.dumps({"err": reply.err.payload.to_bytes().decode()}), flush=True)
            print(json.dumps({"done": n}), flush=True)
        elif what == "put":
            session.put(sys.argv[3], sys.argv[4])
            time.sleep(1.0)
            print(json.dumps({"put": sys.argv[3]}), flush=True)
        elif what == "count":
            want, timeout = int(sys.argv[4]), float(sys.argv[5])
            got = [0]
            enough = threading.Event()

            def on_sample(_sample):
                got[0] += 1
                if got[0] >= want:
                    enough.set()

            session.declare_subscriber(sys.argv[3], on_sample)
            print(json.dumps({"subscribed": sys.argv[3]}), flush=True)
            enough.wait(timeout)
            print(json.dumps({"count": got[0]}), flush=True)
        else:
            print(f"unknown command {what}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
