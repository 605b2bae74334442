import { describe, expect, it } from "vitest";
import { parametersTable } from "../src/identify/answer-tables";
import { result } from "./identify-fixture";

describe("the fitted plant parameters table", () => {
  it("is absent when no parameters were fitted", () => {
    expect(parametersTable(result())).toBeNull();
  });

  it("lists each value with its uncertainty and the residual", () => {
    const table = parametersTable(
      result({
        parameters: {
          values: { coulomb: 2.0123, omega_n: 120.04 },
          uncertainty: { coulomb: 0.0123, omega_n: null },
          params: { coulomb: 2.0123, omega_n: 120.04, zeta: 0.03 },
          residual_rms: 1.9e-6,
          signal_rms: 4e-4,
        },
      }),
    )!;
    const cell = (key: string) => table.querySelector(`tr[data-key="${key}"] td`)?.textContent;
    expect(cell("coulomb")).toMatch(/^2\.012\d* ± 0\.012/);
    expect(cell("omega_n")).toMatch(/^120\.0/);
    expect(cell("omega_n")).not.toContain("±");
    expect(cell("residual_rms")).toBe("1.9 µm");
  });
});
