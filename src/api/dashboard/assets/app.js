// bridgewatch operator dashboard: hash-routed pages over the JSON API (/api/v1), drawn with the
// vendored uPlot. No build step. Every value from the API enters the DOM as text
// (textContent / createTextNode), never as HTML. No physics here: regressions, histograms and
// fits come from the API (docs/dashboard.md).

const API = "/api/v1";
const POLL_MS = 4000;
const SLOW_POLL_MS = 12000;
/** Ingest is "live" while its last block arrived within this many seconds (wall clock). */
const STALE_AFTER_S = 15;

// ---------------------------------------------------------------------------------------------
// Small helpers

window.__bwErrors = [];
window.addEventListener("error", (e) => window.__bwErrors.push(String(e.message)));
window.addEventListener("unhandledrejection", (e) => window.__bwErrors.push(String(e.reason)));

const $ = (id) => document.getElementById(id);

/** Element builder: attributes as properties or data-*, children as nodes or text. */
function el(tag, attrs = {}, ...children) {
  const n = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") n.className = v;
    else if (k.startsWith("data-")) n.setAttribute(k, String(v));
    else if (k === "on") for (const [ev, f] of Object.entries(v)) n.addEventListener(ev, f);
    else n[k] = v;
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null) continue;
    n.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return n;
}

class HttpError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

async function api(path, init) {
  const r = await fetch(API + path, { cache: "no-store", ...init });
  let body = null;
  try { body = await r.json(); } catch (_) { body = null; }
  if (!r.ok) {
    const e = body && body.error ? body.error : { code: "http_" + r.status, message: r.statusText };
    throw new HttpError(r.status, e.code, e.message);
  }
  return body;
}

/** GET that answers null on 404 (e.g. no indicator snapshot yet). */
async function apiOr404(path) {
  try { return await api(path); } catch (e) {
    if (e instanceof HttpError && e.status === 404) return null;
    throw e;
  }
}

const NS = 1e9;
const pad = (x) => String(x).padStart(2, "0");
function fmtTime(ns) {
  if (ns === null || ns === undefined) return "–";
  const d = new Date(ns / 1e6);
  return `${d.getUTCFullYear()}-${pad(d.getUTCMonth() + 1)}-${pad(d.getUTCDate())} ` +
    `${pad(d.getUTCHours())}:${pad(d.getUTCMinutes())}:${pad(d.getUTCSeconds())}`;
}
function fmt(x, digits = 1) {
  return x === null || x === undefined || !Number.isFinite(x) ? "–" : x.toFixed(digits);
}
const kN = (n) => (n === null || n === undefined ? null : n / 1000);
/** Display scale of a statistic's unit: weights in kN, frequencies in Hz. */
function unitScale(unit) { return unit === "N" ? { k: 1e-3, u: "kN" } : { k: 1, u: unit || "" }; }
function since(ns, nowNs) {
  if (!ns) return "never";
  const s = (nowNs - ns) / NS;
  if (s < 90) return `${s.toFixed(0)} s ago`;
  if (s < 5400) return `${(s / 60).toFixed(0)} min ago`;
  return `${(s / 3600).toFixed(1)} h ago`;
}
function card(k, v, s) {
  return el("div", { class: "card" }, el("div", { class: "k" }, k), el("div", { class: "v" }, v),
    s ? el("div", { class: "s" }, s) : null);
}
function setRows(tbody, rows) { tbody.replaceChildren(...rows); }
function td(v, cls) { return el("td", cls ? { class: cls } : {}, v); }
function stateCell(state) { return el("span", { class: `cell st-${state}` }, state); }

// ---------------------------------------------------------------------------------------------
// Charts (uPlot)

const AXIS = { stroke: "#c9d1d9", grid: { stroke: "#2a323d", width: 1 }, ticks: { stroke: "#2a323d", width: 1 } };
const COLORS = ["#5fb3ff", "#f0883e", "#3fb950", "#bc8cff", "#f85149", "#d29922"];
const charts = new Map();
/** An x axis of data time (s since the epoch) labelled in UTC, 24 h. */
const TIME_AXIS = {
  label: "data time (UTC)",
  values: (u, splits) => splits.map((s) => fmtTime(s * NS).slice(5, 16)),
  space: 90,
};
// For the browser test (tests/dashboard_browser.rs) and curious operators: the uPlot instances.
window.__bwCharts = charts;

function chartWidth(box) { return Math.max(260, box.clientWidth - 8); }

/**
 * Draws (or redraws) a chart in `box`. `data` is uPlot's columnar [x, y1, y2, ...]; the box gets
 * data-points = the number of finite y values, which the browser test reads.
 */
function plot(box, opts, data, extra = {}) {
  let points = 0;
  for (let i = 1; i < data.length; i++) for (const v of data[i]) if (v !== null && Number.isFinite(v)) points++;
  box.setAttribute("data-points", String(points));
  for (const [k, v] of Object.entries(extra)) box.setAttribute(k, String(v));
  const key = box.id;
  const old = charts.get(key);
  if (points === 0) {
    if (old) { old.destroy(); charts.delete(key); }
    box.replaceChildren(el("div", { class: "empty" }, opts.empty || "no data yet"));
    return null;
  }
  const sig = JSON.stringify(opts.series.map((s) => s.label)) + opts.title;
  if (old && old.__sig === sig && !opts.hooks) {
    old.setData(data);
    return old;
  }
  if (old) old.destroy();
  box.replaceChildren();
  const u = new uPlot({
    width: chartWidth(box),
    height: opts.height || 260,
    title: opts.title,
    scales: opts.scales || {},
    series: opts.series,
    axes: (opts.axes || []).map((a) => ({ ...AXIS, ...a })),
    legend: { show: true },
    cursor: { drag: { x: true, y: false } },
    hooks: opts.hooks || {},
    bands: opts.bands,
    // Room on the right for the last x tick label.
    padding: [10, 28, 0, 0],
  }, data, box);
  u.__sig = sig;
  charts.set(key, u);
  return u;
}

window.addEventListener("resize", () => {
  for (const [id, u] of charts) {
    const box = document.getElementById(id);
    if (box && box.offsetParent !== null) u.setSize({ width: chartWidth(box), height: u.height });
  }
});

const line = (label, color, extra = {}) => ({ label, stroke: color, width: 1.6, ...extra });
/** A derived line (fit, band edge): never with point markers. */
const thin = (label, color, extra = {}) => line(label, color, { points: { show: false }, ...extra });
const dots = (label, color, size = 5) => ({
  label, stroke: color, fill: color, paths: () => null, points: { show: true, size, stroke: color, fill: color },
});

/** A hook that draws dashed vertical lines at `xs` (x-scale values). */
function markersHook(xs, color = "#e6edf3b0") {
  return {
    draw: [(u) => {
      const ctx = u.ctx;
      ctx.save();
      ctx.strokeStyle = color;
      ctx.lineWidth = 1.5 * devicePixelRatio;
      ctx.setLineDash([6 * devicePixelRatio, 4 * devicePixelRatio]);
      for (const x of xs) {
        const px = u.valToPos(x, "x", true);
        if (px < u.bbox.left || px > u.bbox.left + u.bbox.width) continue;
        ctx.beginPath();
        ctx.moveTo(px, u.bbox.top);
        ctx.lineTo(px, u.bbox.top + u.bbox.height);
        ctx.stroke();
      }
      ctx.restore();
    }],
  };
}

// ---------------------------------------------------------------------------------------------
// Shared state: the status bar

let lastStatus = null;

async function refreshStatus() {
  const s = await api("/status");
  lastStatus = s;
  $("site-name").textContent = `bridgewatch · ${s.site}`;
  document.title = `bridgewatch · ${s.site}`;
  const ing = s.ingest;
  const age = ing.last_block_wall_ns ? (s.now_ns - ing.last_block_wall_ns) / NS : Infinity;
  const live = ing.ready && age < STALE_AFTER_S;
  const badge = $("ingest-badge");
  badge.textContent = live ? `live · ${ing.source}` : `stale · ${ing.source || "no source"}`;
  badge.className = "badge " + (live ? "live" : "stale");
  badge.title = ing.message || "";
  $("data-clock").textContent = ing.last_block_ns ? fmtTime(ing.last_block_ns) + " UTC" : "";
  const na = $("nav-alarms");
  na.hidden = !s.open_alarms;
  na.textContent = String(s.open_alarms);
  $("foot-updated").textContent = `updated ${new Date().toISOString().slice(11, 19)} UTC (browser clock)`;
  return s;
}

/** Alarm state per (statistic bin) from the snapshot's alarm instances. */
function binStates(snapshot) {
  const m = new Map();
  const rank = { firing: 3, acknowledged: 2, pending: 1 };
  for (const a of snapshot.alarms || []) {
    let st = a.state;
    if (st === "inactive" && a.breaches > 0) st = "pending";
    if (!rank[st]) continue;
    const key = a.bin === null || a.bin === undefined ? "all" : String(a.bin);
    if (!m.has(key) || rank[st] > rank[m.get(key)]) m.set(key, st);
  }
  return m;
}

// ---------------------------------------------------------------------------------------------
// Overview

async function overview() {
  const s = await refreshStatus();
  const [counts, snap] = await Promise.all([api("/vehicles/counts"), apiOr404("/indicators")]);
  const ing = s.ingest;
  const lv = s.last_vehicle;
  const today = counts.days.length ? counts.days[counts.days.length - 1] : null;
  $("ov-cards").replaceChildren(
    card("Site", s.site, `source: ${ing.source}${ing.speed_factor ? ` · ${fmt(ing.speed_factor, 0)}× real time` : ""}`),
    card("Ingest", $("ingest-badge").textContent, `last block ${since(ing.last_block_wall_ns, s.now_ns)} (wall clock)`),
    card("Last vehicle", lv ? `${lv.class} · ${fmt(kN(lv.strain.gvw_n), 1)} kN` : "none yet",
      lv ? `${fmtTime(lv.time_ns)} UTC · lane ${lv.lane} · ${fmt(lv.speed_mps * 3.6, 0)} km/h` : ""),
    card("Open alarms", String(s.open_alarms), s.open_alarms ? "see Alarms" : "all quiet"),
    card("Traffic today", today ? String(today.count) : "0", today ? `vehicles on ${today.day} (data time)` : ""),
    card("Stored", String(s.stored_vehicles), `vehicles · ${ing.rejected} events rejected`),
  );
  $("ov-cards").children[3].classList.toggle("alarm", s.open_alarms > 0);
  // Traffic per day as bars.
  const days = counts.days.slice(-30);
  plot($("ch-counts"), {
    title: "",
    height: 180,
    scales: { x: { time: false } },
    series: [{ label: "day", value: (u, v) => (v === null ? "–" : days[v] ? days[v].day : "") },
      { label: "vehicles per day", stroke: COLORS[0], fill: "#5fb3ff55", paths: uPlot.paths.bars({ size: [0.6, 60] }), points: { show: false } }],
    axes: [{ label: "day (UTC)", values: (u, vals) => vals.map((v) => (Number.isInteger(v) && days[v] ? days[v].day.slice(5) : "")), incrs: [1] },
      { label: "vehicles", size: 60 }],
    empty: "no vehicles yet",
  }, [days.map((_, i) => i), days.map((d) => d.count)]);
  // Indicators per bin.
  const box = $("ov-indicators");
  if (!snap) {
    box.replaceChildren(el("p", { class: "hint" }, "No indicator snapshot yet: the monitor has not evaluated a vehicle."));
    return;
  }
  const states = binStates(snap);
  const tables = snap.statistics.map((stat) => {
    const sc = unitScale(stat.unit);
    const rows = stat.bins.map((b) => {
      let st = states.get(String(b.bin)) || states.get("all");
      if (!st) st = b.baseline_frozen ? "ok" : "learning";
      const ratio = b.std_ratio;
      return el("tr", { class: `row-${st}`, "data-state": st },
        td(`${b.bin}`), td(`${fmt(b.lower_c, 1)} … ${fmt(b.upper_c, 1)}`),
        td(stateCell(st)),
        td(String(b.current.n), "num"), td(fmt(b.current.mean * sc.k, 2), "num"), td(fmt(b.current.std * sc.k, 2), "num"),
        td(String(b.baseline.n), "num"), td(fmt(b.baseline.mean * sc.k, 2), "num"), td(fmt(b.baseline.std * sc.k, 2), "num"),
        td(fmt(ratio, 3), "num"), td(fmt(b.mean_shift_sigma, 2), "num"),
        td(b.variance_test ? fmt(b.variance_test.p_two_sided, 3) : "–", "num"));
    });
    return el("div", {},
      el("h3", {}, `${stat.statistic} `, el("small", {}, `${stat.accepted} accepted · values in ${sc.u} · phase ${snap.phase}`)),
      el("div", { class: "table-wrap" }, el("table", { class: "data", "data-statistic": stat.statistic },
        el("thead", {}, el("tr", {}, ["bin", "range, °C", "state", "n cur", `mean cur, ${sc.u}`, `std cur, ${sc.u}`,
          "n base", `mean base, ${sc.u}`, `std base, ${sc.u}`, "std ratio", "mean shift, σ", "F-test p"].map((h) => el("th", {}, h)))),
        el("tbody", {}, rows))));
  });
  box.replaceChildren(...tables);
}

// ---------------------------------------------------------------------------------------------
// Vehicles

let vehFilter = new URLSearchParams();
let vehOlder = [];
let vehCursor = null;

function vehRow(v) {
  const tr = el("tr", { class: "click", "data-id": v.id, on: { click: () => { location.hash = `#/vehicles/${v.id}`; } } },
    td(String(v.id)), td(fmtTime(v.time_ns)), td(String(v.lane)), td(v.class), td(String(v.axle_count), "num"),
    td(fmt(v.speed_mps * 3.6, 1), "num"), td(fmt(kN(v.strain.gvw_n), 1), "num"),
    td(v.acceleration ? fmt(kN(v.acceleration.gvw_n), 1) : "–", "num"),
    td(fmt(v.temperature_c, 1), "num"), td(fmt(v.free_vibration_hz, 2), "num"),
    td(v.flag_names.length ? v.flag_names.join(", ") : "–"));
  return tr;
}

function toNsParam(local) {
  // datetime-local is read as UTC (the page shows UTC everywhere).
  if (!local) return null;
  const ms = Date.parse(local + (local.length === 16 ? ":00Z" : "Z"));
  return Number.isFinite(ms) ? new Date(ms).toISOString() : null;
}

function readFilter() {
  const f = new FormData($("veh-filter"));
  const q = new URLSearchParams();
  const from = toNsParam(f.get("from"));
  const to = toNsParam(f.get("to"));
  if (from) q.set("from", from);
  if (to) q.set("to", to);
  for (const k of ["lane", "class", "min_gvw_kn", "max_gvw_kn"]) {
    const v = String(f.get(k) || "").trim();
    if (v) q.set(k, v);
  }
  return q;
}

async function vehicleList() {
  await refreshStatus();
  const q = new URLSearchParams(vehFilter);
  q.set("limit", "50");
  const page = await api("/vehicles?" + q.toString());
  const rows = page.items.map(vehRow);
  const extra = vehOlder.map(vehRow);
  setRows($("veh-table").tBodies[0], rows.concat(extra));
  if (!vehOlder.length) vehCursor = page.next_cursor;
  $("veh-more").hidden = !vehCursor;
  $("veh-hint").textContent = `${page.items.length + vehOlder.length} shown, newest first` +
    (vehFilter.toString() ? " · filtered" : "") + " · refreshes every few seconds";
}

async function vehicleOlder() {
  if (!vehCursor) return;
  const q = new URLSearchParams(vehFilter);
  q.set("limit", "50");
  q.set("cursor", vehCursor);
  const page = await api("/vehicles?" + q.toString());
  vehOlder = vehOlder.concat(page.items);
  vehCursor = page.next_cursor;
  await vehicleList();
}

let detailShown = null;

async function vehicleDetail(id) {
  await refreshStatus();
  if (detailShown === id) return; // a stored vehicle does not change
  const d = await api(`/vehicles/${encodeURIComponent(id)}`);
  const v = d.vehicle;
  $("veh-title").textContent = `Vehicle ${v.id} · class ${v.class} · lane ${v.lane} · ${fmtTime(v.time_ns)} UTC`;
  $("veh-cards").replaceChildren(
    card("GVW strain B-WIM", `${fmt(kN(v.strain.gvw_n), 1)} kN`, `axles: ${v.strain.axle_loads_n.map((x) => fmt(x / 1000, 1)).join(" · ")} kN`),
    card("GVW acceleration B-WIM", v.acceleration ? `${fmt(kN(v.acceleration.gvw_n), 1)} kN` : "–",
      v.acceleration ? `axles: ${v.acceleration.axle_loads_n.map((x) => fmt(x / 1000, 1)).join(" · ")} kN` : "no acceleration signal"),
    card("Speed", `${fmt(v.speed_mps * 3.6, 1)} km/h`, `${fmt(v.speed_mps, 2)} m/s`),
    card("Axle spacings", v.spacings_m.length ? v.spacings_m.map((x) => fmt(x, 2)).join(" · ") + " m" : "–", `${v.axle_count} axles`),
    card("Deck temperature", `${fmt(v.temperature_c, 1)} °C`, `f₁ free vibration: ${fmt(v.free_vibration_hz, 2)} Hz`),
    card("Fit quality", `χ²ᵣ ${fmt(v.strain.reduced_chi2, 2)}`, `condition number ${fmt(v.strain.condition_number, 1)}`),
  );
  const flags = $("veh-flags");
  flags.replaceChildren(...(v.flag_names.length ? v.flag_names.map((f) => el("span", { class: "flag" }, f))
    : [el("span", { class: "flag none" }, "no warning flags")]));
  const sig = d.signals;
  if (!sig) {
    for (const id2 of ["ch-strain", "ch-acc", "ch-fad"]) plot($(id2), { empty: "no event signals stored for this vehicle", series: [{}] }, [[]]);
    detailShown = id;
    return;
  }
  const fs = sig.sample_rate_hz;
  const t = sig.weighing_sum.map((_, i) => i / fs);
  const axles = sig.axle_samples.map((s) => s / fs);
  const ue = (a) => a.map((x) => x * 1e6);
  const xAxis = { label: "time from event start, s" };
  plot($("ch-strain"), {
    title: "", series: [{ label: "t, s", value: (u, x) => fmt(x, 3) }, line("measured, µε", COLORS[0]), thin("Moses fit, µε", COLORS[1], { dash: [6, 3] })],
    scales: { x: { time: false } }, axes: [xAxis, { label: "strain, µε", size: 60 }], hooks: markersHook(axles),
  }, [t, ue(sig.weighing_sum), ue(sig.weighing_fit)], { "data-axles": axles.length });
  const ta = sig.acceleration.map((_, i) => i / fs);
  const fit = sig.acceleration_fit.length === sig.acceleration.length ? sig.acceleration_fit : sig.acceleration.map(() => null);
  plot($("ch-acc"), {
    title: "", series: [{ label: "t, s", value: (u, x) => fmt(x, 3) }, line("derived, m/s²", COLORS[2]), thin("Moses fit, m/s²", COLORS[1], { dash: [6, 3] })],
    scales: { x: { time: false } }, axes: [xAxis, { label: "acceleration, m/s²", size: 60 }], hooks: markersHook(axles),
  }, [ta, sig.acceleration, fit], { "data-axles": axles.length });
  const tf = sig.fad[0].map((_, i) => i / fs);
  plot($("ch-fad"), {
    title: "", height: 200, series: [{ label: "t, s", value: (u, x) => fmt(x, 3) }, line("FAD 1, µε", COLORS[3]), line("FAD 2, µε", COLORS[5])],
    scales: { x: { time: false } }, axes: [xAxis, { label: "strain, µε", size: 60 }], hooks: markersHook(axles),
  }, [tf, ue(sig.fad[0]), sig.fad[1].length === sig.fad[0].length ? ue(sig.fad[1]) : tf.map(() => null)], { "data-axles": axles.length });
  detailShown = id;
}

// ---------------------------------------------------------------------------------------------
// Indicators

let indStat = null;

async function indicators() {
  await refreshStatus();
  const bins = await apiOr404("/bins");
  const sel = $("ind-stat");
  if (!bins) {
    $("ind-phase").textContent = "No indicator snapshot yet.";
  } else {
    const names = bins.statistics.map((s) => s.statistic);
    if (sel.options.length !== names.length || names.some((n, i) => sel.options[i].value !== n)) {
      sel.replaceChildren(...names.map((n) => el("option", { value: n }, n)));
    }
    if (!indStat || !names.includes(indStat)) indStat = names[0] || null;
    sel.value = indStat || "";
    $("ind-phase").textContent = `monitor phase: ${bins.phase}` + (bins.edges_c ? ` · bin edges ${bins.edges_c.map((e) => fmt(e, 1)).join(", ")} °C` : "");
  }
  const stat = bins ? bins.statistics.find((s) => s.statistic === indStat) : null;
  const q = indStat ? `?statistic=${encodeURIComponent(indStat)}` : "";
  const [series, hist, freq] = await Promise.all([
    indStat ? api("/indicators/series" + q) : Promise.resolve(null),
    api("/vehicles/histogram?width_kn=20"),
    api("/vehicles/frequencies?limit=3000"),
  ]);
  // Per-bin history.
  const grid = $("ind-bins");
  const sc = unitScale(stat ? stat.unit : series ? series.unit : "");
  const binsSeries = series ? series.bins : [];
  const want = binsSeries.map((b) => `bin-${b.bin}`).join(",");
  if (grid.getAttribute("data-bins") !== want) {
    for (const k of [...charts.keys()]) if (k.startsWith("ch-bin-")) { charts.get(k).destroy(); charts.delete(k); }
    grid.replaceChildren(...binsSeries.map((b) => el("div", {},
      el("div", { class: "bin-title" }, `bin ${b.bin}: ${fmt(b.lower_c, 1)} … ${fmt(b.upper_c, 1)} °C`),
      el("div", { class: "chart", id: `ch-bin-${b.bin}-mean` }),
      el("div", { class: "chart", id: `ch-bin-${b.bin}-std` }))));
    grid.setAttribute("data-bins", want);
  }
  if (!binsSeries.length) grid.replaceChildren(el("p", { class: "hint" }, "No stored snapshots yet."));
  for (const b of binsSeries) {
    const t = b.time_ns.map((x) => x / NS);
    const s = (a) => a.map((x) => (x === null ? null : x * sc.k));
    const lo = b.baseline_mean.map((m, i) => (m === null || b.baseline_std[i] === null ? null : (m - b.baseline_std[i]) * sc.k));
    const hi = b.baseline_mean.map((m, i) => (m === null || b.baseline_std[i] === null ? null : (m + b.baseline_std[i]) * sc.k));
    plot($(`ch-bin-${b.bin}-mean`), {
      title: `rolling mean, ${sc.u}`, height: 200,
      series: [{ label: "UTC", value: (u, v) => (v === null ? "–" : fmtTime(v * NS)) }, line(`current mean, ${sc.u}`, COLORS[0]), line("baseline mean", COLORS[2], { dash: [5, 4] }),
        thin("baseline − 1 std", "#3fb95066"), thin("baseline + 1 std", "#3fb95066")],
      bands: [{ series: [4, 3], fill: "#3fb9501f" }],
      axes: [TIME_AXIS, { label: `mean, ${sc.u}`, size: 64 }],
    }, [t, s(b.current_mean), s(b.baseline_mean), lo, hi]);
    plot($(`ch-bin-${b.bin}-std`), {
      title: `rolling std, ${sc.u}`, height: 200,
      series: [{ label: "UTC", value: (u, v) => (v === null ? "–" : fmtTime(v * NS)) }, line(`current std, ${sc.u}`, COLORS[1]), line("baseline std", COLORS[2], { dash: [5, 4] })],
      axes: [TIME_AXIS, { label: `std, ${sc.u}`, size: 64 }],
    }, [t, s(b.current_std), s(b.baseline_std)]);
  }
  // Std against bin temperature (seed-000 Fig. 18).
  if (stat) {
    const pts = [];
    for (const b of stat.bins) {
      if (b.current.n >= 2 && b.current_mean_temperature_c !== null) pts.push([b.current_mean_temperature_c, b.current.std * sc.k, null]);
      if (b.baseline.n >= 2 && b.baseline_mean_temperature_c !== null) pts.push([b.baseline_mean_temperature_c, null, b.baseline.std * sc.k]);
    }
    pts.sort((a, b) => a[0] - b[0]);
    const x = pts.map((p) => p[0]);
    const reg = stat.current_regression;
    const breg = null; // baseline line is drawn from /baselines below when present
    const lineAt = (r) => x.map((t) => (r ? (r.fit.intercept + r.fit.slope * t) * sc.k : null));
    let base = null;
    try { base = await apiOr404("/baselines"); } catch (_) { base = null; }
    const bst = base ? base.statistics.find((s) => s.statistic === indStat) : null;
    const bre = bst ? bst.regression : breg;
    plot($("ch-stdtemp"), {
      title: "", height: 280, scales: { x: { time: false } },
      series: [{ label: "T, °C", value: (u, v) => fmt(v, 2) }, dots(`current std, ${sc.u}`, COLORS[1], 8), dots(`baseline std, ${sc.u}`, COLORS[2], 8),
        thin("current regression", COLORS[1], { spanGaps: true }), thin("baseline regression", COLORS[2], { dash: [5, 4], spanGaps: true })],
      axes: [{ label: "bin mean deck temperature, °C" }, { label: `std, ${sc.u}`, size: 64 }],
      empty: "no bin has two vehicles yet",
    }, [x, pts.map((p) => p[1]), pts.map((p) => p[2]), lineAt(reg), lineAt(bre)]);
    $("ind-reg").textContent = reg
      ? `current: slope ${fmt(reg.fit.slope * sc.k, 3)} ${sc.u}/°C, R² = ${fmt(reg.fit.r_squared, 3)}, ${fmt(reg.relative_slope_per_c * 100, 2)} %/°C over ${reg.fit.n} bins`
        + (bre ? ` · baseline: R² = ${fmt(bre.fit.r_squared, 3)}, ${fmt(bre.relative_slope_per_c * 100, 2)} %/°C` : "")
      : "regression needs three bins with a current window" + (bre ? ` · baseline: R² = ${fmt(bre.fit.r_squared, 3)}, ${fmt(bre.relative_slope_per_c * 100, 2)} %/°C` : "");
  } else {
    plot($("ch-stdtemp"), { series: [{}], empty: "no indicator snapshot yet" }, [[]]);
    $("ind-reg").textContent = "";
  }
  // GVW histogram.
  const mids = hist.counts.map((_, i) => (hist.edges_kn[i] + hist.edges_kn[i + 1]) / 2);
  plot($("ch-hist"), {
    title: "", height: 280, scales: { x: { time: false } },
    series: [{ label: "GVW, kN", value: (u, v) => (v === null ? "–" : `${fmt(v - hist.width_kn / 2, 0)}–${fmt(v + hist.width_kn / 2, 0)}`) },
      { label: "vehicles", stroke: COLORS[0], fill: "#5fb3ff66", paths: uPlot.paths.bars({ size: [1, 100], gap: 1 }), points: { show: false } }],
    axes: [{ label: "gross vehicle weight, kN" }, { label: "vehicles per bar", size: 60 }],
    empty: "no vehicles yet",
  }, [mids, hist.counts]);
  $("ind-hist").textContent = `${hist.vehicles} vehicles in bars of ${fmt(hist.width_kn, 0)} kN` + (hist.truncated ? " (newest 100,000)" : "") +
    (hist.negative ? ` · ${hist.negative} below 0 kN left out` : "");
  // Natural frequency against temperature.
  const order = freq.temperature_c.map((_, i) => i).sort((a, b) => freq.temperature_c[a] - freq.temperature_c[b]);
  const fx = order.map((i) => freq.temperature_c[i]);
  const fy = order.map((i) => freq.frequency_hz[i]);
  const fl = fx.map((t) => (freq.fit ? freq.fit.intercept + freq.fit.slope * t : null));
  // The monitor's bins: drawn as extra points at their mean temperatures.
  const bx = [], by = [], bb = [];
  for (const b of freq.bins) {
    if (b.current_temperature_c !== null && b.current_mean_hz !== null) { bx.push(b.current_temperature_c); by.push(b.current_mean_hz); bb.push(null); }
    if (b.baseline_temperature_c !== null && b.baseline_mean_hz !== null) { bx.push(b.baseline_temperature_c); by.push(null); bb.push(b.baseline_mean_hz); }
  }
  const all = fx.map((x, i) => [x, fy[i], fl[i], null, null]).concat(bx.map((x, i) => [x, null, null, by[i], bb[i]]));
  all.sort((a, b) => a[0] - b[0]);
  plot($("ch-freq"), {
    title: "", height: 280, scales: { x: { time: false } },
    series: [{ label: "T, °C", value: (u, v) => fmt(v, 2) }, dots("per vehicle, Hz", "#5fb3ff99", 4), thin("line fit", COLORS[1], { spanGaps: true }),
      dots("bin mean (current), Hz", COLORS[4], 10), dots("bin mean (baseline), Hz", COLORS[2], 10)],
    axes: [{ label: "deck temperature, °C" }, { label: "first natural frequency, Hz", size: 64 }],
    empty: "no vehicle with a free-vibration frequency yet",
  }, [all.map((r) => r[0]), all.map((r) => r[1]), all.map((r) => r[2]), all.map((r) => r[3]), all.map((r) => r[4])]);
  $("ind-freq").textContent = freq.fit
    ? `${freq.temperature_c.length} vehicles · least squares: f₁ = ${fmt(freq.fit.intercept, 3)} Hz + ${fmt(freq.fit.slope * 1000, 2)} mHz/°C × T, R² = ${fmt(freq.fit.r_squared, 3)}`
    : `${freq.temperature_c.length} vehicles with a frequency and a temperature`;
}

// ---------------------------------------------------------------------------------------------
// Alarms

const TOKEN_KEY = "bridgewatch.token";
const BY_KEY = "bridgewatch.by";

function deliveryCell(detail) {
  if (!detail) return td("…");
  const d = detail.deliveries;
  if (!d.length) return td("none");
  const ok = d.filter((x) => x.delivered_ns !== null).length;
  const last = d[d.length - 1];
  const txt = `${ok}/${d.length} delivered` + (last.last_error ? ` · last error: ${last.last_error}` : "") +
    (last.last_status ? ` · HTTP ${last.last_status}` : "");
  return el("td", { title: d.map((x) => `${x.receiver}: ${x.attempts} attempt(s)${x.delivered_ns ? ", delivered " + fmtTime(x.delivered_ns) : ""}`).join("\n") },
    el("span", { class: `cell ${ok === d.length ? "st-ok" : "st-warn"}` }, txt));
}

function showAck(kind, msg) {
  $("ack-error").hidden = kind !== "error";
  $("ack-ok").hidden = kind !== "ok";
  $(kind === "error" ? "ack-error" : "ack-ok").textContent = msg;
}

async function acknowledge(id, button) {
  const token = sessionStorage.getItem(TOKEN_KEY) || $("ack-token").value.trim();
  if (!token) { showAck("error", "Type the API token first."); return; }
  const by = $("ack-by").value.trim() || sessionStorage.getItem(BY_KEY) || "";
  button.disabled = true;
  try {
    const row = await api(`/alarms/${id}/ack`, {
      method: "POST",
      headers: { "content-type": "application/json", authorization: `Bearer ${token}` },
      body: JSON.stringify(by ? { by } : {}),
    });
    showAck("ok", `Alarm ${row.id} acknowledged by ${row.acked_by}.`);
  } catch (e) {
    const what = e instanceof HttpError && e.status === 401 ? "the token was refused" : "acknowledging failed";
    showAck("error", `Alarm ${id}: ${what} (${e.message}).`);
    if (e instanceof HttpError && e.status === 401) {
      sessionStorage.removeItem(TOKEN_KEY);
      $("ack-token").placeholder = "kept for this tab only";
    }
  } finally {
    button.disabled = false;
  }
  await alarms();
}

async function alarms() {
  await refreshStatus();
  const [open, past] = await Promise.all([api("/alarms?state=open&limit=200"), api("/alarms?state=past&limit=200")]);
  const details = new Map();
  await Promise.all(open.items.concat(past.items.slice(0, 50)).map(async (a) => {
    try { details.set(a.id, await api(`/alarms/${a.id}`)); } catch (_) { /* shown as … */ }
  }));
  const ackBy = (a) => (a.acked_by ? `${a.acked_by} · ${fmtTime(a.acked_ns)}` : "–");
  setRows($("alarms-open").tBodies[0], open.items.length ? open.items.map((a) => el("tr", { class: `row-${a.state}`, "data-id": a.id, "data-state": a.state },
    td(String(a.id)), td(a.rule), td(a.bin === null ? "all" : String(a.bin)), td(stateCell(a.state)),
    td(fmt(a.value, 3), "num"), td(fmt(a.threshold, 3), "num"), td(fmtTime(a.started_ns)), td(ackBy(a)), deliveryCell(details.get(a.id)),
    el("td", {}, a.state === "firing"
      ? el("button", { type: "button", class: "primary ack", "data-id": a.id, on: { click: (e) => acknowledge(a.id, e.currentTarget) } }, "Acknowledge")
      : ""))) : [el("tr", {}, el("td", { colSpan: 10, class: "hint" }, "No open alarm."))]);
  setRows($("alarms-past").tBodies[0], past.items.length ? past.items.map((a) => el("tr", { "data-id": a.id },
    td(String(a.id)), td(a.rule), td(a.bin === null ? "all" : String(a.bin)), td(stateCell(a.state)),
    td(fmt(a.value, 3), "num"), td(fmt(a.threshold, 3), "num"), td(fmtTime(a.started_ns)), td(fmtTime(a.resolved_ns)), td(ackBy(a)),
    deliveryCell(details.get(a.id)))) : [el("tr", {}, el("td", { colSpan: 10, class: "hint" }, "No past alarm."))]);
}

// ---------------------------------------------------------------------------------------------
// Router and polling

const PAGES = { overview, vehicles: null, indicators, alarms };
let timer = null;
let busy = false;

function route() {
  const h = location.hash.replace(/^#\/?/, "");
  const [page, arg] = h.split("/");
  return { page: PAGES.hasOwnProperty(page) ? page : "overview", arg };
}

async function tick() {
  if (busy) return;
  busy = true;
  const { page, arg } = route();
  try {
    if (page === "vehicles") {
      $("veh-list-view").hidden = !!arg;
      $("veh-detail-view").hidden = !arg;
      if (arg) await vehicleDetail(arg); else await vehicleList();
    } else {
      await PAGES[page]();
    }
    $("banner").hidden = true;
    document.body.setAttribute("data-loaded", page);
  } catch (e) {
    $("banner").hidden = false;
    $("banner").textContent = `Cannot read the API: ${e.message}`;
    document.body.setAttribute("data-loaded", "error");
  } finally {
    busy = false;
  }
}

function show() {
  const { page, arg } = route();
  for (const p of Object.keys(PAGES)) $(`page-${p}`).hidden = p !== page;
  for (const a of document.querySelectorAll("nav a")) a.classList.toggle("active", a.dataset.page === page);
  if (page !== "vehicles" || !arg) detailShown = null;
  document.body.removeAttribute("data-loaded");
  clearInterval(timer);
  tick().then(() => {
    // Charts drawn while hidden have no width: resize once visible.
    window.dispatchEvent(new Event("resize"));
  });
  timer = setInterval(tick, page === "indicators" ? SLOW_POLL_MS : POLL_MS);
}

function init() {
  $("veh-filter").addEventListener("submit", (e) => {
    e.preventDefault();
    vehFilter = readFilter();
    vehOlder = [];
    vehCursor = null;
    tick();
  });
  $("veh-filter").addEventListener("reset", () => {
    vehFilter = new URLSearchParams();
    vehOlder = [];
    vehCursor = null;
    setTimeout(tick, 0);
  });
  $("veh-more").addEventListener("click", () => vehicleOlder().catch((e) => { $("veh-hint").textContent = e.message; }));
  $("ind-stat").addEventListener("change", (e) => { indStat = e.target.value; tick(); });
  const tok = $("ack-token");
  if (sessionStorage.getItem(TOKEN_KEY)) tok.placeholder = "token kept for this tab";
  $("ack-by").value = sessionStorage.getItem(BY_KEY) || "";
  $("ack-form").addEventListener("submit", (e) => {
    e.preventDefault();
    if (tok.value.trim()) sessionStorage.setItem(TOKEN_KEY, tok.value.trim());
    if ($("ack-by").value.trim()) sessionStorage.setItem(BY_KEY, $("ack-by").value.trim());
    tok.value = "";
    tok.placeholder = "token kept for this tab";
    showAck("ok", "Token kept for this browser tab (sessionStorage).");
  });
  $("ack-forget").addEventListener("click", () => {
    sessionStorage.removeItem(TOKEN_KEY);
    tok.placeholder = "kept for this tab only";
    showAck("ok", "Token forgotten.");
  });
  // Lanes from the site.
  api("/site").then((site) => {
    const sel = $("veh-filter").elements.lane;
    for (const l of site.lanes || []) {
      const n = l.id;
      if (n !== undefined) sel.append(el("option", { value: String(n) }, `lane ${n}`));
    }
  }).catch(() => {});
  window.addEventListener("hashchange", show);
  show();
}

if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
else init();
