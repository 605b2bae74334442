// The replay and spectrum views on a run: what they ask the service, and what they show of its answer.
import { describe, expect, it } from "vitest";
import { Api, ApiError } from "../src/api/client";
import { Context } from "../src/context";
import { ReplayView } from "../src/panels/replay";
import { SpectrumView } from "../src/panels/spectrum";
import type { RigStatus } from "../src/api/types";
import { identification, result } from "./identify-fixture";
import "./canvas-stub";

class FakeApi extends Api {
  sent: { method: string; url: string; body: unknown; query: unknown }[] = [];
  constructor(private reply: (method: string, url: string, body: unknown, query: Record<string, unknown>) => unknown) {
    super();
  }
  override async request(method: string, url: string, body?: unknown, query?: Record<string, string | number | boolean | undefined>): Promise<unknown> {
    this.sent.push({ method, url, body, query });
    return this.reply(method, url, body, query ?? {});
  }
}

const STATUS = { id: "piezo-x", display_unit: "um", plant: "piezo_cruciform" } as unknown as RigStatus;
const FITTED = identification({ id: 4, result: result({ parameters: { params: {}, values: { omega_1: 3500, zeta_1: 0.07 }, uncertainty: {}, residual_rms: 1e-9 } as never }) });
const settle = async () => {
  for (let i = 0; i < 10; i++) await new Promise((r) => setTimeout(r, 0));
};

function context(api: Api) {
  const ctx = new Context(api);
  ctx.role = "operator";
  ctx.status = STATUS;
  return ctx;
}

const run = { kind: "run" as const, label: "run 17", resolve: async () => 17 };

describe("replay view", () => {
  it("replays the run on the identification chosen, then overlays and tabulates the answer", async () => {
    const api = new FakeApi((method, url) => {
      if (url === "/api/identifications") return [identification(), FITTED];
      if (url === "/api/replays")
        return {
          source: "run", id: 17, rig: "piezo-x", plant: { model: "piezo_cruciform", params: {} }, controller: { name: "mrzv", params: {} }, sample_rate: 10_000, setpoint: 1e-6, initial: 0,
          t: [0, 1e-4], measured: [0, 1e-6], simulated: [0, 0.99e-6], model_error: [0, 1e-8], rms_error: 7e-9, max_error: 1e-8,
          metrics: { measured: { overshoot_percent: 2, settling_time: 1e-3, steady_state_error: 0, rmse: 4e-8 }, simulated: { overshoot_percent: 1.5, settling_time: 1.2e-3, steady_state_error: 0, rmse: 4.1e-8 } },
          tripped: false,
        };
      return null;
    });
    const ctx = context(api);
    const view = new ReplayView(ctx, "run");
    document.body.replaceChildren(view.element);
    view.setRecord(run);
    await settle();
    const model = document.querySelector<HTMLSelectElement>("#run-replay-model")!;
    expect([...model.options].map((o) => o.textContent)).toEqual(["nominal (the rig's model)", "identification #4's fit (omega_1, zeta_1)"]);
    model.value = "4";
    document.querySelector<HTMLButtonElement>("#run-replay")!.click();
    await settle();
    expect(api.sent.find((r) => r.url === "/api/replays")?.body).toEqual({ run: 17, identification: 4 });
    expect(document.querySelector("#run-replay-status")!.textContent).toBe("run 17 replayed on identification #4's fit (omega_1, zeta_1): model error (measured − simulated): rms 7 nm, largest 10 nm.");
    expect(view.plot!.series.slice(1).map((s) => s.label)).toEqual(["measured [µm]", "simulated [µm]", "model error, measured − simulated [nm]"]);
    const row = [...document.querySelectorAll('#run-replay-table [data-metric="settling_time"] td')].map((e) => e.textContent);
    expect(row).toEqual(["1 ms", "1.2 ms"]);
  });

  it("says why a replay is refused, naming the field", async () => {
    const api = new FakeApi((method, url) => {
      if (url === "/api/replays") throw new ApiError(422, "run: run 17 holds no samples", { run: "run 17 holds no samples (or there is none)" });
      return [];
    });
    const view = new ReplayView(context(api), "run");
    document.body.replaceChildren(view.element);
    view.setRecord(run);
    document.querySelector<HTMLButtonElement>("#run-replay")!.click();
    await settle();
    expect(document.querySelector("#run-replay-status")!.textContent).toBe("No replay of run 17: run 17 holds no samples (or there is none)");
    expect(view.shown).toBeNull();
  });
});

describe("spectrum view", () => {
  it("asks for the chosen channel and segment, lists the record's channels, and redraws on a new choice", async () => {
    const api = new FakeApi((method, url, body, query) => {
      if (query.part === "before" && query.channel === "command") throw new ApiError(422, "query.part: …", { "query.part": "8 samples before: a spectrum needs at least 16" });
      return { source: "run", id: 17, channel: query.channel, channels: ["position", "command", "error"], part: query.part, unit: "m^2/Hz", frequencies: [0, 10, 20], psd: [1, 1e-18, 2e-18], rms: 1e-9, resolution: 10, samples: 100 };
    });
    const view = new SpectrumView(context(api), "run", { channel: "error", part: "before" });
    document.body.replaceChildren(view.element);
    view.setRecord(run);
    document.querySelector<HTMLButtonElement>("#run-psd")!.click();
    await settle();
    expect(api.sent.at(-1)).toMatchObject({ url: "/api/runs/17/psd", query: { channel: "error", part: "before" } });
    const channel = document.querySelector<HTMLSelectElement>("#run-psd-channel")!;
    expect([...channel.options].map((o) => o.value)).toEqual(["position", "command", "error"]);
    expect(view.plot!.axes[1].label).toBe("PSD [nm²/Hz]");
    expect(Array.from(view.plot!.data[1] as number[])).toEqual([1, 2]);
    expect(document.querySelector("#run-psd-summary")!.textContent).toMatch(/^error, at rest \(before the trigger\): rms 1 nm/);
    channel.value = "command";
    channel.dispatchEvent(new Event("change"));
    await settle();
    expect(api.sent.at(-1)).toMatchObject({ query: { channel: "command", part: "before" } });
    expect(document.querySelector("#run-psd-status")!.textContent).toBe("No spectrum of run 17: segment: 8 samples before: a spectrum needs at least 16");
    expect(view.plot).toBeNull(); // not the other channel's, under this one's name
    const part = document.querySelector<HTMLSelectElement>("#run-psd-part")!;
    part.value = "all";
    part.dispatchEvent(new Event("change"));
    await settle();
    expect(api.sent.at(-1)).toMatchObject({ query: { channel: "command", part: "all" } });
    expect(document.querySelector("#run-psd-summary")!.textContent).toMatch(/^command, all samples/);
  });
});
