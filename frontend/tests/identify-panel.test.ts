import { describe, expect, it } from "vitest";
import { Api, ApiError } from "../src/api/client";
import { Context, setHold } from "../src/context";
import { IdentifyPanel } from "../src/panels/identify";
import type { EventMessage, RigStatus } from "../src/api/types";
import { identification, result } from "./identify-fixture";
import "./canvas-stub";

/** An Api that records the requests and answers from ``reply`` (a thrown ApiError becomes a refusal). */
class FakeApi extends Api {
  sent: { method: string; url: string; body: unknown }[] = [];
  constructor(private reply: (method: string, url: string, body: unknown) => unknown) {
    super();
  }
  override async request(method: string, url: string, body?: unknown): Promise<unknown> {
    if (url === "/api/rigs/piezo-x") return STATUS; // the status refresh after a job
    this.sent.push({ method, url, body });
    return this.reply(method, url, body);
  }
}

const STATUS = {
  id: "piezo-x",
  plant: "piezo",
  sample_rate: 10_000,
  setpoint: 0,
  travel: [-5e-6, 5e-6],
  display_unit: "um",
  inputs: ["u"],
  input_units: ["m"],
  armed: true,
  tripped: false,
  trip: null,
  controller: { name: "mrzv", params: {} },
  controllers: ["mrzv"],
} as unknown as RigStatus;

const settle = async () => {
  for (let i = 0; i < 5; i++) await new Promise((r) => setTimeout(r, 0));
};

function panel(api: FakeApi, status: Partial<RigStatus> = {}) {
  const ctx = new Context(api);
  ctx.role = "operator";
  ctx.status = { ...STATUS, ...status };
  const handed: { design: unknown; id: number }[] = [];
  const p = new IdentifyPanel(ctx, (design, id) => handed.push({ design, id }));
  document.body.replaceChildren(p.element);
  ctx.emit("role", "operator");
  ctx.emit("rig", ctx.status!);
  const $ = <T extends HTMLElement = HTMLElement>(sel: string) => p.element.querySelector<T>(sel)!;
  const event = (event: string, fields: Record<string, unknown>) => ctx.emit("event", { type: "event", rig: "piezo-x", event, sample: 0, ...fields } as EventMessage);
  return { ctx, p, $, handed, event };
}

const none = (method: string, url: string) => (method === "get" && url === "/api/identifications" ? [] : null);

describe("identify panel", () => {
  it("disables Start with the reason while the rig is disarmed or tripped", async () => {
    const api = new FakeApi(none);
    const { ctx, $ } = panel(api, { armed: false });
    await settle();
    expect($<HTMLButtonElement>("#ident-start").disabled).toBe(true);
    expect($("#ident-start-why").textContent).toMatch(/disarmed: arm it first/);
    ctx.status = { ...STATUS, armed: false, tripped: true, trip: { reason: "position beyond the travel", cause: "travel", sample: 1, time: 0 } };
    ctx.emit("status", ctx.status);
    expect($("#ident-start-why").textContent).toMatch(/^TRIPPED: position beyond the travel\. Re-arm/);
    ctx.status = STATUS;
    ctx.emit("status", STATUS);
    expect($<HTMLButtonElement>("#ident-start").disabled).toBe(false);
    setHold(ctx, { job: "experiment", id: 3 });
    expect($("#ident-start-why").textContent).toBe("Experiment #3 runs on this rig: identify when it has ended.");
    expect($<HTMLButtonElement>("#ident-start").disabled).toBe(true);
    setHold(ctx, null);
    expect($<HTMLButtonElement>("#ident-cancel").disabled).toBe(true);
  });

  it("shows the amplitude in the injection point's unit", async () => {
    const api = new FakeApi(none);
    const { $ } = panel(api, { input_units: ["V"], display_unit: "mm", travel: [-1.5e-3, 1.5e-3] } as Partial<RigStatus>);
    await settle();
    expect($("label[for=ident-amplitude]").textContent).toBe("Amplitude (peak) [mm]");
    expect($<HTMLInputElement>("#ident-amplitude").value).toBe("0.2");
    const injection = $<HTMLSelectElement>("#ident-injection");
    injection.value = "plant_input";
    injection.dispatchEvent(new Event("change"));
    expect($("label[for=ident-amplitude]").textContent).toBe("Amplitude (peak) [V]");
    expect($<HTMLInputElement>("#ident-amplitude").value).toBe("1");
  });

  it("sends the form in SI units and puts the service's 422 at the field it names", async () => {
    const api = new FakeApi((method, url) => {
      if (method === "post") throw new ApiError(422, "excitation.amplitude: …", { "excitation.amplitude": "the set point would span [-5e-05, 5e-05] m, outside the travel [-5e-06, 5e-06] m" });
      return none(method, url);
    });
    const { $ } = panel(api);
    await settle();
    $<HTMLInputElement>("#ident-amplitude").value = "50";
    $("form").dispatchEvent(new Event("submit"));
    await settle();
    const post = api.sent.find((r) => r.method === "post")!;
    expect(post.url).toBe("/api/rigs/piezo-x/identifications");
    expect(post.body).toEqual({
      excitation: { kind: "multisine", injection: "setpoint", amplitude: 5e-5, f_min: 10, f_max: 2000, duration: 4, periods: 8, points: 30 },
      fit: { modes: "auto", of: null, parameters: [] },
      points: 200,
    });
    expect($("#ident-amplitude-error").textContent).toBe("the set point would span [-50 µm, 50 µm], outside the travel [-5 µm, 5 µm]");
    expect($("#ident-amplitude").getAttribute("aria-invalid")).toBe("true");
    expect($("#ident-amplitude").getAttribute("aria-describedby")).toMatch(/ident-amplitude-error/);
    expect($("#ident-status").dataset.kind).toBe("error");
    // what the form alone can tell is never sent
    const sent = api.sent.length;
    $<HTMLInputElement>("#ident-fmax").value = "6000";
    $("form").dispatchEvent(new Event("submit"));
    await settle();
    expect(api.sent.length).toBe(sent);
    expect($("#ident-fmax-error").textContent).toBe("at most the Nyquist frequency 5 kHz");
    expect($("#ident-amplitude-error").textContent).toBe("");
  });

  it("sends the plant parameters to fit, and puts the service's refusal of one at their field", async () => {
    const api = new FakeApi((method, url) => {
      if (method === "post") throw new ApiError(422, "fit.parameters.1: …", { "fit.parameters.1": "mass: not a numeric parameter of piezo_cruciform" });
      return none(method, url);
    });
    const { $ } = panel(api);
    await settle();
    $<HTMLInputElement>("#ident-parameters").value = "zeta_1, mass";
    $("form").dispatchEvent(new Event("submit"));
    await settle();
    const post = api.sent.find((r) => r.method === "post")!;
    expect((post.body as { fit: { parameters: string[] } }).fit.parameters).toEqual(["zeta_1", "mass"]);
    expect($("#ident-parameters-error").textContent).toBe("mass: not a numeric parameter of piezo_cruciform");
    expect($("#ident-parameters").getAttribute("aria-invalid")).toBe("true");
  });

  it("follows the job on the stream's events to its outcome, then shows the model, the margins and the downloads", async () => {
    let state = identification({ status: "running", result: null, links: { self: "/api/identifications/7" }, progress: { fraction: 0, played: 0, total: 40000, phase: "starting", cancelling: false } });
    let started = false;
    const api = new FakeApi((method, url) => {
      if (method === "post") {
        started = true;
        return { id: 7, status: "running", links: {} };
      }
      if (url === "/api/identifications") return started ? [state] : [];
      if (url === "/api/identifications/7") return state;
      return null;
    });
    const { ctx, p, $, event } = panel(api);
    await settle();
    $("form").dispatchEvent(new Event("submit"));
    await settle();
    expect($("#ident-status").textContent).toBe("Identification #7 started: it runs until its outcome shows here.");
    // the job holds the rig: the other panels lock manual motion and the controller
    expect(ctx.hold).toEqual({ job: "identification", id: 7 });
    expect($("#ident-start-why").textContent).toBe("Identification #7 runs on this rig: wait for it, or cancel it.");
    expect($<HTMLButtonElement>("#ident-start").disabled).toBe(true);
    expect($<HTMLButtonElement>("#ident-cancel").disabled).toBe(false);
    event("identification_progress", { identification: 7, fraction: 0.5, played: 20000, total: 40000, phase: "exciting" });
    expect($<HTMLProgressElement>("#ident-progress").value).toBe(0.5);
    expect($("#ident-progress-text").textContent).toBe("Identification #7: exciting — 20,000 of 40,000 samples (50 %)");
    event("identification_progress", { identification: 8, fraction: 0.9, played: 1, total: 2, phase: "exciting" }); // not ours
    expect($<HTMLProgressElement>("#ident-progress").value).toBe(0.5);
    state = identification();
    event("identification_finished", { identification: 7, status: "completed", message: null });
    await settle();
    expect($<HTMLProgressElement>("#ident-progress").value).toBe(1);
    expect($("#ident-progress-text").textContent).toMatch(/#7: completed — 40,000 of 40,000 samples \(100 %\)/);
    expect($("#ident-status").textContent).toBe("Identification #7 completed: 40,000 samples (4 s at 10 kHz); fit of the closed loop T: 2 modes, misfit 0.38 %.");
    expect($("#ident-status").dataset.kind).toBe("ok");
    expect($<HTMLButtonElement>("#ident-start").disabled).toBe(false);
    expect(ctx.hold).toBeNull();
    const modes = [...p.element.querySelectorAll("#ident-modes tbody tr")].map((r) => [...r.querySelectorAll("td")].map((c) => c.textContent));
    expect(modes).toEqual([
      ["1", "second order", "3277", "521.5", "0.0958", "0.00994"],
      ["2", "real pole, τ = 12 ms", "–", "–", "–", "0.5"],
    ]);
    expect($("#ident-modes caption").textContent).toMatch(/closed loop T/);
    expect($("#ident-modes thead").textContent).toMatch(/gain \[m\/m\]/);
    expect($('#ident-fit [data-key="delay"] td').textContent).toBe("129.2 µs");
    expect($('#ident-fit [data-key="error"] td').textContent).toBe("0.38 %");
    expect($('#ident-margins [data-key="gain_margin"] td').textContent).toMatch(/^2\.99 dB at 1\.068 kHz$/);
    expect($('#ident-margins [data-key="phase_margin"] td').textContent).toBe("6.2°");
    expect($('#ident-margins [data-key="crossover"] td').textContent).toBe("599 Hz");
    expect($('#ident-margins [data-key="modulus_margin"] td').textContent).toBe("0.1111, peak |S| = 19.09 dB");
    expect($<HTMLAnchorElement>("#ident-csv").getAttribute("href")).toBe("/api/identifications/7/data.csv");
    expect($<HTMLAnchorElement>("#ident-mat").getAttribute("download")).toBe("identification-7.mat");
    // the Bode view is drawn only while its tab is shown, on the response the fit is of
    expect(p.bode.plots).toEqual([]);
    p.element.dispatchEvent(new Event("tab-shown"));
    expect($<HTMLSelectElement>("#ident-response").value).toBe("closed_loop");
    expect(p.bode.plots.map((u) => u.series.length)).toEqual([5, 5, 2]);
    expect([...p.element.querySelectorAll("#ident-legend li")].map((li) => li.textContent)).toEqual(["measured", "measured, coherence < 0.9", "fitted model (2 modes)", "nominal (the rig's model)"]);
    const pick = $<HTMLSelectElement>("#ident-response");
    pick.value = "loop_gain";
    pick.dispatchEvent(new Event("change"));
    expect(p.bode.plots.map((u) => u.series.length)).toEqual([3, 3, 2]);
    p.element.dispatchEvent(new Event("tab-hidden"));
    expect(p.bode.plots).toEqual([]);
  });

  it("polls the job when the stream is quiet", async () => {
    let state = identification({ status: "running", result: null, progress: { fraction: 0.25, played: 10000, total: 40000, phase: "exciting", cancelling: false } });
    const api = new FakeApi((method, url) => (url === "/api/identifications" ? [state] : url === "/api/identifications/7" ? state : null));
    const { $ } = panel(api);
    await settle();
    // the list holds a running job (started elsewhere): it is followed; without events it is polled
    await new Promise((r) => setTimeout(r, 2700));
    expect($("#ident-progress-text").textContent).toBe("Identification #7: exciting — 10,000 of 40,000 samples (25 %)");
    state = identification();
    await new Promise((r) => setTimeout(r, 1200));
    expect($("#ident-status").textContent).toMatch(/^Identification #7 completed/);
  });

  it("says that a trip keeps what was measured", async () => {
    const tripped = identification({ status: "tripped", message: "the excitation ended early (tripped): position beyond the travel [-5e-06, 5e-06] m", progress: { fraction: 0.6, played: 24000, total: 40000, phase: "done", cancelling: false }, result: result({ tripped: true }) });
    const api = new FakeApi((method, url) => (url === "/api/identifications" ? [identification({ status: "running", result: null })] : url === "/api/identifications/7" ? tripped : null));
    const { $, event } = panel(api);
    await settle();
    event("identification_finished", { identification: 7, status: "tripped", message: tripped.message });
    await settle();
    expect($("#ident-status").textContent).toBe(
      "Identification #7 tripped: the excitation ended early (tripped): position beyond the travel [-5 µm, 5 µm]. What was measured is kept: the responses below are estimated from the 24,000 samples that ran (2.4 s at 10 kHz); fit of the closed loop T: 2 modes, misfit 0.38 %.",
    );
    expect($("#ident-status").dataset.kind).toBe("error");
    expect($("#ident-bode-note").textContent).toMatch(/tripped during the excitation/);
  });

  it("says who cancelled, once", async () => {
    const cancelled = identification({ status: "cancelled", message: "cancelled by operator@127.0.0.1", progress: { fraction: 0.6, played: 24000, total: 40000, phase: "done", cancelling: false }, result: null });
    const api = new FakeApi((method, url) => (url === "/api/identifications" ? [identification({ status: "running", result: null })] : url === "/api/identifications/7" ? cancelled : null));
    const { $, event } = panel(api);
    await settle();
    event("identification_finished", { identification: 7, status: "cancelled", message: cancelled.message });
    await settle();
    expect($("#ident-status").textContent).toBe(
      "Identification #7 cancelled by operator@127.0.0.1. What was measured is kept (24,000 samples over 2.4 s) and can be downloaded below, but too little ran to estimate the responses.",
    );
    expect($("#ident-bode-note").textContent).toBe("No responses: too little was measured to estimate them.");
    expect($<HTMLAnchorElement>("#ident-csv").href).toMatch(/\/api\/identifications\/7\/data\.csv$/);
  });

  it("hands a shaper designed from the identification to the shaper panel, or shows why there is none", async () => {
    const design = { kind: "zvd", omega_n: 3276.7, zeta: 0.0958, modes: [], times: [0, 0.001, 0.002], amplitudes: [0.25, 0.5, 0.25], residual: 0, ratio: [], sensitivity: [] };
    let refuse = false;
    const api = new FakeApi((method, url) => {
      if (url === "/api/shapers/design") {
        if (refuse) throw new ApiError(409, "identification: …", { identification: "identification 7 fitted the plant: a shaper cancels the closed loop's modes; identify with set-point injection (or fit of: closed_loop)" });
        return design;
      }
      return url === "/api/identifications" ? [identification()] : null;
    });
    const { $, handed } = panel(api);
    await settle();
    const kind = $<HTMLSelectElement>("#ident-shaper-kind");
    kind.value = "zvd";
    $<HTMLButtonElement>("#ident-shaper").click();
    await settle();
    expect(api.sent.at(-1)).toEqual({ method: "post", url: "/api/shapers/design", body: { kind: "zvd", source: "identification", identification: 7 } });
    expect(handed).toEqual([{ design, id: 7 }]);
    expect($("#ident-shaper-status").textContent).toMatch(/^ZVD shaper designed from identification #7 for ω = 3277 rad\/s \(521\.5 Hz\), ζ = 0\.0958/);
    refuse = true;
    $<HTMLButtonElement>("#ident-shaper").click();
    await settle();
    expect($("#ident-shaper-status").textContent).toBe("No shaper from identification #7: identification 7 fitted the plant: a shaper cancels the closed loop's modes; identify with set-point injection (or fit of: closed_loop)");
    expect($("#ident-shaper-status").dataset.kind).toBe("error");
    expect(handed.length).toBe(1);
  });
});
