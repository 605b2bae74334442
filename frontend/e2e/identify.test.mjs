// End-to-end: the Identify tab against a real `stagelab serve` in headless Chromium. A refused start puts
// the service's reason at the amplitude field; a 2 s set-point multisine on piezo-x runs to completed with
// the progress bar at 100 %, the Bode chart drawn with the measured, fitted and nominal curves, the fitted
// model's table, the recording's CSV and spectrum, the reason no reference model can be taken from it for PI,
// and a shaper designed from it handed to the Shaper tab.
// Every wait is for a condition with a generous deadline (busy 2-core machines), never a fixed sleep.
import assert from "node:assert/strict";
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import { openPanel, startStack, TOKEN, waitFor } from "./harness.mjs";

const status = (page) => page.evaluate(() => window.__stagelab.ctx.status);
/** A JSON call to the service from here, with the operator token (set-ups and cleanups). */
const service = (stack, method, url, body) =>
  fetch(`${stack.backend.url}${url}`, {
    method,
    headers: { authorization: `Bearer ${TOKEN}`, ...(body === undefined ? {} : { "content-type": "application/json" }) },
    body: body === undefined ? undefined : JSON.stringify(body),
  });

/** Pixels of the magnitude chart's canvas within a small distance of each colour (#rrggbb). */
const inked = (page, colours) =>
  page.evaluate((colours) => {
    const c = document.querySelector(".bode-charts canvas");
    const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
    const rgb = colours.map((h) => [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16)));
    const counts = colours.map(() => 0);
    for (let i = 0; i < d.length; i += 4) {
      if (d[i + 3] < 200) continue;
      rgb.forEach(([r, g, b], k) => {
        if (Math.abs(d[i] - r) + Math.abs(d[i + 1] - g) + Math.abs(d[i + 2] - b) < 40) counts[k]++;
      });
    }
    return counts;
  }, colours);

describe("identification in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  before(async () => {
    stack = await startStack();
  });
  after(async () => {
    await stack?.close();
  });

  test("a set-point multisine on piezo-x: refused at the amplitude, then run to its Bode chart, model, CSV and shaper", async (t) => {
    t.after(async () => {
      await service(stack, "POST", "/api/rigs/piezo-x/disarm");
      await service(stack, "PUT", "/api/rigs/piezo-x/controller", { name: "mrzv", params: {} });
    });
    // the PI loop keeps the stage's first mode lightly damped: a shaper can be designed from its fit
    // (asked until the rig takes it: a loop process may still be starting)
    await waitFor(async () => (await service(stack, "PUT", "/api/rigs/piezo-x/controller", { name: "pi", params: {} })).status === 200, { what: "piezo-x on PI" });
    const { page, errors } = await openPanel(stack, { login: true, rig: "piezo-x" });
    await page.click("#tab-identify");
    await waitFor(async () => /disarmed: arm it first/.test(await page.textContent("#ident-start-why")), { what: "the reason Start is disabled" });
    assert.equal(await page.locator("#ident-start").isDisabled(), true);
    assert.match(await page.textContent("label[for=ident-amplitude]"), /\[µm\]/);
    await page.click("#arm");
    await waitFor(async () => (await status(page)).armed && !(await page.locator("#ident-start").isDisabled()), { what: "armed, Start enabled" });

    // 50 µm about the set point would leave the ±5 µm travel: the service's reason is shown at the field
    await page.selectOption("#ident-kind", "multisine");
    await page.fill("#ident-amplitude", "50");
    await page.click("#ident-start");
    await waitFor(async () => /outside the travel \[-5 µm, 5 µm\]/.test(await page.textContent("#ident-amplitude-error")), { what: "the refusal at the amplitude" });
    assert.equal(await page.getAttribute("#ident-amplitude", "aria-invalid"), "true");
    assert.match(await page.textContent("#ident-status"), /refused/);
    assert.equal((await (await service(stack, "GET", "/api/identifications?rig=piezo-x")).json()).length, 0, "nothing was started");

    // 0.5 µm, 10 Hz to 2 kHz, 2 s of 4 periods
    await page.fill("#ident-amplitude", "0.5");
    await page.fill("#ident-fmin", "10");
    await page.fill("#ident-fmax", "2000");
    await page.fill("#ident-duration", "2");
    await page.fill("#ident-periods", "4");
    await page.click("#ident-start");
    await waitFor(async () => /Identification #1 started/.test(await page.textContent("#ident-status")), { what: "the start" });
    // while it runs, the job holds the rig: manual motion and the controller are locked
    await waitFor(async () => /Identification #1 runs on this rig/.test(await page.textContent("#motion-lock")), { what: "the motion lock" });
    assert.equal(await page.locator("#setpoint-go").isDisabled(), true);
    assert.equal(await page.locator("#controller-switch").isDisabled(), true);
    assert.equal(await page.getAttribute("#ident-amplitude", "aria-invalid"), "false");
    const seen = new Set();
    await waitFor(async () => {
      seen.add(Number(await page.getAttribute("#ident-progress", "value")));
      return /#1: completed — 20,000 of 20,000 samples \(100 %\)/.test(await page.textContent("#ident-progress-text"));
    }, { timeout: 120_000, interval: 100, what: "the identification to complete" });
    assert.ok([...seen].some((v) => v > 0 && v < 1), `progress seen: ${[...seen]}`);
    assert.equal(Number(await page.getAttribute("#ident-progress", "value")), 1);
    assert.match(await page.textContent("#ident-status"), /^Identification #1 completed: 20,000 samples \(2 s at 10 kHz\); fit of the closed loop T: \d modes?, misfit [\d.]+ %\.$/);
    assert.equal(await page.getAttribute("#ident-status", "data-kind"), "ok");
    await waitFor(async () => !(await page.locator("#setpoint-go").isDisabled()), { what: "manual motion unlocked" });
    assert.equal(await page.textContent("#motion-lock"), "");

    // the Bode chart of the closed loop: measured, fitted and nominal, drawn
    assert.equal(await page.inputValue("#ident-response"), "closed_loop");
    const legend = page.locator("#ident-legend li");
    await waitFor(async () => (await legend.count()) === 4, { what: "the legend" });
    assert.deepEqual(await legend.evaluateAll((li) => li.map((e) => e.dataset.curve)), ["measured", "poor", "fitted", "nominal"]);
    const plots = await page.evaluate(() =>
      window.__stagelab.identify.bode.plots.map((u) => ({ series: u.series.slice(1).map((s) => s.label), axes: u.axes.map((a) => a.label), points: u.data[0].length, distr: u.scales.x.distr })),
    );
    assert.equal(plots.length, 3);
    assert.deepEqual(plots[0].series.map((s) => s.split(" ")[0]), ["measured", "measured,", "fitted", "nominal"]);
    assert.ok(plots.every((p) => p.points > 50 && p.distr === 3), JSON.stringify(plots));
    const [blue, red, green] = await inked(page, ["#1f6feb", "#d1242f", "#1a7f37"]);
    assert.ok(blue > 200 && red > 50 && green > 50, `measured ${blue}, fitted ${red}, nominal ${green} pixels`);
    assert.deepEqual(plots.map((p) => p.axes), [["frequency [Hz]", "magnitude [dB re 1 m/m]"], ["frequency [Hz]", "phase [deg]"], ["frequency [Hz]", "γ² [0…1]"]]);
    // the frequency cursor reads out frequency, magnitude, phase and coherence at the pointer
    const over = page.locator(".bode-charts .u-over").first();
    const box = await over.boundingBox();
    await over.hover({ position: { x: box.width * 0.5, y: box.height / 2 } });
    const reading = await waitFor(async () => {
      const text = await page.textContent("#ident-readout");
      return text.startsWith("f = ") && text;
    }, { what: "the cursor readout" });
    assert.match(reading, /^f = [\d.]+ Hz: \|T\| = -?\d+\.\d\d dB, ∠T = -?\d+\.\d°, coherence [\d.]+ — fitted: .* dB, .*°; nominal: .* dB, .*°$/);

    // the fitted model and the margins, in numbers
    const modes = page.locator("#ident-modes tbody tr");
    assert.ok((await modes.count()) >= 1);
    assert.match(await modes.first().locator('[data-col="omega_n"]').textContent(), /^\d/);
    assert.match(await page.textContent('#ident-fit [data-key="delay"] td'), /s$/);
    assert.match(await page.textContent('#ident-margins [data-key="phase_margin"] td'), /^-?\d+\.\d°$/);
    assert.match(await page.textContent('#ident-margins [data-key="crossover"] td'), /Hz$/);
    // the loop gain: no fit nor nominal of it; the margins are marked on it
    await page.selectOption("#ident-response", "loop_gain");
    await waitFor(async () => (await legend.count()) === 2, { what: "the loop gain's legend" });

    // the recording as CSV
    const [csv] = await Promise.all([page.waitForEvent("download"), page.click("#ident-csv")]);
    const lines = readFileSync(await csv.path(), "utf8").trim().split("\n");
    assert.match(lines[0], /^t \[s\],excitation \[m\],setpoint \[m\],position \[m\]/);
    assert.equal(lines.length, 20_001);
    assert.equal(await page.getAttribute("#ident-mat", "href"), "/api/identifications/1/data.mat");

    // the reference model: PI has no omega_m and zeta_m to set, and the fit is of the closed loop: the reason shows
    assert.equal(await page.locator("#ident-reference").isDisabled(), true);
    assert.match(await page.textContent("#ident-reference-status"), /^No reference model from identification #1: the controller pi has no reference-model mode to set/);
    // the recording's spectrum: the position over the whole excitation, log-log in nm²/Hz
    assert.equal(await page.inputValue("#ident-psd-channel"), "position");
    await page.click("#ident-psd");
    await waitFor(async () => /^position, all samples: rms [\d.]+ nm about the mean, 20,000 samples/.test(await page.textContent("#ident-psd-summary")), { what: "the recording's spectrum" });
    const psd = await page.evaluate(() => {
      const u = window.__stagelab.identify.spectrum.plot;
      return { axes: u.axes.map((a) => a.label), distr: [u.scales.x.distr, u.scales.y.distr] };
    });
    assert.deepEqual(psd, { axes: ["frequency [Hz]", "PSD [nm²/Hz]"], distr: [3, 3] });
    assert.ok((await page.locator("#ident-psd-channel option").evaluateAll((o) => o.map((e) => e.value))).includes("excitation"));

    // a shaper from the fitted closed-loop modes, handed to the Shaper tab
    await page.click("#ident-shaper");
    await waitFor(async () => (await page.getAttribute("#tab-shaper", "aria-selected")) === "true", { what: "the Shaper tab" });
    assert.equal(await page.isChecked("#shaper-from-identification"), true);
    assert.match(await page.textContent("#shaper-modes"), /mode 1: ω = \d+/);
    assert.ok((await page.locator("#shaper-impulses tbody tr").count()) >= 2);
    assert.match(await page.textContent("#ident-shaper-status"), /ZV shaper designed from identification #1/);
    // back on the Identify tab, the past identification is listed and drawn again
    await page.click("#tab-identify");
    await waitFor(async () => (await page.evaluate(() => window.__stagelab.identify.bode.plots.length)) === 3, { what: "the Bode chart again" });
    assert.match(await page.textContent("#ident-history"), /#1 multisine at the set point — completed/);
    assert.deepEqual(errors, []);
    await page.close();
  });
});

// A friction oscillator (130 rad/s, ζ 0.05, no friction) under MRC at 1 kHz whose reference model is the
// thesis's 100 rad/s, 0.03: its plant, identified at the plant input, gives MRC's reference model.
const OSCILLATOR = `
[[rigs]]
id = "oscillator"
sample_rate = 1000.0
display_unit = "mm"
travel = [-0.05, 0.05]
safe_outputs = [0.0]
controller = { name = "mrc", params = { k_mp = 1.0, omega_m = 100.0, zeta_m = 0.03 } }
plant = { model = "friction_oscillator", params = { omega_n = 130.0, zeta = 0.05, coulomb = 0.0 } }
sensor = { noise_std = 1e-6, seed = 1 }
`;

describe("the reference model and the rig's model from a measured plant in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  let folder;
  before(async () => {
    folder = mkdtempSync(join(tmpdir(), "stagelab-e2e-rigs-"));
    writeFileSync(join(folder, "rigs.toml"), OSCILLATOR);
    stack = await startStack({ env: { STAGELAB_CONFIG: join(folder, "rigs.toml"), STAGELAB_SCENE: "false" } });
  });
  after(async () => {
    await stack?.close();
    rmSync(folder, { recursive: true, force: true });
  });

  test("a plant-input multisine's mode goes into MRC's omega_m and zeta_m as pending, predicted, then applied", async (t) => {
    t.after(() => service(stack, "POST", "/api/rigs/oscillator/disarm"));
    await waitFor(async () => (await service(stack, "POST", "/api/rigs/oscillator/arm")).status === 200, { what: "the oscillator armed" });
    const spec = { excitation: { kind: "multisine", injection: "plant_input", amplitude: 1e-3, f_min: 1, f_max: 100, duration: 4, periods: 4 }, fit: { modes: 1 } };
    const started = await service(stack, "POST", "/api/rigs/oscillator/identifications", spec);
    assert.equal(started.status, 202, await started.text());
    const { page, errors } = await openPanel(stack, { login: true, rig: "oscillator" });
    await page.click("#tab-identify");
    await waitFor(async () => /#1: completed/.test(await page.textContent("#ident-progress-text")), { timeout: 120_000, what: "the identification to complete" });
    await waitFor(async () => !(await page.locator("#ident-reference").isDisabled()), { what: "Use for the reference model enabled" });
    const before = (await status(page)).controller.params;
    assert.deepEqual(before, { zeta_m: 0.03, omega_m: 100, k_mp: 1, filters: [] });

    await page.click("#ident-reference");
    assert.match(await page.textContent("#ident-reference-status"), /^Proposed to mrc from identification #1's plant mode: ω_m = [\d.]+ rad\/s \([\d.]+ Hz\), ζ_m = [\d.]+\. Not applied/);
    const omega = Number(await page.inputValue("#param-omega_m"));
    const zeta = Number(await page.inputValue("#param-zeta_m"));
    console.log(`the oscillator's plant mode as identified: omega_m = ${omega} rad/s (130 exact), zeta_m = ${zeta} (0.05 exact)`);
    assert.ok(Math.abs(omega / 130 - 1) < 0.005, `omega_m ${omega} rad/s`);
    assert.ok(Math.abs(zeta / 0.05 - 1) < 0.1, `zeta_m ${zeta}`);
    assert.deepEqual(await page.locator(".field.pending").evaluateAll((e) => e.map((x) => x.dataset.field).sort()), ["omega_m", "zeta_m"]);
    // nothing was applied: the rig runs the nominal reference model until the operator applies
    assert.deepEqual((await status(page)).controller.params, before);
    // the loop the proposal makes on the measured plant, beside the measured one
    await waitFor(async () => (await page.locator("#params-prediction-margins tbody tr").count()) === 4, { what: "the predicted margins" });
    // MRC's reference model is outside the loop (u = r + k_mp (y_m - y)): the margins of L = k_mp P stay,
    // the closed loop T = P (1 + k_mp G_m) / (1 + k_mp P) loses the 100 rad/s model's resonance
    const pm = await page.locator('#params-prediction-margins [data-key="phase_margin_deg"] td').allTextContents();
    assert.ok(pm.every((c) => /^-?[\d.]+°$/.test(c)), pm.join(" | "));
    assert.equal(pm[0], pm[1]);
    assert.match(await page.textContent('#params-prediction-margins [data-key="crossover_hz"] [data-col="candidate"]'), /Hz$/);
    const gap = await page.evaluate(() => {
      const u = document.querySelector("#params-prediction .uplot") && window.__stagelab.controller.predictionPlot;
      const [f, now, next] = u.data;
      let worst = 0;
      f.forEach((x, i) => x > 10 && x < 25 && Number.isFinite(now[i]) && Number.isFinite(next[i]) && (worst = Math.max(worst, Math.abs(now[i] - next[i]))));
      return worst;
    });
    console.log(`predicted |T| against the measured one between 10 and 25 Hz: up to ${gap.toFixed(1)} dB apart`);
    assert.ok(gap > 3, `${gap} dB`);

    await page.click("#params-apply-proposed");
    await waitFor(async () => {
      const p = (await status(page)).controller.params;
      return p.omega_m === omega && p.zeta_m === zeta && p.k_mp === 1;
    }, { what: "the proposed values applied" });
    assert.equal(await page.locator(".field.pending").count(), 0);
    assert.equal(await page.locator("#params-proposal").isHidden(), true);
    assert.match(await page.textContent("#controller-status"), /^Retune omega_m = [\d.]+, zeta_m = [\d.]+: done/);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("Use as the rig's model: the measured plant previewed with its predicted step, then the rig's design model", async () => {
    await service(stack, "PUT", "/api/rigs/oscillator/model", { params: { omega_n: 100, zeta: 0.03 }, force: false }); // the thesis's model
    const { page, errors } = await openPanel(stack, { login: true, rig: "oscillator" });
    await page.click("#tab-identify");
    await waitFor(async () => (await page.locator('#ident-history option[value="1"]').count()) === 1, { what: "identification #1 listed" });
    await page.selectOption("#ident-history", "1");
    await waitFor(async () => !(await page.locator("#ident-model").isDisabled()), { what: "Use as the rig's model enabled" });
    await page.click("#ident-model");
    await waitFor(async () => /redesigned from identification #1's model is stable at the rig's rate on the measured model, largest \|z\| 0\.\d+\. Not applied/.test(await page.textContent("#ident-model-status")), { what: "the preview" });
    const cell = (name, col) => page.textContent(`#ident-model-changes [data-param="${name}"] td:nth-of-type(${col})`);
    assert.equal(await cell("omega_n", 1), "100");
    const omega = Number(await cell("omega_n", 2));
    const zeta = Number(await cell("zeta", 2));
    console.log(`the oscillator's model from identification #1: omega_n = ${omega} rad/s (130 exact), zeta = ${zeta} (0.05 exact)`);
    assert.ok(Math.abs(omega / 130 - 1) < 0.005, `omega_n ${omega}`);
    assert.ok(Math.abs(zeta / 0.05 - 1) < 0.1, `zeta ${zeta}`);
    assert.equal(await cell("omega_n", 3), "rad/s");
    assert.deepEqual(await page.locator("#ident-model-steps tbody tr").evaluateAll((r) => r.map((x) => x.dataset.step)), ["today", "redesigned"]);
    assert.match(await page.textContent("#ident-model-steps caption"), /^Predicted step .* on the measured model$/);
    assert.equal((await status(page)).model_params.omega_n, 100); // nothing applied yet

    await page.click("#ident-model-apply");
    await waitFor(async () => /designed from identification #1's model \(mrc redesigned at sample [\d,]+\)/.test(await page.textContent("#ident-model-status")), { what: "the model applied" });
    const s = await status(page);
    assert.ok(Math.abs(s.model_params.omega_n / 130 - 1) < 0.005 && s.plant_params.omega_n === 130, JSON.stringify(s.model_params));
    assert.equal(await page.locator("#ident-model-apply").isHidden(), true);
    assert.deepEqual(errors, []);
    await page.close();
  });
});
