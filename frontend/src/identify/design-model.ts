// "Use as the rig's model": the plant parameters an identification measured become the rig's design model,
// the plant model its controllers are designed from (PUT /api/rigs/{id}/model). First a preview (POST
// .../model/preview): each parameter today and measured, the active controller redesigned from it, its
// sampled-data check at the rig's rate, and the predicted step of it and of today's controller on the
// measured model. Apply sends it; the service checks it again, audits it, and the Controller panel's Undo
// takes it back.
import { ApiError } from "../api/client";
import type { components } from "../api/schema";
import type { Context } from "../context";
import { h, say } from "../dom";
import { fmt, fmtTime, humanise, inUnit, lengthLabel, unitLabel } from "../units";

type Preview = components["schemas"]["DesignModelPreview"];
type Step = components["schemas"]["PredictedStep"];

const col = (text: string) => h("th", { scope: "col" }, text);

export class DesignModelView {
  readonly element: HTMLElement;
  readonly button: HTMLButtonElement;
  private applyButton: HTMLButtonElement;
  private out: HTMLElement;
  private table: HTMLElement;
  private previewed: { rig: string; identification: number } | null = null;

  constructor(private ctx: Context) {
    this.button = h("button", { type: "button", id: "ident-model", disabled: true, "aria-describedby": "ident-model-status" }, "Use as the rig's model");
    this.applyButton = h("button", { type: "button", id: "ident-model-apply", hidden: true }, "Apply the model");
    this.applyButton.addEventListener("click", () => void this.apply());
    this.out = h("div", { class: "status-line", role: "status", id: "ident-model-status" });
    this.table = h("div", { id: "ident-model-preview" });
    this.element = h("div", {}, h("div", { class: "field-row" }, this.button, this.applyButton), this.out, this.table);
  }

  /** Enable the button for an estimated identification of the chosen rig (operators only). */
  update(identification: { id: number; rig: string; result: unknown } | null): void {
    this.button.disabled = !identification?.result || !this.ctx.isOperator || identification.rig !== this.ctx.rigId;
    if (identification?.id !== this.previewed?.identification) this.clear();
  }

  private clear(): void {
    this.previewed = null;
    this.applyButton.hidden = true;
    this.table.replaceChildren();
  }

  /** Preview the measured model of identification ``id``: nothing is applied. */
  async preview(id: number): Promise<void> {
    const rig = this.ctx.rigId;
    if (!rig) return;
    this.clear();
    say(this.out, `Predicting the loop redesigned from identification #${id}'s model…`, "info");
    let p: Preview;
    try {
      p = await this.ctx.api.call("post", "/api/rigs/{rig_id}/model/preview", { path: { rig_id: rig }, body: { identification: id, force: false } });
    } catch (e) {
      const msg = e instanceof ApiError ? e.fields.identification ?? e.message : (e as Error).message;
      say(this.out, `No model from identification #${id}: ${humanise(msg)}`, "error");
      return;
    }
    this.previewed = { rig, identification: id };
    this.table.replaceChildren(this.changes(p), this.steps(p));
    const check = p.stability;
    const stable = !check || check.sampled_stable;
    const z = check ? `, largest |z| ${fmt(check.max_pole_magnitude, 5)}` : "";
    say(
      this.out,
      `${p.controller.name} redesigned from identification #${id}'s model is ${stable ? "stable" : "UNSTABLE"} at the rig's rate on the measured model${z}. Not applied: Apply sends it; Undo in the Controller panel takes it back.`,
      stable ? "ok" : "error",
    );
    this.applyButton.hidden = false;
  }

  private async apply(): Promise<void> {
    const p = this.previewed;
    if (!p || p.rig !== this.ctx.rigId) return;
    say(this.out, `Designing from identification #${p.identification}'s model…`, "info");
    try {
      const r = await this.ctx.api.call("put", "/api/rigs/{rig_id}/model", { path: { rig_id: p.rig }, body: { identification: p.identification, force: false } });
      say(this.out, `The rig's controllers are designed from identification #${p.identification}'s model (${r.new.name} redesigned at sample ${r.sample.toLocaleString()}); Undo in the Controller panel returns to the old model.`, "ok");
      this.applyButton.hidden = true;
    } catch (e) {
      const msg = e instanceof ApiError ? e.fields.controller ?? e.fields.trip ?? e.message : (e as Error).message;
      say(this.out, `The model was refused: ${humanise(msg)}`, "error");
    }
    await this.ctx.refreshStatus();
  }

  /** Each changed parameter: the design model today and measured, with its unit. */
  private changes(p: Preview): HTMLElement {
    const s = this.ctx.status;
    const schema = s ? (this.ctx.catalog?.plants[s.plant]?.schema as { properties?: Record<string, { unit?: string }> } | undefined) : undefined;
    const rows = Object.entries(p.changes).map(([name, value]) => {
      const today = s?.model_params[name];
      const unit = unitLabel(schema?.properties?.[name]?.unit);
      return h(
        "tr",
        { "data-param": name },
        h("th", { scope: "row" }, name),
        h("td", {}, typeof today === "number" ? fmt(today, 5) : "–"),
        h("td", { "data-col": "measured" }, typeof value === "number" ? fmt(value, 5) : String(value)),
        h("td", {}, unit),
      );
    });
    return h("table", { class: "data", id: "ident-model-changes" }, h("thead", {}, h("tr", {}, col("parameter"), col("model today"), col("measured"), col("unit"))), h("tbody", {}, ...rows));
  }

  /** The predicted step of today's and the redesigned controller on the measured model. */
  private steps(p: Preview): HTMLElement {
    const unit = this.ctx.unit;
    const row = (label: string, key: string, step: Step) =>
      h(
        "tr",
        { "data-step": key },
        h("th", { scope: "row" }, label),
        h("td", {}, step.tripped ? "diverges" : `${fmt(step.metrics.overshoot_percent, 3)} %`),
        h("td", {}, fmtTime(step.metrics.settling_time)),
        h("td", {}, inUnit(step.position[step.position.length - 1], unit)),
      );
    const caption = `Predicted step ${inUnit(p.initial, unit)} → ${inUnit(p.setpoint, unit)} ${lengthLabel(unit)} on the measured model`;
    return h(
      "table",
      { class: "data", id: "ident-model-steps" },
      h("caption", {}, caption),
      h("thead", {}, h("tr", {}, col("controller"), col("overshoot"), col("settling time"), col(`final [${lengthLabel(unit)}]`))),
      h("tbody", {}, row(`${p.controller.name} today`, "today", p.today), row(`${p.controller.name} redesigned`, "redesigned", p.redesigned)),
    );
  }
}
