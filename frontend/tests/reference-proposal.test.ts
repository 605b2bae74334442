// "Use for the reference model": an identification's plant mode goes into the controller's form as pending
// values, the loop they make on the measured plant is predicted beside the measured one, and only the
// operator's apply sends them (the service's usual retune, which checks the sampled loop).
import { beforeAll, describe, expect, it } from "vitest";
import { Api } from "../src/api/client";
import { Context } from "../src/context";
import { ControllerPanel } from "../src/panels/controller";
import { IdentifyPanel } from "../src/panels/identify";
import type { Catalog, RigStatus } from "../src/api/types";
import { identification, result } from "./identify-fixture";
import { hasPython, py } from "./python";
import "./canvas-stub";

const STATUS = {
  id: "stage",
  plant: "friction_oscillator",
  sample_rate: 2000,
  setpoint: 0,
  travel: [-9e-4, 9e-4],
  display_unit: "mm",
  inputs: ["u"],
  input_units: ["m"],
  armed: true,
  tripped: false,
  trip: null,
  controller: { name: "mrc", params: { zeta_m: null, omega_m: null, k_mp: 2 } },
  controllers: ["mrc", "mrzv"],
  plant_params: {},
  model_params: {},
  param_history: { undo: 0, redo: 0 },
} as unknown as RigStatus;

const margins = (pm: number) => ({ gain_margin_db: 12.5, phase_margin_deg: pm, crossover_hz: 80, modulus_margin: 0.6 });
const loop = (pm: number) => ({ loop_gain: result().loop_gain, sensitivity: result().sensitivity, closed_loop: result().closed_loop, margins: margins(pm) });
const PLANT_FIT = identification({
  id: 5,
  rig: "stage",
  result: result({ fit: { of: "plant", dc_gain: 1, delay: 0, error: 0.01, modes: [{ omega_n: 101.234, zeta: 0.05123, gain: 1, rate: null }] } }),
});

class FakeApi extends Api {
  sent: { method: string; url: string; body: unknown }[] = [];
  params: Record<string, unknown> = { ...STATUS.controller.params };
  override async request(method: string, url: string, body?: unknown): Promise<unknown> {
    this.sent.push({ method, url, body });
    if (url === "/api/rigs/stage") return { ...STATUS, controller: { name: "mrc", params: this.params } };
    if (url === "/api/identifications") return [PLANT_FIT];
    if (url.endsWith("/paramsets")) return [];
    if (url === "/api/analysis/linearize") return { stable: true, discrete_stable: true, max_discrete_pole_magnitude: 0.99 };
    if (url === "/api/identifications/5/predict") return { frequencies: result().frequencies, coherence: result().coherence, controller: (body as { controller: unknown }).controller, current: loop(30), candidate: loop(52.3) };
    if (method === "patch") {
      this.params = { ...this.params, ...(body as { params: Record<string, unknown> }).params };
      return { new: { name: "mrc", params: this.params } };
    }
    return null;
  }
}

const settle = async () => {
  for (let i = 0; i < 10; i++) await new Promise((r) => setTimeout(r, 0));
};

let catalog: Catalog;
// the real catalog (its import takes long on a busy machine)
beforeAll(() => {
  if (hasPython) catalog = JSON.parse(py("import json; from simulation.catalog import describe; print(json.dumps(describe()))"));
}, 120_000);

async function panels(status: RigStatus = STATUS) {
  const api = new FakeApi();
  const ctx = new Context(api);
  ctx.role = "operator";
  ctx.catalog = catalog;
  ctx.status = status;
  const controller = new ControllerPanel(ctx);
  const identify = new IdentifyPanel(ctx, () => {}, (params, id, mode) => controller.propose(params, id, mode));
  document.body.replaceChildren(controller.element, identify.element);
  ctx.emit("role", "operator");
  ctx.emit("rig", status);
  ctx.emit("status", status);
  await settle();
  const $ = <T extends HTMLElement = HTMLElement>(sel: string) => document.querySelector<T>(sel)!;
  return { api, ctx, $ };
}

describe.skipIf(!hasPython)("the reference model from an identification", () => {
  it("fills omega_m and zeta_m as pending, predicts the loop beside the measured one, and sends them only on apply", async () => {
    const { api, $ } = await panels();
    expect($("#ident-caption").textContent).toMatch(/^Identification #5/);
    const button = $<HTMLButtonElement>("#ident-reference");
    expect(button.disabled).toBe(false);
    button.click();
    await settle();
    expect($("#ident-reference-status").textContent).toMatch(/^Proposed to mrc from identification #5's plant mode: ω_m = 101.23 rad\/s \(16.11 Hz\), ζ_m = 0.05123\. Not applied/);
    expect($<HTMLInputElement>("#param-omega_m").value).toBe("101.23");
    expect($<HTMLInputElement>("#param-zeta_m").value).toBe("0.05123");
    const pending = [...document.querySelectorAll<HTMLElement>(".field.pending")].map((e) => e.dataset.field);
    expect(pending.sort()).toEqual(["omega_m", "zeta_m"]);
    expect(api.sent.filter((r) => r.method === "patch")).toEqual([]);
    // the candidate is the running parameters with the proposed ones laid over them
    const predict = api.sent.find((r) => r.url === "/api/identifications/5/predict")!;
    expect(predict.body).toEqual({ controller: { name: "mrc", params: { zeta_m: 0.05123, omega_m: 101.23, k_mp: 2 } } });
    const cell = (key: string, col: string) => $(`#params-prediction-margins [data-key="${key}"] [data-col="${col}"]`).textContent;
    expect([cell("phase_margin_deg", "current"), cell("phase_margin_deg", "candidate")]).toEqual(["30.0°", "52.3°"]);
    expect(cell("crossover_hz", "candidate")).toBe("80 Hz");
    expect($("#params-proposal-text").textContent).toMatch(/^Proposed from identification #5 \(its plant's dominant mode: ω_n = 101.23 rad\/s = 16.11 Hz, ζ = 0.05123\): omega_m = 101.23 rad\/s, zeta_m = 0.05123\. Not applied yet/);

    $<HTMLButtonElement>("#params-apply-proposed").click();
    await settle();
    const patches = api.sent.filter((r) => r.method === "patch");
    expect(patches).toEqual([{ method: "patch", url: "/api/rigs/stage/controller/params", body: { params: { omega_m: 101.23, zeta_m: 0.05123 }, force: false } }]);
    expect(document.querySelectorAll(".field.pending").length).toBe(0);
    expect($("#params-proposal").hidden).toBe(true);
  });

  it("discards the proposal: the fields show the rig's values again and nothing is sent", async () => {
    const { api, $ } = await panels();
    $<HTMLButtonElement>("#ident-reference").click();
    await settle();
    $<HTMLButtonElement>("#params-discard-proposed").click();
    expect($<HTMLInputElement>("#param-k_mp").value).toBe("2");
    expect(document.querySelectorAll(".field.pending").length).toBe(0);
    expect($("#controller-status").textContent).toBe("Proposed values discarded.");
    expect(api.sent.filter((r) => r.method === "patch")).toEqual([]);
  });

  it("says why not for a controller whose reference model has no omega_m and zeta_m", async () => {
    const { $ } = await panels({ ...STATUS, plant: "piezo_cruciform", controller: { name: "mrzv", params: {} }, controllers: ["mrzv"] } as unknown as RigStatus);
    expect($<HTMLButtonElement>("#ident-reference").disabled).toBe(true);
    expect($("#ident-reference-status").textContent).toMatch(/^No reference model from identification #5: the controller mrzv has no reference-model mode to set/);
  });
});
