// Switching and retuning the controller: the list from the catalog, a form generated from the chosen
// controller's JSON Schema, each field committed on its own and applied at the next sample (a refused value
// snaps back to the rig's, with the reason under the field), undo and redo through the rig's parameter
// history, defaults (confirmed on an armed rig) and named parameter sets; values proposed from an
// identification (the reference model's omega_m and zeta_m) shown in the form as pending, with the loop
// they would make on the measured plant beside the measured one, until the operator applies or discards them.
import { ApiError } from "../api/client";
import type { components } from "../api/schema";
import { act, holdText, type Context } from "../context";
import { confirmed, h, labelled } from "../dom";
import { SchemaForm, type FormResult } from "../form/schema-form";
import type { RigStatus } from "../api/types";
import type { DominantMode } from "../identify/reference-model";
import { Chart, PALETTE } from "../scope/chart";
import { fmt, fmtDb, fmtDeg, fmtSI, humanise } from "../units";
import { ParamSets } from "./paramsets";

type Prediction = components["schemas"]["Prediction"];
type Margins = components["schemas"]["Margins"];

/** Values proposed to the active controller, not applied yet. */
interface Proposal {
  rig: string;
  controller: string;
  params: Record<string, number>;
  identification: number;
}

/** The margins of today's measured loop and of the proposed one, one row each, with their units. */
export function marginRows(current: Margins, candidate: Margins): { key: string; label: string; current: string; candidate: string }[] {
  const rows: { key: keyof Margins; label: string; text: (v: number | null) => string }[] = [
    { key: "gain_margin_db", label: "gain margin", text: fmtDb },
    { key: "phase_margin_deg", label: "phase margin", text: fmtDeg },
    { key: "crossover_hz", label: "crossover frequency", text: (v) => fmtSI(v, "Hz") },
    { key: "modulus_margin", label: "modulus margin min |1 + L|", text: (v) => fmt(v, 4) },
  ];
  return rows.map((r) => ({ key: r.key, label: r.label, current: r.text(current[r.key]), candidate: r.text(candidate[r.key]) }));
}

/** The parameters the rig runs after an accepted command (its answer's ``new`` controller). */
function runs(answer: unknown): Record<string, unknown> | undefined {
  return (answer as { new?: { params?: Record<string, unknown> } } | null)?.new?.params;
}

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
  private redo: HTMLButtonElement;
  private applied: Record<string, unknown> = {};
  private stability: HTMLElement;
  /** A retune refused as unstable at the rig's rate, with its confirmed "apply anyway". */
  private refusal: HTMLElement;
  private checkedFor = "";
  private proposalBox: HTMLElement;
  private proposal: Proposal | null = null;
  private predictionChart: Chart | null = null;

  constructor(private ctx: Context) {
    this.select = h("select", { id: "controller-select" });
    const switchButton = h("button", { type: "button", id: "controller-switch", class: "primary" }, "Switch");
    switchButton.addEventListener("click", () => void this.switchTo(this.select.value));
    this.undo = h("button", { type: "button", id: "params-undo" }, "Undo");
    this.undo.addEventListener("click", () => void this.step("undo"));
    this.redo = h("button", { type: "button", id: "params-redo" }, "Redo");
    this.redo.addEventListener("click", () => void this.step("redo"));
    const defaults = h("button", { type: "button", id: "params-defaults" }, "Defaults");
    defaults.addEventListener("click", () => void this.defaults());
    this.out = h("div", { class: "status-line", role: "status", id: "controller-status" });
    const sets = new ParamSets(ctx, this.out, (name, params) => this.load(name, params));
    this.about = h("p", { class: "muted about" });
    this.stability = h("p", { class: "stability", id: "controller-stability", "aria-live": "polite" });
    this.formBox = h("div", { class: "form-box" });
    this.refusal = h("div", { class: "refusal", id: "retune-refusal", role: "alert", hidden: true });
    this.proposalBox = h("div", { class: "proposal", id: "params-proposal", hidden: true });
    this.fieldset = h(
      "fieldset",
      { class: "operator-only", "aria-describedby": "role-banner" },
      h("legend", {}, "Controller"),
      h("div", { class: "field-row" }, labelled("Controller", this.select), switchButton),
      this.about,
      this.stability,
      h("h3", {}, "Parameters"),
      h("p", { class: "hint" }, "Each field is applied on its own at the next sample when you release its slider, stop pressing its arrow keys, or press Enter."),
      this.formBox,
      this.proposalBox,
      this.refusal,
      h("div", { class: "button-row" }, this.undo, this.redo, defaults),
      sets.element,
    );
    this.element = h("section", { class: "panel", "aria-labelledby": "controller-title" }, h("h2", { id: "controller-title" }, "Controller"), this.fieldset, this.out);
    ctx.on("status", (s) => this.show(s));
    const lock = h("p", { class: "experiment-lock", id: "controller-lock", role: "status" });
    this.fieldset.before(lock);
    const enable = () => (this.fieldset.disabled = !ctx.isOperator || ctx.hold !== null);
    ctx.on("role", enable);
    ctx.on("hold", (hold) => {
      enable();
      lock.textContent = hold ? `${holdText(hold).name} runs on this rig: its controller is locked until it ends.` : "";
    });
    enable();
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
      this.clearProposal();
    }
    const history = s.param_history ?? { undo: s.previous_params ? 1 : 0, redo: 0 };
    this.undo.disabled = history.undo === 0;
    this.redo.disabled = history.redo === 0;
    this.undo.textContent = history.undo ? `Undo (${history.undo})` : "Undo";
    this.redo.textContent = history.redo ? `Redo (${history.redo})` : "Redo";
    void this.checkStability(s);
  }

  /** The sampled-data check: is the active design stable at the rig's sample rate, not only in continuous time?
   * The rig's own check (its status's ``stability``, on the plant its loop runs, which is what an arm is judged
   * by) when it has one; else the linearisation of its design model. */
  private async checkStability(s: RigStatus): Promise<void> {
    const key = JSON.stringify([s.id, s.controller, s.model_params, s.sample_rate, s.stability]);
    if (key === this.checkedFor) return;
    if (s.stability) {
      this.checkedFor = key;
      this.showStability(s.stability.sampled_stable, s.stability.continuous_stable, s.stability.max_pole_magnitude, s.sample_rate);
      return;
    }
    if (!this.ctx.isOperator) return;
    this.checkedFor = key;
    try {
      const r = await this.ctx.api.call("post", "/api/analysis/linearize", {
        body: { plant: { model: s.plant, params: s.model_params }, controller: { name: s.controller.name, params: s.controller.params }, sample_rate: s.sample_rate },
      });
      if (key !== this.checkedFor) return;
      this.showStability(r.discrete_stable, r.stable, r.max_discrete_pole_magnitude, s.sample_rate);
    } catch (e) {
      if (key !== this.checkedFor) return;
      this.stability.dataset.level = "idle";
      this.stability.textContent = e instanceof ApiError ? `No linear check: ${e.message}` : "";
      this.ctx.emit("stability", { stable: null, text: this.stability.textContent });
    }
  }

  private showStability(sampled: boolean, continuous: boolean, magnitude: number, sampleRate: number): void {
    const rate = `${fmt(sampleRate / 1000)} kHz`;
    const z = fmt(magnitude, 6);
    this.stability.dataset.level = sampled ? "ok" : "bad";
    this.stability.textContent = sampled
      ? `Linearised loop stable at ${rate} (largest |z| = ${z}).`
      : continuous
        ? `Warning: stable in continuous time but UNSTABLE at ${rate} (largest |z| = ${z}): do not arm this design.`
        : `Warning: the linearised loop is unstable (largest |z| = ${z} at ${rate}).`;
    this.ctx.emit("stability", { stable: sampled, text: this.stability.textContent });
  }

  private build(s: RigStatus): void {
    this.clearProposal();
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
      onCommit: (r, field) => void this.commit(r, field),
    });
    this.form.setDisabled(false);
    this.formBox.append(this.form.element);
  }

  /**
   * Send ``field`` if it is valid, whatever the other fields hold (each is validated on its own). A refused
   * value snaps back to the rig's, with the refusal under the field in the operator's terms.
   */
  private async commit(r: FormResult, field: string): Promise<void> {
    const id = this.ctx.rigId;
    if (!id || !this.form) return;
    if (field in r.errors) {
      this.out.dataset.kind = "error";
      this.out.textContent = `Not sent: ${field} ${r.errors[field]}`;
      return;
    }
    const value = r.value[field];
    if (JSON.stringify(value) === JSON.stringify(this.applied[field] ?? null)) return;
    await this.send({ [field]: value }, field);
  }

  /**
   * PATCH ``changed`` (``force``: although unstable at the rig's rate); on a refusal put ``field`` (or
   * every changed field) back to the rig's value, and for a retune refused as unstable offer a confirmed
   * "apply anyway".
   */
  private async send(changed: Record<string, unknown>, field?: string, force = false): Promise<boolean> {
    const id = this.ctx.rigId;
    const form = this.form;
    if (!id || !form) return false;
    const names = Object.keys(changed);
    const what = `${force ? "Apply anyway: retune" : "Retune"} ${names.map((k) => `${k} = ${JSON.stringify(changed[k])}`).join(", ")}`;
    this.refusal.hidden = true;
    const result = await act(this.out, what, async () => {
      try {
        return await this.ctx.api.call("patch", "/api/rigs/{rig_id}/controller/params", { path: { rig_id: id }, body: { params: changed, force } });
      } catch (e) {
        if (e instanceof ApiError && e.status === 409 && "controller" in e.fields) this.offerAnyway(changed, field, humanise(e.fields.controller));
        if (e instanceof ApiError) {
          const running = this.ctx.status?.controller.params ?? this.applied;
          for (const k of names) form.setValue(k, running[k]);
          const own = names.map((k) => Object.entries(e.fields).find(([key]) => key === k || key.endsWith(`.${k}`))?.[1]).find(Boolean);
          const why = humanise(own ?? e.message.replace(/^params(\.\w+)?: /, "the design it gives is invalid: "));
          const shown = field ?? names[0];
          form.setFieldError(shown, `${shown} = ${JSON.stringify(changed[shown])} refused (${why}); the rig keeps ${shown} = ${JSON.stringify(running[shown] ?? null)}`);
        }
        throw e;
      }
    });
    if (result) this.applied = runs(result) ?? { ...this.applied, ...changed };
    this.settleProposal(names);
    await this.ctx.refreshStatus();
    return result !== null;
  }

  /**
   * Put ``params`` (from identification ``identification``'s ``mode``) into the form as pending values of
   * the active controller, and predict the loop they make on the plant the identification measured.
   * Nothing is sent until the operator applies them.
   */
  propose(params: Record<string, number>, identification: number, mode: DominantMode): void {
    const s = this.ctx.status;
    if (!s || !this.form || `${s.id}:${s.controller.name}` !== this.formFor) return;
    this.clearProposal();
    this.proposal = { rig: s.id, controller: s.controller.name, params, identification };
    for (const [k, v] of Object.entries(params)) this.form.setValue(k, v);
    this.form.markPending(Object.keys(params));
    const apply = h("button", { type: "button", id: "params-apply-proposed", class: "primary" }, "Apply the proposed values");
    apply.addEventListener("click", () => this.proposal && void this.send({ ...this.proposal.params }));
    const discard = h("button", { type: "button", id: "params-discard-proposed" }, "Discard");
    discard.addEventListener("click", () => this.discardProposal());
    const values = Object.entries(params).map(([k, v]) => `${k} = ${fmt(v, 5)}${k.startsWith("omega") ? " rad/s" : ""}`).join(", ");
    this.proposalBox.replaceChildren(
      h(
        "p",
        { id: "params-proposal-text" },
        `Proposed from identification #${identification} (its plant's dominant mode: ω_n = ${fmt(mode.omega_n, 5)} rad/s = ${fmtSI(mode.omega_n / 2 / Math.PI, "Hz")}, ζ = ${fmt(mode.zeta, 4)}): ${values}. Not applied yet: the marked fields hold them; the rig runs its current values until you apply.`,
      ),
      h("div", { class: "prediction", id: "params-prediction" }, h("p", { class: "muted" }, "Predicting the loop on the measured plant…")),
      h("div", { class: "button-row" }, apply, discard),
    );
    this.proposalBox.hidden = false;
    void this.predict(this.proposal);
  }

  /** The loop the proposal makes on the measured plant beside the one the identification measured. */
  private async predict(p: Proposal): Promise<void> {
    const box = this.proposalBox.querySelector<HTMLElement>("#params-prediction")!;
    let r: Prediction;
    try {
      r = await this.ctx.api.call("post", "/api/identifications/{identification_id}/predict", {
        path: { identification_id: p.identification },
        body: { controller: { name: p.controller, params: { ...this.applied, ...p.params } } },
      });
    } catch (e) {
      if (this.proposal !== p) return;
      box.replaceChildren(h("p", { class: "field-error" }, `No prediction: ${humanise(e instanceof ApiError ? (Object.values(e.fields)[0] ?? e.message) : (e as Error).message)}`));
      return;
    }
    if (this.proposal !== p) return;
    const rows = marginRows(r.current.margins, r.candidate.margins).map((m) =>
      h("tr", { "data-key": m.key }, h("th", { scope: "row" }, m.label), h("td", { "data-col": "current" }, m.current), h("td", { "data-col": "candidate" }, m.candidate)),
    );
    const chartBox = h("div", { class: "prediction-chart" });
    box.replaceChildren(
      h(
        "table",
        { class: "data", id: "params-prediction-margins" },
        h("caption", {}, `Loop on the plant measured by identification #${p.identification}`),
        h("thead", {}, h("tr", {}, h("th", { scope: "col" }, ""), h("th", { scope: "col" }, "measured (as identified)"), h("th", { scope: "col" }, "predicted with the proposed values"))),
        h("tbody", {}, ...rows),
      ),
      chartBox,
    );
    const keep = r.frequencies.map((f, i) => (f !== null && f > 0 ? i : -1)).filter((i) => i >= 0);
    this.predictionChart?.destroy();
    this.predictionChart = new Chart(chartBox, {
      title: "closed loop |T| from the set point",
      xLabel: "frequency [Hz]",
      yLabel: "|T| [dB re 1 m/m]",
      xLog: true,
      zoom: false,
      series: [
        { label: "measured", color: PALETTE[0], width: 2 },
        { label: "predicted", color: PALETTE[1], dash: [8, 4] },
      ],
      height: 200,
      ariaLabel: "Closed-loop magnitude in dB against frequency: measured and predicted with the proposed values",
    });
    const pick = (v: (number | null)[]) => keep.map((i) => v[i] ?? null);
    this.predictionChart.setData([pick(r.frequencies), pick(r.current.closed_loop.magnitude_db), pick(r.candidate.closed_loop.magnitude_db)] as ArrayLike<number>[]);
  }

  /** The predicted closed loop's uPlot (frequency, measured, predicted), for the page's tests. */
  get predictionPlot() {
    return this.predictionChart?.plot ?? null;
  }

  /** Put the proposed fields back to the rig's values. */
  private discardProposal(): void {
    const p = this.proposal;
    if (!p || !this.form) return;
    for (const k of Object.keys(p.params)) this.form.setValue(k, this.applied[k]);
    this.clearProposal();
    this.out.dataset.kind = "info";
    this.out.textContent = "Proposed values discarded.";
  }

  /** ``names`` were sent (applied or refused): they are no longer pending; the proposal ends with the last. */
  private settleProposal(names: string[]): void {
    const p = this.proposal;
    if (!p) return;
    for (const k of names) delete p.params[k];
    if (!Object.keys(p.params).length) this.clearProposal();
    else this.form?.markPending(Object.keys(p.params));
  }

  private clearProposal(): void {
    this.proposal = null;
    this.form?.markPending([]);
    this.predictionChart?.destroy();
    this.predictionChart = null;
    this.proposalBox.replaceChildren();
    this.proposalBox.hidden = true;
  }

  /** A retune refused because the armed loop would be unstable at the rig's rate: say why, and offer to
   * send it with force after a confirmation (the override is recorded in the audit log). */
  private offerAnyway(changed: Record<string, unknown>, field: string | undefined, why: string): void {
    const values = Object.entries(changed).map(([k, v]) => `${k} = ${JSON.stringify(v)}`).join(", ");
    const anyway = h("button", { type: "button", id: "retune-force", class: "warn" }, "Apply anyway…");
    anyway.addEventListener("click", () => {
      const s = this.ctx.status;
      if (confirmed(`Retune ${s?.id ?? "the rig"} to ${values} although the armed loop is then unstable at the rig's sample rate (${why})? The stage may oscillate; the forced retune is recorded in the audit log.`)) void this.send(changed, field, true);
    });
    this.refusal.replaceChildren(h("p", {}, `Retune refused: ${why}`), anyway);
    this.refusal.hidden = false;
  }

  /** Defaults of the active controller, after a confirmation when the rig is armed. */
  private async defaults(): Promise<void> {
    const s = this.ctx.status;
    const info = s && this.ctx.controllerInfo(s.controller.name);
    if (!s || !info || !this.form) return;
    if (s.armed && !confirmed(`Apply the defaults of ${s.controller.name} to the ARMED rig ${s.id}? The stage follows them at the next sample.`)) {
      this.out.dataset.kind = "info";
      this.out.textContent = "Defaults not applied.";
      return;
    }
    const changed = Object.fromEntries(Object.entries(info.defaults).filter(([k, v]) => JSON.stringify(v) !== JSON.stringify(this.applied[k] ?? null)));
    if (!Object.keys(changed).length) {
      this.out.dataset.kind = "info";
      this.out.textContent = "The rig already runs the defaults.";
      return;
    }
    await this.send(changed);
  }

  /** Load a named set: a retune of the active controller, or a switch to the set's controller. */
  private async load(name: string, params: Record<string, unknown>): Promise<void> {
    const s = this.ctx.status;
    if (!s) return;
    if (s.armed && !confirmed(`Load the parameter set into the ARMED rig ${s.id} (${name})? The stage follows it at the next sample.`)) return;
    if (name === s.controller.name) await this.send(params);
    else await this.switchTo(name, params);
  }

  private async switchTo(name: string, params: Record<string, unknown> = {}): Promise<void> {
    const id = this.ctx.rigId;
    if (!id) return;
    await act(this.out, `Switch to ${name}`, () => this.ctx.api.call("put", "/api/rigs/{rig_id}/controller", { path: { rig_id: id }, body: { name, params, force: false } }));
    await this.ctx.refreshStatus();
  }

  /** One step back (undo) or forward (redo) in the rig's parameter history. */
  private async step(which: "undo" | "redo"): Promise<void> {
    const id = this.ctx.rigId;
    if (!id) return;
    const r = await act(this.out, which === "undo" ? "Undo" : "Redo", () =>
      which === "undo"
        ? this.ctx.api.call("post", "/api/rigs/{rig_id}/controller/undo", { path: { rig_id: id } })
        : this.ctx.api.call("post", "/api/rigs/{rig_id}/controller/redo", { path: { rig_id: id } }),
    );
    if (r && this.form) {
      this.applied = runs(r) ?? this.applied;
      this.form.setValues(this.applied);
    }
    await this.ctx.refreshStatus();
  }
}
