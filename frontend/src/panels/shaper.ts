// Shaper design: the service designs it (POST /api/shapers/design) from the linearised loop's modes, from a
// capture the operator picks (refused by the service when that step was itself shaped), from a typed
// overshoot and peak time, or from an identification's fitted closed-loop modes (handed over by the
// Identify tab, :meth:`ShaperPanel.adopt`); the panel shows the impulses and the predicted residual vibration, simulates the
// predicted step with them (POST /api/simulations), and only after that preview applies them (operators).
import type uPlot from "uplot";
import { ApiError } from "../api/client";
import type { components } from "../api/schema";
import { act, type Context } from "../context";
import { h, labelled } from "../dom";
import { parseNumber } from "../form/schema-form";
import { Chart, PALETTE } from "../scope/chart";
import type { Linearization, CaptureMetrics } from "../api/types";
import { fmt, fmtTime, humanise, lengthFactor, lengthLabel } from "../units";
import type { CapturePanel } from "./captures";

type ShaperRequest = components["schemas"]["ShaperRequest"];
type ShaperDesign = components["schemas"]["ShaperDesign"];

type Source = "model" | "capture" | "step" | "identification";

/** The shaper kinds the service designs, for every select that offers them. */
export const SHAPER_KINDS: { value: ShaperRequest["kind"]; label: string }[] = [
  { value: "zv", label: "ZV (two impulses)" },
  { value: "zvd", label: "ZVD (robust)" },
  { value: "ei", label: "EI (extra-insensitive)" },
];

const pct = (v: number) => (v < 0.01 ? "< 0.01 %" : `${fmt(v, 2)} %`);

export class ShaperPanel {
  readonly element: HTMLElement;
  private kind: HTMLSelectElement;
  private source: Source = "capture";
  /** The identification a design was handed over from (source identification), or null. */
  private identification: number | null = null;
  private fromIdentification: HTMLInputElement;
  private identificationLabel: HTMLElement;
  private capturePick: HTMLSelectElement;
  private previewBox: HTMLElement;
  private previewText: HTMLElement;
  private previewChart: Chart | null = null;
  private previewButton: HTMLButtonElement;
  /** The design whose predicted step has been shown (Apply needs it). */
  private previewed: ShaperDesign | null = null;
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
    this.kind = h("select", { id: "shaper-kind" }, ...SHAPER_KINDS.map((k) => h("option", { value: k.value }, k.label)));
    this.kind.addEventListener("change", () => void this.compute());
    const fromModel = h("input", { type: "radio", name: "shaper-source", id: "shaper-from-model", value: "model" });
    const fromCapture = h("input", { type: "radio", name: "shaper-source", id: "shaper-from-capture", value: "capture", checked: true });
    const fromStep = h("input", { type: "radio", name: "shaper-source", id: "shaper-from-step", value: "step" });
    this.fromIdentification = h("input", { type: "radio", name: "shaper-source", id: "shaper-from-identification", value: "identification" });
    for (const r of [fromModel, fromCapture, fromStep, this.fromIdentification]) r.addEventListener("change", () => { this.source = r.value as Source; void this.compute(); });
    this.identificationLabel = h("label", { hidden: true }, this.fromIdentification, h("span", {}));
    const analyse = h("button", { type: "button", id: "shaper-analyse" }, "Analyse the model");
    analyse.addEventListener("click", () => void this.analyse());
    this.capturePick = h("select", { id: "shaper-capture" });
    this.capturePick.addEventListener("change", () => {
      this.source = "capture";
      fromCapture.checked = true;
      void this.compute();
    });
    ctx.on("capture", () => this.listCaptures());
    ctx.on("rig", () => {
      this.listCaptures();
      this.forgetIdentification(fromCapture);
    });
    this.modesBox = h("ul", { class: "modes", id: "shaper-modes" });
    this.overshoot = h("input", { id: "shaper-overshoot", type: "text", inputmode: "decimal", class: "num short", "aria-describedby": "shaper-step-error" });
    this.peak = h("input", { id: "shaper-peak", type: "text", inputmode: "decimal", class: "num short", "aria-describedby": "shaper-step-error" });
    this.stepError = h("div", { class: "field-error", id: "shaper-step-error", role: "alert" });
    for (const e of [this.overshoot, this.peak]) e.addEventListener("input", () => { this.source = "step"; fromStep.checked = true; void this.compute(); });
    this.result = h("div", { class: "shaper-result", "aria-live": "polite" });
    this.impulseBox = h("div", { class: "mini-chart" });
    this.curveBox = h("div", { class: "mini-chart" });
    this.out = h("div", { class: "status-line", role: "status", id: "shaper-status" });
    this.apply = h("button", { type: "button", id: "shaper-apply", class: "primary", "aria-describedby": "shaper-apply-why" }, "Apply to the controller");
    this.apply.addEventListener("click", () => void this.applyShaper());
    this.applyWhy = h("div", { class: "field-hint", id: "shaper-apply-why" });
    this.previewButton = h("button", { type: "button", id: "shaper-preview" }, "Preview the predicted step");
    this.previewButton.addEventListener("click", () => void this.preview());
    this.previewText = h("p", { id: "shaper-preview-text", "aria-live": "polite" });
    this.previewBox = h("div", { class: "mini-chart" });
    const fieldset = h(
      "fieldset",
      {},
      h("legend", {}, "Shaper design"),
      h("div", { class: "field-row" }, labelled("Shaper", this.kind)),
      h("div", { class: "source", role: "radiogroup", "aria-label": "Design from" },
        h("label", {}, fromCapture, " from a captured step (of an unshaped controller)"),
        h("label", {}, fromStep, " from a step's overshoot and peak time"),
        h("label", {}, fromModel, " from the model (linearised closed loop)"),
        this.identificationLabel,
      ),
      h("div", { class: "field-row" }, labelled("Capture", this.capturePick)),
      h("div", { class: "field-row" }, labelled("Overshoot [%]", this.overshoot), labelled("Peak time [ms]", this.peak)),
      this.stepError,
      h("div", { class: "field-row" }, analyse),
      this.modesBox,
      this.result,
      h("div", { class: "shaper-charts" }, this.impulseBox, this.curveBox),
    );
    const applying = h("fieldset", { class: "operator-only", "aria-describedby": "role-banner" }, h("div", { class: "button-row" }, this.previewButton, this.apply), this.applyWhy, this.previewText, this.previewBox);
    this.element = h("section", { class: "panel", "aria-labelledby": "shaper-title" }, h("h2", { id: "shaper-title" }, "Input shaper"), fieldset, applying, this.out);
    ctx.on("role", () => (applying.disabled = !ctx.isOperator));
    ctx.on("status", () => this.updateApply());
    applying.disabled = !ctx.isOperator;
  }

  /**
   * Show ``design``, designed by the service from identification ``id``'s fitted closed-loop modes: it
   * becomes the design source (a change of kind designs again from it), previewed and applied as any other.
   */
  adopt(design: ShaperDesign, id: number): void {
    this.identification = id;
    this.identificationLabel.hidden = false;
    this.identificationLabel.lastElementChild!.textContent = ` from identification #${id} (its fitted closed-loop modes)`;
    this.fromIdentification.checked = true;
    this.source = "identification";
    this.kind.value = design.kind;
    this.asked++; // an answer still on its way for an earlier source is dropped
    this.stepError.textContent = "";
    this.shaper = design;
    this.previewed = null;
    this.previewText.textContent = "";
    this.render(design);
    this.updateApply();
  }

  /** Another rig: an identification of the previous one is no source any more. */
  private forgetIdentification(fallback: HTMLInputElement): void {
    if (this.identification === null) return;
    this.identification = null;
    this.identificationLabel.hidden = true;
    if (this.source === "identification") {
      this.source = "capture";
      fallback.checked = true;
      this.shaper = null;
      this.result.textContent = "";
      this.updateApply();
    }
  }

  /** The captures to design from, newest first; the operator picks one (none is chosen for them). */
  private listCaptures(): void {
    const keep = this.capturePick.value;
    const list = [...this.captures.captures].reverse();
    this.capturePick.replaceChildren(
      h("option", { value: "" }, list.length ? "(pick a capture)" : "(no capture yet: command a step)"),
      ...list.map((c) => h("option", { value: String(c.id) }, `#${c.id} ${c.controller.name}: ${captureText(c.metrics)}`)),
    );
    if (list.some((c) => String(c.id) === keep)) this.capturePick.value = keep;
  }

  /** Check the linearised loop's stability, then design from its modes. */
  private async analyse(): Promise<void> {
    const s = this.ctx.status;
    if (!s) return;
    const r = (await act(this.out, "Linearise", () =>
      this.ctx.api.call("post", "/api/analysis/linearize", { body: { plant: { model: s.plant, params: s.model_params }, controller: s.controller, sample_rate: s.sample_rate } }),
    )) as Linearization | null;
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
    const s = this.ctx.status;
    if (this.source === "model") {
      if (!s) return null;
      return { kind, source: "model", plant: { model: s.plant, params: s.model_params }, controller: s.controller, sample_rate: s.sample_rate };
    }
    if (this.source === "identification") {
      if (this.identification === null) return null;
      return { kind, source: "identification", identification: this.identification };
    }
    if (this.source === "capture") {
      const id = Number(this.capturePick.value);
      if (!s || !id) {
        this.result.textContent = "Pick the capture to design from.";
        return null;
      }
      return { kind, source: "capture", rig: s.id, capture: id };
    }
    const mp = parseNumber(this.overshoot.value);
    const tp = parseNumber(this.peak.value);
    if (mp === null || tp === null) {
      this.result.textContent = "Give the step's overshoot and peak time.";
      return null;
    }
    return { kind, source: "step", overshoot: mp / 100, peak_time: tp / 1e3 };
  }

  private async compute(): Promise<void> {
    const ask = ++this.asked;
    this.stepError.textContent = "";
    this.shaper = null;
    this.previewed = null;
    this.previewText.textContent = "";
    this.updateApply();
    const body = this.request();
    if (!body) return;
    let shaper: ShaperDesign;
    try {
      shaper = await this.ctx.api.call("post", "/api/shapers/design", { body });
    } catch (e) {
      if (ask !== this.asked) return;
      const fields = e instanceof ApiError ? e.fields : {};
      const step = ["overshoot", "peak_time", "capture", "identification"].map((f) => fields[f] && `${f.replace("_", " ")}: ${humanise(fields[f])}`).filter(Boolean);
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
          : this.previewed !== this.shaper
            ? "Preview the predicted step first: the design is applied only after you have seen it."
            : `Sets impulse_times and impulse_amplitudes of ${s.controller.name} at the next sample.`;
    this.applyWhy.textContent = why;
    this.previewButton.disabled = !can || !this.shaper;
    this.apply.disabled = !can || !this.shaper || this.previewed !== this.shaper;
  }

  /** The shaper's impulses, rounded as they are sent. */
  private params(shaper: ShaperDesign): { impulse_times: number[]; impulse_amplitudes: number[] } {
    return { impulse_times: shaper.times.map((t) => Number(t.toPrecision(12))), impulse_amplitudes: shaper.amplitudes.map((a) => Number(a.toPrecision(12))) };
  }

  /** Simulate the rig's plant and active controller with the designed impulses: a step from the set point. */
  private async preview(): Promise<void> {
    const s = this.ctx.status;
    const shaper = this.shaper;
    if (!s || !shaper) return;
    const [lo, hi] = s.travel;
    const target = s.setpoint + (s.setpoint < (lo + hi) / 2 ? 0.3 : -0.3) * (hi - lo);
    const delay = shaper.times[shaper.times.length - 1];
    const duration = Math.min(2, Math.max(0.05, 20 * delay));
    const scenario = {
      plant: { model: s.plant, params: s.model_params },
      controller: { name: s.controller.name, params: { ...s.controller.params, ...this.params(shaper) } },
      initial_position: s.setpoint,
      setpoint: target,
      duration,
      sample_rate: s.sample_rate,
      max_trace_points: 2000,
    };
    const r = await act(this.out, "Preview the predicted step", () => this.ctx.api.call("post", "/api/simulations", { body: scenario }));
    if (!r || shaper !== this.shaper) return;
    const { t, position, command } = r.traces; // null only with include_traces false (not sent: true)
    if (!t || !position || !command) return;
    const unit = this.ctx.unit;
    const f = lengthFactor(unit);
    this.previewText.textContent = `Predicted step ${fmt(s.setpoint * f)} → ${fmt(target * f)} ${lengthLabel(unit)} with this shaper on ${s.controller.name}: ${r.stable ? captureText(r.metrics) : "UNSTABLE"}.`;
    this.previewText.dataset.level = r.stable ? "ok" : "bad";
    if (!this.previewChart) {
      this.previewChart = new Chart(this.previewBox, {
        title: "Predicted step with the shaper",
        xLabel: "time after the step [ms]",
        yLabel: `position [${lengthLabel(unit)}]`,
        series: [
          { label: `position [${lengthLabel(unit)}]`, color: PALETTE[0] },
          { label: `shaped command [${lengthLabel(unit)}]`, color: PALETTE[1] },
        ],
        height: 200,
        zoom: false,
        ariaLabel: "Predicted step response with the designed shaper",
      });
    }
    this.previewChart.setData([t.map((x) => x * 1e3), position.map((v) => v * f), command.map((v) => v * f)]);
    this.previewed = r.stable ? shaper : null;
    this.updateApply();
  }

  private async applyShaper(): Promise<void> {
    const s = this.ctx.status;
    if (!s || !this.shaper || this.previewed !== this.shaper) return;
    const params = this.params(this.shaper);
    await act(this.out, "Apply shaper", () => this.ctx.api.call("patch", "/api/rigs/{rig_id}/controller/params", { path: { rig_id: s.id }, body: { params, force: false } }));
    await this.ctx.refreshStatus();
  }
}

/** A step's overshoot, peak and settling time in words. */
function captureText(m: CaptureMetrics): string {
  const os = m.overshoot_percent === null ? "–" : `${fmt(m.overshoot_percent, 3)} %`;
  return `overshoot ${os}, peak at ${fmtTime(m.peak_time ?? null)}, settles in ${fmtTime(m.settling_time)}`;
}
