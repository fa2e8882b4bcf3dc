// freeplay's live view: a Foxglove WebSocket client (foxglove.sdk.v1) that
// decodes the node's CDR messages and draws each surface with uPlot.
// Written from the protocol's specification; no framework, no network but
// the page's own host.
"use strict";

const WINDOW_S = 20;        // seconds of trace a panel shows
const MAX_PANELS = 12;      // panels drawn at once; the table lists every surface
const DEG = 180 / Math.PI;

// CDR (little or big endian, after the 4-byte encapsulation header); the
// alignment counts from the end of that header, as in ROS 2.
class Cdr {
  constructor(bytes) {
    this.v = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
    this.le = bytes[1] === 1;
    this.o = 4;
  }
  align(n) { const r = (this.o - 4) % n; if (r) this.o += n - r; }
  u8() { return this.v.getUint8(this.o++); }
  i32() { this.align(4); const x = this.v.getInt32(this.o, this.le); this.o += 4; return x; }
  u32() { this.align(4); const x = this.v.getUint32(this.o, this.le); this.o += 4; return x; }
  u64() { this.align(8); const x = this.v.getBigUint64(this.o, this.le); this.o += 8; return Number(x); }
  f64() { this.align(8); const x = this.v.getFloat64(this.o, this.le); this.o += 8; return x; }
  str() { const n = this.u32(); const s = new TextDecoder().decode(new Uint8Array(this.v.buffer, this.v.byteOffset + this.o, Math.max(0, n - 1))); this.o += n; return s; }
  header() { return { sec: this.i32(), nanosec: this.u32(), frame_id: this.str() }; }
}

const decoders = {
  "freeplay_msgs/msg/AeroelasticState": (c) => ({
    header: c.header(), step: c.u64(), sim_time_s: c.f64(), true_airspeed_m_s: c.f64(), air_density_kg_m3: c.f64(),
    reduced_velocity: c.f64(), commanded_deflection_rad: c.f64(), pitch_rad: c.f64(), pitch_rate_rad_s: c.f64(),
    plunge_m: c.f64(), plunge_rate_m_s: c.f64(), induced_flow_m_s: c.f64(), gust_velocity_m_s: c.f64(),
  }),
  "freeplay_msgs/msg/FlutterStatus": (c) => ({
    header: c.header(), step: c.u64(), state: c.u8(), flag: c.u8() !== 0, amplitude_rad: c.f64(), frequency_hz: c.f64(),
    period: c.u32(), growth_rate_per_s: c.f64(), damping_ratio: c.f64(), linear_flutter_airspeed_m_s: c.f64(),
    flutter_margin: c.f64(), measured_flutter_airspeed_m_s: c.f64(), measured_flutter_margin: c.f64(),
  }),
  "std_msgs/msg/Bool": (c) => ({ data: c.u8() !== 0 }),
};
const STATES = ["STABLE", "LCO", "IRREGULAR", "DIVERGENT"];

const surfaces = new Map();   // name → model
const channels = new Map();   // channel id → {topic, schemaName, surface, kind}
const subscriptions = new Map(); // subscription id → channel id
let nextSub = 1, ws = null, samples = 0, serverInfo = null, playbackPaused = false;

function el(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}
const fmt = (x, digits) => (x === undefined || x === null || !isFinite(x)) ? "–" : x.toFixed(digits);

function surface(name) {
  let s = surfaces.get(name);
  if (s) return s;
  s = { name, t: [], pitch: [], plunge: [], samples: 0, status: null, flag: false, last: null, panel: null, row: null, dirty: true };
  surfaces.set(name, s);
  const row = el("tr", { "data-surface": name });
  for (let i = 0; i < 8; i++) row.appendChild(el("td"));
  row.cells[0].textContent = name;
  row.addEventListener("click", () => { showPanel(s); });
  document.querySelector("#fleet tbody").appendChild(row);
  s.row = row;
  document.getElementById("fleet").hidden = surfaces.size < 2;
  if (document.querySelectorAll("section.surface").length < MAX_PANELS) showPanel(s);
  return s;
}

function showPanel(s) {
  if (s.panel) { s.panel.scrollIntoView({ block: "nearest" }); return; }
  const panel = el("section", { class: "surface", "data-surface": s.name, "data-samples": "0" });
  const h = el("h2");
  h.append(el("span", {}, s.name), el("span", { class: "badge state" }, "–"), el("span", { class: "flag" }, "flag down"));
  panel.appendChild(h);
  const plot = el("div", { class: "plot" });
  panel.appendChild(plot);
  const dl = el("dl");
  for (const [key, label] of [["amplitude", "amplitude"], ["frequency", "frequency"], ["damping", "damping ζ"], ["margin", "flutter margin"],
                              ["airspeed", "airspeed"], ["vf", "linear V_f"], ["measured", "measured V_f"], ["pitch", "pitch"]]) {
    dl.append(el("dt", {}, label), el("dd", { "data-field": key }, "–"));
  }
  panel.appendChild(dl);
  document.getElementById("panels").appendChild(panel);
  s.panel = panel;
  s.plot = new uPlot({
    width: 610, height: 200,
    scales: { x: { time: false } },
    axes: [{ label: "time, s" }, { label: "pitch, °", scale: "deg" }, { label: "plunge, mm", scale: "mm", side: 1, grid: { show: false } }],
    series: [{}, { label: "pitch °", stroke: "#1f5fbf", scale: "deg", width: 1.5 }, { label: "plunge mm", stroke: "#d9822b", scale: "mm", width: 1 }],
  }, [[], [], []], plot);
  subscribeSurface(s.name);
  s.dirty = true;
}

function subscribe(channelIds) {
  const subs = [];
  for (const id of channelIds) {
    if ([...subscriptions.values()].includes(id)) continue;
    const sub = nextSub++;
    subscriptions.set(sub, id);
    subs.push({ id: sub, channelId: id });
  }
  if (subs.length) ws.send(JSON.stringify({ op: "subscribe", subscriptions: subs }));
}

// States only for the surfaces drawn; status and flag for every one.
function subscribeSurface(name) {
  if (!ws) return;
  subscribe([...channels.entries()].filter(([, c]) => c.surface === name && c.kind === "state").map(([id]) => id));
}

function onAdvertise(list) {
  const always = [];
  for (const c of list) {
    const m = /^\/(.+)\/(state|flutter_status|lco_flag)$/.exec(c.topic);
    const info = { topic: c.topic, schemaName: c.schemaName, surface: m ? m[1] : null, kind: m ? m[2] : null };
    channels.set(c.id, info);
    if (!m) continue;
    const s = surface(m[1]);
    if (info.kind !== "state") always.push(c.id);
    else if (s.panel) subscribe([c.id]);
  }
  subscribe(always);
}

function onMessage(sub, timeNs, payload) {
  const ch = channels.get(subscriptions.get(sub));
  if (!ch) return;
  const decode = decoders[ch.schemaName];
  if (!decode) return;
  let m;
  try { m = decode(new Cdr(payload)); } catch (e) { return; }
  const s = surface(ch.surface);
  if (ch.kind === "state") {
    s.t.push(m.sim_time_s); s.pitch.push(m.pitch_rad * DEG); s.plunge.push(m.plunge_m * 1000);
    while (s.t.length && s.t[0] < m.sim_time_s - WINDOW_S) { s.t.shift(); s.pitch.shift(); s.plunge.shift(); }
    s.samples++; samples++;
    s.last = m;
    if (s.panel) {
      s.panel.dataset.samples = s.samples;
      s.panel.dataset.lastStampNs = String(BigInt(m.header.sec) * 1000000000n + BigInt(m.header.nanosec));
      s.panel.dataset.lastStep = m.step;
      s.panel.dataset.lastPitchRad = m.pitch_rad;
    }
    const sum = document.getElementById("summary");
    sum.dataset.samples = samples;
  } else if (ch.kind === "flutter_status") {
    s.status = m;
    if (s.panel) s.panel.dataset.state = STATES[m.state] || "?";
  } else if (ch.kind === "lco_flag") {
    s.flag = m.data;
    if (s.panel) s.panel.dataset.flag = m.data;
  }
  s.dirty = true;
}

function render() {
  let air = null, time = null;
  for (const s of surfaces.values()) {
    if (s.last) { air = s.last.true_airspeed_m_s; time = s.last.sim_time_s; }
    if (!s.dirty) continue;
    s.dirty = false;
    const st = s.status, state = st ? (STATES[st.state] || "?") : "–";
    const cells = s.row.cells;
    cells[1].textContent = state; cells[2].textContent = s.flag ? "UP" : "down";
    cells[3].textContent = st ? fmt(st.amplitude_rad * DEG, 3) : "–";
    cells[4].textContent = st ? fmt(st.frequency_hz, 2) : "–";
    cells[5].textContent = st ? fmt(st.damping_ratio, 3) : "–";
    cells[6].textContent = st ? fmt(st.flutter_margin, 3) : "–";
    cells[7].textContent = s.last ? fmt(s.last.pitch_rad * DEG, 3) : "–";
    s.row.classList.toggle("flagged", s.flag);
    if (!s.panel) continue;
    const badge = s.panel.querySelector(".state");
    badge.textContent = state; badge.className = "badge state " + state;
    s.panel.querySelector(".flag").textContent = s.flag ? "FLAG UP" : "flag down";
    const set = (k, v) => { s.panel.querySelector(`[data-field="${k}"]`).textContent = v; };
    if (st) {
      set("amplitude", fmt(st.amplitude_rad * DEG, 3) + " °");
      set("frequency", fmt(st.frequency_hz, 2) + " Hz");
      set("damping", fmt(st.damping_ratio, 3));
      set("margin", fmt(st.flutter_margin, 3));
      set("vf", fmt(st.linear_flutter_airspeed_m_s, 1) + " m/s");
      set("measured", fmt(st.measured_flutter_airspeed_m_s, 1) + " m/s");
    }
    if (s.last) {
      set("airspeed", fmt(s.last.true_airspeed_m_s, 1) + " m/s");
      set("pitch", fmt(s.last.pitch_rad * DEG, 3) + " °");
    }
    s.plot.setData([s.t, s.pitch, s.plunge]);
  }
  document.getElementById("summary").textContent = samples;
  if (air !== null) document.getElementById("airspeed").textContent = fmt(air, 1) + " m/s";
  if (time !== null) document.getElementById("time").textContent = fmt(time, 2) + " s";
}

function setPlayback(values) {
  for (const p of values) {
    if (p.name === "playback.paused") { playbackPaused = !!p.value; document.getElementById("pause").textContent = playbackPaused ? "play" : "pause"; }
    if (p.name === "playback.speed" && p.value !== undefined) document.getElementById("speed").value = String(p.value);
  }
}

function connect() {
  const conn = document.getElementById("connection");
  ws = new WebSocket(`ws://${location.host}/`, ["foxglove.sdk.v1"]);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { conn.textContent = "open"; conn.dataset.connected = "true"; };
  ws.onclose = () => {
    conn.textContent = "closed: reconnecting"; conn.dataset.connected = "false";
    subscriptions.clear(); channels.clear();
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") {
      const op = JSON.parse(ev.data);
      if (op.op === "serverInfo") {
        serverInfo = op;
        document.getElementById("title").textContent = "freeplay: " + op.name;
        if ((op.metadata || {}).mode === "replay") {
          document.getElementById("playback").classList.add("on");
          ws.send(JSON.stringify({ op: "subscribeParameterUpdates", parameterNames: ["playback.paused", "playback.speed"] }));
          ws.send(JSON.stringify({ op: "getParameters", parameterNames: ["playback.paused", "playback.speed"], id: "playback" }));
        }
      } else if (op.op === "advertise") onAdvertise(op.channels);
      else if (op.op === "parameterValues") setPlayback(op.parameters);
      else if (op.op === "status") document.getElementById("note").textContent = op.message;
      return;
    }
    const b = new Uint8Array(ev.data);
    const v = new DataView(ev.data);
    if (b[0] === 1) onMessage(v.getUint32(1, true), v.getBigUint64(5, true), b.subarray(13));
    else if (b[0] === 2) document.getElementById("time").dataset.timeNs = String(v.getBigUint64(1, true));
  };
}

document.getElementById("pause").addEventListener("click", () => {
  ws.send(JSON.stringify({ op: "setParameters", parameters: [{ name: "playback.paused", value: !playbackPaused }], id: "playback" }));
});
document.getElementById("speed").addEventListener("change", (e) => {
  ws.send(JSON.stringify({ op: "setParameters", parameters: [{ name: "playback.speed", value: Number(e.target.value), type: "float64" }], id: "playback" }));
});
setInterval(render, 200);
connect();
