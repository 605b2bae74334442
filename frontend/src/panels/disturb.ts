// Simulated rigs only: disturbances (friction, hysteresis, creep: plant parameters from the catalog's
// schema; sensor noise) changed live, and faults injected for a while.
import { ApiError } from "../api/client";
import { act, type Context } from "../context";
import { h, labelled } from "../dom";
import { parseNumber, SchemaForm } from "../form/schema-form";
import type { JsonSchema, RigStatus } from "../api/types";
import { finerUnit, fmt, lengthFactor, lengthLabel } from "../units";

const DISTURBANCE = /coulomb|viscous|friction|drift|hysteresis|creep|bw_/;
const FAULTS: [string, string][] = [
  ["sensor_nan", "sensor reads NaN (trips the rig)"],
  ["sensor_stuck", "sensor stuck at its last value"],
  ["converter_timeout", "converter timeout (trips the rig)"],
];

/** The plant schema restricted to the parameters that act as disturbances. */
export function disturbanceSchema(plant: JsonSchema): JsonSchema {
  const props = Object.entries(plant.properties ?? {}).filter(([k]) => DISTURBANCE.test(k));
  return { ...plant, properties: Object.fromEntries(props.length ? props : Object.entries(plant.properties ?? {})) };
}

export class DisturbancePanel {
  readonly element: HTMLElement;
  private fieldset: HTMLFieldSetElement;
  private formBox: HTMLElement;
  private form: SchemaForm | null = null;
  private formFor = "";
  private noise: HTMLInputElement;
  private noiseUnit: HTMLElement;
  private noiseError: HTMLElement;
  private out: HTMLElement;
  private faultKind: HTMLSelectElement;
  private faultDuration: HTMLInputElement;
  private active: HTMLElement;

  constructor(private ctx: Context) {
    this.out = h("div", { class: "status-line", role: "status", id: "disturb-status" });
    this.formBox = h("div", { class: "form-box" });
    this.noise = h("input", { id: "noise-std", type: "text", inputmode: "decimal", class: "num", "aria-describedby": "noise-error" });
    this.noiseUnit = h("span", { class: "field-unit" });
    this.noiseError = h("div", { class: "field-error", id: "noise-error", role: "alert" });
    const apply = h("button", { type: "button", id: "disturb-apply", class: "primary" }, "Apply disturbances");
    apply.addEventListener("click", () => void this.apply());
    this.faultKind = h("select", { id: "fault-kind" }, ...FAULTS.map(([k, text]) => h("option", { value: k }, `${k} — ${text}`)));
    this.faultDuration = h("input", { id: "fault-duration", type: "text", inputmode: "decimal", class: "num short", value: "0.2" });
    const inject = h("button", { type: "button", id: "fault-inject", class: "warn" }, "Inject fault");
    inject.addEventListener("click", () => void this.inject());
    this.active = h("p", { class: "muted", "aria-live": "polite" });
    this.fieldset = h(
      "fieldset",
      { class: "operator-only", "aria-describedby": "role-banner" },
      h("legend", {}, "Disturbances and faults"),
      this.formBox,
      h("div", { class: "field" }, h("label", { for: "noise-std" }, "sensor noise rms ", this.noiseUnit), this.noise, this.noiseError),
      apply,
      h("h3", {}, "Inject a fault"),
      h("div", { class: "field-row" }, labelled("Fault", this.faultKind), labelled("Duration [s]", this.faultDuration), inject),
      this.active,
    );
    this.element = h("section", { class: "panel", "aria-labelledby": "disturb-title" }, h("h2", { id: "disturb-title" }, "Simulation: disturbances and faults"), this.fieldset, this.out);
    ctx.on("status", (s) => this.show(s));
    ctx.on("role", () => (this.fieldset.disabled = !ctx.isOperator || !ctx.status?.simulated));
  }

  private show(s: RigStatus): void {
    this.fieldset.disabled = !this.ctx.isOperator || !s.simulated;
    this.active.textContent = s.faults.length ? `Active faults: ${s.faults.join(", ")}` : "No fault active.";
    const fine = finerUnit(this.ctx.unit);
    this.noiseUnit.textContent = `[${lengthLabel(fine)}]`;
    if (this.formFor === s.id) return;
    this.formFor = s.id;
    const plant = this.ctx.catalog?.plants[s.plant];
    this.formBox.replaceChildren();
    if (plant) {
      this.form = new SchemaForm(disturbanceSchema(plant.schema), s.plant_params, { idPrefix: "plant" });
      this.formBox.append(this.form.element);
    }
    // null: the rig has no simulated sensor noise to set (a hardware rig)
    this.noise.value = s.noise_std === null ? "" : fmt(s.noise_std * lengthFactor(fine));
  }

  private async apply(): Promise<void> {
    const s = this.ctx.status;
    if (!s || !this.form) return;
    const r = this.form.result();
    const noise = parseNumber(this.noise.value);
    this.noiseError.textContent = noise === null || noise < 0 ? "must be a number ≥ 0" : "";
    if (!r.valid || noise === null || noise < 0) {
      this.out.dataset.kind = "error";
      this.out.textContent = "Not sent: fix the fields marked in red.";
      return;
    }
    const plant: Record<string, unknown> = {};
    for (const [k, v] of Object.entries(r.value)) if (JSON.stringify(v) !== JSON.stringify(s.plant_params[k])) plant[k] = v;
    const form = this.form;
    await act(this.out, "Disturbances", async () => {
      try {
        return await this.ctx.api.call("post", "/api/rigs/{rig_id}/disturbances", {
          path: { rig_id: s.id },
          body: { plant, noise_std: noise / lengthFactor(finerUnit(this.ctx.unit)) },
        });
      } catch (e) {
        if (e instanceof ApiError) form.setServerErrors(Object.fromEntries(Object.entries(e.fields).map(([k, v]) => [k.replace(/^plant\./, ""), v])));
        throw e;
      }
    });
    this.formFor = "";
    await this.ctx.refreshStatus();
  }

  private async inject(): Promise<void> {
    const s = this.ctx.status;
    if (!s) return;
    const d = parseNumber(this.faultDuration.value);
    if (d === null || d <= 0 || d > 3600) {
      this.out.dataset.kind = "error";
      this.out.textContent = "Duration must be between 0 and 3600 s.";
      return;
    }
    await act(this.out, `Fault ${this.faultKind.value}`, () =>
      this.ctx.api.call("post", "/api/rigs/{rig_id}/faults", { path: { rig_id: s.id }, body: { kind: this.faultKind.value, duration: d } }),
    );
    await this.ctx.refreshStatus();
  }
}
