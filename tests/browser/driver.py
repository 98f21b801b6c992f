"""A headless Chromium driven by Playwright, one JSON command per line on stdin, one JSON answer
per line on stdout: what the Rust browser tests use (test_support::Browser starts it).

The browser is Debian's chromium (--chromium PATH), never Playwright's own download; each run
has a fresh profile. Console errors and page errors are kept from the start and returned by
"errors". tests/browser/firefox.mjs speaks this same protocol for Firefox.

Commands (each answered {"ok": true, ...} or {"ok": false, "error": "..."}):
  {"op": "open", "url": U, "width": W, "height": H}   a page at that viewport size
  {"op": "viewport", "width": W, "height": H}
  {"op": "wait_text", "selector": S, "text": T, "timeout_ms": N}   until S's text contains T
  {"op": "wait_attr", "selector": S, "attr": A, "value": V, "timeout_ms": N}
  {"op": "text", "selector": S}                        -> "text"
  {"op": "fill", "selector": S, "value": V}
  {"op": "click", "selector": S}
  {"op": "screenshot", "path": P, "full_page": bool}
  {"op": "errors"}                                     -> "errors": [...]
  {"op": "close"}
"""

import argparse
import json
import sys
import tempfile
import time

from playwright.sync_api import sync_playwright

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--chromium", required=True)
    a = ap.parse_args()
    errors = []
    with tempfile.TemporaryDirectory(prefix="salvage-chromium-") as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile,
            executable_path=a.chromium,
            headless=True,
            args=FLAGS,
            viewport={"width": 1280, "height": 800},
        )
        page = None

        def watch(p):
            p.on("console", lambda m: m.type == "error" and errors.append("console: " + m.text))
            p.on("pageerror", lambda e: errors.append("page error: " + str(e)))

        ctx.on("page", watch)
        for p in ctx.pages:
            watch(p)
        say({"ok": True, "event": "ready", "version": ctx.browser.version if ctx.browser else None})
        for line in sys.stdin:
            if not line.strip():
                continue
            cmd = json.loads(line)
            op = cmd.get("op")
            try:
                t0 = time.monotonic()
                out = {"ok": True}
                if op == "open":
                    page = ctx.pages[0] if ctx.pages else ctx.new_page()
                    page.set_viewport_size({"width": cmd.get("width", 1280), "height": cmd.get("height", 800)})
                    page.goto(cmd["url"], wait_until="load")
                elif op == "viewport":
                    page.set_viewport_size({"width": cmd["width"], "height": cmd["height"]})
                elif op == "wait_text":
                    page.wait_for_function(
                        "(a) => { const e = document.querySelector(a.s); return !!e && e.textContent.includes(a.t); }",
                        arg={"s": cmd["selector"], "t": cmd["text"]},
                        polling=10,
                        timeout=cmd.get("timeout_ms", 10000),
                    )
                elif op == "wait_attr":
                    page.wait_for_function(
                        "(a) => { const e = document.querySelector(a.s); return !!e && e.getAttribute(a.a) === a.v; }",
                        arg={"s": cmd["selector"], "a": cmd["attr"], "v": cmd["value"]},
                        polling=10,
                        timeout=cmd.get("timeout_ms", 10000),
                    )
                elif op == "text":
                    out["text"] = page.text_content(cmd["selector"])
                elif op == "fill":
                    page.fill(cmd["selector"], cmd["value"])
                elif op == "click":
                    page.click(cmd["selector"])
                elif op == "screenshot":
                    page.screenshot(path=cmd["path"], full_page=cmd.get("full_page", False))
                elif op == "errors":
                    out["errors"] = list(errors)
                elif op == "close":
                    say(out)
                    break
                else:
                    raise ValueError("unknown op %r" % op)
                out["ms"] = (time.monotonic() - t0) * 1000.0
                say(out)
            except Exception as e:  # every failure is an answer, the driver goes on
                text = str(e)
                if page is not None:
                    try:
                        text += "\n--- page text ---\n" + (page.text_content("body") or "")[:2000]
                    except Exception:
                        pass
                say({"ok": False, "op": op, "error": text})
        ctx.close()


def say(v):
    sys.stdout.write(json.dumps(v) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
