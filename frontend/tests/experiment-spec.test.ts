import { describe, expect, it } from "vitest";
import { parseDetail } from "../src/api/client";
import { controllersPart, duplicateLabels, groupRows, runLabel, runPhase, specLabels, splitErrors } from "../src/experiments/spec";

const row = (controller: string, setpoint: number) => ({ controller, setpoint, n: 1 }) as unknown as Parameters<typeof groupRows>[0][number];

describe("an experiment of several controllers", () => {
  it("sends one controller as controller and several as controllers, labels trimmed (none: null)", () => {
    const zvb = { name: "zvb", params: { k: 6000 }, label: " ZVB (K = 6000) " };
    const mr = { name: "mrzvb", params: {}, label: "" };
    expect(controllersPart([mr])).toEqual({ controller: { name: "mrzvb", params: {}, label: null } });
    expect(controllersPart([zvb, mr])).toEqual({
      controllers: [
        { name: "zvb", params: { k: 6000 }, label: "ZVB (K = 6000)" },
        { name: "mrzvb", params: {}, label: null },
      ],
    });
  });

  it("names the second of two controllers sharing a table label", () => {
    const a = { name: "zvb", params: {}, label: "" };
    expect([...duplicateLabels([a, { ...a, label: "other" }])]).toEqual([]);
    const dup = duplicateLabels([a, { ...a, params: { k: 1 } }, { name: "mrzvb", params: {}, label: "zvb" }]);
    expect([...dup.keys()]).toEqual([1, 2]);
    expect(dup.get(1)).toMatch(/“zvb” is taken/);
  });

  it("sorts a refusal's fields to the controller they name, the rest apart", () => {
    const e = parseDetail(422, {
      detail: [
        { loc: ["body", "controllers", 1, "params", "k_mp"], msg: "Input should be a valid number" },
        { loc: ["body", "controllers", 1, "label"], msg: "labelled 'zvb' too" },
        { loc: ["body", "controllers", 0], msg: "unstable" },
        { loc: ["body", "setpoints"], msg: "outside the travel" },
      ],
    });
    const { entries, other } = splitErrors(e.fields);
    expect(entries.get(1)).toEqual({ "params.k_mp": "Input should be a valid number", label: "labelled 'zvb' too" });
    expect(entries.get(0)).toEqual({ "": "unstable" });
    expect(other).toEqual({ setpoints: "outside the travel" });
    // one controller: "controller.name" is the first entry's
    expect(splitErrors({ "controller.name": "unknown", "": "give either controller or controllers" })).toEqual({
      entries: new Map([[0, { name: "unknown" }]]),
      other: { "": "give either controller or controllers" },
    });
    expect(splitErrors({ controllers_x: "?" }).other).toEqual({ controllers_x: "?" });
  });

  it("groups the summary table by controller label in the order they ran", () => {
    const groups = groupRows([row("ZVB", 1e-4), row("ZVB", 2e-4), row("mrzvb", 1e-4), row("mrzvb", 2e-4)]);
    expect(groups.map((g) => [g.controller, g.rows.map((r) => r.setpoint)])).toEqual([
      ["ZVB", [1e-4, 2e-4]],
      ["mrzvb", [1e-4, 2e-4]],
    ]);
    expect(groupRows([])).toEqual([]);
  });

  it("labels runs and experiments from the stored spec", () => {
    const spec = { controllers: [{ name: "zvb", label: "ZVB (K = 6000)" }, { name: "mrzvb", label: null }], setpoints: [1e-4, 2e-4], repeats: 2 };
    expect(specLabels(spec)).toEqual(["ZVB (K = 6000)", "mrzvb"]);
    expect([0, 3, 4, 7].map((i) => runLabel(spec, i))).toEqual(["ZVB (K = 6000)", "ZVB (K = 6000)", "mrzvb", "mrzvb"]);
    expect(specLabels({ controller: { name: "pid", params: {} } })).toEqual(["pid"]);
    expect(runLabel({ controller: { name: "pid" }, setpoints: [1], repeats: 3 }, 2)).toBe("pid");
  });

  it("says which controller runs, at which set point in the display unit", () => {
    const c = { run_id: 7, index: 2, controller: "ZVB (K = 6000)", setpoint: 3e-4, repeat: 0, phase: "stepping" };
    expect(runPhase(c, 4, "mm")).toBe("run 3 of 4 (ZVB (K = 6000), set point 0.3 mm): stepping");
    expect(runPhase(c, 4, "um")).toBe("run 3 of 4 (ZVB (K = 6000), set point 300 µm): stepping");
    expect(runPhase(null, 4, "mm")).toBe("");
  });
});
