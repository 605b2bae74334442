// A small identification answer, in the service's shape (values taken from a piezo-x multisine at the set
// point, thinned to five frequencies), for the identification tests.
import type { components } from "../src/api/schema";

type Result = components["schemas"]["IdentifyResult"];
type Identification = components["schemas"]["IdentificationOut"];

const bode = (magnitude_db: (number | null)[], phase_deg: (number | null)[]) => ({ magnitude_db, phase_deg });

export function result(over: Partial<Result> = {}): Result {
  return {
    frequencies: [10, 90, 496, 844, 1712],
    plant: bode([3.1, 3.0, 4.2, -6.0, -12.0], [-0.3, -2.7, -20, -95, -170]),
    closed_loop: bode([0, -0.01, 1.5, -3, -20], [-2.3, -20, -100, -160, -250]),
    loop_gain: bode([17.6, 1.98, 10.6, -16.7, -3.0], [-83.7, -47.2, -132.8, -175.0, -190.0]),
    sensitivity: bode([-17.8, -5, -8, 0.3, 2], [76, 40, 20, 5, 1]),
    coherence: [1, 0.95, 0.5, null, 0.99],
    fit: {
      of: "closed_loop",
      dc_gain: 1.0003,
      delay: 1.2923e-4,
      error: 0.0038,
      modes: [
        { omega_n: 3276.67, zeta: 0.0958, gain: 0.00994, rate: -1.98e-6 },
        { omega_n: null, zeta: null, gain: 0.5, rate: 0.012 },
      ],
    },
    parameters: null,
    fitted: bode([0.001, -0.02, 1.4, -3.1, -19], [-2.2, -19, -99, -161, -249]),
    nominal: { plant: bode([3.1, 3.05, 4, -6.2, -12.5], [0, -2, -19, -96, -171]), closed_loop: bode([-0.002, -0.01, 1.6, -2.9, -21], [-2, -21, -101, -159, -251]) },
    margins: { gain_margin_db: 2.986, phase_margin_deg: 6.211, crossover_hz: 598.97, modulus_margin: 0.1111 },
    tripped: false,
    units: { frequencies: "Hz", magnitude_db: "dB", phase_deg: "deg", coherence: "1", plant: "m/m", closed_loop: "m/m" },
    ...over,
  };
}

export function identification(over: Partial<Identification> = {}): Identification {
  return {
    id: 7,
    rig: "piezo-x",
    who: "operator@127.0.0.1",
    status: "completed",
    message: null,
    spec: { excitation: { kind: "multisine", injection: "setpoint", amplitude: 5e-7, f_min: 10, f_max: 2000, duration: 4, periods: 8, points: 30 }, fit: { modes: "auto", of: null }, points: 200 },
    controller: { name: "mrzv", params: {} },
    created: "2026-12-18T03:11:20Z",
    finished: "2026-12-18T03:11:27Z",
    progress: { fraction: 1, played: 40000, total: 40000, phase: "done", cancelling: false },
    result: result(),
    sample_rate: 10000,
    samples: 40000,
    links: { self: "/api/identifications/7", csv: "/api/identifications/7/data.csv", mat: "/api/identifications/7/data.mat" },
    ...over,
  };
}
