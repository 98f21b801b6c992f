// A headless Firefox (Debian's firefox-esr) driven over WebDriver BiDi by puppeteer-core, one
// JSON command per line on stdin, one JSON answer per line on stdout: the same line protocol
// and the same commands as driver.py (the Chromium driver), so test_support::Browser starts
// either. See driver.py for the commands and their answers.
//
// Firefox speaks WebDriver BiDi itself (no geckodriver); puppeteer-core never downloads a
// browser, it is given --firefox PATH. Each run has a fresh profile, made and removed by
// puppeteer.
//
// What "errors" holds, from the start of the run: what the page logged with console.error and
// its uncaught exceptions and unhandled rejections (BiDi's log.entryAdded, "console" and
// "pageerror" here), and, since BiDi does not pass on the browser's own network messages that
// Chromium prints on its console ("Failed to load resource: ... 404"), every response with an
// HTTP status of 400 or more and every request that failed, from the network events. Messages
// Firefox writes to its own web console and not through the page (a CSS parse error, a
// security warning, a refused WebSocket connection) are not seen.

import { createInterface } from "node:readline";
import puppeteer from "puppeteer-core";

function say(v) {
  process.stdout.write(JSON.stringify(v) + "\n");
}

function arg(name) {
  const i = process.argv.indexOf(name);
  if (i < 0 || i + 1 >= process.argv.length) {
    throw new Error(`usage: firefox.mjs ${name} PATH`);
  }
  return process.argv[i + 1];
}

const errors = [];

function watch(page) {
  page.on("console", (m) => {
    if (m.type() === "error") errors.push("console: " + m.text());
  });
  page.on("pageerror", (e) => errors.push("page error: " + (e && e.message ? e.message : String(e))));
  page.on("response", (r) => {
    if (r.status() >= 400) errors.push(`response: ${r.status()} ${r.url()}`);
  });
  page.on("requestfailed", (r) => {
    const why = r.failure() ? r.failure().errorText : "failed";
    errors.push(`request failed: ${r.url()} (${why})`);
  });
}

async function main() {
  const browser = await puppeteer.launch({
    browser: "firefox",
    executablePath: arg("--firefox"),
    headless: true,
    defaultViewport: { width: 1280, height: 800 },
    // The machine and the boat are offline: nothing of Firefox's own reaches out.
    extraPrefsFirefox: {
      "network.captive-portal-service.enabled": false,
      "network.connectivity-service.enabled": false,
      "browser.safebrowsing.update.enabled": false,
    },
  });
  let page = null;
  const pages = await browser.pages();
  pages.forEach(watch);
  browser.on("targetcreated", async (t) => {
    const p = await t.page();
    if (p && !pages.includes(p)) {
      pages.push(p);
      watch(p);
    }
  });
  say({ ok: true, event: "ready", version: await browser.version() });

  const lines = createInterface({ input: process.stdin, crlfDelay: Infinity });
  for await (const line of lines) {
    if (!line.trim()) continue;
    let cmd;
    let op;
    try {
      cmd = JSON.parse(line);
      op = cmd.op;
      const t0 = performance.now();
      const out = { ok: true };
      const timeout = cmd.timeout_ms ?? 10000;
      if (op === "open") {
        if (page === null) {
          page = pages[0] ?? (await browser.newPage());
          if (!pages.includes(page)) {
            pages.push(page);
            watch(page);
          }
        }
        await page.setViewport({ width: cmd.width ?? 1280, height: cmd.height ?? 800 });
        await page.goto(cmd.url, { waitUntil: "load" });
      } else if (op === "viewport") {
        await page.setViewport({ width: cmd.width, height: cmd.height });
      } else if (op === "wait_text") {
        await page.waitForFunction(
          (s, t) => {
            const e = document.querySelector(s);
            return !!e && e.textContent.includes(t);
          },
          { polling: 10, timeout },
          cmd.selector,
          cmd.text,
        );
      } else if (op === "wait_attr") {
        await page.waitForFunction(
          (s, a, v) => {
            const e = document.querySelector(s);
            return !!e && e.getAttribute(a) === v;
          },
          { polling: 10, timeout },
          cmd.selector,
          cmd.attr,
          cmd.value,
        );
      } else if (op === "text") {
        const e = await page.waitForSelector(cmd.selector, { timeout });
        out.text = await e.evaluate((n) => n.textContent);
      } else if (op === "fill") {
        await page.locator(cmd.selector).setTimeout(timeout).fill(cmd.value);
      } else if (op === "click") {
        await page.locator(cmd.selector).setTimeout(timeout).click();
      } else if (op === "screenshot") {
        await page.screenshot({ path: cmd.path, fullPage: cmd.full_page ?? false });
      } else if (op === "errors") {
        out.errors = [...errors];
      } else if (op === "close") {
        say(out);
        break;
      } else {
        throw new Error(`unknown op ${JSON.stringify(op)}`);
      }
      out.ms = performance.now() - t0;
      say(out);
    } catch (e) {
      // Every failure is an answer; the driver goes on.
      let text = e && e.message ? e.message : String(e);
      if (page !== null) {
        try {
          const body = await page.evaluate(() => (document.body ? document.body.textContent : ""));
          text += "\n--- page text ---\n" + (body ?? "").slice(0, 2000);
        } catch {
          // The page itself is gone: the error says enough.
        }
      }
      say({ ok: false, op, error: text });
    }
  }
  await browser.close();
}

main().catch((e) => {
  say({ ok: false, event: "failed", error: e && e.stack ? e.stack : String(e) });
  process.exit(1);
});
