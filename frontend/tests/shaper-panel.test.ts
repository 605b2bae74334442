import { describe, expect, it } from "vitest";
import { Api, ApiError } from "../src/api/client";
import { Context } from "../src/context";
import type { CapturePanel } from "../src/panels/captures";
import { ShaperPanel } from "../src/panels/shaper";
import type { CaptureFull } from "../src/api/types";
import "./canvas-stub";

/** An Api that records the requests and answers from ``reply`` (a thrown ApiError becomes a refusal). */
class FakeApi extends Api {
  sent: { method: string; url: string; body: unknown }[] = [];
  constructor(private reply: (url: string, body: unknown) => unknown) {
    super();
  }
  override async request(method: string, url: string, body?: unknown): Promise<unknown> {
    this.sent.push({ method, url, body });
    return this.reply(url, body);
  }
}

const DESIGN = {
  kind: "zv",
  omega_n: 100,
  zeta: 0.03,
  modes: [{ omega_n: 100, zeta: 0.03 }],
  times: [0, 0.0314],
  amplitudes: [0.5236, 0.4764],
  residual: 0,
  ratio: [0.9, 1, 1.1],
  sensitivity: [0.15, 0, 0.16],
};

const STATUS = {
  id: "solenoid-x",
  plant: "dual_solenoid",
  plant_params: {},
  model_params: {},
  sample_rate: 10000,
  setpoint: 0,
  travel: [-0.001, 0.001],
  display_unit: "mm",
  controller: { name: "zvb", params: { k: 7500 } },
  controllers: ["zvb"],
};
const CATALOG = { plants: { dual_solenoid: { controllers: { zvb: { schema: { properties: { impulse_times: {}, impulse_amplitudes: {} } } } } } } };
const capture = (id: number, name: string) =>
  ({ id, rig: "solenoid-x", controller: { name, params: {} }, metrics: { overshoot_percent: 20, peak_time: 0.025, settling_time: 0.05, steady_state_error: null, rmse: null } }) as unknown as CaptureFull;

function panel(api: FakeApi): { shaper: ShaperPanel; root: HTMLElement; ctx: Context } {
  const ctx = new Context(api);
  ctx.status = STATUS as never;
  ctx.catalog = CATALOG as never;
  const captures = { captures: [capture(1, "on_off"), capture(2, "mrzvb")] } as unknown as CapturePanel;
  const shaper = new ShaperPanel(ctx, captures);
  document.body.replaceChildren(shaper.element);
  ctx.emit("capture", captures.captures[1]);
  return { shaper, root: shaper.element, ctx };
}

const settle = () => new Promise((r) => setTimeout(r, 0));
const pick = (root: HTMLElement, id: string) => {
  const select = root.querySelector<HTMLSelectElement>("#shaper-capture")!;
  select.value = id;
  select.dispatchEvent(new Event("change"));
};

describe("shaper panel", () => {
  it("designs from the capture the operator picks (none is picked for them), and applies only after a preview", async () => {
    const api = new FakeApi((url) => (url === "/api/simulations" ? { stable: true, metrics: { overshoot_percent: 0.5, peak_time: 0.03, settling_time: 0.04 }, traces: { t: [0, 0.01], position: [0, 0.0003], command: [0, 0.0003] } } : DESIGN));
    const { root } = panel(api);
    const options = [...root.querySelectorAll<HTMLOptionElement>("#shaper-capture option")].map((o) => o.value);
    expect(options).toEqual(["", "2", "1"]);
    expect(root.querySelector<HTMLSelectElement>("#shaper-capture")!.value).toBe("");
    expect(api.sent).toEqual([]);
    pick(root, "1");
    await settle();
    expect(api.sent).toEqual([{ method: "post", url: "/api/shapers/design", body: { kind: "zv", source: "capture", rig: "solenoid-x", capture: 1 } }]);
    expect(root.querySelectorAll("#shaper-impulses tbody tr").length).toBe(2);
    expect(root.querySelector("#shaper-residual")?.textContent).toMatch(/< 0\.01 % at the design frequency, 16 % with a ±10 %/);
    const apply = root.querySelector<HTMLButtonElement>("#shaper-apply")!;
    expect(apply.disabled).toBe(true);
    expect(root.querySelector("#shaper-apply-why")?.textContent).toMatch(/Preview the predicted step first/);
    root.querySelector<HTMLButtonElement>("#shaper-preview")!.click();
    await settle();
    await settle();
    const sim = api.sent.at(-1)!;
    expect(sim.url).toBe("/api/simulations");
    expect((sim.body as { controller: { params: Record<string, unknown> } }).controller.params).toMatchObject({ k: 7500, impulse_times: [0, 0.0314], impulse_amplitudes: [0.5236, 0.4764] });
    expect(root.querySelector("#shaper-preview-text")?.textContent).toMatch(/Predicted step .* overshoot 0\.5 %/);
    expect(apply.disabled).toBe(false);
  });

  it("shows the service's refusal of a shaped capture, naming it, and offers nothing to apply", async () => {
    const api = new FakeApi(() => {
      throw new ApiError(409, "capture: capture 2 is a step shaped by mrzvb", { capture: "capture 2 is a step shaped by mrzvb (2 impulses): its overshoot is the shaped loop's, not the plant's" });
    });
    const { root } = panel(api);
    pick(root, "2");
    await settle();
    expect(root.querySelector("#shaper-step-error")?.textContent).toMatch(/capture: capture 2 is a step shaped by mrzvb/);
    expect(root.querySelector<HTMLButtonElement>("#shaper-apply")!.disabled).toBe(true);
    expect(root.querySelector<HTMLButtonElement>("#shaper-preview")!.disabled).toBe(true);
  });

  it("shows the service's 422 on the step fields", async () => {
    const api = new FakeApi(() => {
      throw new ApiError(422, "overshoot: must be < 1", { overshoot: "Input should be less than 1" });
    });
    const { root } = panel(api);
    const input = root.querySelector<HTMLInputElement>("#shaper-overshoot")!;
    root.querySelector<HTMLInputElement>("#shaper-peak")!.value = "25";
    input.value = "120";
    input.dispatchEvent(new Event("input"));
    await settle();
    expect(root.querySelector("#shaper-step-error")?.textContent).toBe("overshoot: Input should be less than 1");
    expect(root.querySelector<HTMLButtonElement>("#shaper-apply")!.disabled).toBe(true);
  });

  it("takes a design handed over from an identification; a change of kind designs again from it", async () => {
    const api = new FakeApi(() => ({ ...DESIGN, kind: "zvd", times: [0, 0.0314, 0.0628], amplitudes: [0.27, 0.5, 0.23] }));
    const { shaper, root, ctx } = panel(api);
    shaper.adopt({ ...DESIGN, kind: "ei" } as never, 7);
    expect(api.sent).toEqual([]);
    const radio = root.querySelector<HTMLInputElement>("#shaper-from-identification")!;
    expect(radio.checked).toBe(true);
    expect(radio.closest("label")!.hidden).toBe(false);
    expect(radio.closest("label")!.textContent).toBe(" from identification #7 (its fitted closed-loop modes)");
    expect(root.querySelector<HTMLSelectElement>("#shaper-kind")!.value).toBe("ei");
    expect(root.querySelectorAll("#shaper-impulses tbody tr").length).toBe(2);
    expect(root.querySelector("#shaper-apply-why")?.textContent).toMatch(/Preview the predicted step first/);
    const kind = root.querySelector<HTMLSelectElement>("#shaper-kind")!;
    kind.value = "zvd";
    kind.dispatchEvent(new Event("change"));
    await settle();
    expect(api.sent).toEqual([{ method: "post", url: "/api/shapers/design", body: { kind: "zvd", source: "identification", identification: 7 } }]);
    expect(root.querySelectorAll("#shaper-impulses tbody tr").length).toBe(3);
    // another rig: the identification is no source any more
    ctx.emit("rig", { ...STATUS, id: "piezo-x" } as never);
    expect(radio.closest("label")!.hidden).toBe(true);
    expect(root.querySelector<HTMLInputElement>("#shaper-from-capture")!.checked).toBe(true);
  });
});
