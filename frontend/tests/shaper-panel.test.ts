import { describe, expect, it } from "vitest";
import { Api, ApiError } from "../src/api/client";
import { Context } from "../src/context";
import type { CapturePanel } from "../src/panels/captures";
import { ShaperPanel } from "../src/panels/shaper";
import type { CaptureFull } from "../src/types";

// happy-dom has no 2D canvas: the charts draw on a context and paths whose methods do nothing
const inert = () =>
  new Proxy({} as Record<string | symbol, unknown>, {
    get: (t, k) => (k in t ? t[k] : () => ({ width: 0 })),
    set: (t, k, v) => ((t[k] = v), true),
  });
HTMLCanvasElement.prototype.getContext = inert as never;
(globalThis as Record<string, unknown>).Path2D = function Path2D() {
  return inert();
};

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

function panel(api: FakeApi): { shaper: ShaperPanel; root: HTMLElement } {
  const latest = { metrics: { overshoot_percent: 20, peak_time: 0.025, settling_time: null, steady_state_error: null, rmse: null } } as unknown as CaptureFull;
  const shaper = new ShaperPanel(new Context(api), { latest } as CapturePanel);
  document.body.replaceChildren(shaper.element);
  return { shaper, root: shaper.element };
}

const settle = () => new Promise((r) => setTimeout(r, 0));

describe("shaper panel", () => {
  it("designs from the last capture through the service and shows the impulses", async () => {
    const api = new FakeApi(() => DESIGN);
    const { shaper, root } = panel(api);
    shaper.fromLastCapture();
    await settle();
    expect(api.sent).toEqual([{ method: "post", url: "/api/shapers/design", body: { kind: "zv", source: "step", overshoot: 0.2, peak_time: 0.025 } }]);
    expect(root.querySelectorAll("#shaper-impulses tbody tr").length).toBe(2);
    expect(root.querySelector("#shaper-residual")?.textContent).toMatch(/< 0\.01 % at the design frequency, 16 % with a ±10 %/);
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
});
