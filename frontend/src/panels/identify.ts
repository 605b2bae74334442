// Identification (the Identify tab): excite the armed rig about its set point (POST
// /api/rigs/{id}/identifications), follow the job on the rig's stream (identification_progress and
// identification_finished; GET when the stream is quiet), and show its answer: the Bode view of the chosen
// response, the fitted model and the margins, the recording's downloads, the rig's past identifications,
// "Use for the shaper" (the service designs a shaper from the fitted closed-loop modes; the design is
// handed to the Shaper tab), "Use for the reference model" (the fitted plant's dominant mode proposed as
// the controller's omega_m and zeta_m, in the controller's form, not applied), "Use as the rig's model"
// (the measured plant parameters as the rig's design model, previewed, then applied), and the power spectral
// density of the recording. The Bode charts exist only while the tab is shown.
import { ApiError } from "../api/client";
import type { components } from "../api/schema";
import { act, setHold, type Context } from "../context";
import { h, labelled, say } from "../dom";
import { marginsTable, modelTable, parametersTable } from "../identify/answer-tables";
import { bodeView, RESPONSES, type ResponseKey } from "../identify/bode-data";
import { DesignModelView } from "../identify/design-model";
import { historyLabel, kindText, outcomeText, progressText, rigIdentifications, startBlocked } from "../identify/job";
import { referenceProposal, type DominantMode } from "../identify/reference-model";
import { amplitudeUnit, buildRequest, defaultAmplitude, defaultForm, fieldsFor, KINDS, type FieldKey, type IdentifyForm } from "../identify/request";
import { BodeChart } from "../scope/bode";
import type { EventMessage } from "../stream/decoder";
import { fmt, fmtSI, humanise, inUnit, lengthLabel } from "../units";
import { SHAPER_KINDS } from "./shaper";
import { SpectrumView } from "./spectrum";

type Identification = components["schemas"]["IdentificationOut"];
type Created = components["schemas"]["JobCreated"];
type ShaperDesign = components["schemas"]["ShaperDesign"];

/** ms without a stream event before the job is polled (the events come about twice a second). */
const QUIET = 1500;
const POLL = 1000;

export class IdentifyPanel {
  readonly element: HTMLElement;
  readonly bode = new BodeChart();
  private fieldset: HTMLFieldSetElement;
  private inputs = {} as Record<keyof IdentifyForm, HTMLInputElement | HTMLSelectElement>;
  private fieldErrors = new Map<FieldKey, { input: HTMLElement; error: HTMLElement }>();
  private amplitudeUnitLabel: HTMLElement;
  private amplitudeHint: HTMLElement;
  private fMaxHint: HTMLElement;
  private optional: Record<"periods" | "points" | "reported", HTMLElement>;
  private startButton: HTMLButtonElement;
  private cancelButton: HTMLButtonElement;
  private startWhy: HTMLElement;
  private progress: HTMLProgressElement;
  private progressLine: HTMLElement;
  private out: HTMLElement;
  private history: HTMLSelectElement;
  private downloads: HTMLElement;
  private caption: HTMLElement;
  private responsePick: HTMLSelectElement;
  private bodeNote: HTMLElement;
  private tables: HTMLElement;
  private shaperKind: HTMLSelectElement;
  private shaperButton: HTMLButtonElement;
  private shaperOut: HTMLElement;
  private referenceButton: HTMLButtonElement;
  private referenceOut: HTMLElement;
  private model: DesignModelView;
  readonly spectrum: SpectrumView;
  /** The running job followed here, or null. */
  private current: number | null = null;
  /** The identification shown. */
  private shown: Identification | null = null;
  /** The identification whose answer was last drawn: a new answer opens on the response its fit is of. */
  private answered: number | null = null;
  private tabShown = false;
  private lastHeard = 0;
  private polling = 0;
  private builtFor = "";

  constructor(
    private ctx: Context,
    /** Hand a shaper designed from identification ``id`` to the Shaper tab. */
    private toShaper: (design: ShaperDesign, id: number) => void,
    /** Propose reference-model parameters from identification ``id``'s ``mode`` to the controller's form. */
    private toReference: (params: Record<string, number>, id: number, mode: DominantMode) => void = () => {},
  ) {
    const select = (key: keyof IdentifyForm, id: string, options: { value: string; label: string }[]) => {
      const e = h("select", { id }, ...options.map((o) => h("option", { value: o.value }, o.label)));
      this.inputs[key] = e;
      return e;
    };
    const text = (key: keyof IdentifyForm, id: string, mode = "decimal", cls = "num short") => {
      const e = h("input", { id, type: "text", inputmode: mode, class: cls, autocomplete: "off" });
      this.inputs[key] = e;
      return e;
    };
    /** A labelled control with its hint and the error the checks or the service's 422 put there. */
    const field = (key: FieldKey, label: string, control: HTMLElement, hint?: string | HTMLElement) => {
      const error = h("div", { class: "field-error", id: `${control.id}-error`, role: "alert" });
      const wrap = labelled(label, control);
      const ids = [`${control.id}-error`];
      if (hint) {
        const e = typeof hint === "string" ? h("div", { class: "field-hint" }, hint) : hint;
        e.id = `${control.id}-hint`;
        wrap.append(e);
        ids.unshift(e.id);
      }
      control.setAttribute("aria-describedby", ids.join(" "));
      wrap.append(error);
      this.fieldErrors.set(key, { input: control, error });
      return wrap;
    };
    const kind = select("kind", "ident-kind", KINDS);
    const injection = select("injection", "ident-injection", [
      { value: "setpoint", label: "set point (closed-loop response)" },
      { value: "plant_input", label: "plant input (added to the controller's output)" },
    ]);
    const modes = select("modes", "ident-modes-count", [{ value: "auto", label: "auto" }, ...[1, 2, 3, 4, 5, 6, 7, 8].map((n) => ({ value: String(n), label: String(n) }))]);
    const of = select("of", "ident-of", [
      { value: "", label: "as injected (T at the set point, P at the plant input)" },
      { value: "closed_loop", label: "closed loop T" },
      { value: "plant", label: "plant P" },
    ]);
    this.amplitudeUnitLabel = h("span", { class: "field-unit" });
    this.amplitudeHint = h("div", { class: "field-hint" });
    this.fMaxHint = h("div", { class: "field-hint" });
    const amplitude = field("excitation.amplitude", "Amplitude (peak)", text("amplitude", "ident-amplitude"), this.amplitudeHint);
    amplitude.querySelector("label")!.append(" ", this.amplitudeUnitLabel);
    this.optional = {
      periods: field("excitation.periods", "Periods", text("periods", "ident-periods", "numeric"), "sweeps or periods; a multisine's first is its transient (≥ 2)"),
      points: field("excitation.points", "Points", text("points", "ident-points", "numeric"), "frequencies of the stepped sine"),
      reported: field("points", "Frequencies reported", text("reported", "ident-reported", "numeric"), "log-spaced, in the answer"),
    };
    kind.addEventListener("change", () => this.showOptional());
    injection.addEventListener("change", () => this.showAmplitudeUnit(true));
    this.startButton = h("button", { type: "submit", id: "ident-start", class: "primary", "aria-describedby": "ident-start-why" }, "Start");
    this.cancelButton = h("button", { type: "button", id: "ident-cancel", disabled: true }, "Cancel");
    this.cancelButton.addEventListener("click", () => void this.cancel());
    this.startWhy = h("div", { class: "field-hint", id: "ident-start-why", role: "status" });
    const form = h(
      "form",
      { class: "ident-form", "aria-label": "New identification", novalidate: true },
      h("div", { class: "field-row" }, field("excitation.kind", "Excitation", kind), field("excitation.injection", "Injected at", injection)),
      h(
        "div",
        { class: "field-row" },
        amplitude,
        field("excitation.f_min", "Lowest frequency [Hz]", text("fMin", "ident-fmin")),
        field("excitation.f_max", "Highest frequency [Hz]", text("fMax", "ident-fmax"), this.fMaxHint),
        field("excitation.duration", "Duration [s]", text("duration", "ident-duration")),
        this.optional.periods,
        this.optional.points,
      ),
      h("div", { class: "field-row" }, field("fit.modes", "Modes to fit", modes), field("fit.of", "Fit the", of), this.optional.reported),
      field(
        "fit.parameters",
        "Plant parameters to fit",
        text("parameters", "ident-parameters", "text", "names"),
        "names separated by commas, e.g. coulomb, omega_n: fitted to the recorded traces, from the rig's model",
      ),
      h("div", { class: "button-row" }, this.startButton, this.cancelButton),
      this.startWhy,
    );
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      void this.start();
    });
    this.fieldset = h("fieldset", { class: "operator-only", "aria-describedby": "role-banner" }, h("legend", {}, "New identification"), form);
    this.progress = h("progress", { id: "ident-progress", max: "1", value: "0", "aria-label": "Identification progress" });
    this.progressLine = h("div", { class: "muted", id: "ident-progress-text", "aria-live": "polite" });
    this.out = h("div", { class: "status-line", role: "status", id: "ident-status" });
    this.history = h("select", { id: "ident-history" });
    this.history.addEventListener("change", () => this.history.value && void this.open(Number(this.history.value)));
    this.downloads = h("p", { class: "exports", id: "ident-downloads" });
    this.caption = h("p", { class: "ident-caption", id: "ident-caption" });
    this.responsePick = h("select", { id: "ident-response" }, ...RESPONSES.map((r) => h("option", { value: r.key }, r.label)));
    this.responsePick.addEventListener("change", () => this.drawBode());
    this.bodeNote = h("p", { class: "muted", id: "ident-bode-note" }, "No identification yet: start one above, or reopen one from the list.");
    this.tables = h("div", { class: "ident-tables" });
    this.shaperKind = h("select", { id: "ident-shaper-kind" }, ...SHAPER_KINDS.map((k) => h("option", { value: k.value }, k.label)));
    this.shaperButton = h("button", { type: "button", id: "ident-shaper", disabled: true, "aria-describedby": "ident-shaper-status" }, "Use for the shaper");
    this.shaperButton.addEventListener("click", () => void this.useForShaper());
    this.shaperOut = h("div", { class: "status-line", role: "status", id: "ident-shaper-status" });
    this.referenceButton = h("button", { type: "button", id: "ident-reference", disabled: true, "aria-describedby": "ident-reference-status" }, "Use for the reference model");
    this.referenceButton.addEventListener("click", () => this.useForReference());
    this.referenceOut = h("div", { class: "status-line", role: "status", id: "ident-reference-status" });
    this.model = new DesignModelView(ctx);
    this.model.button.addEventListener("click", () => this.shown && void this.model.preview(this.shown.id));
    this.spectrum = new SpectrumView(ctx, "ident", { channel: "position", part: "all" });
    this.element = h(
      "section",
      { class: "panel", "aria-labelledby": "ident-title" },
      h("h2", { id: "ident-title" }, "Identification (frequency response)"),
      this.fieldset,
      h("div", { class: "progress-row" }, this.progress, this.progressLine),
      this.out,
      h("div", { class: "field-row" }, labelled("Identification", this.history)),
      this.caption,
      this.downloads,
      h("div", { class: "field-row" }, labelled("Response", this.responsePick)),
      this.bodeNote,
      this.bode.element,
      this.tables,
      h("div", { class: "field-row" }, labelled("Shaper", this.shaperKind), this.shaperButton),
      this.shaperOut,
      h("div", { class: "field-row" }, this.referenceButton),
      this.referenceOut,
      this.model.element,
      h("h3", {}, "Spectrum of the recording"),
      this.spectrum.element,
    );
    const enable = () => {
      this.fieldset.disabled = !ctx.isOperator;
      this.updateStart();
      this.updateReference();
    };
    ctx.on("role", enable);
    ctx.on("status", () => {
      this.updateStart();
      this.updateReference();
    });
    ctx.on("hold", () => this.updateStart());
    ctx.on("rig", (s) => {
      if (this.builtFor === s.id) return;
      this.builtFor = s.id;
      this.reset();
      this.fill(defaultForm(s));
      void this.loadHistory();
    });
    ctx.on("event", (e) => this.onEvent(e));
    this.element.addEventListener("tab-shown", () => {
      this.tabShown = true;
      this.drawBode();
    });
    this.element.addEventListener("tab-hidden", () => {
      this.tabShown = false;
      this.bode.clear();
    });
    enable();
  }

  // ---- the form ------------------------------------------------------------------------------------

  private fill(form: IdentifyForm): void {
    for (const [k, v] of Object.entries(form)) this.inputs[k as keyof IdentifyForm].value = v;
    this.showOptional();
    this.showAmplitudeUnit(false);
    this.showErrors({});
  }

  private read(): IdentifyForm {
    const v = (k: keyof IdentifyForm) => this.inputs[k].value;
    return {
      kind: v("kind") as IdentifyForm["kind"],
      injection: v("injection") as IdentifyForm["injection"],
      amplitude: v("amplitude"),
      fMin: v("fMin"),
      fMax: v("fMax"),
      duration: v("duration"),
      periods: v("periods"),
      points: v("points"),
      modes: v("modes"),
      of: v("of") as IdentifyForm["of"],
      reported: v("reported"),
      parameters: v("parameters"),
    };
  }

  /** Show the fields the chosen kind uses. */
  private showOptional(): void {
    const uses = fieldsFor(this.inputs.kind.value as IdentifyForm["kind"]);
    for (const [k, e] of Object.entries(this.optional)) e.hidden = !uses[k as keyof typeof uses];
  }

  /** The amplitude's unit for the chosen injection; ``reset`` also puts that injection's default in. */
  private showAmplitudeUnit(reset: boolean): void {
    const s = this.ctx.status;
    if (!s) return;
    const injection = this.inputs.injection.value as IdentifyForm["injection"];
    const unit = amplitudeUnit(s, injection);
    this.amplitudeUnitLabel.textContent = `[${unit.label}]`;
    this.amplitudeHint.textContent =
      injection === "setpoint"
        ? "about the set point; the service checks it against the travel, clamps and slew limits"
        : `added to the controller's output (${s.inputs.join(", ")}, in ${unit.label})`;
    this.fMaxHint.textContent = `at most the Nyquist frequency, ${fmtSI(s.sample_rate / 2, "Hz")}`;
    if (reset) this.inputs.amplitude.value = String(Number((defaultAmplitude(s, injection) * unit.factor).toPrecision(6)));
  }

  /** Put each error at its field (aria-invalid); clears the others. Returns the errors no field took. */
  private showErrors(given: Record<string, string>): string[] {
    // the service names a parameter by its place in the list (fit.parameters.1): the list's field takes it
    const errors = Object.fromEntries(Object.entries(given).map(([k, m]) => [k.replace(/^fit\.parameters\.\d+$/, "fit.parameters"), m]));
    const rest = { ...errors };
    for (const [key, { input, error }] of this.fieldErrors) {
      const msg = errors[key];
      error.textContent = msg ? humanise(msg) : "";
      input.setAttribute("aria-invalid", msg ? "true" : "false");
      delete rest[key];
    }
    return Object.entries(rest).map(([k, m]) => (k ? `${k}: ${humanise(m)}` : humanise(m)));
  }

  private updateStart(): void {
    const why = startBlocked(this.ctx.status, this.ctx.isOperator, this.ctx.hold);
    this.startButton.disabled = why !== null;
    this.cancelButton.disabled = this.current === null || !this.ctx.isOperator;
    const s = this.ctx.status;
    const unit = this.ctx.unit;
    this.startWhy.textContent = why ?? (s ? `Plays the excitation on the armed loop about the set point, ${inUnit(s.setpoint, unit)} ${lengthLabel(unit)}, then estimates and fits.` : "");
    this.startWhy.dataset.level = why ? "warn" : "";
  }

  // ---- the job -------------------------------------------------------------------------------------

  private async start(): Promise<void> {
    const s = this.ctx.status;
    if (!s || this.startButton.disabled) return;
    const form = this.read();
    const request = buildRequest(form, { sampleRate: s.sample_rate, amplitude: amplitudeUnit(s, form.injection) });
    if (request.errors) {
      this.showErrors(request.errors);
      say(this.out, "Not started: correct the marked fields.", "error");
      return;
    }
    this.showErrors({});
    const rig = s.id;
    const created = (await act(this.out, "Start identification", async () => {
      try {
        return await this.ctx.api.call("post", "/api/rigs/{rig_id}/identifications", { path: { rig_id: rig }, body: request.body });
      } catch (e) {
        if (e instanceof ApiError && Object.keys(e.fields).length) {
          const rest = this.showErrors(e.fields);
          throw new ApiError(e.status, rest.length ? rest.join("; ") : "see the marked field", e.fields);
        }
        throw e;
      }
    })) as Created | null;
    if (!created || rig !== this.ctx.rigId) return;
    say(this.out, `Identification #${created.id} started: it runs until its outcome shows here.`, "info");
    this.follow(created.id);
    await this.loadHistory(created.id);
  }

  /** Follow job ``id``: its events move the progress bar; when they pause, GET it. */
  private follow(id: number): void {
    this.current = id;
    this.lastHeard = Date.now();
    this.progress.value = 0;
    setHold(this.ctx, { job: "identification", id });
    this.updateStart();
    clearTimeout(this.polling);
    const poll = async () => {
      if (this.current !== id) return;
      if (Date.now() - this.lastHeard > QUIET) {
        try {
          const d = await this.get(id);
          if (this.current !== id) return;
          if (d.status !== "running") return this.finished(d);
          this.showProgress(d.id, d.status, d.progress);
        } catch {
          /* asked again below */
        }
      }
      this.polling = window.setTimeout(poll, POLL);
    };
    this.polling = window.setTimeout(poll, POLL);
  }

  private onEvent(e: EventMessage): void {
    if (e.rig !== this.ctx.rigId) return;
    if (e.event === "identification_progress") {
      const id = e.identification;
      if (this.current === null) {
        this.follow(id); // started elsewhere (another operator, a script): shown here too
        void this.loadHistory(id);
      }
      if (id !== this.current) return;
      this.lastHeard = Date.now();
      this.showProgress(id, "running", e);
    } else if (e.event === "identification_finished") {
      const id = e.identification ?? null; // null: an experiment's end
      if (id === null || id !== this.current) return void this.loadHistory(); // one that ran elsewhere: listed
      this.lastHeard = Date.now();
      void this.get(id).then((d) => this.current === id && this.finished(d));
    }
  }

  private get(id: number): Promise<Identification> {
    return this.ctx.api.call("get", "/api/identifications/{identification_id}", { path: { identification_id: id } });
  }

  private finished(d: Identification): void {
    clearTimeout(this.polling);
    this.current = null;
    setHold(this.ctx, null);
    this.updateStart();
    this.showProgress(d.id, d.status, d.progress);
    const outcome = outcomeText(d);
    say(this.out, outcome.text, outcome.kind);
    this.out.dataset.identification = String(d.id);
    this.show(d);
    void this.loadHistory(d.id);
    void this.ctx.refreshStatus();
  }

  private showProgress(id: number, status: string, p: Parameters<typeof progressText>[2]): void {
    this.progress.value = p.fraction;
    this.progress.dataset.status = status;
    this.progressLine.textContent = progressText(id, status, p);
  }

  private async cancel(): Promise<void> {
    const id = this.current;
    if (id === null) return;
    await act(this.out, `Cancel identification #${id}`, () => this.ctx.api.call("post", "/api/identifications/{identification_id}/cancel", { path: { identification_id: id } }));
  }

  /** Stop following and forget what was shown (another rig). */
  private reset(): void {
    clearTimeout(this.polling);
    this.current = null;
    setHold(this.ctx, null);
    this.shown = null;
    this.answered = null;
    this.bode.clear();
    this.bode.element.hidden = true;
    this.tables.replaceChildren();
    this.downloads.replaceChildren();
    this.caption.textContent = "";
    this.progress.value = 0;
    this.progressLine.textContent = "";
    this.shaperButton.disabled = true;
    this.spectrum.setRecord(null);
    for (const e of [this.out, this.shaperOut, this.referenceOut]) say(e, "", "info");
    this.updateReference();
    this.bodeNote.textContent = "No identification yet: start one above, or reopen one from the list.";
    this.updateStart();
  }

  // ---- past identifications and the answer ----------------------------------------------------------

  private async loadHistory(select?: number): Promise<void> {
    const list = await rigIdentifications(this.ctx);
    if (!list) return;
    this.history.replaceChildren(
      h("option", { value: "" }, list.length ? "(reopen an identification)" : "(none on this rig yet)"),
      ...list.map((d) => h("option", { value: String(d.id) }, historyLabel(d))),
    );
    const running = list.find((d) => d.status === "running");
    const pick = select ?? running?.id ?? this.shown?.id ?? list[0]?.id; // the newest, when none is shown yet
    if (pick !== undefined && list.some((d) => d.id === pick)) this.history.value = String(pick);
    if (running && this.current === null) this.follow(running.id);
    const shown = list.find((d) => d.id === pick);
    if (shown && shown.id !== this.shown?.id) this.show(shown);
  }

  private async open(id: number): Promise<void> {
    try {
      this.show(await this.get(id));
    } catch (e) {
      say(this.out, `Identification #${id}: ${(e as Error).message}`, "error");
    }
  }

  /** Show ``d``: what it was, its downloads, and (once estimated) its Bode view, model and margins. */
  private show(d: Identification): void {
    const fresh = d.id !== this.shown?.id;
    this.shown = d;
    const e = (d.spec as { excitation?: Record<string, unknown> }).excitation ?? {};
    const s = this.ctx.status;
    const unit = s ? amplitudeUnit(s, e.injection === "plant_input" ? "plant_input" : "setpoint") : null;
    const amp = typeof e.amplitude === "number" && unit ? `${fmt(e.amplitude * unit.factor)} ${unit.label}` : "";
    const controller = (d.controller as { name?: string }).name ?? "";
    this.caption.textContent = `Identification #${d.id} (${d.status}): ${kindText(e.kind)} at the ${e.injection === "plant_input" ? "plant input" : "set point"}, ${amp}, ${fmtSI(Number(e.f_min), "Hz")} to ${fmtSI(Number(e.f_max), "Hz")}, ${fmt(Number(e.duration))} s; controller ${controller}; by ${d.who}.`;
    const link = (key: "csv" | "mat", text: string) => (d.links[key] ? h("a", { href: d.links[key], download: `identification-${d.id}.${key}`, id: `ident-${key}` }, text) : null);
    const csv = link("csv", "Recording as CSV");
    const mat = link("mat", "Recording as .mat");
    this.downloads.replaceChildren(...(csv || mat ? [csv ?? "", csv && mat ? " " : "", mat ?? ""] : [d.status === "running" ? "The recording can be downloaded once the excitation has ended." : "Nothing was recorded."]));
    const r = d.result;
    this.shaperButton.disabled = !r;
    if (fresh) for (const e of [this.shaperOut, this.referenceOut]) say(e, "", "info");
    this.updateReference();
    this.spectrum.setRecord(d.samples ? { kind: "identification", label: `identification #${d.id}`, resolve: async () => d.id } : null);
    if (!r) {
      this.bode.clear();
      this.bode.element.hidden = true;
      this.tables.replaceChildren();
      this.bodeNote.textContent = d.status === "running" ? "The responses are shown when the excitation has ended and been estimated." : "No responses: too little was measured to estimate them.";
      return;
    }
    if (this.answered !== d.id) this.responsePick.value = RESPONSES.some((x) => x.key === r.fit.of) ? r.fit.of : "closed_loop";
    this.answered = d.id;
    this.bodeNote.textContent =
      d.status === "tripped" ? "The loop tripped during the excitation: these responses are estimated from what ran before it." : d.status === "cancelled" ? "The excitation was cancelled: these responses are estimated from what ran before." : "";
    const fitted = parametersTable(r);
    this.tables.replaceChildren(modelTable(r), marginsTable(r, bodeView(r, "loop_gain").margins), ...(fitted ? [fitted] : []));
    this.drawBode();
  }

  /** Draw the chosen response of the shown identification, while the tab is shown. */
  private drawBode(): void {
    const r = this.shown?.result;
    if (!this.tabShown || !r) return;
    this.bode.element.hidden = false;
    this.bode.show(bodeView(r, this.responsePick.value as ResponseKey));
  }

  /** "Use for the reference model" is enabled when the shown fit gives the active controller's omega_m and
   * zeta_m; else the reason is shown beside it. */
  private updateReference(): void {
    this.model.update(this.shown);
    const r = this.shown?.result;
    const s = this.ctx.status;
    if (!r || !s) {
      this.referenceButton.disabled = true;
      return;
    }
    const p = referenceProposal(r, s.controller.name, this.ctx.controllerInfo(s.controller.name)?.schema);
    this.referenceButton.disabled = !p.params || !this.ctx.isOperator;
    if (p.why) say(this.referenceOut, `No reference model from identification #${this.shown!.id}: ${p.why}.`, "info");
    else if (this.referenceOut.dataset.kind !== "ok") say(this.referenceOut, "", "info");
  }

  /** Propose the shown fit's dominant plant mode as the active controller's reference model. */
  private useForReference(): void {
    const d = this.shown;
    const s = this.ctx.status;
    if (!d?.result || !s) return;
    const p = referenceProposal(d.result, s.controller.name, this.ctx.controllerInfo(s.controller.name)?.schema);
    if (!p.params) return;
    say(
      this.referenceOut,
      `Proposed to ${s.controller.name} from identification #${d.id}'s plant mode: ω_m = ${fmt(p.params.omega_m, 5)} rad/s (${fmtSI(p.params.omega_m / 2 / Math.PI, "Hz")}), ζ_m = ${fmt(p.params.zeta_m, 4)}. Not applied: check the predicted loop in the Controller panel, then apply there.`,
      "ok",
    );
    this.toReference(p.params, d.id, p.mode);
  }

  /** Have the service design a shaper from the shown identification's fitted closed-loop modes. */
  private async useForShaper(): Promise<void> {
    const d = this.shown;
    if (!d?.result) return;
    const kind = this.shaperKind.value as ShaperDesign["kind"];
    say(this.shaperOut, `Designing a ${kind.toUpperCase()} shaper from identification #${d.id}…`, "info");
    let design: ShaperDesign;
    try {
      design = await this.ctx.api.call("post", "/api/shapers/design", { body: { kind, source: "identification", identification: d.id } });
    } catch (e) {
      const msg = e instanceof ApiError ? e.fields.identification ?? e.message : (e as Error).message;
      say(this.shaperOut, `No shaper from identification #${d.id}: ${humanise(msg)}`, "error");
      return;
    }
    if (this.shown !== d) return;
    say(this.shaperOut, `${design.kind.toUpperCase()} shaper designed from identification #${d.id} for ω = ${fmt(design.omega_n)} rad/s (${fmtSI(design.omega_n / 2 / Math.PI, "Hz")}), ζ = ${fmt(design.zeta, 3)}: in the Shaper tab, to preview and apply.`, "ok");
    this.toShaper(design, d.id);
  }
}
