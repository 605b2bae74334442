import { describe, expect, it } from "vitest";
import { bodeView, marginMarks, readoutAt, readoutText } from "../src/identify/bode-data";
import { result } from "./identify-fixture";

describe("Bode data of an identification", () => {
  it("splits the measured curve at coherence 0.9: poor points (and their neighbours, to join the lines) go grey", () => {
    const v = bodeView(result(), "closed_loop");
    expect(v.frequency).toEqual([10, 90, 496, 844, 1712]);
    const [good, poor] = v.curves;
    expect(good.key).toBe("measured");
    // coherence [1, 0.95, 0.5, null, 0.99]: 496 Hz is poor, 844 Hz has none (poor too)
    expect(good.magnitude).toEqual([0, -0.01, null, null, -20]);
    expect(poor.key).toBe("poor");
    expect(poor.magnitude).toEqual([null, -0.01, 1.5, -3, -20]);
    expect(poor.phase).toEqual([null, -20, -100, -160, -250]);
    expect(v.measured.magnitude).toEqual([0, -0.01, 1.5, -3, -20]);
  });

  it("overlays the fit only on the response it is of, and the nominal on the plant and the closed loop", () => {
    const keys = (r: Parameters<typeof bodeView>[1]) => bodeView(result(), r).curves.map((c) => c.key);
    expect(keys("closed_loop")).toEqual(["measured", "poor", "fitted", "nominal"]);
    expect(keys("plant")).toEqual(["measured", "poor", "nominal"]);
    expect(keys("loop_gain")).toEqual(["measured", "poor"]);
    expect(keys("sensitivity")).toEqual(["measured", "poor"]);
    const plantFit = result({ fit: { ...result().fit, of: "plant" } });
    expect(bodeView(plantFit, "plant").curves.map((c) => c.key)).toEqual(["measured", "poor", "fitted", "nominal"]);
    const v = bodeView(result(), "closed_loop");
    expect(v.curves[2].magnitude).toEqual(result().fitted.magnitude_db);
    expect(v.curves[2].label).toBe("fitted model (2 modes)");
    expect(v.curves[3].phase).toEqual(result().nominal.closed_loop.phase_deg);
  });

  it("names the response's unit (m/m, m/V); loop gain and sensitivity are dimensionless", () => {
    expect(bodeView(result(), "plant").unit).toBe("m/m");
    expect(bodeView(result({ units: { plant: "m/V", closed_loop: "m/m" } }), "plant").unit).toBe("m/V");
    expect(bodeView(result(), "loop_gain").unit).toBe("");
    expect(bodeView(result(), "sensitivity").symbol).toBe("S");
  });

  it("leaves out rows without a usable frequency and sorts by frequency", () => {
    const r = result({ frequencies: [90, null, 10, 844, 1712], coherence: [0.95, 1, 1, 1, 1] });
    const v = bodeView(r, "closed_loop");
    expect(v.frequency).toEqual([10, 90, 844, 1712]);
    expect(v.measured.magnitude).toEqual([1.5, 0, -3, -20]);
    expect(v.coherence).toEqual([1, 0.95, 1, 1]);
  });

  it("places the margins on the loop gain: the phase at the crossover, and the phase crossover", () => {
    const v = bodeView(result(), "loop_gain");
    expect(bodeView(result(), "closed_loop").margins).toBeNull();
    const m = v.margins!;
    // 598.97 Hz lies between 496 Hz (-132.8°) and 844 Hz (-175°), 0.355 of the way in log f
    expect(m.crossover!.frequency).toBe(598.97);
    expect(m.crossover!.phase).toBeCloseTo(-147.78, 1);
    expect(m.crossover!.reference).toBe(-180);
    expect(m.crossover!.margin).toBe(6.211);
    // ∠L passes -180° a third of the way (in phase) from 844 Hz (-175°) to 1712 Hz (-190°)
    expect(m.phaseCrossover!.frequency).toBeCloseTo(844 * (1712 / 844) ** (1 / 3), 6);
    expect(m.phaseCrossover!.magnitude).toBeCloseTo(-16.7 + 13.7 / 3, 6);
    expect(m.phaseCrossover!.margin).toBe(2.986);
  });

  it("of several phase crossovers, marks the one whose |L| is the gain margin", () => {
    const f = [100, 200, 300, 400];
    const m = marginMarks(f, { magnitude: [-10, -10, -3, -3], phase: [-170, -190, -170, -190] }, { gain_margin_db: 3, phase_margin_deg: null, crossover_hz: null, modulus_margin: null });
    expect(m.crossover).toBeNull();
    expect(m.phaseCrossover!.frequency).toBeGreaterThan(300);
    expect(m.phaseCrossover!.magnitude).toBeCloseTo(-3, 9);
    // phases that wrapped (-540° is -180° too)
    const w = marginMarks(f, { magnitude: [0, -6, -6, -6], phase: [-500, -530, -550, -560] }, { gain_margin_db: 6, phase_margin_deg: 10, crossover_hz: 100, modulus_margin: null });
    expect(w.phaseCrossover!.reference).toBe(-540);
    expect(w.crossover!.reference).toBe(-540);
    // no gain margin from the service: nothing is marked
    expect(marginMarks(f, { magnitude: [0, 0, 0, 0], phase: [-170, -190, -170, -190] }, { gain_margin_db: null, phase_margin_deg: null, crossover_hz: null, modulus_margin: null }).phaseCrossover).toBeNull();
  });

  it("reads out frequency, magnitude, phase and coherence at the cursor, with the fitted and nominal values", () => {
    const v = bodeView(result(), "closed_loop");
    const r = readoutAt(v, 4)!;
    expect(r).toMatchObject({ frequency: 1712, coherence: 0.99, poor: false });
    expect(r.rows.map((x) => [x.key, x.magnitude, x.phase])).toEqual([
      ["measured", -20, -250],
      ["fitted", -19, -249],
      ["nominal", -21, -251],
    ]);
    expect(readoutText(v, r)).toBe("f = 1.712 kHz: |T| = -20.00 dB, ∠T = -250.0°, coherence 0.99 — fitted: -19.00 dB, -249.0°; nominal: -21.00 dB, -251.0°");
    // a poor point says so; a missing coherence is a dash
    expect(readoutText(v, readoutAt(v, 2)!)).toMatch(/^f = 496 Hz: \|T\| = 1\.50 dB, ∠T = -100\.0°, coherence 0\.5 \(below 0\.9: not to be trusted\)/);
    expect(readoutText(v, readoutAt(v, 3)!)).toMatch(/coherence – \(below 0\.9/);
    expect(readoutAt(v, null)).toBeNull();
    expect(readoutAt(v, 5)).toBeNull();
    const loop = bodeView(result(), "loop_gain");
    expect(readoutText(loop, readoutAt(loop, 0)!)).toBe("f = 10 Hz: |L| = 17.60 dB, ∠L = -83.7°, coherence 1");
  });
});
