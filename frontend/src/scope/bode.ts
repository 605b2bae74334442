// The Bode view: magnitude (dB), phase (deg) and coherence (0-1) over a log frequency axis (Hz), three
// charts with one cursor; measured (greyed where the coherence is below 0.9), fitted and nominal curves,
// shown or hidden from a legend of check boxes; the margins marked on the loop gain; and a readout of
// frequency, magnitude, phase and coherence under the pointer.
import type uPlot from "uplot";
import { h, uid } from "../dom";
import { COHERENCE_THRESHOLD, readoutAt, readoutText, type BodeView, type CurveKey } from "../identify/bode-data";
import { fmtDb, fmtDeg, fmtSI } from "../units";
import { Chart, PALETTE, type SeriesSpec } from "./chart";

/** How each curve is drawn. */
const CURVE_STYLE: Record<CurveKey, Omit<SeriesSpec, "label">> = {
  measured: { color: PALETTE[0], width: 2 },
  poor: { color: "#8c959f", width: 1, points: true },
  fitted: { color: PALETTE[1], width: 1.5, dash: [8, 4] },
  nominal: { color: PALETTE[2], width: 1.5, dash: [2, 3] },
};
const COHERENCE_COLOR = PALETTE[3];
const MARK_COLOR = "#bf8700";

/** A label on a white ground at canvas pixel (x, y) (its left end, baseline), pulled inside the plot. */
function tag(u: uPlot, text: string, x: number, y: number): void {
  const ctx = u.ctx;
  const r = devicePixelRatio;
  ctx.save();
  ctx.font = `${12 * r}px sans-serif`;
  ctx.textAlign = "left";
  ctx.textBaseline = "alphabetic";
  const w = ctx.measureText(text).width;
  const left = Math.min(x, u.bbox.left + u.bbox.width - w - 4 * r);
  const base = Math.max(y, u.bbox.top + 14 * r);
  ctx.fillStyle = "rgba(255, 255, 255, 0.85)";
  ctx.fillRect(left - 2 * r, base - 12 * r, w + 4 * r, 15 * r);
  ctx.fillStyle = MARK_COLOR;
  ctx.fillText(text, left, base);
  ctx.restore();
}

/** A line from (x0, y0) to (x1, y1) in values of x and ``scale``, labelled beside its upper end. */
function mark(u: uPlot, scale: string, x0: number, y0: number, x1: number, y1: number, label?: string, dash: number[] = [4, 3]): void {
  const ctx = u.ctx;
  const px = (x: number) => u.valToPos(x, "x", true);
  const py = (y: number) => u.valToPos(y, scale, true);
  const r = devicePixelRatio;
  ctx.save();
  ctx.beginPath();
  ctx.rect(u.bbox.left, u.bbox.top, u.bbox.width, u.bbox.height);
  ctx.clip();
  ctx.strokeStyle = MARK_COLOR;
  ctx.lineWidth = 1.5 * r;
  ctx.setLineDash(dash.map((d) => d * r));
  ctx.beginPath();
  ctx.moveTo(px(x0), py(y0));
  ctx.lineTo(px(x1), py(y1));
  ctx.stroke();
  ctx.restore();
  if (label) tag(u, label, px(x1) + 5 * r, Math.min(py(y0), py(y1)) - 5 * r);
}

/** A horizontal line across the plot at ``y`` on ``scale``, labelled at its right end. */
function level(u: uPlot, scale: string, y: number, label: string): void {
  const x = u.scales.x;
  if (x.min === undefined || x.max === undefined) return;
  mark(u, scale, x.min, y, x.max, y);
  tag(u, label, Infinity, u.valToPos(y, scale, true) - 4 * devicePixelRatio);
}

export class BodeChart {
  readonly element: HTMLElement;
  private legend: HTMLElement;
  private chartsBox: HTMLElement;
  private readout: HTMLElement;
  private charts: Chart[] = [];
  private view: BodeView | null = null;
  private hidden = new Set<CurveKey>();

  constructor() {
    this.legend = h("ul", { class: "bode-legend", id: "ident-legend", "aria-label": "Curves (tick to show)" });
    this.chartsBox = h("div", { class: "bode-charts" });
    this.readout = h("p", { class: "bode-readout", id: "ident-readout", "aria-live": "polite" }, "Point at the chart to read a frequency.");
    this.element = h("div", { class: "bode" }, this.legend, this.chartsBox, this.readout);
  }

  /** Draw ``view`` (replacing what was drawn). */
  show(view: BodeView): void {
    this.clear();
    if (view.response !== this.view?.response) this.readout.textContent = "Point at the chart to read a frequency.";
    this.view = view;
    const sync = uid("bode");
    const series = view.curves.map((c) => ({ label: c.label, ...CURVE_STYLE[c.key], show: !this.hidden.has(c.key) }));
    const common = { xLabel: "frequency [Hz]", xLog: true, zoom: false, legend: false, syncKey: sync, onCursor: (idx: number | null) => this.showReadout(idx) };
    const marks = view.margins;
    const magnitude = new Chart(this.chartsBox, {
      ...common,
      title: view.label,
      yLabel: view.unit ? `magnitude [dB re 1 ${view.unit}]` : "magnitude [dB]",
      series,
      height: 230,
      ariaLabel: `Bode magnitude of ${view.symbol} in dB against frequency`,
      draw: marks
        ? (u) => {
            level(u, "y", 0, "0 dB");
            if (marks.crossover) mark(u, "y", marks.crossover.frequency, u.scales.y.min ?? -1, marks.crossover.frequency, u.scales.y.max ?? 1, `f_c = ${fmtSI(marks.crossover.frequency, "Hz")}`);
            const pc = marks.phaseCrossover;
            if (pc) mark(u, "y", pc.frequency, pc.magnitude, pc.frequency, 0, `GM = ${fmtDb(pc.margin)}`, []);
          }
        : undefined,
    });
    const phase = new Chart(this.chartsBox, {
      ...common,
      yLabel: "phase [deg]",
      series,
      height: 200,
      ariaLabel: `Bode phase of ${view.symbol} in degrees against frequency`,
      draw: marks
        ? (u) => {
            const c = marks.crossover;
            const ref = c?.reference ?? marks.phaseCrossover?.reference;
            if (ref !== undefined) level(u, "y", ref, `${ref}°`);
            if (c) mark(u, "y", c.frequency, c.reference, c.frequency, c.phase, c.margin === null ? undefined : `PM = ${fmtDeg(c.margin)}`, []);
            if (marks.phaseCrossover) mark(u, "y", marks.phaseCrossover.frequency, u.scales.y.min ?? -1, marks.phaseCrossover.frequency, u.scales.y.max ?? 1);
          }
        : undefined,
    });
    const coherence = new Chart(this.chartsBox, {
      ...common,
      title: "coherence of the closed loop (0 to 1; below 0.9 the measured points are grey)",
      yLabel: "γ² [0…1]",
      series: [{ label: "coherence", color: COHERENCE_COLOR }],
      height: 170,
      yRange: () => [0, 1.05],
      ariaLabel: "Coherence (0 to 1) against frequency",
      draw: (u) => level(u, "y", COHERENCE_THRESHOLD, `${COHERENCE_THRESHOLD}`),
    });
    magnitude.setData([view.frequency, ...view.curves.map((c) => c.magnitude)] as ArrayLike<number>[]);
    phase.setData([view.frequency, ...view.curves.map((c) => c.phase)] as ArrayLike<number>[]);
    coherence.setData([view.frequency, view.coherence] as ArrayLike<number>[]);
    this.charts = [magnitude, phase, coherence];
    this.showLegend(view);
  }

  /** Remove the charts (the legend and readout stay until the next :meth:`show`). */
  clear(): void {
    for (const c of this.charts) c.destroy();
    this.charts = [];
  }

  /** The uPlot instances drawn (magnitude, phase, coherence), for the page's tests. */
  get plots(): uPlot[] {
    return this.charts.map((c) => c.plot);
  }

  private showLegend(view: BodeView): void {
    this.legend.replaceChildren(
      ...view.curves.map((c, i) => {
        const box = h("input", { type: "checkbox", checked: !this.hidden.has(c.key), "data-curve": c.key });
        box.addEventListener("change", () => {
          if (box.checked) this.hidden.delete(c.key);
          else this.hidden.add(c.key);
          for (const chart of this.charts.slice(0, 2)) chart.plot.setSeries(i + 1, { show: box.checked });
        });
        const style = CURVE_STYLE[c.key];
        const swatch = h("span", { class: "swatch", "aria-hidden": "true" });
        swatch.style.borderTop = `3px ${style.dash ? "dashed" : "solid"} ${style.color}`;
        return h("li", { "data-curve": c.key }, h("label", {}, box, swatch, c.label));
      }),
    );
  }

  private showReadout(idx: number | null): void {
    const view = this.view;
    if (!view) return;
    const r = readoutAt(view, idx);
    if (!r) return; // the pointer left: keep the last reading
    this.readout.textContent = readoutText(view, r);
    this.readout.dataset.poor = String(r.poor);
  }
}
