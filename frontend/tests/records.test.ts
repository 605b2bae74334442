import { describe, expect, it } from "vitest";
import type { components } from "../src/api/schema";
import { dominantMode, referenceProposal } from "../src/identify/reference-model";
import { marginRows } from "../src/panels/controller";
import { replayModels } from "../src/panels/replay";
import { channelUnit, psdView } from "../src/records/psd-data";
import { modelErrorText, modelLabel, replayRows, replayTraces } from "../src/records/replay-data";
import type { JsonSchema } from "../src/api/types";
import { identification, result } from "./identify-fixture";

type Spectrum = components["schemas"]["Spectrum"];
type Replay = components["schemas"]["ReplayOut"];

const spectrum = (over: Partial<Spectrum> = {}): Spectrum => ({
  source: "capture",
  id: 3,
  channel: "error",
  channels: ["position", "command", "error"],
  part: "before",
  unit: "m^2/Hz",
  frequencies: [0, 1250, 2500, 3750, 5000],
  psd: [4e-19, 2e-19, 0, -1e-30, 1e-21],
  rms: 2.2e-8,
  resolution: 1250,
  samples: 500,
  ...over,
});

describe("PSD data", () => {
  it("keeps f > 0 and densities > 0 for the log-log chart, lengths in the finer display unit squared per Hz", () => {
    const v = psdView(spectrum(), "um");
    expect(v.frequency).toEqual([1250, 2500, 3750, 5000]);
    expect(v.unit).toBe("nm²/Hz");
    expect(v.amplitudeUnit).toBe("nm");
    // 2e-19 m²/Hz = 2e-19 * 1e18 nm²/Hz
    expect(v.density[0]).toBeCloseTo(0.2, 12);
    expect(v.density.slice(1, 3)).toEqual([null, null]);
    expect(v.density[3]).toBeCloseTo(1e-3, 15);
    expect(v.summary).toBe("error, at rest (before the trigger): rms 22 nm about the mean, 500 samples, resolution 1.25 kHz");
    expect(psdView(spectrum(), "mm").unit).toBe("µm²/Hz");
  });

  it("names other channels' units squared per Hz, a dimensionless one per Hz", () => {
    expect(channelUnit("V^2/Hz")).toBe("V");
    const volts = psdView(spectrum({ unit: "V^2/Hz", channel: "u", part: "all", rms: 0.012 }), "um");
    expect(volts.unit).toBe("V²/Hz");
    expect(volts.density[0]).toBe(2e-19);
    expect(volts.summary).toMatch(/^u, all samples: rms 12 mV/);
    expect(psdView(spectrum({ unit: "1^2/Hz" }), "um").unit).toBe("1/Hz");
  });
});

const replay = (over: Partial<Replay> = {}): Replay => ({
  source: "capture",
  id: 3,
  rig: "piezo-x",
  plant: { model: "piezo_cruciform", params: {} },
  controller: { name: "mrzv", params: {} },
  sample_rate: 10_000,
  setpoint: 1e-6,
  initial: 0,
  t: [0, 1e-4, 2e-4],
  measured: [0, 5e-7, 1.01e-6],
  simulated: [0, 4.9e-7, 1e-6],
  model_error: [0, 1e-8, 1e-8],
  rms_error: 8.2e-9,
  max_error: 1e-8,
  metrics: {
    measured: { overshoot_percent: 1.234, settling_time: 0.0021, steady_state_error: 1e-8, rmse: 2e-7 },
    simulated: { overshoot_percent: 0, settling_time: null, steady_state_error: 0, rmse: 1.9e-7 },
  },
  tripped: false,
  ...over,
});

describe("replay overlay data", () => {
  it("shows both positions in the display unit over ms from the step, the model error in the finer unit", () => {
    const tr = replayTraces(replay(), "um");
    expect(tr.t).toEqual([0, 0.1, 0.2]);
    expect(tr.measured.map((v) => Number(v.toFixed(9)))).toEqual([0, 0.5, 1.01]);
    expect(tr.simulated.map((v) => Number(v.toFixed(9)))).toEqual([0, 0.49, 1]);
    expect(tr.error.map((v) => Number(v.toFixed(9)))).toEqual([0, 10, 10]);
    expect([tr.unit, tr.errorUnit]).toEqual(["µm", "nm"]);
  });

  it("tabulates both traces' metrics side by side with units, and the model error's size", () => {
    expect(replayRows(replay())).toEqual([
      { key: "overshoot_percent", label: "overshoot [%]", measured: "1.23", simulated: "0" },
      { key: "settling_time", label: "settling time", measured: "2.1 ms", simulated: "–" },
      { key: "steady_state_error", label: "steady-state error", measured: "10 nm", simulated: "0 nm" },
      { key: "rmse", label: "RMSE against the set point", measured: "200 nm", simulated: "190 nm" },
    ]);
    expect(modelErrorText(replay())).toBe("model error (measured − simulated): rms 8.2 nm, largest 10 nm");
    expect(modelErrorText(replay({ tripped: true }))).toMatch(/diverged before the record's end$/);
  });

  it("offers the identifications that fitted plant parameters as models", () => {
    const fitted = identification({ id: 9, result: result({ parameters: { params: {}, values: { zeta_1: 0.1, gain_1: 0.8 }, uncertainty: {}, residual_rms: 1e-9 } as never }) });
    expect(replayModels([identification(), fitted])).toEqual([{ id: 9, names: ["zeta_1", "gain_1"] }]);
    expect(modelLabel(null)).toBe("nominal (the rig's model)");
    expect(modelLabel(9, ["zeta_1"])).toBe("identification #9's fit (zeta_1)");
  });
});

const MRC: JsonSchema = { properties: { zeta_m: {}, omega_m: {}, k_mp: {} } };
const plantFit = (modes: components["schemas"]["IdentifyResult"]["fit"]["modes"]) => result({ fit: { ...result().fit, of: "plant", modes } });

describe("the reference model from an identification", () => {
  it("takes the plant fit's under-damped mode of largest |gain| as omega_m and zeta_m", () => {
    const r = plantFit([
      { omega_n: 10264.0, zeta: 0.0046, gain: 0.2, rate: null },
      { omega_n: 3436.91234, zeta: 0.080123, gain: -0.77, rate: null },
      { omega_n: 900, zeta: 1.5, gain: 5, rate: null },
      { omega_n: null, zeta: null, gain: 9, rate: 0.01 },
    ]);
    expect(dominantMode(r)).toEqual({ omega_n: 3436.91234, zeta: 0.080123, gain: -0.77 });
    const p = referenceProposal(r, "mrc", MRC);
    expect(p.params).toEqual({ omega_m: 3436.9, zeta_m: 0.08012 });
  });

  it("says why not: a controller without omega_m and zeta_m, a closed-loop fit, no under-damped mode", () => {
    expect(referenceProposal(plantFit(result().fit.modes), "mrzv", { properties: { modes: {}, k_mp: {} } }).why).toMatch(/^the controller mrzv has no reference-model mode to set/);
    expect(referenceProposal(result(), "mrc", MRC).why).toMatch(/^this fit is of the closed loop T/);
    expect(referenceProposal(plantFit([{ omega_n: null, zeta: null, gain: 1, rate: 0.01 }]), "mrc", MRC).why).toMatch(/no under-damped second-order mode/);
  });

  it("tabulates today's margins beside the predicted ones with units", () => {
    const rows = marginRows(
      { gain_margin_db: 2.986, phase_margin_deg: 6.211, crossover_hz: 598.97, modulus_margin: 0.1111 },
      { gain_margin_db: null, phase_margin_deg: 45.04, crossover_hz: 1234.6, modulus_margin: 0.5 },
    );
    expect(rows.map((r) => [r.label, r.current, r.candidate])).toEqual([
      ["gain margin", "2.99 dB", "–"],
      ["phase margin", "6.2°", "45.0°"],
      ["crossover frequency", "599 Hz", "1.235 kHz"],
      ["modulus margin min |1 + L|", "0.1111", "0.5"],
    ]);
  });
});
