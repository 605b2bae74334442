import { beforeAll, describe, expect, it, vi } from "vitest";
import { checkNumber, defaultsOf, parseNumber, SchemaForm, sliderRange, unwrapNullable } from "../src/form/schema-form";
import type { Catalog, JsonSchema } from "../src/api/types";
import { hasPython, py } from "./python";

const gains: JsonSchema = {
  type: "object",
  description: "test controller",
  properties: {
    k_mp: { type: "number", default: 100, exclusiveMinimum: -1, unit: "1", description: "Model-reference gain" },
    zeta_m: { anyOf: [{ type: "number", minimum: 0, exclusiveMaximum: 1 }, { type: "null" }], default: null, unit: "1", description: "damping" },
    shaper: { type: "string", enum: ["zv", "zvd", "ei", "none"], default: "zv", unit: "" },
    impulse_times: { anyOf: [{ type: "array", items: { type: "number" } }, { type: "null" }], default: null, unit: "s" },
    modes: { type: "array", minItems: 1, items: { $ref: "#/$defs/Mode" }, default: [{ omega_n: 3436.9, zeta: 0.08 }] },
  },
  $defs: {
    Mode: {
      type: "object",
      properties: {
        omega_n: { type: "number", default: 100, exclusiveMinimum: 0, unit: "rad/s" },
        zeta: { type: "number", default: 0.03, minimum: 0, exclusiveMaximum: 1, unit: "1" },
      },
    },
  },
};

function type(input: HTMLInputElement, text: string, commit = true) {
  input.value = text;
  input.dispatchEvent(new Event("input", { bubbles: true }));
  if (commit) input.dispatchEvent(new Event("change", { bubbles: true }));
}

const q = <T extends Element>(root: Element, sel: string) => root.querySelector(sel) as T;

describe("number helpers", () => {
  it("parses numbers as people type them, and refuses the rest", () => {
    expect(parseNumber(" 2.5 ")).toBe(2.5);
    expect(parseNumber("1e-3")).toBe(0.001);
    expect(parseNumber("-.5")).toBe(-0.5);
    for (const bad of ["", "abc", "1,5", "1e", "NaN", "Infinity", "0x10"]) expect(parseNumber(bad)).toBeNull();
  });

  it("checks bounds, exclusive and inclusive", () => {
    const s: JsonSchema = { type: "number", exclusiveMinimum: 0, maximum: 1 };
    expect(checkNumber(0, s)).toMatch(/> 0/);
    expect(checkNumber(1, s)).toBeNull();
    expect(checkNumber(1.01, s)).toMatch(/≤ 1/);
    expect(checkNumber(0.5, { type: "integer" })).toMatch(/whole/);
  });

  it("gives sliders a range from the bounds or around the value", () => {
    const b = sliderRange({ minimum: 0, exclusiveMaximum: 1 }, 0.3);
    expect(b.min).toBe(0);
    expect(b.max).toBeLessThan(1); // an exclusive bound is not a value the slider may send
    expect(b.max).toBeGreaterThan(0.99);
    const r = sliderRange({ default: 7500 }, 7500);
    expect(r.min).toBeGreaterThan(0); // the slider never offers a sign nobody asked for
    expect(r.max).toBeGreaterThanOrEqual(30000);
    expect(sliderRange({ minimum: 0 }, 4).max).toBeGreaterThan(4);
    expect(sliderRange({ minimum: 0 }, 4).min).toBe(0);
  });

  it("keeps the slider of zvb's k on its side of zero (it ran from -19350 to 77400)", () => {
    const r = sliderRange({ type: "number", default: 7500, unit: "V/m" }, 19350);
    expect(r.min).toBeGreaterThan(0);
    expect(r.min).toBeLessThan(19350);
    expect(r.max).toBeGreaterThan(19350);
    const neg = sliderRange({ type: "number", exclusiveMaximum: 0 }, -2);
    expect(neg.max).toBeLessThan(0);
    const ex = sliderRange({ type: "number", exclusiveMinimum: 0, default: 0.5 }, 0);
    expect(ex.min).toBeGreaterThan(0);
  });

  it("commits a slider once on pointer release, never while dragging, and keyboard steps once", async () => {
    vi.useFakeTimers();
    try {
      const onCommit = vi.fn();
      const f = new SchemaForm(gains, { k_mp: 1 }, { idPrefix: "d", onCommit });
      const slider = q<HTMLInputElement>(f.element, '[data-field="k_mp"] input[type="range"]');
      slider.dispatchEvent(new Event("pointerdown"));
      for (const v of ["1.5", "2", "2.5"]) {
        slider.value = v;
        slider.dispatchEvent(new Event("input"));
        slider.dispatchEvent(new Event("change")); // a browser may fire change mid-drag: not a commit
      }
      expect(onCommit).not.toHaveBeenCalled();
      slider.dispatchEvent(new Event("pointerup"));
      expect(onCommit).toHaveBeenCalledTimes(1);
      expect(onCommit.mock.calls[0][0].value.k_mp).toBe(2.5);
      for (const v of ["2.6", "2.7", "2.8"]) {
        slider.dispatchEvent(new KeyboardEvent("keydown", { key: "ArrowRight" }));
        slider.value = v;
        slider.dispatchEvent(new Event("input"));
        slider.dispatchEvent(new Event("change"));
      }
      expect(onCommit).toHaveBeenCalledTimes(1);
      vi.advanceTimersByTime(1000);
      expect(onCommit).toHaveBeenCalledTimes(2);
      expect(onCommit.mock.calls[1][0].value.k_mp).toBe(2.8);
    } finally {
      vi.useRealTimers();
    }
  });

  it("unwraps nullable anyOf keeping the outer unit", () => {
    const { inner, nullable } = unwrapNullable(gains.properties!.zeta_m);
    expect(nullable).toBe(true);
    expect(inner).toMatchObject({ type: "number", minimum: 0, exclusiveMaximum: 1, unit: "1" });
  });
});

describe("SchemaForm", () => {
  it("generates one labelled field per property with units, defaults and descriptions", () => {
    const f = new SchemaForm(gains, {}, { idPrefix: "t" });
    const root = f.element;
    expect(root.querySelectorAll(":scope > .field[data-field]").length).toBe(5);
    const label = q<HTMLLabelElement>(root, 'label[for="t-k_mp"]');
    expect(label.textContent).toContain("k_mp");
    expect(q<HTMLInputElement>(root, "#t-k_mp").value).toBe("100");
    expect(q(root, "#t-k_mp-hint").textContent).toMatch(/Model-reference gain.*default: 100.*> -1/);
    expect(q<HTMLInputElement>(root, "#t-k_mp").getAttribute("aria-describedby")).toContain("t-k_mp-error");
    expect(q<HTMLSelectElement>(root, "#t-shaper").value).toBe("zv");
    expect(q<HTMLInputElement>(root, "#t-zeta_m-auto").checked).toBe(true);
    expect(f.result()).toEqual({ valid: true, errors: {}, value: { k_mp: 100, zeta_m: null, shaper: "zv", impulse_times: null, modes: [{ omega_n: 3436.9, zeta: 0.08 }] } });
  });

  it("shows invalid input inline and reports the form invalid (so it is never sent)", () => {
    const onCommit = vi.fn();
    const f = new SchemaForm(gains, { k_mp: 0.2 }, { idPrefix: "u", onCommit });
    const box = q<HTMLInputElement>(f.element, "#u-k_mp");
    type(box, "-3");
    expect(onCommit).toHaveBeenCalledTimes(1);
    const r = onCommit.mock.calls[0][0];
    expect(r.valid).toBe(false);
    expect(r.errors.k_mp).toMatch(/> -1/);
    expect(q(f.element, "#u-k_mp-error").textContent).toMatch(/> -1/);
    expect(box.getAttribute("aria-invalid")).toBe("true");
    type(box, "abc");
    expect(f.result().errors.k_mp).toBe("not a number");
    type(box, "0.5");
    expect(f.result().valid).toBe(true);
    expect(q(f.element, "#u-k_mp-error").textContent).toBe("");
  });

  it("moves the number box with the slider and commits on release", () => {
    const onCommit = vi.fn();
    const onInput = vi.fn();
    const f = new SchemaForm(gains, { k_mp: 1 }, { idPrefix: "s", onCommit, onInput });
    const slider = q<HTMLInputElement>(f.element, '[data-field="k_mp"] input[type="range"]');
    slider.value = "2";
    slider.dispatchEvent(new Event("input"));
    expect(q<HTMLInputElement>(f.element, "#s-k_mp").value).toBe("2");
    expect(onInput).toHaveBeenCalled();
    expect(onCommit).not.toHaveBeenCalled();
    slider.dispatchEvent(new Event("change"));
    expect(onCommit.mock.calls[0][0].value.k_mp).toBe(2);
  });

  it("handles nullable numbers, number lists and lists of objects", () => {
    const f = new SchemaForm(gains, { zeta_m: 0.2, impulse_times: [0, 0.001] }, { idPrefix: "n" });
    expect(f.result().value.zeta_m).toBe(0.2);
    expect(q<HTMLInputElement>(f.element, "#n-impulse_times").value).toBe("0, 0.001");
    type(q<HTMLInputElement>(f.element, "#n-impulse_times"), "0, x");
    expect(f.result().errors.impulse_times).toMatch(/not a number/);
    type(q<HTMLInputElement>(f.element, "#n-impulse_times"), "");
    expect(f.result().value.impulse_times).toBeNull();
    const auto = q<HTMLInputElement>(f.element, "#n-zeta_m-auto");
    auto.checked = true;
    auto.dispatchEvent(new Event("change"));
    expect(f.result().value.zeta_m).toBeNull();
    // modes: add one (copies the last), edit it, refuse a bad zeta, remove it
    const modes = q(f.element, '[data-field="modes"]');
    (Array.from(modes.querySelectorAll("button")).find((b) => b.textContent?.includes("add")) as HTMLButtonElement).click();
    expect(f.result().value.modes).toHaveLength(2);
    const zetas = modes.querySelectorAll<HTMLInputElement>('[data-field="zeta"] input.num');
    type(zetas[1], "1.5");
    expect(f.result().valid).toBe(false);
    expect(f.result().errors.modes).toMatch(/modes 2: zeta must be < 1/);
    (modes.querySelector('button[aria-label="remove modes 2"]') as HTMLButtonElement).click();
    expect(f.result()).toMatchObject({ valid: true, value: { modes: [{ omega_n: 3436.9, zeta: 0.08 }] } });
    // minItems 1: the last one cannot be removed
    expect((modes.querySelector('button[aria-label="remove modes 1"]') as HTMLButtonElement).disabled).toBe(true);
  });

  it("maps server errors to fields and can be disabled as a whole", () => {
    const f = new SchemaForm(gains, {}, { idPrefix: "e" });
    f.setServerErrors({ "params.k_mp": "refused by the rig" });
    expect(q(f.element, "#e-k_mp-error").textContent).toBe("refused by the rig");
    f.setDisabled(true);
    expect(q<HTMLInputElement>(f.element, "#e-k_mp").disabled).toBe(true);
    expect(q<HTMLSelectElement>(f.element, "#e-shaper").disabled).toBe(true);
  });

  it("reads defaults from a schema", () => {
    expect(defaultsOf(gains)).toMatchObject({ k_mp: 100, zeta_m: null, shaper: "zv" });
  });
});

describe.skipIf(!hasPython)("SchemaForm on every controller of the real catalog", () => {
  let catalog: Catalog;
  beforeAll(() => {
    catalog = JSON.parse(py("import json; from simulation.catalog import describe; print(json.dumps(describe()))"));
  }, 120_000); // the catalog's import takes a minute on a loaded machine

  it("renders each controller's defaults as a valid form that gives the defaults back", () => {
    let count = 0;
    for (const [plant, p] of Object.entries(catalog.plants)) {
      for (const [name, c] of Object.entries(p.controllers)) {
        const f = new SchemaForm(c.schema, c.defaults, { idPrefix: `${plant}-${name}` });
        const r = f.result();
        expect(r.errors, `${plant}/${name}`).toEqual({});
        expect(r.value, `${plant}/${name}`).toEqual(c.defaults);
        count++;
      }
    }
    expect(count).toBeGreaterThanOrEqual(15);
  });

  it("refuses what the backend's pydantic model refuses, for every bounded number", () => {
    for (const p of Object.values(catalog.plants)) {
      for (const c of Object.values(p.controllers)) {
        for (const [field, s] of Object.entries(c.schema.properties ?? {})) {
          const inner = unwrapNullable(s).inner;
          if (inner.type !== "number") continue;
          const bound = inner.exclusiveMinimum ?? inner.minimum;
          if (bound === undefined) continue;
          const f = new SchemaForm(c.schema, c.defaults, { idPrefix: "b" });
          const auto = f.element.querySelector<HTMLInputElement>(`[data-field="${field}"] input.auto`);
          if (auto?.checked) {
            auto.checked = false;
            auto.dispatchEvent(new Event("change"));
          }
          const box = f.element.querySelector<HTMLInputElement>(`[data-field="${field}"] input.num`)!;
          type(box, String(inner.exclusiveMinimum !== undefined ? bound : bound - 1));
          expect(f.result().valid, field).toBe(false);
        }
      }
    }
  });
});
