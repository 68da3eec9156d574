// Line plots as plain SVG: the practice entropy curve (with its ceiling log2 n, the entropy of a
// uniform density over the n goal states — the paper's Algorithm 1 objective), the long-horizon
// success rate over evaluations, and Compare's curves, one per run. A few hundred points need no
// chart library. Every plot answers the pointer: hovering shows the values at that episode,
// dragging across it zooms into those episodes (double-click or "Reset zoom" goes back), and
// "Smooth" draws a moving average over the raw curve. Zoom and smoothing are kept per plot while
// the page stays, so a live redraw does not undo them.
import { h, s } from "./dom.js";

const W = 560;
const H = 220;
const M = { left: 46, right: 18, top: 16, bottom: 34 };
const MAX_POINTS = 600; // more than the plot has pixels for
const DRAG_PX = 8; // a shorter drag is a click, not a zoom
const views = new Map(); // page + plot -> {zoom: [x0, x1] | null, smooth: boolean}

function niceStep(span, count) {
  const raw = span / Math.max(1, count);
  const power = 10 ** Math.floor(Math.log10(raw));
  return [1, 2, 2.5, 5, 10].map((m) => m * power).find((step) => step >= raw) ?? raw;
}

function ticks(min, max, count, integer) {
  let step = niceStep(max - min || 1, count);
  if (integer) step = Math.max(1, Math.round(step));
  const out = [];
  for (let v = Math.ceil(min / step) * step; v <= max + 1e-9; v += step) out.push(Number(v.toFixed(6)));
  return out;
}

/** Keep every k-th point (and the last) so the path stays light on long runs. */
function thin(points) {
  if (points.length <= MAX_POINTS) return points;
  const k = Math.ceil(points.length / MAX_POINTS);
  return points.filter((_, i) => i % k === 0 || i === points.length - 1);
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

/** The points inside [x0, x1], with one on each side so the line runs to the plot's edges. */
function within(points, x0, x1) {
  const first = Math.max(0, points.findIndex((p) => p.x >= x0) - 1);
  const after = points.findIndex((p) => p.x > x1);
  return points.slice(first, after === -1 ? points.length : after + 1);
}

/** The axes of a plot over x in [xMin, xMax] and y in [0, yMax]: scales, grid, ticks, label. */
function axes(xMin, xMax, yMax, format, xLabel) {
  const x = (v) => M.left + ((v - xMin) / (xMax - xMin)) * (W - M.left - M.right);
  const y = (v) => H - M.bottom - (Math.min(Math.max(v, 0), yMax) / yMax) * (H - M.top - M.bottom);
  const nodes = [
    ticks(0, yMax, 4, false).map((v) => s("g", { class: "grid" },
      s("line", { x1: M.left, x2: W - M.right, y1: y(v), y2: y(v) }),
      s("text", { x: M.left - 8, y: y(v) + 4, "text-anchor": "end" }, format(v)))),
    ticks(xMin, xMax, 6, true).map((v) => s("text", { class: "tick", x: x(v), y: H - M.bottom + 16, "text-anchor": "middle" }, v)),
    s("text", { class: "axis-label", x: W - M.right, y: H - 4, "text-anchor": "end" }, xLabel)];
  return { x, y, nodes };
}

const pathOf = (data, x, y) => data.map((p, i) => `${i ? "L" : "M"}${x(p.x).toFixed(1)},${y(p.y).toFixed(1)}`).join("");

/** The point of `data` (sorted by x) nearest to `v`. */
function nearest(data, v) {
  return data.reduce((best, p) => (Math.abs(p.x - v) < Math.abs(best.x - v) ? p : best), data[0]);
}

/**
 * One plot: the curves of `series` ([{label, points: [{x, y}]}]; a series without points is only
 * named in the legend) on shared axes, with the pointer's hover values, drag-to-zoom and smoothing.
 * `single`: one curve, drawn with its area and its last value labelled.
 */
function chart({ series, yMax, reference, format, xLabel, testid, empty, markers = false, single = false }) {
  if (!series.some((one) => one.points.length)) return h("div", { class: "plot-empty", testid }, empty);
  const key = `${location.hash}|${testid}`;
  const view = views.get(key) ?? { zoom: null, smooth: false };
  views.set(key, view);
  const figure = h("figure", { class: `chart ${single ? "" : "overlay"}`, testid });
  const redraw = () => figure.replaceChildren(...content());

  function content() {
    const curves = series.map((one, i) => ({ ...one, colour: `series-${i}`, raw: thin(one.points),
      data: thin(view.smooth ? smooth(one.points) : one.points) })).filter((one) => one.data.length);
    const fullMin = Math.min(0, ...curves.map((one) => one.data[0].x));
    const fullMax = Math.max(fullMin + 1, ...curves.map((one) => one.data[one.data.length - 1].x));
    const [xMin, xMax] = view.zoom ?? [fullMin, fullMax];
    const { x, y, nodes } = axes(xMin, xMax, yMax, format, xLabel);
    const shown = curves.map((one) => ({ ...one, data: within(one.data, xMin, xMax), raw: within(one.raw, xMin, xMax) }));
    const cursor = s("line", { class: "cursor", y1: M.top, y2: H - M.bottom, visibility: "hidden" });
    const band = s("rect", { class: "zoom-band", y: M.top, height: H - M.top - M.bottom, width: 0, visibility: "hidden" });
    const hit = s("rect", { class: "hit", x: M.left, y: M.top, width: W - M.left - M.right, height: H - M.top - M.bottom, testid: "plot-hit" });
    const svg = s("svg", { viewBox: `0 0 ${W} ${H}`, class: "plot", role: "img", "aria-label": xLabel },
      s("defs", {}, s("clipPath", { id: `clip-${testid}` }, s("rect", { x: M.left, y: 0, width: W - M.left - M.right, height: H }))),
      nodes,
      reference && s("g", { class: "reference" },
        s("line", { x1: M.left, x2: W - M.right, y1: y(reference.y), y2: y(reference.y) }),
        s("text", { x: M.left + 8, y: y(reference.y) - 6 }, reference.label)),
      s("g", { "clip-path": `url(#clip-${testid})` }, shown.map((one) => s("g", { class: one.colour, testid: single ? null : "overlay-series" },
        single && !view.smooth && s("path", { class: "area", d: `${pathOf(one.data, x, y)}L${x(one.data.at(-1).x).toFixed(1)},${y(0)}L${x(one.data[0].x).toFixed(1)},${y(0)}Z` }),
        view.smooth && s("path", { class: "line-raw", d: pathOf(one.raw, x, y) }),
        s("path", { class: "line", d: pathOf(one.data, x, y) }),
        markers && one.data.map((p) => s("circle", { class: "marker", cx: x(p.x), cy: y(p.y), r: single ? 3.5 : 3 },
          s("title", {}, `${single ? "" : `${one.label}, `}episode ${p.x}: ${format(p.y)}`)))))),
      single && lastLabel(shown[0], x, y, format),
      cursor, band, hit);
    const tip = h("div", { class: "plot-tip", testid: "plot-tip", hidden: true });
    interact({ svg, hit, cursor, band, tip, curves: shown, xMin, xMax, x, format, single });
    const tools = h("div", { class: "chart-tools" },
      h("label", { title: "draw a moving average over the raw curve" },
        h("input", { type: "checkbox", testid: "plot-smooth", checked: view.smooth,
          onchange: (e) => { view.smooth = e.currentTarget.checked; redraw(); } }), " Smooth"),
      view.zoom
        ? h("button", { class: "btn btn-small btn-ghost", type: "button", testid: "plot-unzoom",
          onclick: () => { view.zoom = null; redraw(); } }, `Reset zoom (episodes ${Math.round(xMin)}–${Math.round(xMax)})`)
        : h("span", { class: "muted" }, "drag across to zoom"));
    function interact(o) {
      let dragFrom = null;
      const dataX = (event) => {
        const box = o.svg.getBoundingClientRect();
        const px = Math.min(Math.max(((event.clientX - box.left) * W) / box.width, M.left), W - M.right);
        return { px, v: o.xMin + ((px - M.left) / (W - M.left - M.right)) * (o.xMax - o.xMin) };
      };
      o.hit.addEventListener("mousemove", (event) => {
        const { px, v } = dataX(event);
        if (dragFrom !== null) {
          o.band.setAttribute("x", Math.min(px, dragFrom));
          o.band.setAttribute("width", Math.abs(px - dragFrom));
          o.band.setAttribute("visibility", "visible");
        }
        const near = o.curves.filter((one) => one.data.length).map((one) => ({ one, p: nearest(one.data, v) }));
        if (!near.length) return;
        const at = near.reduce((best, n) => (Math.abs(n.p.x - v) < Math.abs(best.p.x - v) ? n : best)).p.x;
        o.cursor.setAttribute("x1", o.x(at));
        o.cursor.setAttribute("x2", o.x(at));
        o.cursor.setAttribute("visibility", "visible");
        o.tip.replaceChildren(h("strong", {}, `episode ${at}`),
          ...near.map(({ one, p }) => h("div", { class: one.colour }, h("span", { class: "swatch" }),
            `${o.single ? "" : `${one.label}: `}${p.x === at ? o.format(p.y) : `${o.format(p.y)} (episode ${p.x})`}`)));
        const box = figure.getBoundingClientRect();
        o.tip.style.left = `${Math.min(event.clientX - box.left + 12, box.width - 180)}px`;
        o.tip.style.top = `${event.clientY - box.top + 12}px`;
        o.tip.hidden = false;
      });
      o.hit.addEventListener("mouseleave", () => {
        o.cursor.setAttribute("visibility", "hidden");
        o.band.setAttribute("visibility", "hidden");
        o.tip.hidden = true;
        dragFrom = null;
      });
      o.hit.addEventListener("mousedown", (event) => {
        event.preventDefault();
        dragFrom = dataX(event).px;
      });
      o.hit.addEventListener("mouseup", (event) => {
        if (dragFrom === null) return;
        const { px } = dataX(event);
        const from = dragFrom;
        dragFrom = null;
        o.band.setAttribute("visibility", "hidden");
        if (Math.abs(px - from) < DRAG_PX) return;
        const toX = (p) => o.xMin + ((p - M.left) / (W - M.left - M.right)) * (o.xMax - o.xMin);
        view.zoom = [toX(Math.min(px, from)), toX(Math.max(px, from))];
        redraw();
      });
      o.hit.addEventListener("dblclick", () => {
        view.zoom = null;
        redraw();
      });
    }
    return [svg, tip, tools, !single && h("figcaption", { class: "legend" }, series.map((one, i) => h("span", { class: `lg series-${i}` },
      one.points.length ? one.label : `${one.label} (no data yet)`)))].filter(Boolean);
  }

  redraw();
  return figure;
}

function lastLabel(one, x, y, format) {
  const last = one?.data.at(-1);
  if (!last) return null;
  return [s("circle", { class: "last", cx: x(last.x), cy: y(last.y), r: 5 }),
    s("text", { class: "last-label", x: Math.min(x(last.x), W - M.right - 4), y: y(last.y) - 10,
      "text-anchor": x(last.x) > W - 80 ? "end" : "middle" }, format(last.y))];
}

/**
 * @param {object} o
 * @param {{x: number, y: number}[]} o.points
 * @param {number} o.yMax        top of the y axis
 * @param {{y: number, label: string}} [o.reference]  a dashed horizontal line
 * @param {(y: number) => string} o.format  y values as text
 */
export function lineChart({ points, yMax, reference, format, xLabel, testid, empty, markers = false }) {
  return chart({ series: [{ label: xLabel, points }], yMax, reference, format, xLabel, testid, empty, markers, single: true });
}

/** Several runs' curves on one pair of axes, each in its own colour and dash (series-0 … series-5
 *  in style.css, so equal curves stay visible), with a legend naming them; a series without points
 *  is named and left out. */
export function overlayChart({ series, yMax, format, xLabel, testid, empty, markers = false }) {
  return chart({ series, yMax, format, xLabel, testid, empty, markers });
}
