// Switching and retuning the controller: the list from the catalog, a form generated from the chosen
// controller's JSON Schema, changes applied at the next sample, undo to the previous parameters.
import { ApiError } from "../api/client";
import { act, type Context } from "../context";
import { h, labelled } from "../dom";
import { SchemaForm, type FormResult } from "../form/schema-form";
import type { Linearized, RigStatus } from "../types";
import { fmt } from "../units";

export class ControllerPanel {
  readonly element: HTMLElement;
  private select: HTMLSelectElement;
  private about: HTMLElement;
  private formBox: HTMLElement;
  private form: SchemaForm | null = null;
  private formFor = "";
  private fieldset: HTMLFieldSetElement;
  private out: HTMLElement;
  private undo: HTMLButtonElement;
  private applied: Record<string, unknown> = {};
  private stability: HTMLElement;
  private checkedFor = "";

  constructor(private ctx: Context) {
    this.select = h("select", { id: "controller-select" });
    const switchButton = h("button", { type: "button", id: "controller-switch", class: "primary" }, "Switch");
    switchButton.addEventListener("click", () => void this.switchTo(this.select.value));
    this.undo = h("button", { type: "button", id: "params-undo" }, "Undo");
    this.undo.addEventListener("click", () => void this.doUndo());
    const defaults = h("button", { type: "button", id: "params-defaults" }, "Defaults");
    defaults.addEventListener("click", () => {
      const info = this.ctx.status && this.ctx.controllerInfo(this.ctx.status.controller.name);
      if (info && this.form) {
        this.form.setValues(info.defaults);
        void this.commit(this.form.result());
      }
    });
    this.about = h("p", { class: "muted about" });
    this.stability = h("p", { class: "stability", id: "controller-stability", "aria-live": "polite" });
    this.formBox = h("div", { class: "form-box" });
    this.out = h("div", { class: "status-line", role: "status", id: "controller-status" });
    this.fieldset = h(
      "fieldset",
      { class: "operator-only", "aria-describedby": "role-banner" },
      h("legend", {}, "Controller"),
      h("div", { class: "field-row" }, labelled("Controller", this.select), switchButton),
      this.about,
      this.stability,
      h("h3", {}, "Parameters"),
      h("p", { class: "hint" }, "Each change is applied at the next sample when you release a slider or press Enter."),
      this.formBox,
      h("div", { class: "button-row" }, this.undo, defaults),
    );
    this.element = h("section", { class: "panel", "aria-labelledby": "controller-title" }, h("h2", { id: "controller-title" }, "Controller"), this.fieldset, this.out);
    ctx.on("status", (s) => this.show(s));
    ctx.on("role", () => (this.fieldset.disabled = !ctx.isOperator));
    this.fieldset.disabled = !ctx.isOperator;
  }

  private show(s: RigStatus): void {
    if (this.select.options.length !== s.controllers.length || this.select.dataset.rig !== s.id) {
      this.select.dataset.rig = s.id;
      this.select.replaceChildren(
        ...s.controllers.map((name) => {
          const info = this.ctx.controllerInfo(name);
          return h("option", { value: name }, info ? `${name} — ${info.title}` : name);
        }),
      );
    }
    const key = `${s.id}:${s.controller.name}`;
    if (key !== this.formFor) {
      this.select.value = s.controller.name;
      this.build(s);
    } else if (this.form && !this.form.element.contains(document.activeElement) && JSON.stringify(s.controller.params) !== JSON.stringify(this.applied)) {
      // someone else retuned it (another operator, an experiment): show the live values
      this.applied = s.controller.params;
      this.form.setValues(s.controller.params);
    }
    this.undo.disabled = !s.previous_params;
    void this.checkStability(s);
  }

  /** The sampled-data check: is the active design stable at the rig's sample rate, not only in continuous time? */
  private async checkStability(s: RigStatus): Promise<void> {
    const key = JSON.stringify([s.id, s.controller, s.plant_params, s.sample_rate]);
    if (key === this.checkedFor || !this.ctx.isOperator) return;
    this.checkedFor = key;
    try {
      const r = (await this.ctx.api.call("post", "/api/analysis/linearize", {
        body: { plant: { model: s.plant, params: s.plant_params }, controller: { name: s.controller.name, params: s.controller.params }, sample_rate: s.sample_rate },
      })) as unknown as Linearized;
      if (key !== this.checkedFor) return;
      const rate = `${fmt(s.sample_rate / 1000)} kHz`;
      const z = fmt(r.max_discrete_pole_magnitude, 6);
      this.stability.dataset.level = r.discrete_stable ? "ok" : "bad";
      this.stability.textContent = r.discrete_stable
        ? `Linearised loop stable at ${rate} (largest |z| = ${z}).`
        : r.stable
          ? `Warning: stable in continuous time but UNSTABLE at ${rate} (largest |z| = ${z}): do not arm this design.`
          : `Warning: the linearised loop is unstable (largest |z| = ${z} at ${rate}).`;
      this.ctx.emit("stability", { stable: r.discrete_stable, text: this.stability.textContent });
    } catch (e) {
      if (key !== this.checkedFor) return;
      this.stability.dataset.level = "idle";
      this.stability.textContent = e instanceof ApiError ? `No linear check: ${e.message}` : "";
      this.ctx.emit("stability", { stable: null, text: this.stability.textContent });
    }
  }

  private build(s: RigStatus): void {
    this.formFor = `${s.id}:${s.controller.name}`;
    const info = this.ctx.controllerInfo(s.controller.name);
    this.formBox.replaceChildren();
    if (!info) {
      this.about.textContent = `${s.controller.name}: not in the catalog`;
      this.form = null;
      return;
    }
    this.about.textContent = `${info.title} — ${info.equations}. ${info.schema.description ?? ""}`;
    this.applied = s.controller.params;
    this.form = new SchemaForm(info.schema, s.controller.params, {
      idPrefix: "param",
      onCommit: (r) => void this.commit(r),
    });
    this.form.setDisabled(false);
    this.formBox.append(this.form.element);
  }

  /** Send the changed fields if the form is valid; otherwise the inline errors stay and nothing goes out. */
  private async commit(r: FormResult): Promise<void> {
    const id = this.ctx.rigId;
    if (!id || !this.form) return;
    if (!r.valid) {
      this.out.dataset.kind = "error";
      this.out.textContent = `Not sent: ${Object.entries(r.errors).map(([k, v]) => `${k} ${v}`).join("; ")}`;
      return;
    }
    const changed: Record<string, unknown> = {};
    for (const [k, v] of Object.entries(r.value)) if (JSON.stringify(v) !== JSON.stringify(this.applied[k] ?? null)) changed[k] = v;
    if (!Object.keys(changed).length) return;
    const form = this.form;
    const result = await act(this.out, `Retune ${Object.keys(changed).join(", ")}`, async () => {
      try {
        return await this.ctx.api.call("patch", "/api/rigs/{rig_id}/controller/params", { path: { rig_id: id }, body: { params: changed, force: false } });
      } catch (e) {
        if (e instanceof ApiError) form.setServerErrors(e.fields);
        throw e;
      }
    });
    if (result) this.applied = (result as { new?: Record<string, unknown> }).new ?? { ...this.applied, ...changed };
    await this.ctx.refreshStatus();
  }

  private async switchTo(name: string): Promise<void> {
    const id = this.ctx.rigId;
    if (!id) return;
    await act(this.out, `Switch to ${name}`, () => this.ctx.api.call("put", "/api/rigs/{rig_id}/controller", { path: { rig_id: id }, body: { name, params: {}, force: false } }));
    await this.ctx.refreshStatus();
  }

  private async doUndo(): Promise<void> {
    const id = this.ctx.rigId;
    if (!id) return;
    const r = await act(this.out, "Undo", () => this.ctx.api.call("post", "/api/rigs/{rig_id}/controller/undo", { path: { rig_id: id } }));
    if (r && this.form) {
      this.applied = (r as { new?: Record<string, unknown> }).new ?? this.applied;
      this.form.setValues(this.applied);
    }
    await this.ctx.refreshStatus();
  }
}
