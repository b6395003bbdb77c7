// spacehil live page: server-sent events -> rolling buffers -> uPlot charts.
// window.live holds the page's state (the browser tests read it).
"use strict";
(function () {
  const WINDOW_S = 10.0;
  const KEYS = ["t", "Fm", "Fc", "Ft", "vd", "va", "pen", "E", "Ea"];
  const buf = {};
  KEYS.forEach((k) => (buf[k] = []));
  const live = (window.live = { points: 0, messages: 0, snapshots: 0, state: "connecting",
                                reason: null, code: null, status: null, collisions: [] });

  function ticks(u, vals) {
    return vals.map((v) => (v === null ? "" : String(Number(v.toPrecision(4)))));
  }

  function chart(id, series, scale) {
    const el = document.getElementById(id);
    const w = Math.max(300, el.clientWidth - 10);
    const opts = {
      width: w, height: 230,
      scales: { x: { time: false } },
      legend: { live: false },
      axes: [{ label: "t [s]", values: ticks }, { size: 60, values: ticks }],
      series: [{ label: "t" }].concat(series.map((s) => ({
        label: s[0], stroke: s[1], width: 1.5, spanGaps: false, points: { show: false } })))
    };
    const data = [[]].concat(series.map(() => []));
    const u = new uPlot(opts, data, el);
    return { u: u, keys: series.map((s) => s[2]), scale: scale || 1.0 };
  }
  const charts = [
    chart("p_force", [["true (sim.)", "#9ca3af", "Ft"], ["measured", "#2563eb", "Fm"],
                      ["compensated", "#dc2626", "Fc"]]),
    chart("p_vel", [["commanded (v_des)", "#7c3aed", "vd"], ["actual (FK)", "#059669", "va"]], 1e3),
    chart("p_pen", [["penetration", "#b45309", "pen"]]),
    chart("p_energy", [["into the contact (sim.)", "#9ca3af", "Ea"],
                       ["port energy E_port", "#0f766e", "E"]])
  ];

  function trim() {
    const t = buf.t;
    if (!t.length) return;
    const t0 = t[t.length - 1] - WINDOW_S;
    let i = 0;
    while (i < t.length && t[i] < t0) i++;
    if (i > 0) KEYS.forEach((k) => buf[k].splice(0, i));
  }

  // redraw at most every RENDER_MS (the updates come at 25 Hz): the browser's CPU is the
  // machine's too, and a software-rendered canvas costs
  const RENDER_MS = 80;
  let dirty = false;
  let latest = null;
  function render() {
    if (!dirty) return;
    dirty = false;
    const m = latest;
    setText("tsim", fmt(live.t_last, 2));
    status(m.status);
    table(m.collisions);
    ident(m.ident);
    charts.forEach((c) => {
      const d = [buf.t].concat(c.keys.map((k) =>
        c.scale === 1.0 ? buf[k] : buf[k].map((v) => (v === null ? null : v * c.scale))));
      c.u.setData(d);
    });
    live.renders = (live.renders || 0) + 1;
  }

  const $ = (id) => document.getElementById(id);
  // touch the DOM only where a value changed (each change costs a layout and a paint)
  const shown = {};
  function setText(id, v) {
    const t = String(v);
    if (shown[id] !== t) { shown[id] = t; $(id).textContent = t; }
  }
  const fmt = (v, d) => (v === null || v === undefined ? "-" : Number(v).toFixed(d));

  function status(s) {
    if (!s) return;
    live.status = s;
    live.state = s.state;
    live.reason = s.reason;
    live.code = s.code;
    setText("run", s.scenario + " (" + s.strategy + ")" + (s.mode === "emulate" ? ", emulator" : ""));
    const st = $("state");
    let label = s.state;
    if (s.stop_requested && s.state === "running") label = "stop requested";
    setText("state", label + (s.code ? ": " + s.code : ""));
    const cls = "state " + s.state.replace(" ", "-");
    if (st.className !== cls) st.className = cls;
    setText("reason", s.reason || "");
    setText("cycles", s.cycles);
    setText("late", s.late);
    setText("missed", s.missed);
    setText("deadline", s.deadline_misses);
    setText("gaps", s.sensor_gaps);
    setText("faults", s.sensor_faults + s.rail_faults);
    setText("latency", fmt(s.latency_us, 1));
    setText("latmax", fmt(s.latency_max_us, 1));
    setText("normal", "(" + s.normal.join(", ") + ")");
    setText("truthstate", s.truth === "ready" ? "" : "(truth: " + s.truth + ")");
    const ended = s.state !== "running" && s.state !== "starting";
    $("stop").disabled = ended || s.stop_requested;
  }

  function table(rows) {
    if (!rows) return;
    live.collisions = rows;
    const key = JSON.stringify(rows);
    if (key === shown.coll) return;
    shown.coll = key;
    const tb = document.querySelector("#coll tbody");
    tb.innerHTML = rows.slice().reverse().map((r) =>
      "<tr><td>" + r.n + "</td><td>" + fmt(r.t, 3) + "</td><td>" + fmt(r.cov, 3) + "</td><td>" +
      fmt(r.cof, 3) + "</td><td>" + fmt(r.peak, 1) + "</td><td>" + fmt(r.truth_cov, 3) +
      "</td><td>" + fmt(r.dcov, 3) + "</td></tr>").join("");
  }

  function ident(d) {
    if (!d) return;
    live.ident = d;
    const kN = (v) => (v === null ? null : v * 1e-3);
    setText("k_now", d.updates ? fmt(kN(d.k), 2) : "no update yet");
    setText("c_now", fmt(kN(d.c), 4));
    setText("k_mean", d.k_mean === null ? "-" :
      fmt(kN(d.k_mean), 2) + " ± " + fmt(kN(d.k_std), 2) + " (n = " + d.n + ")");
    setText("c_mean", d.c_mean === null ? "-" :
      fmt(kN(d.c_mean), 4) + " ± " + fmt(kN(d.c_std), 4));
    setText("k_ref", fmt(kN(d.k_ref), 2));
    setText("c_ref", fmt(kN(d.c_ref), 4));
  }

  function onmessage(ev) {
    const m = JSON.parse(ev.data);
    live.messages++;
    if (m.type === "snapshot") {
      live.snapshots++;
      KEYS.forEach((k) => (buf[k] = m[k].slice()));
    } else {
      KEYS.forEach((k) => Array.prototype.push.apply(buf[k], m[k]));
      live.points += m.t.length;
    }
    if (m.type === "snapshot") live.points += m.t.length;
    trim();
    live.buffered = buf.t.length;
    live.t_last = buf.t.length ? buf.t[buf.t.length - 1] : null;
    latest = m;  // shown (and copied into window.live) at the next render
    dirty = true;
  }
  setInterval(render, RENDER_MS);

  const es = new EventSource("/events");
  es.onmessage = onmessage;
  es.onopen = () => { setText("link", "live"); $("link").className = "ok"; live.connected = true; };
  es.onerror = () => {
    live.connected = false;
    setText("link", "server gone: the last state is shown");
    $("link").className = "lost";
    if (live.state !== "running") es.close();
  };

  $("stop").addEventListener("click", () => {
    $("stop").disabled = true;
    fetch("/stop", { method: "POST", headers: { "Content-Type": "application/json" }, body: "{}" })
      .then((r) => r.json()).then(() => {
      live.stopSent = true;
    }).catch(() => { $("stop").disabled = false; });
  });
})();
