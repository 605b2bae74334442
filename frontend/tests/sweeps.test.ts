// The Sweeps tab's pure logic: grid detection from rows, the heatmap's cells (unstable and error cells kept
// apart), histogram bins, units in headings and cells, and the presets accepted by the service's own
// spec parser (simulation.sweep.parse_spec, run in the project's Python).
import { describe, expect, it } from "vitest";
import { Api } from "../src/api/client";
import { Context } from "../src/context";
import { SweepPanel } from "../src/panels/sweeps";
import { Chart, unitAxis } from "../src/scope/chart";
import { PRESETS, parseSpecText, presetText } from "../src/sweeps/presets";
import { heatmapSvg } from "../src/sweeps/svg";
import { axesOf, binCount, cellText, colourAt, gridAxes, heading, heatmapCells, histogram, logSpaced, scaleOf, valueRange, type Row } from "../src/sweeps/table";
import { hasPython, py } from "./python";
import "./canvas-stub";

const KP = [-0.5, 0.1, 0.3];
const KI = [125, 333, 1000, 3000];

/** A 3 x 4 grid, kp slowest (the service's order); kp 0.3 / ki 3000 unstable, kp -0.5 / ki 125 an error. */
function gridRows(): Row[] {
  const rows: Row[] = [];
  for (const kp of KP)
    for (const ki of KI) {
      const error = kp === -0.5 && ki === 125 ? { field: "controller.params.kp", message: "bad" } : null;
      rows.push({ "controller.params.kp": kp, "controller.params.ki": ki, stable: !(kp === 0.3 && ki === 3000), rmse: error ? null : kp * 1e-7 + ki * 1e-9 + 1e-7, error });
    }
  return rows;
}

describe("grid detection", () => {
  it("finds each varied field's sorted values and tells grid axes from random draws", () => {
    const rows = gridRows().reverse().map((r, k) => ({ ...r, "plant.params.coulomb": 0.72 + k * 0.01 }));
    const axes = axesOf(rows, ["controller.params.kp", "controller.params.ki", "plant.params.coulomb"]);
    expect(axes[0].values).toEqual(KP);
    expect(axes[1].values).toEqual(KI);
    expect(axes[1].log).toBe(true); // 125 .. 3000, about 3x apart each
    expect(axes[0].log).toBe(false); // has a negative value
    expect(gridAxes(rows, ["controller.params.kp", "controller.params.ki", "plant.params.coulomb"]).map((a) => a.path)).toEqual([
      "controller.params.kp",
      "controller.params.ki",
    ]);
  });

  it("calls evenly spaced values linear and geometric ones log", () => {
    expect(logSpaced([1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11])).toBe(false);
    expect(logSpaced([1e-9, 1e-8, 1e-7, 1e-6])).toBe(true);
    expect(logSpaced([1, 10])).toBe(false); // two values: nothing to tell
  });
});

describe("heatmap cells", () => {
  const rows = gridRows();
  const [kp, ki] = axesOf(rows, ["controller.params.kp", "controller.params.ki"]);

  it("puts each row in its cell, x by column and y by row, unstable and error cells marked", () => {
    const cells = heatmapCells(rows, ki, kp, "rmse");
    expect(cells).toHaveLength(12);
    const at = (i: number, j: number) => cells.find((c) => c.i === i && c.j === j)!;
    expect(at(1, 1)).toMatchObject({ state: "ok", n: 1, value: rows[5].rmse }); // kp 0.1, ki 333
    expect(at(0, 0)).toMatchObject({ state: "error", value: null, message: "bad" });
    expect(at(3, 2).state).toBe("unstable");
    expect(at(3, 2).value).toBeCloseTo(0.3e-7 + 3e-6 + 1e-7, 15);
    expect(cells.filter((c) => c.state === "ok")).toHaveLength(10);
    // the colour scale spans the ok cells only, not the unstable one
    expect(valueRange(cells)![1]).toBeCloseTo(0.1e-7 + 3e-6 + 1e-7, 15);
  });

  it("marks cells without rows missing and averages several rows in one cell", () => {
    const partial = rows.slice(0, 5);
    const cells = heatmapCells([...partial, { ...partial[1], rmse: 1 }], ki, kp, "rmse");
    expect(cells.filter((c) => c.state === "missing")).toHaveLength(7);
    expect(cells.find((c) => c.i === 1 && c.j === 0)).toMatchObject({ n: 2, value: ((partial[1].rmse as number) + 1) / 2 });
  });

  it("draws one rect per cell with its state, and the axes and colour bar with units", () => {
    const svg = heatmapSvg(heatmapCells(rows, ki, kp, "rmse"), ki, kp, "rmse", { "controller.params.kp": "1", "controller.params.ki": "1/s", rmse: "m" });
    const states = [...svg.querySelectorAll("rect.cell")].map((r) => r.getAttribute("data-state"));
    expect(states).toHaveLength(12);
    expect(states.filter((s) => s === "unstable")).toHaveLength(1);
    expect(states.filter((s) => s === "error")).toHaveLength(1);
    expect(svg.querySelector(".x-label")!.textContent).toBe("controller.params.ki [1/s] (log-spaced)");
    expect(svg.querySelector(".y-label")!.textContent).toBe("controller.params.kp");
    expect(svg.querySelector(".scale-label")!.textContent).toMatch(/^rmse \[m\]/);
    expect(svg.querySelector(".scale-max")!.textContent).toMatch(/µm$/);
  });

  it("maps values onto the colour scale, linear or log", () => {
    expect(scaleOf(5, [0, 10])).toBe(0.5);
    expect(scaleOf(10, [1, 100], true)).toBeCloseTo(0.5, 12);
    expect(colourAt(0)).toBe("rgb(68, 1, 84)");
    expect(colourAt(1)).toBe("rgb(253, 231, 37)");
    expect(colourAt(2)).toBe(colourAt(1));
  });
});

describe("histogram", () => {
  it("bins values equally, the maximum in the last bin", () => {
    const b = histogram([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, NaN], 5);
    expect(b.counts).toEqual([2, 2, 2, 2, 3]);
    expect(b.edges).toEqual([0, 2, 4, 6, 8, 10]);
    expect(b.counts.reduce((s, n) => s + n, 0)).toBe(11);
  });

  it("puts a constant in one bin around it and an empty list in none", () => {
    expect(histogram([2, 2, 2], 10)).toEqual({ edges: [1.9, 2.1], counts: [3] });
    expect(histogram([], 10)).toEqual({ edges: [], counts: [] });
    expect([binCount(4), binCount(400), binCount(1e6)]).toEqual([5, 20, 50]);
  });
});

describe("units", () => {
  it("names each column's unit and shows values in engineering format", () => {
    const units = { rmse: "m", "controller.params.kp": "1", settling_time: "s", overshoot_percent: "%" };
    expect(heading("rmse", units)).toBe("rmse [m]");
    expect(heading("controller.params.kp", units)).toBe("controller.params.kp");
    expect(heading("stable", units)).toBe("stable");
    expect(cellText(2.5e-8, "m")).toBe("25 nm");
    expect(cellText(0.0123, "s")).toBe("12.3 ms");
    expect(cellText(12.5, "%")).toBe("12.5 %");
    expect(cellText(2.2e-14, "%")).toBe("0 %");
    expect(cellText(0.9167, "m/s^2")).toBe("0.9167 m/s^2");
    expect(cellText(333, "1/s")).toBe("333 1/s");
    expect(cellText(-0.5, "1")).toBe("-0.5");
    expect(cellText(null, "m")).toBe("–");
    expect(cellText(false, undefined)).toBe("false");
    expect(cellText({ field: "controller.params.ki", message: "must be >= 0" }, undefined)).toBe("controller.params.ki: must be >= 0");
    // a whole list-valued field (controller.params.filters): its JSON, also as a grid axis's values
    expect(cellText([{ kind: "notch", frequency: 800 }], "")).toBe('[{"kind":"notch","frequency":800}]');
    const lists = axesOf([{ f: [{ kind: "notch" }] }, { f: [] }, { f: [{ kind: "notch" }] }], ["f"])[0];
    expect(lists.values).toEqual([[], [{ kind: "notch" }]]);
  });
});

describe("presets", () => {
  it("are JSON objects the editor reads back", () => {
    for (const p of PRESETS) expect(parseSpecText(presetText(p))).toEqual(p.spec);
    expect(() => parseSpecText("{")).toThrow(/not JSON/);
    expect(() => parseSpecText("[1]")).toThrow(/JSON object/);
  });

  it.skipIf(!hasPython)("pass the service's spec parser, Table 5.2's grid with 20 cells", () => {
    const specs = JSON.stringify(PRESETS.map((p) => p.spec));
    const out = py(`import json\nfrom simulation.sweep import parse_spec\nspecs = [parse_spec(s) for s in json.loads(${JSON.stringify(specs)})]\nprint(json.dumps([[s.size, s.units()] for s in specs]))`);
    const [[size, units], [mc, mcUnits]] = JSON.parse(out) as [number, Record<string, string>][];
    expect(size).toBe(20);
    expect(units).toMatchObject({ "controller.params.kp": "1", "controller.params.ki": "1/s", rmse: "m" });
    expect(mc).toBe(200);
    expect(mcUnits["plant.params.coulomb"]).toBe("m/s^2");
  });
});

describe("the scatter's axes", () => {
  /** An Api answering a finished 3-draw Monte Carlo over the sensor noise (log-uniform, metres). */
  class SweepApi extends Api {
    override async request(_method: string, url: string): Promise<unknown> {
      const sweep = {
        id: 1,
        who: "reader",
        status: "completed",
        message: null,
        spec: { base: { plant: { model: "friction_oscillator" } }, grid: {}, random: { n: 3, seed: 0, design: "independent", vary: { "sensor.noise_std": { log_uniform: [1e-10, 1e-8] } } }, metrics: ["rmse"] },
        columns: ["sensor.noise_std", "stable", "rmse", "error"],
        units: { "sensor.noise_std": "m", rmse: "m" },
        created: "2026-12-23T00:00:00Z",
        finished: "2026-12-23T00:00:01Z",
        progress: { done: 3, stored: 3, total: 3, fraction: 1 },
        links: { self: "/api/sweeps/1", csv: "", jsonl: "", parquet: "" },
      };
      if (url.startsWith("/api/sweeps/1/rows")) return [1.2e-10, 9e-10, 8e-9].map((n, k) => ({ "sensor.noise_std": n, stable: true, rmse: 3e-7 + k * 1e-8, error: null }));
      if (url.startsWith("/api/sweeps/1")) return sweep;
      return [sweep];
    }
  }

  it("labels a log axis's ticks in engineering format with their units, and names the unit", () => {
    const axis = unitAxis("sensor.noise_std (log)", "m", true);
    expect(axis.label).toBe("sensor.noise_std (log) [m]");
    const ticks = (axis.values as (u: unknown, splits: number[]) => string[])(null, [1e-10, 2e-10, 3e-10, 5e-10, 1e-9, 2e-9, 1e-8, 1e-6]);
    expect(ticks).toEqual(["0.1 nm", "0.2 nm", "", "0.5 nm", "1 nm", "2 nm", "10 nm", "1 µm"]);
    expect((unitAxis("k", "1", true).values as (u: unknown, splits: number[]) => string[])(null, [1e-6, 1e-3, 1e3])).toEqual(["1e-6", "0.001", "1000"]);
  });

  it("fits a linear axis's unit to its ticks and leaves a dimensionless axis without brackets", () => {
    const plot = { axes: [{ label: "" }] };
    const fitted = (unit: string, splits: number[]) => (unitAxis("x", unit, false).values as (u: unknown, s: number[], i: number) => string[])(plot, splits, 0);
    expect(fitted("m", [0, 5e-7, 1e-6])).toEqual(["0.0", "0.5", "1.0"]);
    expect(plot.axes[0].label).toBe("x [µm]");
    expect(fitted("1", [0, 1, 2])).toEqual(["0", "1", "2"]);
    expect(plot.axes[0].label).toBe("x");
  });

  it("the panel's scatter of a log-uniform draw has a log x axis in metres and the metric's unit on y", async () => {
    const panel = new SweepPanel(new Context(new SweepApi()));
    document.body.append(panel.element);
    panel.element.dispatchEvent(new Event("tab-shown"));
    const history = panel.element.querySelector<HTMLSelectElement>("#sweep-history")!;
    await expect.poll(() => history.options.length).toBe(2);
    history.value = "1";
    history.dispatchEvent(new Event("change"));
    await expect.poll(() => panel.element.querySelector("#sweep-scatter .chart")).not.toBeNull();
    const plot = (panel as unknown as { scatter: Chart }).scatter.plot;
    expect(plot.scales.x.distr).toBe(3); // log
    expect(plot.axes[0].label).toBe("sensor.noise_std (log) [m]");
    const ticks = (plot.axes[0].values as unknown as (u: unknown, splits: number[]) => string[])(plot, [1e-10, 1e-9, 1e-8]);
    expect(ticks).toEqual(["0.1 nm", "1 nm", "10 nm"]);
    expect(plot.axes[1].label).toMatch(/^rmse \[(nm|µm)\]$/);
    panel.element.remove();
  });
});
