// Line plots with uPlot (web/vendor/, made for live data): the practice entropy curve (with its
// ceiling log2 n, the entropy of a uniform density over the n goal states — the paper's Algorithm 1
// objective), the long-horizon success rate over evaluations, and Compare's curves, one per run.
// Every plot answers the pointer: hovering shows the values at the nearest episode (a tip and the
// cursor), dragging across it zooms into those episodes, the wheel zooms around the pointer,
// shift-drag or a middle-button drag pans, a double-click or "Reset zoom" goes back; "Smooth" draws
// a moving average over the faint raw curve. A live update appends the new points with setData and
// keeps the operator's zoom, hover tip and smoothing (kept per plot while the page stays).
import uPlot from "../vendor/uPlot.esm.js";
import { html, useLayoutEffect, useRef, useState } from "./ui.js";

const HEIGHT = 220;
const WHEEL_STEP = 0.8; // one wheel notch shows this share of the episodes shown
// One colour and one dash per series (style.css .series-N): equal curves stay visible.
export const COLOURS = ["#4f46e5", "#d97706", "#0d9488", "#db2777", "#65a30d", "#0284c7"];
export const DASHES = [[], [9, 5], [2, 4], [12, 4, 2, 4], [5, 3], [1, 3]];
const REFERENCE = "#0d9488";
const EPISODE_STEPS = [1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000, 2000, 2500, 5000, 10000, 20000, 50000, 100000]; // whole episodes
const views = new Map(); // page + plot -> {zoom: [x0, x1] | null, smooth: boolean}

function viewOf(testid) {
  const key = `${location.hash}|${testid}`;
  if (!views.has(key)) views.set(key, { zoom: null, smooth: false });
  return views.get(key);
}

/** The centred moving average over about a twelfth of the curve (at least 2 points each side). */
export function smooth(points) {
  if (points.length < 5) return points;
  const k = Math.max(2, Math.round(points.length / 25));
  return points.map((p, i) => {
    const window = points.slice(Math.max(0, i - k), i + k + 1);
    return { x: p.x, y: window.reduce((sum, q) => sum + q.y, 0) / window.length };
  });
}

/** uPlot's columns: one x row (every episode any series has) and one y row per curve (null where a
 *  series has no point at that episode; the line spans the gap). */
function columns(curves) {
  const xs = [...new Set(curves.flatMap((c) => c.points.map((p) => p.x)))].sort((a, b) => a - b);
  const at = new Map(xs.map((x, i) => [x, i]));
  return [xs, ...curves.map((c) => {
    const row = new Array(xs.length).fill(null);
    for (const p of c.points) row[at.get(p.x)] = p.y;
    return row;
  })];
}

function extent(data) {
  const xs = data[0];
  const lo = Math.min(0, xs[0] ?? 0);
  return [lo, Math.max(lo + 1, xs.at(-1) ?? 1)];
}

const css = (name, fallback) => getComputedStyle(document.documentElement).getPropertyValue(name).trim() || fallback;

/** The plugin that adds what uPlot leaves to its users: wheel zoom around the pointer and panning
 *  (shift-drag, or the middle button), both within the data's episodes. */
function wheelAndPan(onUser) {
  return {
    hooks: {
      ready: (u) => {
        const over = u.over;
        over.addEventListener("wheel", (event) => {
          event.preventDefault();
          const { min, max } = u.scales.x;
          const [lo, hi] = u.fullX;
          const at = u.posToVal(event.offsetX, "x");
          const share = event.deltaY < 0 ? WHEEL_STEP : 1 / WHEEL_STEP;
          const span = Math.min(hi - lo, Math.max(1, (max - min) * share));
          let from = at - (at - min) * (span / (max - min));
          from = Math.min(Math.max(from, lo), hi - span);
          onUser(() => u.setScale("x", { min: from, max: from + span }));
        }, { passive: false });
        // capture on the wrapper: a pan's mousedown must not also start uPlot's drag-to-zoom
        u.root.addEventListener("mousedown", (event) => {
          if (!over.contains(event.target) || !(event.shiftKey || event.button === 1)) return;
          event.preventDefault();
          event.stopPropagation();
          const start = { x: event.clientX, min: u.scales.x.min, max: u.scales.x.max };
          const perPx = (start.max - start.min) / over.clientWidth;
          over.dataset.panning = "true";
          const move = (e) => {
            const [lo, hi] = u.fullX;
            const span = start.max - start.min;
            let from = start.min - (e.clientX - start.x) * perPx;
            from = Math.min(Math.max(from, lo), Math.max(lo, hi - span));
            onUser(() => u.setScale("x", { min: from, max: from + span }));
          };
          const up = () => {
            delete over.dataset.panning;
            window.removeEventListener("mousemove", move);
            window.removeEventListener("mouseup", up);
          };
          window.addEventListener("mousemove", move);
          window.addEventListener("mouseup", up);
        }, true);
      },
    },
  };
}

/** The dashed ceiling (log2 n) with its label, and a single curve's last value, drawn on the canvas. */
function overlays(reference, single, format) {
  return {
    hooks: {
      draw: (u) => {
        const { ctx } = u;
        const { left, top, width, height } = u.bbox;
        ctx.save();
        ctx.beginPath();
        ctx.rect(left, top, width, height);
        ctx.clip();
        if (reference) {
          const y = u.valToPos(reference.y, "y", true);
          ctx.strokeStyle = REFERENCE;
          ctx.lineWidth = 1.5 * devicePixelRatio;
          ctx.setLineDash([5 * devicePixelRatio, 4 * devicePixelRatio]);
          ctx.beginPath();
          ctx.moveTo(left, y);
          ctx.lineTo(left + width, y);
          ctx.stroke();
          ctx.setLineDash([]);
          ctx.fillStyle = REFERENCE;
          ctx.textAlign = "left";
          ctx.textBaseline = "alphabetic";
          ctx.font = `600 ${11 * devicePixelRatio}px system-ui, sans-serif`;
          const below = y - top < 18 * devicePixelRatio; // no room above the line: the label goes under it
          ctx.fillText(reference.label, left + 8 * devicePixelRatio, y + (below ? 14 : -6) * devicePixelRatio);
        }
        if (single) {
          const ys = u.data[1];
          let i = ys.length - 1;
          while (i >= 0 && ys[i] === null) i--;
          if (i >= 0) {
            const x = u.valToPos(u.data[0][i], "x", true);
            const y = u.valToPos(ys[i], "y", true);
            ctx.fillStyle = COLOURS[0];
            ctx.beginPath();
            ctx.arc(x, y, 4.5 * devicePixelRatio, 0, 2 * Math.PI);
            ctx.fill();
            ctx.fillStyle = css("--text", "#1b1f27");
            ctx.font = `700 ${12 * devicePixelRatio}px system-ui, sans-serif`;
            ctx.textBaseline = "alphabetic";
            ctx.textAlign = x > left + width - 60 * devicePixelRatio ? "right" : "center";
            ctx.fillText(format(ys[i]), Math.min(x, left + width - 4 * devicePixelRatio), y - 10 * devicePixelRatio);
          }
        }
        ctx.restore();
      },
    },
  };
}

/** The series uPlot draws: each curve (smoothed when asked), and under smoothing each raw curve, faint. */
function seriesOf(labels, smoothOn, markers, single, format) {
  const curve = (label, i, raw) => ({
    label: raw ? `${label} (raw)` : label,
    stroke: raw ? `${COLOURS[i % 6]}55` : COLOURS[i % 6],
    width: raw ? 1 : 2.2,
    dash: single || raw ? undefined : DASHES[i % 6],
    fill: single && !raw && !smoothOn ? `${COLOURS[0]}14` : undefined,
    spanGaps: true,
    points: { show: markers && !raw, size: single ? 7 : 6, fill: css("--surface", "#fff"), width: 2 },
    value: (u, v) => (v === null || v === undefined ? "—" : format(v)),
  });
  return [{ label: "episode" }, ...labels.map((l, i) => curve(l, i, false)), ...(smoothOn ? labels.map((l, i) => curve(l, i, true)) : [])];
}

/**
 * One plot: the curves of `series` ([{label, points: [{x, y}]}]; a series without points is only
 * named in the legend) on shared axes. `single`: one curve, drawn with its area and its last value.
 * The uPlot instance is made once per set of series (and smoothing); live data goes in with setData.
 */
function Chart({ series, yMax, reference, format, xLabel, testid, empty, markers = false, single = false }) {
  const view = viewOf(testid);
  const [, redraw] = useState(0);
  const host = useRef(null);
  const tip = useRef(null);
  const plot = useRef(null); // {u, shape}
  const latest = useRef(null);
  const hasData = series.some((one) => one.points.length);
  const curves = series.filter((one) => one.points.length);
  const shape = JSON.stringify([curves.map((c) => c.label), view.smooth, markers, single, reference?.label ?? null]);
  const drawn = curves.map((c) => ({ ...c, points: view.smooth ? smooth(c.points) : c.points }));
  const data = columns(view.smooth ? [...drawn, ...curves] : drawn);
  latest.current = { data, yMax, format, curves, single };

  useLayoutEffect(() => {
    if (!hasData) return undefined;
    let programmatic = false;
    let u = null;
    // the page's own scale changes, committed at once (uPlot's batch) so that the setScale hook knows them
    const mine = (fn) => { programmatic = true; try { u.batch(fn); } finally { programmatic = false; } };
    const user = (fn) => fn(); // scale changes the operator made: recorded by the setScale hook
    const fitX = (u) => {
      u.fullX = extent(u.data);
      mine(() => u.setScale("x", view.zoom ? { min: view.zoom[0], max: view.zoom[1] } : { min: u.fullX[0], max: u.fullX[1] }));
    };
    const showTip = (u) => {
      const el = tip.current;
      const idx = u.cursor.idx;
      if (idx === null || idx === undefined || u.cursor.left < 0) {
        el.hidden = true;
        return;
      }
      const { format: fmt, curves: named, single: one } = latest.current;
      const x = u.data[0][idx];
      const rows = named.map((c, i) => {
        const ys = u.data[i + 1];
        let j = idx;
        while (j >= 0 && (ys[j] === null || ys[j] === undefined)) j--;
        if (j < 0) return null;
        const text = `${one ? "" : `${c.label}: `}${fmt(ys[j])}${u.data[0][j] === x ? "" : ` (episode ${u.data[0][j]})`}`;
        return [COLOURS[i % 6], text];
      }).filter(Boolean);
      const strong = document.createElement("strong");
      strong.textContent = `episode ${x}`;
      el.replaceChildren(strong, ...rows.map(([colour, text]) => {
        const row = document.createElement("div");
        const swatch = document.createElement("span");
        swatch.className = "swatch";
        swatch.style.background = colour;
        row.append(swatch, text);
        return row;
      }));
      el.hidden = false;
      const box = u.over.getBoundingClientRect();
      const outer = el.parentElement.getBoundingClientRect();
      const left = box.left - outer.left + u.cursor.left + 12;
      el.style.left = `${Math.max(0, Math.min(left, outer.width - el.offsetWidth - 4))}px`;
      el.style.top = `${box.top - outer.top + u.cursor.top + 12}px`;
    };
    const width = Math.max(200, host.current.clientWidth);
    const opts = {
      width, height: HEIGHT,
      series: seriesOf(curves.map((c) => c.label), view.smooth, markers, single, format),
      scales: { x: { time: false, auto: false }, y: { auto: false, range: () => [0, latest.current.yMax] } },
      axes: [
        { stroke: css("--muted", "#667085"), grid: { show: false }, incrs: EPISODE_STEPS, ticks: { stroke: css("--border", "#e2e5ea") }, label: xLabel, labelSize: 18, size: 36, font: "11px system-ui, sans-serif", labelFont: "11px system-ui, sans-serif" },
        { stroke: css("--muted", "#667085"), grid: { stroke: css("--border", "#e2e5ea"), width: 1 }, ticks: { show: false }, size: 46,
          font: "11px system-ui, sans-serif", values: (u, vals) => vals.map((v) => latest.current.format(v)) },
      ],
      legend: { show: false },
      cursor: { drag: { x: true, y: false, setScale: true }, points: { size: 8 } },
      plugins: [wheelAndPan(user), overlays(reference, single, format)],
      hooks: {
        setCursor: [showTip],
        setData: [(u) => showTip(u)],
        setScale: [(u, key) => {
          if (key !== "x" || programmatic || !u.fullX) return;
          const { min, max } = u.scales.x;
          const full = min <= u.fullX[0] + 1e-9 && max >= u.fullX[1] - 1e-9;
          view.zoom = full ? null : [min, max];
          redraw((n) => n + 1);
        }],
      },
    };
    u = new uPlot(opts, latest.current.data, host.current);
    u.over.dataset.testid = "plot-hit";
    host.current.uplot = u; // what the canvas shows (scales, series) for a browser test to read
    u.over.addEventListener("dblclick", () => { view.zoom = null; fitX(u); redraw((n) => n + 1); });
    u.over.addEventListener("mouseleave", () => { tip.current.hidden = true; });
    fitX(u);
    plot.current = { u, fitX, mine };
    const resize = new ResizeObserver(() => {
      const w = Math.max(200, host.current?.clientWidth ?? width);
      if (Math.abs(w - u.width) > 1) u.setSize({ width: w, height: HEIGHT });
    });
    resize.observe(host.current);
    return () => {
      resize.disconnect();
      u.destroy();
      plot.current = null;
    };
  }, [shape, hasData]);

  // live data: appended in place, the operator's zoom (or the whole range, grown) kept
  const serial = JSON.stringify([data, yMax]);
  useLayoutEffect(() => {
    const p = plot.current;
    if (!p) return;
    p.mine(() => {
      p.u.setData(latest.current.data, false);
      p.u.setScale("y", { min: 0, max: yMax });
    });
    p.fitX(p.u);
  }, [serial]);

  if (!hasData) return html`<div class="plot-empty" testid=${testid}>${empty}</div>`;
  const unzoom = () => { view.zoom = null; plot.current?.fitX(plot.current.u); redraw((n) => n + 1); };
  const zoom = view.zoom;
  return html`<figure class=${`chart ${single ? "" : "overlay"}`} testid=${testid}
      data-curves=${drawn.length} data-raw=${view.smooth ? curves.length : 0} data-markers=${markers ? data[0].length : 0}>
    <div class="plot-host" ref=${host}></div>
    <div class="plot-tip" testid="plot-tip" ref=${tip} hidden></div>
    <div class="chart-tools">
      <label title="draw a moving average over the raw curve">
        <input type="checkbox" testid="plot-smooth" checked=${view.smooth}
          onChange=${(e) => { view.smooth = e.currentTarget.checked; redraw((n) => n + 1); }} /> Smooth</label>
      ${zoom
        ? html`<button class="btn btn-small btn-ghost" type="button" testid="plot-unzoom" onClick=${unzoom}>Reset zoom (episodes ${Math.round(zoom[0])}–${Math.round(zoom[1])})</button>`
        : html`<span class="muted">drag to zoom · wheel zooms · shift-drag pans</span>`}
    </div>
    ${!single && html`<figcaption class="legend">${series.map((one, i) => html`<span key=${one.label}
        class=${`lg series-${i}`} testid=${one.points.length ? "overlay-series" : "series-empty"} data-dash=${DASHES[i % 6].join(" ") || "none"}>
        ${one.points.length ? one.label : `${one.label} (no data yet)`}</span>`)}</figcaption>`}
  </figure>`;
}

/**
 * @param {object} o
 * @param {{x: number, y: number}[]} o.points
 * @param {number} o.yMax        top of the y axis
 * @param {{y: number, label: string}} [o.reference]  a dashed horizontal line
 * @param {(y: number) => string} o.format  y values as text
 */
export function LineChart({ points, ...rest }) {
  return html`<${Chart} series=${[{ label: rest.xLabel, points }]} single=${true} ...${rest} />`;
}

/** Several runs' curves on one pair of axes, each in its own colour and dash, with a legend naming
 *  them; a series without points is named and left out. */
export function OverlayChart(props) {
  return html`<${Chart} ...${props} />`;
}
