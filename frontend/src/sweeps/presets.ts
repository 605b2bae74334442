// Ready-made sweep specs (docs/sweeps.md) to start the editor from: the thesis's Table 5.2 PI grid on the
// piezo stage and a Monte Carlo over the Coulomb friction of the friction oscillator.

export interface SweepPreset {
  id: string;
  title: string;
  spec: Record<string, unknown>;
}

export const PRESETS: SweepPreset[] = [
  {
    id: "table-5-2",
    title: "Table 5.2: PI gains on the piezo stage (1 µm step, RMSE)",
    spec: {
      base: {
        plant: { model: "piezo_cruciform" },
        controller: { name: "pi", params: {} },
        setpoint: 1e-6,
        duration: 0.2,
      },
      grid: {
        "controller.params.kp": [-0.5, 0.1, 0.3, 0.5, 5],
        "controller.params.ki": [125, 333, 1000, 3000],
      },
      metrics: ["rmse", "overshoot_percent", "settling_time"],
    },
  },
  {
    id: "friction-mc",
    title: "Monte Carlo: Coulomb friction 0.72–1.3 m/s² on the friction oscillator (MRZV, 1 mm)",
    spec: {
      base: {
        plant: { model: "friction_oscillator" },
        controller: { name: "mrzv", params: { k_mp: 1.0 } },
        setpoint: 1e-3,
        duration: 0.5,
        sample_rate: 10000,
      },
      random: { n: 200, seed: 1, design: "latin_hypercube", vary: { "plant.params.coulomb": { uniform: [0.72, 1.3] } } },
      metrics: ["rmse", "overshoot_percent", "settling_time", "steady_state_error"],
    },
  },
];

/** A preset's spec as the editor's text (2-space JSON). */
export function presetText(preset: SweepPreset): string {
  return JSON.stringify(preset.spec, null, 2);
}

/** The editor's text as a spec object; an Error naming the line's problem when it is not a JSON object. */
export function parseSpecText(text: string): Record<string, unknown> {
  let value: unknown;
  try {
    value = JSON.parse(text);
  } catch (e) {
    throw new Error(`not JSON: ${(e as Error).message}`);
  }
  if (value === null || typeof value !== "object" || Array.isArray(value)) throw new Error("the spec must be a JSON object");
  return value as Record<string, unknown>;
}
