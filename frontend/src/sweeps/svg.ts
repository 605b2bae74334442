// The sweep's pictures as SVG: a heatmap of a metric over two varied fields (unstable and error cells
// hatched and crossed, a colour bar in the metric's unit) and a histogram of a metric.
import { unitLabel } from "../units";
import { cellText, colourAt, logRange, scaleOf, valueRange, valueText, type Axis, type Bins, type Cell, type Value } from "./table";

const NS = "http://www.w3.org/2000/svg";

function el(tag: string, attrs: Record<string, string | number>, ...children: (Node | string)[]): SVGElement {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  e.append(...children);
  return e;
}

/** A tick's text for a value of a field in ``unit``, as in the table. */
function tick(value: Value, unit: string): string {
  return typeof value === "number" ? cellText(value, unit) : valueText(value);
}

const STATE_TEXT = { unstable: "unstable", error: "error", undefined: "undefined", missing: "not computed yet" };

/**
 * The heatmap: one rect per cell (``data-state`` ok, unstable, error, undefined or missing), x's values
 * left to right, y's bottom to top (both in the order of their values, so a log-spaced axis reads as
 * log), a colour bar of the ok cells' range; unstable cells hatched, error cells crossed.
 */
export function heatmapSvg(cells: Cell[], x: Axis, y: Axis, metric: string, units: Record<string, string>): SVGElement {
  const cw = Math.max(36, Math.min(80, 480 / x.values.length));
  const ch = Math.max(24, Math.min(48, 320 / y.values.length));
  const left = 90;
  const top = 10;
  const w = cw * x.values.length;
  const hgt = ch * y.values.length;
  const bar = { x: left + w + 24, w: 16 };
  const width = bar.x + bar.w + 90;
  const height = top + hgt + 56;
  const range = valueRange(cells);
  const log = range !== null && logRange(range);
  const munit = units[metric] ?? "";
  const svg = el("svg", { width, height, viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": `${metric} over ${x.path} and ${y.path}` });
  svg.append(
    el(
      "defs",
      {},
      el("pattern", { id: "sweep-hatch", width: 6, height: 6, patternUnits: "userSpaceOnUse", patternTransform: "rotate(45)" }, el("rect", { width: 6, height: 6, fill: "#fff1f0" }), el("line", { x1: 0, y1: 0, x2: 0, y2: 6, stroke: "#d1242f", "stroke-width": 2 })),
      el("linearGradient", { id: "sweep-scale", x1: 0, y1: 1, x2: 0, y2: 0 }, ...[0, 0.25, 0.5, 0.75, 1].map((t) => el("stop", { offset: t, "stop-color": colourAt(t) }))),
    ),
  );
  for (const c of cells) {
    const cx = left + c.i * cw;
    const cy = top + (y.values.length - 1 - c.j) * ch;
    const fill =
      c.state === "ok" && c.value !== null && range ? colourAt(scaleOf(c.value, range, log)) : c.state === "unstable" ? "url(#sweep-hatch)" : c.state === "error" ? "#fff" : "#eaeef2";
    const what = c.state === "ok" ? cellText(c.value, munit) : `${STATE_TEXT[c.state]}${c.value !== null ? ` (${cellText(c.value, munit)})` : ""}${c.message ? `: ${c.message}` : ""}`;
    const title = `${x.path} = ${tick(x.values[c.i], units[x.path])}, ${y.path} = ${tick(y.values[c.j], units[y.path])}: ${metric} ${what}${c.n > 1 ? ` (mean of ${c.n})` : ""}`;
    const g = el("g", {}, el("rect", { class: "cell", x: cx, y: cy, width: cw - 1, height: ch - 1, fill, stroke: c.state === "error" ? "#d1242f" : "none", "data-state": c.state, "data-i": c.i, "data-j": c.j }, el("title", {}, title)));
    if (c.state === "error") g.append(el("path", { d: `M${cx + 4},${cy + 4}L${cx + cw - 5},${cy + ch - 5}M${cx + cw - 5},${cy + 4}L${cx + 4},${cy + ch - 5}`, stroke: "#d1242f", "stroke-width": 1.5, "pointer-events": "none" }));
    svg.append(g);
  }
  const label = (text: string, attrs: Record<string, string | number>) => el("text", { "font-size": 11, fill: "#24292f", ...attrs }, text);
  x.values.forEach((v, i) => svg.append(label(tick(v, units[x.path]), { x: left + i * cw + cw / 2, y: top + hgt + 14, "text-anchor": "middle" })));
  y.values.forEach((v, j) => svg.append(label(tick(v, units[y.path]), { x: left - 6, y: top + (y.values.length - 1 - j) * ch + ch / 2 + 4, "text-anchor": "end" })));
  const axisName = (a: Axis) => `${a.path}${unitLabel(units[a.path]) ? ` [${unitLabel(units[a.path])}]` : ""}${a.log ? " (log-spaced)" : ""}`;
  svg.append(label(axisName(x), { x: left + w / 2, y: top + hgt + 34, "text-anchor": "middle", class: "x-label" }));
  svg.append(label(axisName(y), { x: 12, y: top + hgt / 2, transform: `rotate(-90 12 ${top + hgt / 2})`, "text-anchor": "middle", class: "y-label" }));
  if (range) {
    svg.append(el("rect", { x: bar.x, y: top, width: bar.w, height: hgt, fill: "url(#sweep-scale)" }));
    svg.append(label(cellText(range[1], munit), { x: bar.x + bar.w + 4, y: top + 10, class: "scale-max" }));
    svg.append(label(cellText(range[0], munit), { x: bar.x + bar.w + 4, y: top + hgt, class: "scale-min" }));
    svg.append(label(`${metric}${unitLabel(munit) ? ` [${unitLabel(munit)}]` : ""}${log ? ", log" : ""}`, { x: bar.x, y: top + hgt + 34, class: "scale-label" }));
  }
  return svg;
}

/** A histogram's bars over their edges (in ``unit``), counts up the left. */
export function histogramSvg(bins: Bins, metric: string, unit: string): SVGElement {
  const left = 50;
  const top = 10;
  const w = 480;
  const hgt = 180;
  const width = left + w + 50;
  const height = top + hgt + 44;
  const svg = el("svg", { width, height, viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": `histogram of ${metric}` });
  const most = Math.max(1, ...bins.counts);
  const bw = w / Math.max(1, bins.counts.length);
  const label = (text: string, attrs: Record<string, string | number>) => el("text", { "font-size": 11, fill: "#24292f", ...attrs }, text);
  bins.counts.forEach((n, k) => {
    const bh = (n / most) * hgt;
    svg.append(el("rect", { class: "bin", x: left + k * bw, y: top + hgt - bh, width: Math.max(1, bw - 1), height: bh, fill: "#1f6feb" }, el("title", {}, `${cellText(bins.edges[k], unit)} to ${cellText(bins.edges[k + 1], unit)}: ${n}`)));
  });
  if (bins.edges.length) {
    const ends = [0, Math.floor(bins.counts.length / 2), bins.counts.length];
    for (const k of ends) svg.append(label(cellText(bins.edges[k], unit), { x: left + k * bw, y: top + hgt + 14, "text-anchor": "middle" }));
  }
  svg.append(label(String(most), { x: left - 6, y: top + 10, "text-anchor": "end" }), label("0", { x: left - 6, y: top + hgt, "text-anchor": "end" }));
  svg.append(label("scenarios", { x: 12, y: top + hgt / 2, transform: `rotate(-90 12 ${top + hgt / 2})`, "text-anchor": "middle" }));
  svg.append(label(`${metric}${unitLabel(unit) ? ` [${unitLabel(unit)}]` : ""}`, { x: left + w / 2, y: top + hgt + 34, "text-anchor": "middle" }));
  return svg;
}
