// Shaper design: the service designs it (POST /api/shapers/design) from the linearised loop's modes or from
// the last captured step (overshoot, peak time); the panel shows the impulses and the predicted residual
// vibration, and applies them to the controller (operators only).
import type uPlot from "uplot";
import { ApiError } from "../api/client";
import type { components } from "../api/schema";
import { act, type Context } from "../context";
import { h, labelled } from "../dom";
import { parseNumber } from "../form/schema-form";
import { Chart, PALETTE } from "../scope/chart";
import type { Linearized } from "../types";
import { fmt, fmtTime } from "../units";
import type { CapturePanel } from "./captures";

type ShaperRequest = components["schemas"]["ShaperRequest"];
type ShaperDesign = components["schemas"]["ShaperDesign"];

const pct = (v: number) => (v < 0.01 ? "< 0.01 %" : `${fmt(v, 2)} %`);

export class ShaperPanel {
  readonly element: HTMLElement;
  private kind: HTMLSelectElement;
  private source: "model" | "capture" = "capture";
  private modesBox: HTMLElement;
  private overshoot: HTMLInputElement;
  private peak: HTMLInputElement;
  private stepError: HTMLElement;
  private result: HTMLElement;
  private impulseBox: HTMLElement;
  private curveBox: HTMLElement;
  private impulseChart: Chart | null = null;
  private curveChart: Chart | null = null;
  private out: HTMLElement;
  private apply: HTMLButtonElement;
  private applyWhy: HTMLElement;
  private shaper: ShaperDesign | null = null;
  /** Number of the latest design request: an older answer that arrives late is dropped. */
  private asked = 0;

  constructor(private ctx: Context, private captures: CapturePanel) {
    this.kind = h("select", { id: "shaper-kind" }, h("option", { value: "zv" }, "ZV (two impulses)"), h("option", { value: "zvd" }, "ZVD (robust)"), h("option", { value: "ei" }, "EI (extra-insensitive)"));
    this.kind.addEventListener("change", () => void this.compute());
    const fromModel = h("input", { type: "radio", name: "shaper-source", id: "shaper-from-model", value: "model" });
    const fromCapture = h("input", { type: "radio", name: "shaper-source", id: "shaper-from-capture", value: "capture", checked: true });
    for (const r of [fromModel, fromCapture]) r.addEventListener("change", () => { this.source = r.value as "model" | "capture"; void this.compute(); });
    const analyse = h("button", { type: "button", id: "shaper-analyse" }, "Analyse the model");
    analyse.addEventListener("click", () => void this.analyse());
    const useCapture = h("button", { type: "button", id: "shaper-use-capture" }, "Use the last capture");
    useCapture.addEventListener("click", () => this.fromLastCapture());
    this.modesBox = h("ul", { class: "modes", id: "shaper-modes" });
    this.overshoot = h("input", { id: "shaper-overshoot", type: "text", inputmode: "decimal", class: "num short", "aria-describedby": "shaper-step-error" });
    this.peak = h("input", { id: "shaper-peak", type: "text", inputmode: "decimal", class: "num short", "aria-describedby": "shaper-step-error" });
    this.stepError = h("div", { class: "field-error", id: "shaper-step-error", role: "alert" });
    for (const e of [this.overshoot, this.peak]) e.addEventListener("input", () => { this.source = "capture"; fromCapture.checked = true; void this.compute(); });
    this.result = h("div", { class: "shaper-result", "aria-live": "polite" });
    this.impulseBox = h("div", { class: "mini-chart" });
    this.curveBox = h("div", { class: "mini-chart" });
    this.out = h("div", { class: "status-line", role: "status", id: "shaper-status" });
    this.apply = h("button", { type: "button", id: "shaper-apply", class: "primary", "aria-describedby": "shaper-apply-why" }, "Apply to the controller");
    this.apply.addEventListener("click", () => void this.applyShaper());
    this.applyWhy = h("div", { class: "field-hint", id: "shaper-apply-why" });
    const fieldset = h(
      "fieldset",
      {},
      h("legend", {}, "Shaper design"),
      h("div", { class: "field-row" }, labelled("Shaper", this.kind)),
      h("div", { class: "source", role: "radiogroup", "aria-label": "Design from" },
        h("label", {}, fromCapture, " from the last captured step"),
        h("label", {}, fromModel, " from the model (linearised closed loop)"),
      ),
      h("div", { class: "field-row" }, labelled("Overshoot [%]", this.overshoot), labelled("Peak time [ms]", this.peak), useCapture),
      this.stepError,
      h("div", { class: "field-row" }, analyse),
      this.modesBox,
      this.result,
      h("div", { class: "shaper-charts" }, this.impulseBox, this.curveBox),
    );
    const applying = h("fieldset", { class: "operator-only", "aria-describedby": "role-banner" }, this.apply, this.applyWhy);
    this.element = h("section", { class: "panel", "aria-labelledby": "shaper-title" }, h("h2", { id: "shaper-title" }, "Input shaper"), fieldset, applying, this.out);
    ctx.on("role", () => (applying.disabled = !ctx.isOperator));
    ctx.on("status", () => this.updateApply());
    applying.disabled = !ctx.isOperator;
  }

  /** Prefill overshoot and peak time from the newest capture's metrics. */
  fromLastCapture(): void {
    const c = this.captures.latest;
    if (!c) {
      this.stepError.textContent = "No capture yet: command a step first.";
      return;
    }
    const m = c.metrics;
    this.overshoot.value = m.overshoot_percent === null ? "" : fmt(m.overshoot_percent, 4);
    this.peak.value = m.peak_time === null || m.peak_time === undefined ? "" : fmt(m.peak_time * 1e3, 4);
    this.source = "capture";
    (this.element.querySelector("#shaper-from-capture") as HTMLInputElement).checked = true;
    void this.compute();
  }

  /** Check the linearised loop's stability, then design from its modes. */
  private async analyse(): Promise<void> {
    const s = this.ctx.status;
    if (!s) return;
    const r = (await act(this.out, "Linearise", () =>
      this.ctx.api.call("post", "/api/analysis/linearize", { body: { plant: { model: s.plant, params: s.plant_params }, controller: s.controller, sample_rate: s.sample_rate } }),
    )) as Linearized | null;
    if (!r) return;
    this.out.textContent += ` — ${r.stable ? "stable" : "UNSTABLE"} in continuous time, ${r.discrete_stable ? "stable" : "UNSTABLE"} at ${fmt(r.sample_rate / 1000)} kHz (largest |z| = ${fmt(r.max_discrete_pole_magnitude, 6)})`;
    if (!r.discrete_stable && r.stable) this.out.dataset.kind = "error";
    this.source = "model";
    (this.element.querySelector("#shaper-from-model") as HTMLInputElement).checked = true;
    await this.compute();
  }

  /** The design request of the chosen source, or null (with the reason shown) when it is incomplete. */
  private request(): ShaperRequest | null {
    const kind = this.kind.value as ShaperRequest["kind"];
    if (this.source === "model") {
      const s = this.ctx.status;
      if (!s) return null;
      return { kind, source: "model", plant: { model: s.plant, params: s.plant_params }, controller: s.controller, sample_rate: s.sample_rate };
    }
    const mp = parseNumber(this.overshoot.value);
    const tp = parseNumber(this.peak.value);
    if (mp === null || tp === null) {
      this.result.textContent = "Give the step's overshoot and peak time (or use the last capture).";
      return null;
    }
    return { kind, source: "step", overshoot: mp / 100, peak_time: tp / 1e3 };
  }

  private async compute(): Promise<void> {
    const ask = ++this.asked;
    this.stepError.textContent = "";
    this.shaper = null;
    this.updateApply();
    const body = this.request();
    if (!body) return;
    let shaper: ShaperDesign;
    try {
      shaper = await this.ctx.api.call("post", "/api/shapers/design", { body });
    } catch (e) {
      if (ask !== this.asked) return;
      const fields = e instanceof ApiError ? e.fields : {};
      const step = ["overshoot", "peak_time"].map((f) => fields[f] && `${f.replace("_", " ")}: ${fields[f]}`).filter(Boolean);
      if (step.length) this.stepError.textContent = step.join("; ");
      this.result.textContent = step.length ? "" : `Design refused: ${(e as Error).message}`;
      return;
    }
    if (ask !== this.asked) return;
    this.shaper = shaper;
    this.render(shaper);
    this.updateApply();
  }

  private render(shaper: ShaperDesign): void {
    const worst = Math.max(...shaper.ratio.map((r, i) => (Math.abs(r - 1) <= 0.1 + 1e-9 ? shaper.sensitivity[i] : 0)));
    this.modesBox.replaceChildren(...shaper.modes.map((m, i) => h("li", { class: "mode" }, `mode ${i + 1}: ω = ${fmt(m.omega_n)} rad/s (${fmt(m.omega_n / 2 / Math.PI)} Hz), ζ = ${fmt(m.zeta, 3)}`)));
    this.result.replaceChildren(
      h("p", {}, `Designed for ω = ${fmt(shaper.omega_n)} rad/s, ζ = ${fmt(shaper.zeta, 3)}${shaper.modes.length > 1 ? ` and ${shaper.modes.length - 1} more mode(s)` : ""}. Delay added to every move: ${fmtTime(shaper.times[shaper.times.length - 1])}.`),
      h("p", { id: "shaper-residual" }, `Predicted residual vibration: ${pct(shaper.residual * 100)} at the design frequency, ${pct(worst * 100)} with a ±10 % frequency error (unshaped: 100 %).`),
      h(
        "table",
        { class: "data", id: "shaper-impulses" },
        h("caption", {}, "Impulses"),
        h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "#"), h("th", { scope: "col" }, "time [ms]"), h("th", { scope: "col" }, "amplitude"))),
        h("tbody", {}, ...shaper.times.map((t, i) => h("tr", {}, h("td", {}, String(i + 1)), h("td", {}, fmt(t * 1e3, 5)), h("td", {}, fmt(shaper.amplitudes[i], 5))))),
      ),
    );
    this.drawCharts(shaper);
  }

  private drawCharts(shaper: ShaperDesign): void {
    if (!this.impulseChart) {
      this.impulseChart = new Chart(this.impulseBox, {
        title: "Impulses",
        xLabel: "time [ms]",
        yLabel: "amplitude",
        series: [{ label: "impulse", color: PALETTE[0] }],
        height: 200,
        zoom: false,
        points: true,
        draw: (u: uPlot) => {
          const xs = u.data[0] as number[];
          const ys = u.data[1] as number[];
          const ctx = u.ctx;
          ctx.save();
          ctx.strokeStyle = PALETTE[0];
          ctx.lineWidth = 2 * devicePixelRatio;
          for (let i = 0; i < xs.length; i++) {
            ctx.beginPath();
            ctx.moveTo(u.valToPos(xs[i], "x", true), u.valToPos(0, "y", true));
            ctx.lineTo(u.valToPos(xs[i], "x", true), u.valToPos(ys[i], "y", true));
            ctx.stroke();
          }
          ctx.restore();
        },
        ariaLabel: "Shaper impulses",
      });
      this.impulseChart.plot.scales.y.range = () => [0, 1];
      this.curveChart = new Chart(this.curveBox, {
        title: "Predicted residual vibration",
        xLabel: "frequency / design frequency",
        yLabel: "residual [%]",
        series: [{ label: "residual vibration [%]", color: PALETTE[1] }],
        height: 200,
        zoom: false,
        ariaLabel: "Predicted residual vibration against frequency error",
      });
    }
    const span = shaper.times[shaper.times.length - 1] * 1e3;
    this.impulseChart.plot.scales.x.range = () => [-0.1 * span - 1e-6, 1.1 * span + 1e-6];
    this.impulseChart.setData([shaper.times.map((t) => t * 1e3), shaper.amplitudes]);
    this.curveChart!.setData([shaper.ratio, shaper.sensitivity.map((v) => v * 100)]);
  }

  private updateApply(): void {
    const s = this.ctx.status;
    const info = s && this.ctx.controllerInfo(s.controller.name);
    const props = info?.schema.properties ?? {};
    const can = "impulse_times" in props && "impulse_amplitudes" in props;
    const why = !s
      ? ""
      : !can
        ? `The active controller (${s.controller.name}) has no shaper: switch to a shaped one (${s.controllers.filter((n) => "impulse_times" in (this.ctx.controllerInfo(n)?.schema.properties ?? {})).join(", ")}).`
        : !this.shaper
          ? "Design a shaper first."
          : `Sets impulse_times and impulse_amplitudes of ${s.controller.name} at the next sample.`;
    this.applyWhy.textContent = why;
    this.apply.disabled = !can || !this.shaper;
  }

  private async applyShaper(): Promise<void> {
    const s = this.ctx.status;
    if (!s || !this.shaper) return;
    const params = { impulse_times: this.shaper.times.map((t) => Number(t.toPrecision(12))), impulse_amplitudes: this.shaper.amplitudes.map((a) => Number(a.toPrecision(12))) };
    await act(this.out, "Apply shaper", () => this.ctx.api.call("patch", "/api/rigs/{rig_id}/controller/params", { path: { rig_id: s.id }, body: { params, force: false } }));
    await this.ctx.refreshStatus();
  }
}
