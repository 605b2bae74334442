// The recorder (docs/recorder.md): the channel trigger (an oscilloscope's trigger on any channel, whose
// firings arrive as captures with source "trigger") and its state; recordings of every sample of the
// chosen channels to Parquet, started, stopped, listed and downloaded (Parquet, CSV, .mat).
import type { components } from "../api/schema";
import { ApiError } from "../api/client";
import { act, type Context } from "../context";
import { h, labelled } from "../dom";
import type { RigStatus } from "../api/types";
import { channelUnit, levelScale, recordingBody, triggerBody, type TriggerForm } from "../recorder/trigger";
import { fmt, fmtSI, humanise } from "../units";

type TriggerState = components["schemas"]["TriggerState"];
type Recording = components["schemas"]["RecordingOut"];
type RecordingSpec = components["schemas"]["RecordingSpec"];

const POLL_MS = 1000;

function select(id: string, options: string[], value: string): HTMLSelectElement {
  const s = h("select", { id }, ...options.map((o) => h("option", { value: o }, o)));
  s.value = value;
  return s;
}

function num(id: string, value: string): HTMLInputElement {
  return h("input", { id, type: "text", inputmode: "decimal", class: "num short", value, autocomplete: "off" });
}

export class RecorderPanel {
  readonly element: HTMLElement;
  private channel = h("select", { id: "trigger-channel" });
  private level = num("trigger-level", "0");
  private levelUnit = h("span", { class: "field-unit", id: "trigger-level-unit" });
  private edge = select("trigger-edge", ["rising", "falling", "either"], "rising");
  private pre = num("trigger-pre", "10");
  private post = num("trigger-post", "50");
  private mode = select("trigger-mode", ["single", "normal", "auto"], "normal");
  private holdoff = num("trigger-holdoff", "0");
  private autoTimeout = num("trigger-auto-timeout", "500");
  private triggerErrors = h("div", { class: "field-error", role: "alert", id: "trigger-errors" });
  private triggerOut = h("div", { class: "status-line", role: "status", id: "trigger-status" });
  private state = h("p", { id: "trigger-state", "aria-live": "polite" }, "Trigger off.");
  private channels = h("select", { id: "recording-channels", multiple: true, size: 4 });
  private maxDuration = num("recording-max-duration", "600");
  private recordErrors = h("div", { class: "field-error", role: "alert", id: "recording-errors" });
  private recordOut = h("div", { class: "status-line", role: "status", id: "recording-status" });
  private stop = h("button", { type: "button", id: "recording-stop", disabled: true }, "Stop recording");
  private list = h("div", { class: "recording-list" });
  private fieldsets: HTMLFieldSetElement[];
  private builtFor = "";
  private running: number | null = null;
  private polling = 0;
  private loads = 0;

  constructor(private ctx: Context) {
    this.channel.addEventListener("change", () => this.showUnit());
    const set = h("button", { type: "submit", id: "trigger-set", class: "primary" }, "Set trigger");
    const clear = h("button", { type: "button", id: "trigger-clear" }, "Clear trigger");
    clear.addEventListener("click", () => void this.clearTrigger());
    const trigger = h(
      "form",
      { "aria-label": "Channel trigger" },
      h("div", { class: "field-row" }, labelled("Channel", this.channel), h("div", { class: "control" }, h("label", { for: "trigger-level" }, "Level ", this.levelUnit), this.level), labelled("Edge", this.edge), labelled("Mode", this.mode)),
      h("div", { class: "field-row" }, labelled("Before [ms]", this.pre), labelled("After [ms]", this.post), labelled("Hold-off [ms]", this.holdoff), labelled("Auto timeout [ms]", this.autoTimeout, "auto mode: fires this long after the last firing")),
      this.triggerErrors,
      h("div", { class: "button-row" }, set, clear),
    );
    trigger.addEventListener("submit", (e) => {
      e.preventDefault();
      void this.setTrigger();
    });
    const start = h("button", { type: "submit", id: "recording-start", class: "primary" }, "Start recording");
    this.stop.addEventListener("click", () => void this.stopRecording());
    const record = h(
      "form",
      { "aria-label": "New recording" },
      h("div", { class: "field-row" }, labelled("Channels", this.channels, "every sample of these; all by default"), labelled("At most [s]", this.maxDuration)),
      this.recordErrors,
      h("div", { class: "button-row" }, start, this.stop),
    );
    record.addEventListener("submit", (e) => {
      e.preventDefault();
      void this.startRecording();
    });
    this.fieldsets = [
      h("fieldset", { class: "operator-only", "aria-describedby": "role-banner" }, h("legend", {}, "Channel trigger"), trigger),
      h("fieldset", { class: "operator-only", "aria-describedby": "role-banner" }, h("legend", {}, "Recording"), record),
    ];
    this.element = h(
      "section",
      { class: "panel", "aria-labelledby": "recorder-title" },
      h("h2", { id: "recorder-title" }, "Recorder"),
      h("p", { class: "muted" }, "A trigger on any channel captures every channel around its crossing (shown in Captures, source “trigger”); a recording keeps every sample of the chosen channels to Parquet."),
      this.fieldsets[0],
      this.triggerOut,
      this.state,
      this.fieldsets[1],
      this.recordOut,
      this.list,
    );
    const role = () => this.fieldsets.forEach((f) => (f.disabled = !ctx.isOperator));
    ctx.on("role", role);
    role();
    ctx.on("rig", (s) => this.build(s));
    // recordings started elsewhere (the CLI, another panel) show when the tab is opened
    this.element.addEventListener("tab-shown", () => void this.loadRecordings());
    ctx.on("status", (s) => s.id === ctx.rigId && this.showState(s.trigger ?? null, s));
  }

  private build(s: RigStatus): void {
    if (this.builtFor === s.id) return;
    this.builtFor = s.id;
    this.channel.replaceChildren(...s.channels.map((c) => h("option", { value: c }, c)));
    this.channels.replaceChildren(...s.channels.map((c) => h("option", { value: c, selected: true }, c)));
    this.channels.size = Math.min(8, s.channels.length);
    const t = s.trigger;
    if (t) {
      this.channel.value = t.channel;
      this.level.value = fmt(t.level * this.scale().factor);
      this.edge.value = t.edge;
      this.mode.value = t.mode;
      this.pre.value = fmt(t.pre * 1e3);
      this.post.value = fmt(t.post * 1e3);
      this.holdoff.value = fmt(t.holdoff * 1e3);
      this.autoTimeout.value = fmt(t.auto_timeout * 1e3);
    } else this.channel.value = s.channels.includes("position") ? "position" : s.channels[0];
    this.showUnit();
    this.showState(t ?? null, s);
    void this.loadRecordings();
  }

  private unit(): string {
    const s = this.ctx.status;
    return s ? channelUnit(this.channel.value, s.inputs, s.input_units) : "";
  }

  private scale(): { factor: number; label: string } {
    return levelScale(this.unit(), this.ctx.unit);
  }

  private showUnit(): void {
    const l = this.scale().label;
    this.levelUnit.textContent = l ? `[${l}]` : "";
  }

  private showState(t: TriggerState | null, s: RigStatus): void {
    this.state.dataset.state = t?.state ?? "off";
    if (!t) {
      this.state.textContent = "Trigger off.";
      return;
    }
    const unit = channelUnit(t.channel, s.inputs, s.input_units);
    const last = t.last_trigger === null ? "none yet" : `sample ${t.last_trigger.toLocaleString()} (${fmtSI(t.last_trigger / s.sample_rate, "s")})`;
    this.state.textContent =
      `Trigger ${t.state === "done" ? "done (single: set it again to re-arm)" : "waiting"}: ${t.channel} ${t.edge} through ${fmtSI(t.level, unit)}, ${t.mode}; ` +
      `${t.fired} firing${t.fired === 1 ? "" : "s"}, last trigger ${last}.`;
  }

  private form(): TriggerForm {
    return { channel: this.channel.value, level: this.level.value, edge: this.edge.value, pre: this.pre.value, post: this.post.value, mode: this.mode.value, holdoff: this.holdoff.value, autoTimeout: this.autoTimeout.value };
  }

  private async setTrigger(): Promise<void> {
    const rig = this.ctx.rigId;
    const r = triggerBody(this.form(), this.unit(), this.ctx.unit);
    this.triggerErrors.textContent = "errors" in r ? Object.entries(r.errors).map(([k, v]) => `${k}: ${v}`).join("; ") : "";
    if (!rig || "errors" in r) return;
    const done = await act(this.triggerOut, "Set trigger", () => this.refusals(this.triggerErrors, () => this.ctx.api.call("put", "/api/rigs/{rig_id}/trigger/config", { path: { rig_id: rig }, body: r.body })));
    if (done) void this.ctx.refreshStatus();
  }

  private async clearTrigger(): Promise<void> {
    const rig = this.ctx.rigId;
    if (!rig) return;
    const done = await act(this.triggerOut, "Clear trigger", () => this.ctx.api.call("delete", "/api/rigs/{rig_id}/trigger/config", { path: { rig_id: rig } }));
    if (done) void this.ctx.refreshStatus();
  }

  /** ``call``, with a refusal's fields shown in ``errors``. */
  private async refusals<T>(errors: HTMLElement, call: () => Promise<T>): Promise<T> {
    try {
      return await call();
    } catch (e) {
      if (e instanceof ApiError && Object.keys(e.fields).length) errors.textContent = humanise(e.message);
      throw e;
    }
  }

  private async startRecording(): Promise<void> {
    const s = this.ctx.status;
    if (!s) return;
    const chosen = [...this.channels.selectedOptions].map((o) => o.value);
    const r = recordingBody(chosen, s.channels, this.maxDuration.value);
    this.recordErrors.textContent = "errors" in r ? Object.entries(r.errors).map(([k, v]) => `${k}: ${v}`).join("; ") : "";
    if ("errors" in r) return;
    // the service fills in max_bytes and part_duration
    const body = r.body as RecordingSpec;
    const rec = await act(this.recordOut, "Start recording", () => this.refusals(this.recordErrors, () => this.ctx.api.call("post", "/api/rigs/{rig_id}/recordings", { path: { rig_id: s.id }, body })));
    if (rec) {
      this.recordOut.textContent = `Recording #${rec.id} started: every sample of ${rec.channels.join(", ")}.`;
      await this.loadRecordings();
    }
  }

  private async stopRecording(): Promise<void> {
    const id = this.running;
    if (id === null) return;
    const rec = await act(this.recordOut, `Stop recording #${id}`, () => this.ctx.api.call("post", "/api/recordings/{recording_id}/stop", { path: { recording_id: id } }));
    if (rec) this.recordOut.textContent = `Recording #${id} ${rec.status}: ${rec.samples.toLocaleString()} samples, ${fmtSI(rec.size_bytes, "B", 3)}.`;
    await this.loadRecordings();
  }

  private async loadRecordings(): Promise<void> {
    const rig = this.ctx.rigId;
    clearTimeout(this.polling);
    const load = ++this.loads;
    if (!rig) return;
    let list: Recording[] = [];
    try {
      list = await this.ctx.api.call("get", "/api/recordings", { query: { rig, limit: 20 } });
    } catch {
      /* shown again at the next poll */
    }
    // only the latest load shows and polls on
    if (rig !== this.ctx.rigId || load !== this.loads) return;
    this.running = list.find((r) => r.status === "running")?.id ?? null;
    this.stop.disabled = this.running === null;
    this.renderList(list);
    if (this.running !== null) this.polling = window.setTimeout(() => void this.loadRecordings(), POLL_MS);
  }

  private renderList(list: Recording[]): void {
    if (!list.length) {
      this.list.replaceChildren(h("p", { class: "muted" }, "No recordings of this rig yet."));
      return;
    }
    const link = (r: Recording, kind: "parquet" | "csv" | "mat", text: string) =>
      r.links[kind] // no .mat beyond the service's limit on its size
        ? h("span", {}, " ", h("a", { href: r.links[kind], download: `recording-${r.id}.${kind}`, class: `export-${kind}` }, text))
        : "";
    const rows = list.map((r) =>
      h(
        "tr",
        { "data-recording": String(r.id), "data-status": r.status },
        h("td", {}, String(r.id)),
        h("td", {}, r.status + (r.message ? ` (${humanise(r.message)})` : "")),
        h("td", {}, r.channels.join(", ")),
        h("td", {}, fmtSI(r.duration, "s")),
        h("td", {}, r.samples.toLocaleString()),
        h("td", {}, r.gaps.length ? `${r.gaps.length} (${r.lost_samples.toLocaleString()} samples lost)` : "none"),
        h("td", {}, fmtSI(r.size_bytes, "B", 3)),
        h("td", {}, r.parts ? h("span", {}, link(r, "parquet", "Parquet"), link(r, "csv", "CSV"), link(r, "mat", ".mat")) : "–"),
      ),
    );
    this.list.replaceChildren(
      h(
        "table",
        { class: "data", id: "recording-list" },
        h("caption", {}, "Recordings of this rig (newest first)"),
        h("thead", {}, h("tr", {}, ...["#", "status", "channels", "duration", "samples", "gaps", "size", "download"].map((t) => h("th", { scope: "col" }, t)))),
        h("tbody", {}, ...rows),
      ),
    );
  }
}
