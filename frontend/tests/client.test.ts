import { describe, expect, it } from "vitest";
import { fillPath, parseDetail } from "../src/api/client";
import { presets } from "../src/panels/command";
import { parseTraceCsv } from "../src/panels/experiments";
import { finerUnit, fmt, fmtLength, fmtTime } from "../src/units";

describe("API client helpers", () => {
  it("names the fields of a 422", () => {
    const e = parseDetail(422, { detail: [{ loc: ["body", "params", "k_mp"], msg: "must be > -1", type: "value_error" }] });
    expect(e.fields).toEqual({ "params.k_mp": "must be > -1" });
    expect(e.message).toBe("params.k_mp: must be > -1");
    expect(parseDetail(401, { detail: "this action needs the operator token" }).message).toMatch(/operator token/);
  });

  it("fills and escapes path parameters", () => {
    expect(fillPath("/api/rigs/{rig_id}/captures/{capture_id}", { rig_id: "a b", capture_id: 3 })).toBe("/api/rigs/a%20b/captures/3");
    expect(() => fillPath("/api/rigs/{rig_id}", {})).toThrow(/rig_id/);
  });
});

describe("display helpers", () => {
  it("formats units sensibly", () => {
    expect(fmtLength(0.3e-3)).toBe("300 µm");
    expect(fmtLength(1e-6)).toBe("1 µm");
    expect(fmtTime(0.0481)).toBe("48.1 ms");
    expect(fmtTime(2.5e-4)).toBe("250 µs");
    expect(finerUnit("mm")).toBe("um");
    expect(finerUnit("um")).toBe("nm");
    expect(fmt(null)).toBe("–");
  });

  it("offers round presets inside the travel", () => {
    expect(presets([-1.5e-3, 1.5e-3])).toEqual([-1.2e-3, -6e-4, 0, 6e-4, 1.2e-3]);
    expect(presets([0, 1e-5])).toEqual([0, 4e-6, 8e-6]);
  });

  it("reads a run's CSV export", () => {
    const c = parseTraceCsv("t [s],position [m],control_u [V]\n-0.001,1e-3,0.5\n0,2e-3,1\n");
    expect(c.t).toEqual([-0.001, 0]);
    expect(c.position).toEqual([1e-3, 2e-3]);
    expect(c.control_u).toEqual([0.5, 1]);
  });
});
