// The fitted modal model and the stability margins of an identification, as tables of numbers in
// engineering format with their units.
import type { components } from "../api/schema";
import { h } from "../dom";
import { fmt, fmtDb, fmtDeg, fmtSI, fmtTime } from "../units";
import { RESPONSES, type MarginMarks } from "./bode-data";

type Result = components["schemas"]["IdentifyResult"];

const col = (text: string) => h("th", { scope: "col" }, text);
const row = (label: string, value: string, key: string) => h("tr", { "data-key": key }, h("th", { scope: "row" }, label), h("td", {}, value));

/** The unit of the fitted response's gain (m/m, m/V). */
const fitUnit = (r: Result) => r.units[r.fit.of] ?? "";

/** The fitted model: one row per mode (ω_n in rad/s and Hz, ζ, static gain; a real pole by its time
 * constant), then DC gain, delay and the relative misfit. */
export function modelTable(r: Result): HTMLElement {
  const fit = r.fit;
  const unit = fitUnit(r);
  const response = RESPONSES.find((x) => x.key === fit.of);
  const modes = fit.modes.map((m, i) => {
    const real = m.omega_n === null;
    return h(
      "tr",
      { "data-mode": String(i + 1) },
      h("td", {}, String(i + 1)),
      h("td", {}, real ? `real pole, τ = ${fmtTime(m.rate)}` : "second order"),
      h("td", { "data-col": "omega_n" }, fmt(m.omega_n, 4)),
      h("td", { "data-col": "f_n" }, m.omega_n === null ? "–" : fmt(m.omega_n / (2 * Math.PI), 4)),
      h("td", { "data-col": "zeta" }, fmt(m.zeta, 3)),
      h("td", { "data-col": "gain" }, fmt(m.gain, 4)),
    );
  });
  return h(
    "div",
    { class: "ident-model" },
    h(
      "table",
      { class: "data", id: "ident-modes" },
      h("caption", {}, `Fitted model of the ${response?.label ?? fit.of}: ${fit.modes.length} mode${fit.modes.length === 1 ? "" : "s"}`),
      h("thead", {}, h("tr", {}, col("#"), col("mode"), col("ω_n [rad/s]"), col("f_n [Hz]"), col("ζ"), col(`gain${unit ? ` [${unit}]` : ""}`))),
      h("tbody", {}, ...modes),
    ),
    h(
      "table",
      { class: "data", id: "ident-fit" },
      h("caption", {}, "Whole model"),
      h(
        "tbody",
        {},
        row(`DC gain${unit ? ` [${unit}]` : ""}`, fmt(fit.dc_gain, 4), "dc_gain"),
        row("delay", fmtTime(fit.delay), "delay"),
        row("misfit (relative rms over the band)", fit.error === null ? "–" : `${fmt(fit.error * 100, 3)} %`, "error"),
      ),
    ),
  );
}

/** The margins of the measured loop gain: gain margin (and where), phase margin at the crossover, and the
 * modulus margin min |1 + L| with the sensitivity peak it means. */
export function marginsTable(r: Result, marks: MarginMarks | null): HTMLElement {
  const m = r.margins;
  const at = (f: number | undefined) => (f === undefined ? "" : ` at ${fmtSI(f, "Hz")}`);
  const peak = m.modulus_margin !== null && m.modulus_margin > 0 ? `, peak |S| = ${fmtDb(-20 * Math.log10(m.modulus_margin))}` : "";
  return h(
    "table",
    { class: "data", id: "ident-margins" },
    h("caption", {}, "Margins of the measured loop gain L"),
    h(
      "tbody",
      {},
      row("gain margin", m.gain_margin_db === null ? "– (∠L never reaches −180°)" : `${fmtDb(m.gain_margin_db)}${at(marks?.phaseCrossover?.frequency)}`, "gain_margin"),
      row("phase margin", m.phase_margin_deg === null ? "– (|L| never crosses 0 dB)" : fmtDeg(m.phase_margin_deg), "phase_margin"),
      row("crossover frequency", m.crossover_hz === null ? "–" : fmtSI(m.crossover_hz, "Hz"), "crossover"),
      row("modulus margin", m.modulus_margin === null ? "–" : `${fmt(m.modulus_margin, 4)}${peak}`, "modulus_margin"),
    ),
  );
}

/** The plant's own parameters fitted in the time domain (``fit.parameters`` of the request): each value
 * with its standard uncertainty, and the residual against the measured position; null when none were. */
export function parametersTable(r: Result): HTMLElement | null {
  const p = r.parameters;
  if (!p) return null;
  const rows = Object.entries(p.values).map(([name, value]) => {
    const sigma = p.uncertainty[name];
    return row(name, `${fmt(value, 5)}${sigma === null || sigma === undefined ? "" : ` ± ${fmt(sigma, 2)}`}`, name);
  });
  return h(
    "table",
    { class: "data", id: "ident-parameters" },
    h("caption", {}, "Plant parameters fitted to the recorded traces (SI units, ± one standard uncertainty)"),
    h("tbody", {}, ...rows, row("residual (rms)", fmtSI(p.residual_rms, "m"), "residual_rms")),
  );
}
