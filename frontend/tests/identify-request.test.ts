import { describe, expect, it } from "vitest";
import { amplitudeUnit, buildRequest, defaultAmplitude, defaultForm, fieldsFor, type IdentifyForm } from "../src/identify/request";

const PIEZO = { input_units: ["m"], display_unit: "um" as const, travel: [-5e-6, 5e-6] as [number, number], setpoint: 0, sample_rate: 10_000 };
const SOLENOID = { input_units: ["V", "V"], display_unit: "mm" as const, travel: [-1.5e-3, 1.5e-3] as [number, number], setpoint: -0.65e-3, sample_rate: 10_000 };
const rig = (s: typeof PIEZO | typeof SOLENOID, form: IdentifyForm) => ({ sampleRate: s.sample_rate, amplitude: amplitudeUnit(s, form.injection) });

describe("the identification form's request", () => {
  it("gives the amplitude in the injection point's unit: the display unit at the set point, the plant input's at the plant input", () => {
    expect(amplitudeUnit(PIEZO, "setpoint")).toEqual({ si: "m", label: "µm", factor: 1e6 });
    expect(amplitudeUnit(SOLENOID, "setpoint")).toEqual({ si: "m", label: "mm", factor: 1e3 });
    // the piezo's drive is input-referred (m): shown in its display unit too
    expect(amplitudeUnit(PIEZO, "plant_input")).toEqual({ si: "m", label: "µm", factor: 1e6 });
    expect(amplitudeUnit(SOLENOID, "plant_input")).toEqual({ si: "V", label: "V", factor: 1 });
  });

  it("starts from a tenth of the room to the nearer end of the travel (one unit at a voltage input)", () => {
    expect(defaultAmplitude(PIEZO, "setpoint")).toBe(5e-7);
    expect(defaultAmplitude(SOLENOID, "setpoint")).toBe(9e-5); // 0.85 mm of room below the set point
    expect(defaultAmplitude(SOLENOID, "plant_input")).toBe(1);
    const f = defaultForm(PIEZO);
    expect(f).toMatchObject({ kind: "multisine", injection: "setpoint", amplitude: "0.5", fMin: "10", fMax: "2000", duration: "4", modes: "auto", of: "" });
    expect(defaultForm(SOLENOID).amplitude).toBe("0.09");
  });

  it("turns the form into the service's body, in SI units", () => {
    const form = { ...defaultForm(PIEZO), periods: "8" };
    expect(buildRequest(form, rig(PIEZO, form))).toEqual({
      body: {
        excitation: { kind: "multisine", injection: "setpoint", amplitude: 5e-7, f_min: 10, f_max: 2000, duration: 4, periods: 8, points: 30 },
        fit: { modes: "auto", of: null, parameters: [] },
        points: 200,
      },
    });
    const volts: IdentifyForm = { ...form, kind: "chirp", injection: "plant_input", amplitude: "0.2", periods: "2", modes: "3", of: "plant", reported: "150" };
    expect(buildRequest(volts, rig(SOLENOID, volts)).body).toEqual({
      excitation: { kind: "chirp", injection: "plant_input", amplitude: 0.2, f_min: 10, f_max: 2000, duration: 4, periods: 2, points: 30 },
      fit: { modes: 3, of: "plant", parameters: [] },
      points: 150,
    });
  });

  it("sends only the fields a kind uses (the others at the service's defaults)", () => {
    expect(fieldsFor("stepped_sine")).toEqual({ periods: false, points: true, reported: false });
    expect(fieldsFor("prbs")).toEqual({ periods: true, points: false, reported: true });
    const form: IdentifyForm = { ...defaultForm(PIEZO), kind: "stepped_sine", points: "12", periods: "junk", reported: "junk" };
    expect(buildRequest(form, rig(PIEZO, form)).body?.excitation).toMatchObject({ kind: "stepped_sine", points: 12, periods: 4 });
    expect(buildRequest(form, rig(PIEZO, form)).body?.points).toBe(200);
  });

  it("sends the plant parameters to fit as a list of names, and refuses what is not one", () => {
    const form: IdentifyForm = { ...defaultForm(PIEZO), parameters: " coulomb, omega_n zeta " };
    expect(buildRequest(form, rig(PIEZO, form)).body?.fit?.parameters).toEqual(["coulomb", "omega_n", "zeta"]);
    const bad: IdentifyForm = { ...defaultForm(PIEZO), parameters: "coulomb, 2x" };
    expect(buildRequest(bad, rig(PIEZO, bad)).errors).toEqual({ "fit.parameters": "parameter names separated by commas" });
    const twice: IdentifyForm = { ...defaultForm(PIEZO), parameters: "zeta, zeta" };
    expect(buildRequest(twice, rig(PIEZO, twice)).errors).toEqual({ "fit.parameters": "name each parameter once" });
  });

  it("names the fields it cannot send, keyed like the service's 422", () => {
    const form: IdentifyForm = { ...defaultForm(PIEZO), amplitude: "0.5x", fMax: "6000", duration: "0", periods: "1", modes: "9" };
    expect(buildRequest(form, rig(PIEZO, form)).errors).toEqual({
      "excitation.amplitude": "not a number",
      "excitation.f_max": "at most the Nyquist frequency 5 kHz",
      "excitation.duration": "must be > 0",
      "excitation.periods": "at least 2",
      "fit.modes": "at most 8",
    });
    const band: IdentifyForm = { ...defaultForm(PIEZO), fMin: "2000", fMax: "100", amplitude: "" };
    expect(buildRequest(band, rig(PIEZO, band)).errors).toEqual({ "excitation.amplitude": "a value is required", "excitation.f_min": "must be below the highest frequency" });
    const chirp: IdentifyForm = { ...defaultForm(PIEZO), kind: "chirp", periods: "1", reported: "2.5" };
    expect(buildRequest(chirp, rig(PIEZO, chirp)).errors).toEqual({ points: "a whole number" });
  });
});
