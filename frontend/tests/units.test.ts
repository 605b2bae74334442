import { describe, expect, it } from "vitest";
import { axisTicks, fmt, fmtLength, fmtSI, fmtTime, humanise, inUnit, logAxisTicks, fmtDb, fmtDeg } from "../src/units";

describe("engineering format with units fit to the magnitude", () => {
  it("never prints e-154 or a tiny value in a coarse unit: below the resolution is 0 in the finest unit", () => {
    expect(fmtLength(5.698e-160)).toBe("0 nm"); // the position card showed 5.698e-154 µm
    expect(fmtLength(-9.512e-11)).toBe("0 nm"); // and -9.512e-5 µm
    expect(inUnit(5.698e-160, "um")).toBe("0");
  });
  it("fits nm, µm, mm and m to the magnitude", () => {
    expect(fmtLength(2e-6)).toBe("2 µm");
    expect(fmtLength(-1.16e-3)).toBe("-1.16 mm");
    expect(fmtLength(3.624e-6)).toBe("3.624 µm");
    expect(fmtLength(140e-6)).toBe("140 µm");
    expect(fmtLength(12.5e-9)).toBe("12.5 nm");
    expect(fmtLength(0.3)).toBe("300 mm");
    expect(fmtLength(1.5)).toBe("1.5 m");
  });
  it("uses SI prefixes for other units, and times from ns to s", () => {
    expect(fmtSI(0.012, "V")).toBe("12 mV");
    expect(fmtSI(4.07, "V")).toBe("4.07 V");
    expect(fmtSI(10_000, "Hz")).toBe("10 kHz");
    expect(fmtTime(0.0314)).toBe("31.4 ms");
    expect(fmtTime(1.1e-4)).toBe("110 µs");
    expect(fmtTime(2)).toBe("2 s");
  });
  it("dimensionless numbers use exponents that are multiples of 3", () => {
    expect(fmt(19350)).toBe("19350");
    expect(fmt(1.935e6)).toBe("1.935e6");
    expect(fmt(2.5e-5)).toBe("25e-6");
    expect(fmt(0.99951, 6)).toBe("0.99951");
  });
  it("axis ticks of a micrometre control signal are readable, not a row of 0", () => {
    const t = axisTicks([-2e-7, 0, 2e-7, 4e-7, 6e-7], "m");
    expect(t.label).toBe("nm");
    expect(t.values).toEqual(["-200", "0", "200", "400", "600"]);
    const v = axisTicks([0, 0.5e-6, 1e-6, 1.5e-6], "m");
    expect(v.label).toBe("µm");
    expect(v.values).toEqual(["0.0", "0.5", "1.0", "1.5"]);
    expect(new Set(axisTicks([1e-9, 1.5e-9, 2e-9], "m").values).size).toBe(3);
  });
});

describe("service messages in the operator's units", () => {
  it("rewrites metres in a message so it never mixes m and µm", () => {
    expect(humanise("the set point was moved by someone else (2e-06 m)")).toBe("the set point was moved by someone else (2 µm)");
    expect(humanise("position: must lie within the travel [-0.001, 0.0012] m")).toBe("position: must lie within the travel [-1 mm, 1.2 mm]");
    expect(humanise("k must be > 0")).toBe("k must be > 0");
  });
});

describe("levels and angles", () => {
  it("dB to 0.01 dB and degrees to 0.1°, never -0", () => {
    expect(fmtDb(-3.0103)).toBe("-3.01 dB");
    expect(fmtDb(-0.0004)).toBe("0.00 dB");
    expect(fmtDb(null)).toBe("–");
    expect(fmtDeg(-179.96)).toBe("-180.0°");
    expect(fmtDeg(-0.02)).toBe("0.0°");
  });
});

describe("log axis ticks", () => {
  it("a log axis labels 1, 2 and 5 of each decade, every tick when it spans less than a decade", () => {
    expect(logAxisTicks([10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 200, 300, 1000, 2000, 5000])).toEqual(["10", "20", "", "", "50", "", "", "", "", "100", "200", "", "1000", "2000", "5000"]);
    expect(logAxisTicks([100, 200, 300, 400])).toEqual(["100", "200", "300", "400"]);
    expect(logAxisTicks([0.5, 1, 2, 3])).toEqual(["0.5", "1", "2", "3"]);
  });
});
