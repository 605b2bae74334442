// The always-visible header: rig picker, state at a glance (armed, tripped, controller, sample rate,
// loop health, stream), the E-stop, and the operator login.
import { act, type Context } from "../context";
import { h, labelled } from "../dom";
import type { LiveScope } from "../scope/live";
import type { StreamConnection } from "../stream/connection";
import type { RigStatus } from "../api/types";
import { fmt, fmtLength, fmtSI, fmtTime } from "../units";

/** The latched state of a rig in the operator's words: ESTOPPED or TRIPPED with the cause, or null. */
export function latched(s: RigStatus): string | null {
  if (!s.tripped) return null;
  if (s.trip?.cause === "estop" || s.trip?.reason === "e-stop") return "ESTOPPED";
  return `TRIPPED: ${s.trip?.reason ?? "unknown cause"}`;
}

export class Header {
  readonly element: HTMLElement;
  readonly rigSelect: HTMLSelectElement;
  private chips: Record<string, HTMLElement> = {};
  private estop: HTMLButtonElement;
  private loginBox: HTMLElement;
  private out: HTMLElement;
  private banner: HTMLElement;

  constructor(
    private ctx: Context,
    stream: StreamConnection,
    private scope: LiveScope,
    onRig: (id: string) => void,
  ) {
    this.rigSelect = h("select", { id: "rig-select" });
    this.rigSelect.addEventListener("change", () => onRig(this.rigSelect.value));
    const chip = (key: string, label: string) => {
      const value = h("span", { class: "chip-value", "data-chip": key }, "–");
      const e = h("div", { class: "chip", "data-key": key }, h("span", { class: "chip-label" }, label), value);
      this.chips[key] = value;
      return e;
    };
    this.estop = h("button", { type: "button", id: "estop", class: "estop", "aria-describedby": "role-banner estop-key", "aria-keyshortcuts": "Escape" }, "E-STOP");
    this.estop.addEventListener("click", () => void this.stopAll());
    document.addEventListener("keydown", (e) => {
      if (e.key === "Escape" && !e.repeat && ctx.isOperator) {
        e.preventDefault();
        void this.stopAll();
      }
    });
    this.out = h("div", { class: "status-line", role: "status", id: "header-status" });
    this.loginBox = h("div", { class: "login" });
    this.banner = h("div", { id: "role-banner", class: "banner", role: "note" });
    this.element = h(
      "header",
      { class: "top" },
      h(
        "div",
        { class: "top-row" },
        h("h1", {}, "stagelab"),
        labelled("Rig", this.rigSelect),
        h(
          "div",
          { class: "chips", role: "group", "aria-label": "Rig state" },
          chip("state", "state"),
          chip("controller", "controller"),
          chip("rate", "sample rate"),
          chip("position", "position"),
          chip("overruns", "overruns"),
          chip("cpu", "loop CPU"),
          chip("late", "lateness p99"),
          chip("dropped", "dropped frames"),
          chip("stream", "stream"),
        ),
        h("div", { class: "estop-box" }, this.estop, h("div", { class: "field-hint", id: "estop-key" }, "key: Esc — stops every rig")),
        this.loginBox,
      ),
      this.banner,
      this.out,
    );
    ctx.on("status", (s) => this.showStatus(s));
    ctx.on("role", () => this.showRole());
    stream.listen({
      state: (state, d) => {
        const text = state === "open" ? "live" : state === "connecting" ? "connecting…" : d.retryIn ? `lost, retry in ${(d.retryIn / 1000).toFixed(1)} s` : "closed";
        this.chips.stream.textContent = text;
        this.chips.stream.parentElement!.dataset.level = state === "open" ? "ok" : "warn";
      },
    });
    setInterval(() => this.showDropped(), 1000);
    this.showRole();
  }

  setRigs(rigs: RigStatus[], current: string): void {
    this.rigSelect.replaceChildren(...rigs.map((r) => h("option", { value: r.id }, `${r.id} — ${r.title}`)));
    this.rigSelect.value = current;
  }

  /** E-stop every rig (POST /api/estop); the button latches at once, before the next status. */
  private async stopAll(): Promise<void> {
    if (!this.ctx.isOperator) return;
    const r = await act(this.out, "E-stop (every rig)", () => this.ctx.api.call("post", "/api/estop"));
    if (r) this.showLatch("ESTOPPED");
    await this.ctx.refreshStatus();
  }

  /** The button's latched look: what stopped the rig, until it is re-armed. */
  private showLatch(latch: string | null): void {
    this.estop.classList.toggle("latched", latch !== null);
    this.estop.textContent = latch ? `${latch.startsWith("ESTOPPED") ? "ESTOPPED" : latch} — re-arm to clear` : "E-STOP";
    document.body.dataset.latched = latch ? "true" : "false";
  }

  private showDropped(): void {
    const s = this.scope.stats;
    const text = `${s.dropped}${s.gapSamples ? ` (${s.gapSamples.toLocaleString()} samples missed)` : ""}`;
    this.chips.dropped.textContent = text;
    this.chips.dropped.parentElement!.dataset.level = s.dropped || s.gapSamples ? "warn" : "ok";
  }

  private showStatus(s: RigStatus): void {
    const latch = latched(s);
    const state = latch ?? (s.armed ? "ARMED" : "disarmed");
    this.chips.state.textContent = state;
    this.showLatch(latch);
    this.chips.state.parentElement!.dataset.level = s.tripped ? "bad" : s.armed ? "ok" : "idle";
    const title = this.ctx.controllerInfo(s.controller.name)?.title;
    this.chips.controller.textContent = title ? `${s.controller.name} (${title})` : s.controller.name;
    this.chips.rate.textContent = `${fmtSI(s.sample_rate, "Hz")}${s.time_scale !== 1 ? ` ×1/${s.time_scale}` : ""}`;
    this.chips.position.textContent = fmtLength(s.position);
    this.chips.overruns.textContent = `${s.loop.overruns} / ${s.loop.blocks.toLocaleString()} blocks`;
    this.chips.overruns.parentElement!.dataset.level = s.loop.overruns ? "warn" : "ok";
    this.chips.cpu.textContent = `${fmt(s.loop.cpu_share * 100, 3)} %`;
    this.chips.late.textContent = fmtTime(s.loop.lateness_p99);
    this.estop.disabled = !this.ctx.isOperator;
  }

  private showRole(): void {
    const op = this.ctx.isOperator;
    document.body.dataset.role = this.ctx.role;
    this.estop.disabled = !op;
    this.estop.title = op ? "Emergency stop of every rig (key: Esc): safe outputs at the next sample, latched until re-armed" : "Read-only view: log in with the operator token to use the E-stop";
    this.banner.textContent = op
      ? ""
      : "Read-only view: you can watch every rig, but the controls are disabled. Log in with the operator token to control the rig.";
    this.banner.hidden = op;
    if (op) {
      const logout = h("button", { type: "button", id: "logout" }, "Log out");
      logout.addEventListener("click", async () => {
        await this.ctx.api.call("post", "/api/logout");
        this.ctx.role = "anonymous";
        this.ctx.emit("role", this.ctx.role);
      });
      this.loginBox.replaceChildren(h("span", { class: "role" }, "operator"), logout);
    } else {
      const token = h("input", { id: "token", type: "password", autocomplete: "current-password", placeholder: "operator token" });
      const form = h("form", { class: "login-form", "aria-label": "Operator login" }, labelled("Token", token), h("button", { type: "submit", id: "login" }, "Log in"));
      form.addEventListener("submit", async (e) => {
        e.preventDefault();
        const r = await act(this.out, "Log in", () => this.ctx.api.call("post", "/api/login", { body: { token: token.value } }));
        if (r) {
          this.ctx.role = "operator";
          this.ctx.emit("role", this.ctx.role);
        }
      });
      this.loginBox.replaceChildren(form);
    }
  }
}
