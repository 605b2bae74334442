// Triggered capture: each step response frozen at full resolution with its metrics, the last ones
// overlaid, and the model error y_m - y (right axis) inside the predicted envelope ± error_bound where the
// service gives one (GET /api/rigs/{id}/captures/{capture_id}); the shown capture replayed on a model
// and its power spectral density.
import type uPlot from "uplot";
import type { Context } from "../context";
import { h } from "../dom";
import { Chart, PALETTE } from "../scope/chart";
import type { CaptureFull, CaptureSummary } from "../api/types";
import { finerUnit, fmt, fmtTime, lengthFactor, lengthLabel } from "../units";
import type { RecordRef } from "./record";
import { ReplayView } from "./replay";
import { SpectrumView } from "./spectrum";

const KEEP = 6;
const OVERLAY_COLOURS = ["#8c959f", "#a8b1ba", "#bfc7cf", "#cfd6dd", "#dde3e8"];
const BAND_EDGE = "#1a7f37";
const BOUND_SERIES = 5; // uPlot index of the bound: after x, position, command, model and error

/** Shade ±(series ``s``) on its own scale, and draw the lower edge the series' line does not. */
function drawBand(u: uPlot, s: number): void {
  const xs = u.data[0] as number[];
  const b = u.data[s] as number[];
  const scale = u.series[s].scale ?? "y";
  if (!xs.length) return;
  const ctx = u.ctx;
  const x = (i: number) => u.valToPos(xs[i], "x", true);
  const y = (v: number) => u.valToPos(v, scale, true);
  ctx.save();
  ctx.fillStyle = "rgba(26, 127, 55, 0.15)";
  ctx.beginPath();
  ctx.moveTo(x(0), y(b[0]));
  for (let i = 1; i < xs.length; i++) ctx.lineTo(x(i), y(b[i]));
  for (let i = xs.length - 1; i >= 0; i--) ctx.lineTo(x(i), y(-b[i]));
  ctx.closePath();
  ctx.fill();
  ctx.strokeStyle = BAND_EDGE;
  ctx.setLineDash([2 * devicePixelRatio, 2 * devicePixelRatio]);
  ctx.lineWidth = devicePixelRatio;
  ctx.beginPath();
  ctx.moveTo(x(0), y(-b[0]));
  for (let i = 1; i < xs.length; i++) ctx.lineTo(x(i), y(-b[i]));
  ctx.stroke();
  ctx.restore();
}

/** What fired a capture: a step, or the channel trigger (its channel, edge and cause). */
function source(c: CaptureFull): string {
  const t = c.trigger_config;
  if (c.source !== "trigger" || !t) return "step";
  return `trigger: ${t.channel} ${t.edge}${t.cause === "timeout" ? " (auto timeout)" : ""} #${t.number}`;
}

export class CapturePanel {
  readonly element: HTMLElement;
  captures: CaptureFull[] = [];
  private chartBox: HTMLElement;
  private chart: Chart | null = null;
  private table: HTMLElement;
  private hold: HTMLInputElement;
  private overlay: HTMLInputElement;
  private shown: CaptureFull | null = null;
  private note: HTMLElement;
  private loadedFor = "";
  readonly replay: ReplayView;
  readonly spectrum: SpectrumView;

  constructor(private ctx: Context) {
    this.replay = new ReplayView(ctx, "capture");
    this.spectrum = new SpectrumView(ctx, "capture", { channel: "error", part: "before" });
    this.hold = h("input", { type: "checkbox", id: "capture-hold" });
    this.overlay = h("input", { type: "checkbox", id: "capture-overlay", checked: true });
    this.hold.addEventListener("change", () => !this.hold.checked && this.captures.length && this.showCapture(this.captures[this.captures.length - 1]));
    this.overlay.addEventListener("change", () => this.shown && this.showCapture(this.shown));
    this.chartBox = h("div", { class: "capture-chart" }, h("p", { class: "muted", id: "capture-empty" }, "No capture yet: command a step (or press Trigger capture)."));
    this.table = h("div", { class: "capture-table" });
    this.note = h("p", { class: "muted", id: "capture-note" });
    this.element = h(
      "section",
      { class: "panel", "aria-labelledby": "capture-title" },
      h("h2", { id: "capture-title" }, "Triggered capture"),
      h(
        "div",
        { class: "toolbar" },
        h("label", {}, this.hold, " hold the shown capture"),
        h("label", {}, this.overlay, ` overlay the last ${KEEP - 1}`),
      ),
      this.chartBox,
      this.note,
      this.table,
      h("h3", {}, "Replay on a model"),
      this.replay.element,
      h("h3", {}, "Spectrum"),
      this.spectrum.element,
    );
    ctx.on("event", (e) => {
      if (e.event === "capture" && e.rig === ctx.rigId) void this.load(e);
    });
    ctx.on("rig", (s) => {
      if (this.loadedFor === s.id) return;
      this.loadedFor = s.id;
      this.captures = [];
      this.shown = null;
      this.replay.setRecord(null);
      this.spectrum.setRecord(null);
      void this.loadExisting(s.id);
    });
  }

  get latest(): CaptureFull | null {
    return this.captures.length ? this.captures[this.captures.length - 1] : null;
  }

  private async loadExisting(rig: string): Promise<void> {
    try {
      const list = await this.ctx.api.call("get", "/api/rigs/{rig_id}/captures", { path: { rig_id: rig } });
      for (const c of list.slice(-KEEP)) await this.load(c);
    } catch {
      /* nothing to show */
    }
    this.renderTable();
  }

  private async load(summary: CaptureSummary): Promise<void> {
    if (this.captures.some((c) => c.id === summary.id && c.rig === summary.rig)) return;
    const full = await this.ctx.api.call("get", "/api/rigs/{rig_id}/captures/{capture_id}", {
      path: { rig_id: summary.rig, capture_id: summary.id },
    });
    if (full.rig !== this.ctx.rigId) return;
    this.captures.push(full);
    this.captures.sort((a, b) => a.id - b.id);
    if (this.captures.length > KEEP) this.captures.splice(0, this.captures.length - KEEP);
    if (!this.hold.checked || !this.shown) this.showCapture(full);
    this.renderTable();
    this.ctx.emit("capture", full);
  }

  /** x (ms after the step) of a capture. */
  private times(c: CaptureFull): number[] {
    const n = c.samples;
    const dt = 1 / this.rate(c);
    const t0 = -c.pre_trigger;
    return Array.from({ length: n }, (_, i) => (t0 + i * dt) * 1e3);
  }

  private rate(_c: CaptureFull): number {
    return this.ctx.status?.sample_rate ?? 10_000;
  }

  /** The shown capture as the replay's and the spectrum's record: found in the store by its rig, number
   * and trigger sample. */
  private record(c: CaptureFull): RecordRef {
    return {
      kind: "capture",
      label: `capture #${c.id}`,
      resolve: async () => {
        const stored = await this.ctx.api.call("get", "/api/captures", { query: { rig: c.rig, limit: 100 } });
        return stored.find((o) => o.rig_capture === c.id && o.trigger_sample === c.trigger)?.id ?? null;
      },
    };
  }

  showCapture(c: CaptureFull): void {
    this.shown = c;
    this.replay.setRecord(this.record(c));
    this.spectrum.setRecord(this.record(c));
    const unit = this.ctx.unit;
    const fine = finerUnit(unit);
    const f = lengthFactor(unit);
    const ff = lengthFactor(fine);
    const t = this.times(c);
    const overlays = this.overlay.checked ? this.captures.filter((o) => o !== c).slice(-(KEEP - 1)) : [];
    const bound = c.error_bound;
    const series = [
      { label: `position #${c.id} [${lengthLabel(unit)}]`, color: PALETTE[0], width: 2 },
      { label: `command [${lengthLabel(unit)}]`, color: PALETTE[1] },
      { label: `reference model [${lengthLabel(unit)}]`, color: PALETTE[2], dash: [6, 3] },
      { label: `model error y_m − y [${lengthLabel(fine)}]`, color: PALETTE[3], scale: "y2" as const },
      ...(bound ? [{ label: `predicted error bound ± [${lengthLabel(fine)}]`, color: BAND_EDGE, scale: "y2" as const, dash: [2, 2] }] : []),
      ...overlays.map((o, i) => ({ label: `position #${o.id} (${o.controller.name})`, color: OVERLAY_COLOURS[i % OVERLAY_COLOURS.length] })),
    ];
    this.chart?.destroy();
    this.chartBox.replaceChildren();
    this.chart = new Chart(this.chartBox, {
      xLabel: c.source === "trigger" ? "time after the trigger [ms]" : "time after the step [ms]",
      yLabel: `position [${lengthLabel(unit)}]`,
      y2Label: `model error [${lengthLabel(fine)}]`,
      series,
      height: 300,
      draw: bound ? (u: uPlot) => drawBand(u, BOUND_SERIES) : undefined,
      ariaLabel: `Capture ${c.id}: step response`,
    });
    const col = (o: CaptureFull, name: string, factor = f) => (o.data[name] ?? []).map((v) => v * factor);
    const model = col(c, "model_position", ff);
    const error = col(c, "position", ff).map((y, i) => model[i] - y);
    const data: number[][] = [t, col(c, "position"), col(c, "command"), col(c, "model_position"), error];
    if (bound) data.push(bound.map((b) => b * ff));
    for (const o of overlays) {
      const op = col(o, "position");
      // overlays share the x of the shown capture (same rate and window): align by index from the trigger
      const offset = Math.round(((o.pre_trigger - c.pre_trigger) * this.rate(c)));
      data.push(t.map((_, i) => op[i + offset] ?? (null as unknown as number)));
    }
    this.chart.setData(data);
    const peak = bound ? Math.max(...bound) : 0;
    this.note.textContent =
      bound === null
        ? `Capture #${c.id} (${c.controller.name}): ${fmt(c.initial * f)} → ${fmt(c.setpoint * f)} ${lengthLabel(unit)}. The service gives no predicted error envelope for this controller (no reference model).`
        : `Capture #${c.id} (${c.controller.name}): shaded band = ± predicted bound on the model error (at most ${fmt(peak * ff)} ${lengthLabel(fine)}), from the sampled linear loop, plus (3.70) where Theorem 3.3 holds.` +
          (c.envelope?.exceeded
            ? ` OUTSIDE THE PREDICTION: the measured model error passes it by up to ${fmt(c.envelope.excess * ff)} ${lengthLabel(fine)} (at most ${fmt(c.envelope.error_max * ff)} ${lengthLabel(fine)}), first at ${fmt((c.envelope.first_exceeded ?? 0) * 1e3)} ms` +
              (c.envelope.noise > 0 ? `, more than a sensor noise of ${fmt(c.envelope.noise * ff)} ${lengthLabel(fine)} rms explains.` : ".")
            : "");
    this.note.dataset.level = c.envelope?.exceeded ? "warn" : "";
    this.renderTable();
  }

  private renderTable(): void {
    const unit = this.ctx.unit;
    const f = lengthFactor(unit);
    const fine = finerUnit(unit);
    const ff = lengthFactor(fine);
    const rows = [...this.captures].reverse().map((c) => {
      const m = c.metrics;
      const show = h("button", { type: "button", class: "small", "aria-label": `show capture ${c.id}` }, c === this.shown ? "shown" : "show");
      show.addEventListener("click", () => {
        this.hold.checked = true;
        this.showCapture(c);
      });
      return h(
        "tr",
        { "data-capture": String(c.id), class: c === this.shown ? "current" : "" },
        h("td", {}, String(c.id)),
        h("td", { "data-source": c.source }, source(c)),
        h("td", {}, c.controller.name),
        h("td", {}, `${fmt(c.initial * f)} → ${fmt(c.setpoint * f)}`),
        h("td", { "data-metric": "overshoot" }, fmt(m.overshoot_percent, 3)),
        h("td", { "data-metric": "settling" }, fmtTime(m.settling_time)),
        h("td", { "data-metric": "sse" }, m.steady_state_error === null ? "–" : fmt(m.steady_state_error * ff, 3)),
        h("td", { "data-metric": "rmse" }, m.rmse === null ? "–" : fmt(m.rmse * ff, 3)),
        h("td", {}, show),
      );
    });
    this.table.replaceChildren(
      h(
        "table",
        { class: "data", id: "capture-metrics" },
        h("caption", {}, "Step metrics of the latest captures (newest first)"),
        h(
          "thead",
          {},
          h(
            "tr",
            {},
            ...["#", "source", "controller", `step [${lengthLabel(unit)}]`, "overshoot [%]", "settling time", `steady-state error [${lengthLabel(fine)}]`, `RMSE [${lengthLabel(fine)}]`, ""].map((t) => h("th", { scope: "col" }, t)),
          ),
        ),
        h("tbody", {}, ...rows),
      ),
    );
  }
}
