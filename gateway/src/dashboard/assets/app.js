// The salvage dashboard: draws the snapshots `gateway watch --http` pushes on /ws. Everything
// received is shown with textContent (never as markup). No framework, nothing fetched from
// elsewhere.
"use strict";

const $ = (id) => document.getElementById(id);
const state = {
  hello: null,
  snap: null,
  trends: new Map(), // board id -> [[t_ms, depth, ascent, pitch, target], ...]
  lastMessage: 0,
  live: false,
  lostAt: null,
  audio: null,
  beepTimer: null,
};

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v;
    else if (k.startsWith("data-")) e.setAttribute(k, v);
    else e[k] = v;
  }
  for (const c of children) {
    if (c === null || c === undefined) continue;
    e.append(c instanceof Node ? c : String(c));
  }
  return e;
}

function fmt(x, digits) {
  return typeof x === "number" && isFinite(x) ? x.toFixed(digits) : "–";
}

function clock(ms) {
  return new Date(ms).toISOString().slice(11, 19) + " UTC";
}

function age(s) {
  if (typeof s !== "number") return "–";
  return s < 60 ? s.toFixed(1) + " s" : (s / 60).toFixed(1) + " min";
}

// ---- connection -----------------------------------------------------------------------

function setLive(live) {
  const c = $("conn");
  state.live = live;
  if (live) {
    state.lostAt = null;
    c.dataset.state = "live";
    c.textContent = "LIVE";
    document.body.classList.remove("stale");
  } else {
    if (state.lostAt === null) state.lostAt = Date.now();
    c.dataset.state = "stale";
    c.textContent = "CONNECTION LOST since " + clock(state.lostAt) + ": values are old";
    document.body.classList.add("stale");
  }
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(proto + "//" + location.host + "/ws");
  ws.onmessage = (ev) => {
    state.lastMessage = Date.now();
    const m = JSON.parse(ev.data);
    if (m.type === "hello") {
      state.hello = m;
      $("commands").hidden = !m.commands;
      return;
    }
    if (m.type === "snapshot") {
      setLive(true);
      take(m);
    }
  };
  ws.onclose = () => {
    setLive(false);
    setTimeout(connect, 1000);
  };
  ws.onerror = () => setLive(false);
}

// The server pushes at least once a second: three seconds of silence is a lost connection
// even when the socket has not said so.
setInterval(() => {
  if (state.live && Date.now() - state.lastMessage > 3000) setLive(false);
  $("clock").textContent = clock(Date.now());
}, 250);

// ---- snapshots ------------------------------------------------------------------------

function take(s) {
  const span = s.limits.trend_span_s * 1000;
  for (const b of s.boards) {
    let t = s.full ? [] : state.trends.get(b.id) || [];
    t = t.concat(b.trend);
    while (t.length && t[0][0] < s.now_ms - span) t.shift();
    state.trends.set(b.id, t);
  }
  state.snap = s;
  drawBanner(s);
  drawBoards(s);
  drawGateways(s);
  $("foot").textContent =
    "samples " + s.samples + " · rejected " + s.rejected + " · updated " + clock(s.now_ms);
  sound(s.unacknowledged > 0);
}

function drawBanner(s) {
  const b = $("banner");
  const list = $("alarm-list");
  list.replaceChildren();
  if (!s.alarms.length) {
    b.dataset.level = "none";
    $("banner-text").textContent = "No alarms";
  } else {
    const worst = s.alarms[0];
    b.dataset.level = worst.level;
    const more = s.alarms.length > 1 ? " (+" + (s.alarms.length - 1) + " more)" : "";
    $("banner-text").textContent =
      worst.level.toUpperCase() + ": " + worst.source + ": " + worst.what + more;
    for (const a of s.alarms) {
      list.append(
        el(
          "li",
          { "data-level": a.level },
          el("span", { class: "lvl" }, a.level.toUpperCase()),
          " " + a.source + ": " + a.what,
          a.acknowledged_by ? el("span", { class: "acked" }, " acknowledged by " + a.acknowledged_by) : null,
        ),
      );
    }
  }
  b.dataset.unacknowledged = String(s.unacknowledged);
  $("ack").disabled = s.unacknowledged === 0;
  const l = s.last_ack;
  $("ack-last").textContent = l
    ? "Last acknowledged by " + l.who + " at " + clock(l.at_ns / 1e6) + " (" + l.alarms.length + " alarms)"
    : "";
}

function figure(cls, label, value, unit, note, bad) {
  return el(
    "div",
    { class: "fig " + cls + (bad ? " bad" : "") },
    el("div", { class: "label" }, label),
    el("div", { class: "value" }, el("span", { class: cls }, value), el("span", { class: "unit" }, unit)),
    note ? el("div", { class: "note" }, note) : null,
  );
}

function valve(name, x) {
  const pct = typeof x === "number" && isFinite(x) ? Math.max(0, Math.min(1, x)) * 100 : 0;
  const bar = el("div", { class: "fill" });
  bar.style.width = pct.toFixed(0) + "%";
  return el(
    "div",
    { class: "valve" },
    el("span", { class: "label" }, name),
    el("div", { class: "bar" }, bar),
    el("span", { class: "pct" }, fmt(x * 100, 0) + " %"),
  );
}

function drawBoards(s) {
  const root = $("boards");
  const cards = [];
  for (const b of s.boards) {
    const t = b.telemetry;
    const lim = s.limits;
    const kids = [
      el(
        "h2",
        {},
        "Board " + b.id,
        el("span", { class: "phase" }, t ? t.phase : "no telemetry"),
        el("span", { class: "status" }, b.status ? " " + b.status : ""),
      ),
    ];
    if (t) {
      const fast = t.ascent_speed_m_s > lim.ascent_speed_m_s;
      const steep = Math.abs(t.pitch_deg) > lim.pitch_deg;
      kids.push(
        el(
          "div",
          { class: "figs" },
          figure("depth", "Depth", fmt(t.depth_m, 2), "m", "target " + fmt(t.target_depth_m, 2) + " m", false),
          figure("ascent", "Ascent speed", fmt(t.ascent_speed_m_s, 2), "m/s", "limit " + lim.ascent_speed_m_s + " m/s" + (fast ? " EXCEEDED" : ""), fast),
          figure("pitch", "Pitch", fmt(t.pitch_deg, 1), "°", "limit ±" + lim.pitch_deg + "°" + (steep ? " EXCEEDED" : ""), steep),
          figure("gas", "Gas in bags", fmt(t.gas_volume_m3, 3), "m³", null, false),
        ),
        el("div", { class: "valves" }, valve("fill", t.fill_valve), valve("dump", t.dump_valve)),
        el("div", { class: "flags" }, t.alarms.length ? "Flags: " + t.alarms.join(", ") : "Flags: none"),
      );
    }
    const trend = state.trends.get(b.id) || [];
    kids.push(
      el(
        "div",
        { class: "charts" },
        chart("Depth m (down)", trend, 1, s.now_ms, lim.trend_span_s, { invert: true, ref: 4 }),
        chart("Ascent speed m/s", trend, 2, s.now_ms, lim.trend_span_s, { limits: [lim.ascent_speed_m_s, -lim.ascent_speed_m_s] }),
        chart("Pitch °", trend, 3, s.now_ms, lim.trend_span_s, { limits: [lim.pitch_deg, -lim.pitch_deg] }),
      ),
    );
    if (b.texts.length) {
      kids.push(
        el(
          "ul",
          { class: "texts" },
          ...b.texts.map((x) =>
            el("li", {}, x.severity + ": " + x.text + (x.repeats > 1 ? " ×" + x.repeats : "") + " (" + age(x.age_s) + " ago)"),
          ),
        ),
      );
    }
    kids.push(el("div", { class: "age" }, "last sample " + age(b.age_s) + " ago"));
    cards.push(el("article", { class: "board", "data-id": b.id }, ...kids));
  }
  if (!cards.length) cards.push(el("p", { class: "empty" }, "No board seen yet."));
  root.replaceChildren(...cards);
}

const SVG = "http://www.w3.org/2000/svg";
function svg(tag, attrs) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

// One trend chart of column `col` of the points over the last `span_s`: the series, the
// reference (another column, dashed) and fixed limits (dashed red).
function chart(title, points, col, now, span_s, opt) {
  const W = 300, H = 110, L = 38, R = 4, T = 6, B = 16;
  const g = svg("svg", { viewBox: "0 0 " + W + " " + H, class: "chart", role: "img", "aria-label": title });
  const t0 = now - span_s * 1000;
  let lo = Infinity, hi = -Infinity;
  const take = (v) => { if (typeof v === "number" && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } };
  for (const p of points) { take(p[col]); if (opt.ref) take(p[opt.ref]); }
  for (const l of opt.limits || []) take(l);
  if (!isFinite(lo)) { lo = 0; hi = 1; }
  if (hi - lo < 1e-6) { hi += 0.5; lo -= 0.5; }
  const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
  const x = (t) => L + ((t - t0) / (span_s * 1000)) * (W - L - R);
  const y = (v) => opt.invert ? T + ((v - lo) / (hi - lo)) * (H - T - B) : H - B - ((v - lo) / (hi - lo)) * (H - T - B);
  g.append(svg("rect", { x: L, y: T, width: W - L - R, height: H - T - B, class: "plot" }));
  for (const v of [lo + pad, hi - pad]) {
    const lab = svg("text", { x: L - 3, y: y(v) + 3, class: "tick", "text-anchor": "end" });
    lab.textContent = v.toFixed(Math.abs(hi - lo) < 3 ? 2 : 1);
    g.append(lab);
  }
  const tl = svg("text", { x: L, y: H - 3, class: "tick" });
  tl.textContent = "-" + Math.round(span_s / 60) + " min";
  g.append(tl);
  const tt = svg("text", { x: W - R, y: H - 3, class: "tick", "text-anchor": "end" });
  tt.textContent = "now";
  g.append(tt);
  const title_ = svg("text", { x: L + 4, y: T + 11, class: "title" });
  title_.textContent = title;
  g.append(title_);
  for (const l of opt.limits || []) {
    g.append(svg("line", { x1: L, x2: W - R, y1: y(l), y2: y(l), class: "limit" }));
  }
  const path = (c) => {
    let d = "";
    for (const p of points) {
      const v = p[c];
      if (typeof v !== "number" || !isFinite(v) || p[0] < t0) { continue; }
      d += (d ? "L" : "M") + x(p[0]).toFixed(1) + " " + y(v).toFixed(1);
    }
    return d;
  };
  if (opt.ref) g.append(svg("path", { d: path(opt.ref) || "M0 0", class: "ref" }));
  g.append(svg("path", { d: path(col) || "M0 0", class: "series" }));
  return g;
}

function drawGateways(s) {
  const cards = [];
  for (const g of s.gateways) {
    const rows = g.links.map((l) =>
      el(
        "tr",
        { "data-fault": String(l.fault) },
        el("td", {}, l.name),
        el("td", { class: "link-state" }, l.state.toUpperCase()),
        el("td", {}, fmt(l.rate_hz, 1) + " Hz"),
        el("td", {}, String(l.frames)),
        el("td", {}, String(l.seq_lost)),
        el("td", {}, String(l.bad_crc + l.malformed)),
        el("td", {}, String(l.refused)),
      ),
    );
    const r = g.recorder;
    cards.push(
      el(
        "article",
        { class: "gateway", "data-name": g.name, "data-state": g.state },
        el("h2", {}, "Gateway " + g.name, el("span", { class: "gw-state" }, g.state.toUpperCase())),
        el("div", { class: "age" }, "status " + (g.status_age_s === null ? "none yet" : age(g.status_age_s) + " ago") + (g.uptime_s !== null ? " · up " + age(g.uptime_s) : "")),
        el(
          "table",
          {},
          el("thead", {}, el("tr", {}, ...["link", "state", "rate", "frames", "lost", "bad", "refused"].map((h) => el("th", {}, h)))),
          el("tbody", {}, ...rows),
        ),
        el(
          "div",
          { class: "recorder" + (r && r.error ? " bad" : "") },
          r
            ? "Recorder: " + (r.writing ? "writing " + (r.file || "") + " (" + (r.file_bytes / 1e6).toFixed(1) + " MB)" : "not writing") +
                (r.free_bytes !== null ? " · free " + (r.free_bytes / 1e9).toFixed(1) + " GB" : "") +
                (r.queue_drops ? " · " + r.queue_drops + " lost" : "") +
                (r.error ? " · ERROR " + r.error : "")
            : "Recorder: none",
        ),
      ),
    );
  }
  if (!cards.length) cards.push(el("p", { class: "empty" }, "No gateway seen yet."));
  $("gateways").replaceChildren(...cards);
}

// ---- sound and acknowledgement --------------------------------------------------------

// Browsers start sound only after a gesture: the first press anywhere turns it on.
function enableSound() {
  if (state.audio) return;
  const Ctx = window.AudioContext || window.webkitAudioContext;
  if (!Ctx) return;
  state.audio = new Ctx();
  $("sound").textContent = "Sound is on";
  $("sound").disabled = true;
}
document.addEventListener("pointerdown", enableSound, { once: true });
$("sound").addEventListener("click", enableSound);

function beep() {
  const a = state.audio;
  if (!a || a.state !== "running") return;
  const o = a.createOscillator();
  const g = a.createGain();
  o.frequency.value = 880;
  g.gain.setValueAtTime(0.3, a.currentTime);
  g.gain.exponentialRampToValueAtTime(0.001, a.currentTime + 0.4);
  o.connect(g).connect(a.destination);
  o.start();
  o.stop(a.currentTime + 0.4);
}

function sound(on) {
  if (on && !state.beepTimer) {
    beep();
    state.beepTimer = setInterval(beep, 1500);
  } else if (!on && state.beepTimer) {
    clearInterval(state.beepTimer);
    state.beepTimer = null;
  }
}

function headers() {
  const h = { "Content-Type": "application/json" };
  const t = $("token").value.trim();
  if (t) h["Authorization"] = "Bearer " + t;
  return h;
}

const who = $("who");
who.value = localStorage.getItem("salvage.who") || "";
who.addEventListener("change", () => localStorage.setItem("salvage.who", who.value.trim()));

// Who this page is signed in as: the name of the crew certificate its connection presented
// (the dashboard then takes commands and acknowledgements in that name, without the token).
async function session() {
  let s;
  try {
    const r = await fetch("/api/session");
    if (!r.ok) return;
    s = await r.json();
  } catch (e) {
    return;
  }
  const e = $("session");
  if (s.signed_in_as) {
    e.dataset.by = "certificate";
    e.textContent = "Signed in as " + s.signed_in_as + " (certificate)";
    who.value = s.signed_in_as;
    who.readOnly = true;
    $("token-row").hidden = true;
  } else {
    e.dataset.by = "none";
    e.textContent = s.client_ca ? "No crew certificate" + (s.token ? ": the token is needed to act" : ": view only") : "";
    who.readOnly = false;
    $("token-row").hidden = false;
  }
}

$("ack").addEventListener("click", async () => {
  const s = state.snap;
  if (!s) return;
  const name = who.value.trim();
  if (!name) {
    $("ack-reply").textContent = "Type your name to acknowledge.";
    who.focus();
    return;
  }
  const alarms = s.alarms.filter((a) => !a.acknowledged_by).map((a) => a.id);
  try {
    const r = await fetch("/api/ack", { method: "POST", headers: headers(), body: JSON.stringify({ who: name, alarms }) });
    const j = await r.json();
    $("ack-reply").textContent = r.ok ? "Acknowledged by " + j.ack.who : "Not acknowledged (" + r.status + "): " + j.error;
  } catch (e) {
    $("ack-reply").textContent = "Not acknowledged: " + e;
  }
});

// ---- commands -------------------------------------------------------------------------

function params(cmd) {
  const p = {};
  for (const input of document.querySelectorAll("[id^='cmd-" + cmd + "-']")) {
    const name = input.id.slice(("cmd-" + cmd + "-").length);
    if (input.value.trim() !== "") p[name] = Number(input.value);
  }
  return p;
}

function ask(text) {
  return new Promise((resolve) => {
    $("confirm-text").textContent = text;
    $("confirm").hidden = false;
    const done = (v) => {
      $("confirm").hidden = true;
      $("confirm-yes").onclick = null;
      $("confirm-no").onclick = null;
      resolve(v);
    };
    $("confirm-yes").onclick = () => done(true);
    $("confirm-no").onclick = () => done(false);
  });
}

for (const b of document.querySelectorAll("button[data-cmd]")) {
  b.addEventListener("click", async () => {
    const cmd = b.dataset.cmd;
    const p = params(cmd);
    const words = Object.entries(p).map(([k, v]) => k + " " + v).join(", ");
    if (!(await ask("Send " + cmd.toUpperCase().replaceAll("_", " ") + (words ? " (" + words + ")" : "") + " to the board?"))) {
      $("cmd-result").textContent = cmd + ": not sent";
      return;
    }
    const out = $("cmd-result");
    out.dataset.outcome = "pending";
    out.textContent = cmd + ": sent, waiting for the board…";
    try {
      const r = await fetch("/api/command/" + cmd, { method: "POST", headers: headers(), body: JSON.stringify(p) });
      const j = await r.json();
      if (!r.ok) {
        out.dataset.outcome = "refused";
        out.textContent = cmd + ": REFUSED (" + r.status + "): " + j.error;
      } else if (j.refused) {
        out.dataset.outcome = "refused";
        out.textContent = cmd + ": REFUSED by the gateway: " + j.refused;
      } else {
        const o = j.reply.outcome || "?";
        out.dataset.outcome = o;
        out.textContent = cmd + ": " + o.toUpperCase() + (j.reply.result ? " " + j.reply.result : "") + " · " + JSON.stringify(j.reply);
      }
    } catch (e) {
      out.dataset.outcome = "error";
      out.textContent = cmd + ": no answer from the dashboard: " + e;
    }
  });
}

session();
connect();
