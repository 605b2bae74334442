// Commanding the rig: arm/disarm (a design unstable at the rig's rate is refused, and armed only after a
// confirmed "arm anyway"), a typed set point, preset buttons, a jog, a manual capture trigger; manual
// motion is locked while a job (an experiment, an identification) holds the rig.
import { ApiError } from "../api/client";
import { act, holdText, type Context, type Hold } from "../context";
import { confirmed, h, labelled } from "../dom";
import { parseNumber } from "../form/schema-form";
import type { CaptureSummary, RigStatus } from "../api/types";
import { fmt, fmtLength, fmtTime, humanise, inUnit, lengthFactor, lengthLabel } from "../units";

/** Round presets inside the travel: 80 %, 40 %, 0, 40 %, 80 % of each side, to 2 significant digits. */
export function presets(travel: [number, number], initial?: number): number[] {
  const [lo, hi] = travel;
  const round = (v: number) => (v === 0 ? 0 : Number(v.toPrecision(2)));
  const out = [lo * 0.8, lo * 0.4, 0, hi * 0.4, hi * 0.8].map(round);
  if (initial !== undefined && !out.includes(initial)) out.push(initial);
  return [...new Set(out)].filter((v) => v >= lo && v <= hi).sort((a, b) => a - b);
}

export class CommandPanel {
  readonly element: HTMLElement;
  private fieldset: HTMLFieldSetElement;
  private setpoint: HTMLInputElement;
  private setpointError: HTMLElement;
  private unitLabels: HTMLElement[] = [];
  private presetBox: HTMLElement;
  private jogStep: HTMLSelectElement;
  private out: HTMLElement;
  private current: HTMLElement;
  private presetsFor = "";
  private armButton: HTMLButtonElement;
  private motion: HTMLFieldSetElement;
  private lock: HTMLElement;
  private refusal: HTMLElement;
  private latest: HTMLElement;
  private trigger: HTMLButtonElement;
  private hold: Hold | null = null;
  private trip: RigStatus["trip"] = null;

  constructor(private ctx: Context) {
    this.out = h("div", { class: "status-line", role: "status", id: "command-status" });
    const arm = h("button", { type: "button", id: "arm", class: "primary" }, "Arm");
    this.armButton = arm;
    const disarm = h("button", { type: "button", id: "disarm" }, "Disarm");
    const trigger = h("button", { type: "button", id: "trigger" }, "Trigger capture");
    this.trigger = trigger;
    arm.addEventListener("click", () => void this.arm(false));
    disarm.addEventListener("click", () => this.simple("Disarm", "/api/rigs/{rig_id}/disarm"));
    trigger.addEventListener("click", () => this.simple("Trigger", "/api/rigs/{rig_id}/trigger"));
    this.setpoint = h("input", { id: "setpoint", type: "text", inputmode: "decimal", class: "num", autocomplete: "off", "aria-describedby": "setpoint-error setpoint-hint" });
    this.setpointError = h("div", { class: "field-error", id: "setpoint-error", role: "alert" });
    const go = h("button", { type: "submit", id: "setpoint-go", class: "primary" }, "Go");
    const form = h(
      "form",
      { class: "setpoint-form", "aria-label": "Set point" },
      h("label", { for: "setpoint" }, "Set point ", this.unitSpan()),
      h("div", { class: "field-row" }, this.setpoint, go),
      h("div", { class: "field-hint", id: "setpoint-hint" }, "within the rig's travel; a step starts a capture"),
      this.setpointError,
    );
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      const v = parseNumber(this.setpoint.value);
      if (v === null) return this.invalid("not a number");
      void this.go(v / lengthFactor(ctx.unit));
    });
    this.setpoint.addEventListener("input", () => this.validate());
    this.presetBox = h("div", { class: "presets", role: "group", "aria-label": "Preset set points" });
    this.jogStep = h("select", { id: "jog-step" });
    const jogMinus = h("button", { type: "button", id: "jog-minus", "aria-label": "Jog down by the jog step" }, "◀ jog −");
    const jogPlus = h("button", { type: "button", id: "jog-plus", "aria-label": "Jog up by the jog step" }, "jog + ▶");
    jogMinus.addEventListener("click", () => this.jog(-1));
    jogPlus.addEventListener("click", () => this.jog(1));
    this.current = h("div", { class: "muted" });
    const warning = h("p", { class: "stability", id: "arm-warning", role: "alert" });
    this.refusal = h("div", { class: "refusal", id: "arm-refusal", role: "alert", hidden: true });
    this.lock = h("p", { class: "experiment-lock", id: "motion-lock", role: "status" });
    this.motion = h("fieldset", { id: "motion", "aria-describedby": "motion-lock" }, h("legend", {}, "Manual motion"));
    ctx.on("stability", (st) => {
      warning.textContent = st.stable === false ? st.text : "";
      warning.dataset.level = st.stable === false ? "bad" : "idle";
    });
    this.fieldset = h(
      "fieldset",
      { class: "operator-only", "aria-describedby": "role-banner" },
      h("legend", {}, "Command"),
      h("div", { class: "button-row" }, arm, disarm, trigger),
      warning,
      this.refusal,
      this.lock,
      this.motion,
    );
    this.motion.append(form, this.current, this.presetBox, h("div", { class: "jog" }, jogMinus, labelled("Jog step", this.jogStep), jogPlus));
    this.latest = h("p", { class: "latest-step", id: "latest-step", "aria-live": "polite" }, "Latest step: none yet");
    this.element = h("section", { class: "panel", "aria-labelledby": "command-title" }, h("h2", { id: "command-title" }, "Set point"), this.fieldset, this.out, this.latest);
    ctx.on("capture", (c) => c.rig === ctx.rigId && this.showLatest(c));
    ctx.on("rig", () => this.latest.replaceChildren("Latest step: none yet"));
    ctx.on("status", (s) => this.show(s));
    ctx.on("role", () => this.showRole());
    ctx.on("hold", (hold) => {
      this.hold = hold;
      this.showLock();
    });
    this.showRole();
  }

  /** Arm; a refusal is shown with its reason, and a design refused as unstable offers a confirmed "arm anyway". */
  private async arm(force: boolean): Promise<void> {
    const id = this.ctx.rigId;
    if (!id) return;
    let refused: ApiError | null = null;
    this.refusal.hidden = true;
    const what = force ? "Arm anyway" : this.ctx.status?.tripped ? "Re-arm" : "Arm";
    const r = await act(this.out, what, async () => {
      try {
        return await this.ctx.api.request("post", `/api/rigs/${encodeURIComponent(id)}/arm`, force ? { force: true } : undefined);
      } catch (e) {
        if (e instanceof ApiError) refused = e;
        throw e;
      }
    });
    if (!r && refused) this.showRefusal(refused);
    await this.ctx.refreshStatus();
  }

  private showRefusal(e: ApiError): void {
    const unstable = e.status === 409 && "controller" in e.fields;
    const text = humanise(unstable ? e.fields.controller : e.message);
    this.refusal.replaceChildren(h("p", {}, `Arm refused: ${text}`));
    if (unstable) {
      const anyway = h("button", { type: "button", id: "arm-force", class: "warn" }, "Arm anyway…");
      anyway.addEventListener("click", () => {
        const s = this.ctx.status;
        if (confirmed(`Arm ${s?.id ?? "the rig"} with ${s?.controller.name ?? "this design"} although it is unstable at the rig's sample rate (${text})? The stage may oscillate; the forced arm is recorded in the audit log.`)) void this.arm(true);
      });
      this.refusal.append(anyway);
    }
    this.refusal.hidden = false;
  }

  /** The latest step's metrics, beside the set point that made it. */
  private showLatest(c: CaptureSummary): void {
    const m = c.metrics;
    const os = m.overshoot_percent === null ? "–" : `${fmt(m.overshoot_percent, 3)} %`;
    this.latest.replaceChildren(
      h("strong", {}, `Latest step #${c.id}`),
      ` (${c.controller.name}, ${fmtLength(c.initial)} → ${fmtLength(c.setpoint)}): `,
      h("span", { "data-metric": "overshoot" }, `overshoot ${os}`),
      ", ",
      h("span", { "data-metric": "settling" }, `settling ${fmtTime(m.settling_time)}`),
      ", ",
      h("span", { "data-metric": "sse" }, `steady-state error ${fmtLength(m.steady_state_error)}`),
    );
  }

  private unitSpan(): HTMLElement {
    const e = h("span", { class: "field-unit" }, "");
    this.unitLabels.push(e);
    return e;
  }

  private showRole(): void {
    this.fieldset.disabled = !this.ctx.isOperator;
  }

  /** Motion (set point, jog, presets, trigger) is locked while a job holds the rig or while it is tripped, as the service refuses it then. */
  private showLock(): void {
    this.motion.disabled = this.hold !== null || this.trip !== null;
    this.trigger.disabled = this.motion.disabled;
    const job = this.hold && holdText(this.hold);
    if (job) this.lock.textContent = `${job.name} runs on this rig: manual motion is locked until it ends (cancel it under ${job.tab}, or E-STOP).`;
    else if (this.trip) this.lock.textContent = `Tripped (${this.trip.cause}: ${humanise(this.trip.reason)}): motion is locked until Re-arm, which never moves the stage.`;
    else this.lock.textContent = "";
  }

  private show(s: RigStatus): void {
    if (s.trip?.cause !== this.trip?.cause || s.trip?.reason !== this.trip?.reason) {
      this.trip = s.trip;
      this.showLock();
    }
    const unit = this.ctx.unit;
    const f = lengthFactor(unit);
    for (const e of this.unitLabels) e.textContent = `[${lengthLabel(unit)}]`;
    this.armButton.textContent = s.tripped ? "Re-arm (clears the trip)" : "Arm";
    if (s.armed) this.refusal.hidden = true;
    this.current.textContent = `now: set point ${inUnit(s.setpoint, unit)} ${lengthLabel(unit)}, travel ${inUnit(s.travel[0], unit)} … ${inUnit(s.travel[1], unit)} ${lengthLabel(unit)}`;
    const key = `${s.id}:${unit}`;
    if (key === this.presetsFor) return;
    this.presetsFor = key;
    if (document.activeElement !== this.setpoint) this.setpoint.value = inUnit(s.setpoint, unit, 6);
    this.presetBox.replaceChildren(
      ...presets(s.travel).map((v) => {
        const b = h("button", { type: "button", class: "preset", "data-value": String(v) }, `${fmt(v * f)} ${lengthLabel(unit)}`);
        b.addEventListener("click", () => void this.go(v));
        return b;
      }),
    );
    const span = s.travel[1] - s.travel[0];
    const steps = [1e-3, 1e-2, 5e-2, 1e-1].map((k) => Number((span * k).toPrecision(1)));
    this.jogStep.replaceChildren(...steps.map((v) => h("option", { value: String(v) }, `${fmt(v * f)} ${lengthLabel(unit)}`)));
    this.jogStep.value = String(steps[1]);
  }

  private invalid(message: string | null): boolean {
    this.setpointError.textContent = message ?? "";
    this.setpoint.setAttribute("aria-invalid", message ? "true" : "false");
    return !message;
  }

  private validate(): boolean {
    const s = this.ctx.status;
    const v = parseNumber(this.setpoint.value);
    if (v === null) return this.invalid(this.setpoint.value.trim() ? "not a number" : "a value is required");
    if (s) {
      const f = lengthFactor(this.ctx.unit);
      const m = v / f;
      if (m < s.travel[0] || m > s.travel[1]) return this.invalid(`must lie within the travel ${fmt(s.travel[0] * f)} … ${fmt(s.travel[1] * f)} ${lengthLabel(this.ctx.unit)}`);
    }
    return this.invalid(null);
  }

  private async go(metres: number): Promise<void> {
    const id = this.ctx.rigId;
    if (!id) return;
    this.setpoint.value = fmt(metres * lengthFactor(this.ctx.unit), 6);
    if (!this.validate()) return;
    await act(this.out, `Set point ${fmt(metres * lengthFactor(this.ctx.unit))} ${lengthLabel(this.ctx.unit)}`, () =>
      this.ctx.api.call("post", "/api/rigs/{rig_id}/setpoint", { path: { rig_id: id }, body: { position: metres } }),
    );
    await this.ctx.refreshStatus();
  }

  private jog(direction: number): void {
    const s = this.ctx.status;
    if (!s) return;
    const step = Number(this.jogStep.value);
    const target = Math.min(s.travel[1], Math.max(s.travel[0], s.setpoint + direction * step));
    void this.go(Number(target.toPrecision(12)));
  }

  private async simple(what: string, path: "/api/rigs/{rig_id}/arm" | "/api/rigs/{rig_id}/disarm" | "/api/rigs/{rig_id}/trigger"): Promise<void> {
    const id = this.ctx.rigId;
    if (!id) return;
    await act(this.out, what, () => this.ctx.api.call("post", path, { path: { rig_id: id } }));
    await this.ctx.refreshStatus();
  }
}
