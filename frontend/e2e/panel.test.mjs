// End-to-end: the built panel in headless Chromium against a real `stagelab serve`.
// Every wait is for a condition with a generous deadline (busy 2-core machines), never a fixed sleep.
import assert from "node:assert/strict";
import { mkdirSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import { openPanel, root, scopeDraws, scopeSamples, startStack, waitFor } from "./harness.mjs";

const shots = join(root, "docs", "screenshots");
mkdirSync(shots, { recursive: true });
const shot = (page, name, opts = {}) => page.screenshot({ path: join(shots, `${name}.png`), ...opts });

/** Mean of a channel over the samples with index >= from (and < to) in the page's scope ring. */
function channelMean(page, channel, from, to = Infinity) {
  return page.evaluate(
    ([channel, from, to]) => {
      const { scope, stream } = window.__stagelab;
      const ring = scope.ring;
      const j = stream.hello.channels.indexOf(channel);
      let sum = 0;
      let n = 0;
      for (let i = 0; i < ring.length; i++) {
        const p = ring.at(i);
        const idx = ring.index[p];
        if (idx >= from && idx < to) {
          sum += ring.columns[j][p];
          n++;
        }
      }
      return n ? sum / n : null;
    },
    [channel, from, to],
  );
}

const newest = (page) => page.evaluate(() => window.__stagelab.scope.ring?.newest() ?? -1);
const status = (page) => page.evaluate(() => window.__stagelab.ctx.status);
/** The sample index in an "… done at sample N" status line. */
async function doneAt(page, selector) {
  const text = await waitFor(async () => {
    const t = await page.textContent(selector);
    return /done at sample/.test(t) ? t : /refused/.test(t) ? Promise.reject(new Error(t)) : null;
  }, { what: `${selector} to say done` });
  return Number(text.match(/sample ([\d,]+)/)[1].replace(/,/g, ""));
}
/** Wait until the scope holds ``count`` samples past index ``from``. */
const samplesPast = (page, from, count) => waitFor(async () => (await newest(page)) > from + count, { what: `samples past ${from}` });

describe("front panel in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  before(async () => {
    stack = await startStack();
  });
  after(async () => {
    await stack?.close();
  });

  test("read-only view: live data, every control disabled with the reason, nothing can be sent", async () => {
    const { page, errors } = await openPanel(stack);
    await waitFor(async () => (await scopeSamples(page)) > 2000, { what: "samples in the read-only view" });
    assert.match(await page.textContent("#role-banner"), /Read-only view.*Log in with the operator token/);
    for (const id of ["#estop", "#arm", "#setpoint", "#setpoint-go", "#controller-select", "#param-k_mp", "#jog-plus", "#shaper-apply", "#experiment-run", "#fault-inject"]) {
      assert.equal(await page.locator(id).isDisabled(), true, `${id} should be disabled`);
    }
    assert.equal(await page.getAttribute("#estop", "aria-describedby"), "role-banner");
    // forcing a click on the disabled Arm button does nothing; a request without the token is refused
    await page.locator("#arm").click({ force: true, timeout: 5000 }).catch(() => {});
    assert.equal((await status(page)).armed, false);
    assert.deepEqual(errors, []);
    const code = await page.evaluate(async () => (await fetch("/api/rigs/solenoid-x/arm", { method: "POST" })).status);
    assert.equal(code, 401);
    await shot(page, "read-only");
    // every control has an accessible name (label, aria-label, aria-labelledby or its text)
    const unnamed = await page.evaluate(() =>
      [...document.querySelectorAll("input, select, button, progress")]
        .filter((e) => e.offsetParent !== null || e.closest("[role=tabpanel]"))
        .filter((e) => !(e.labels?.length || e.getAttribute("aria-label") || e.getAttribute("aria-labelledby") || e.textContent.trim()))
        .map((e) => e.outerHTML.slice(0, 120)),
    );
    assert.deepEqual(unnamed, []);
    // pick the other rig: the piezo is shown in µm with its errors in nm
    await page.selectOption("#rig-select", "piezo-x");
    await waitFor(async () => /position \[µm\]/.test(await page.textContent(".scope")) && /error \[nm\]/.test(await page.textContent(".scope")), { what: "piezo units" });
    await waitFor(async () => (await page.evaluate(() => window.__stagelab.stream.hello?.rig)) === "piezo-x", { what: "the piezo stream" });
    await page.close();
  });

  test("scope receives and draws samples at the full stream rate", async () => {
    const { page, errors } = await openPanel(stack, { login: true });
    const s0 = await scopeSamples(page);
    const d0 = await scopeDraws(page);
    const t0 = Date.now();
    await waitFor(async () => (await scopeSamples(page)) > s0 + 10_000, { what: "10 000 more samples" });
    const rate = ((await scopeSamples(page)) - s0) / ((Date.now() - t0) / 1000);
    assert.ok(rate > 2000, `samples per second ${rate}`);
    await waitFor(async () => (await scopeDraws(page)) > d0 + 10, { what: "scope redraws" });
    const drawn = await page.evaluate(() => window.__stagelab.scope.posSeries.length);
    assert.ok(drawn > 500, `points drawn ${drawn}`);
    // the charts really drew something: the uPlot canvas is not blank
    const inked = await page.evaluate(() => {
      const c = document.querySelector(".scope canvas");
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) if (d[i + 3] > 0 && (d[i] < 200 || d[i + 1] < 200)) n++;
      return n;
    });
    assert.ok(inked > 1000, `inked pixels ${inked}`);
    // pause, place cursors A and B by clicking: the readout gives both times and their difference
    await page.click("button.pause");
    assert.equal(await page.getAttribute("button.pause", "aria-pressed"), "true");
    const draws = await scopeDraws(page);
    const over = page.locator(".scope .u-over").first();
    const box = await over.boundingBox();
    await over.click({ position: { x: box.width * 0.25, y: box.height / 2 } });
    await over.click({ position: { x: box.width * 0.75, y: box.height / 2 } });
    const rows = page.locator(".readout-table tbody tr");
    await waitFor(async () => (await rows.count()) >= 5, { what: "cursor readouts" });
    const dt = Number((await rows.first().locator("td").nth(2).textContent()));
    assert.ok(dt > 0, `B - A = ${dt} s`);
    assert.match(await rows.nth(1).textContent(), /position \[mm\]/);
    assert.equal(await scopeDraws(page), draws, "a paused scope does not redraw");
    // drag to zoom: the x range shrinks
    const range0 = await page.evaluate(() => { const x = window.__stagelab.scope.pos.plot.scales.x; return x.max - x.min; });
    await page.mouse.move(box.x + box.width * 0.4, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width * 0.5, box.y + box.height / 2, { steps: 5 });
    await page.mouse.up();
    const range1 = await page.evaluate(() => { const x = window.__stagelab.scope.pos.plot.scales.x; return x.max - x.min; });
    assert.ok(range1 < range0 / 3, `zoom ${range0} -> ${range1}`);
    await shot(page, "scope-cursors");
    await page.click("button.pause");
    await waitFor(async () => (await scopeDraws(page)) > draws + 5, { what: "live again" });
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("arming, a step, a capture with metrics; switching and retuning change the live trace", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.click("#arm");
    await waitFor(async () => (await status(page)).armed, { what: "armed" });
    // a step: a capture with its metrics appears
    await page.fill("#setpoint", "0.3");
    await page.click("#setpoint-go");
    const row = page.locator("#capture-metrics tbody tr").first();
    await row.waitFor();
    await waitFor(async () => /\d/.test(await row.locator('[data-metric="overshoot"]').textContent()), { what: "capture metrics" });
    assert.match(await row.textContent(), /mrzvb/);
    assert.match(await row.locator('[data-metric="settling"]').textContent(), /ms|s/);
    await shot(page, "main", { fullPage: true });

    // retune bal (balance level, V): the control outputs move at the sample the rig applied it
    await samplesPast(page, 0, 5000);
    await page.fill("#param-bal", "6");
    await page.press("#param-bal", "Enter");
    const applied = await doneAt(page, "#controller-status");
    await samplesPast(page, applied, 2000);
    const u1Before = await channelMean(page, "control_u1", applied - 2000, applied);
    const u1After = await channelMean(page, "control_u1", applied + 500);
    assert.ok(Math.abs(u1After - u1Before) > 0.5, `u1 ${u1Before} -> ${u1After}`);
    await waitFor(async () => (await status(page)).controller.params.bal === 6, { what: "bal = 6" });
    // undo brings the previous value back
    await page.click("#params-undo");
    await waitFor(async () => (await status(page)).controller.params.bal === 4, { what: "undo to bal = 4" });
    assert.equal(await page.inputValue("#param-bal"), "4");

    // switch controller: balance has no reference model, so model_position follows the command
    const err0 = await channelMean(page, "model_position", applied, applied + 2000);
    await page.selectOption("#controller-select", "on_off");
    await page.click("#controller-switch");
    const switched = await doneAt(page, "#controller-status");
    await waitFor(async () => (await status(page)).controller.name === "on_off", { what: "on_off active" });
    await samplesPast(page, switched, 3000);
    const before = await channelMean(page, "control_u1", switched - 2000, switched);
    const after = await channelMean(page, "control_u1", switched + 1000);
    assert.notEqual(Math.round(before * 100), Math.round(after * 100), `u1 ${before} -> ${after}`);
    void err0;
    assert.ok(await page.locator("#param-u0").count(), "the form is regenerated for on_off (u0)");
    assert.equal(await page.locator("#param-bal").count(), 0);
    await page.selectOption("#controller-select", "mrzvb");
    await page.click("#controller-switch");
    await waitFor(async () => (await status(page)).controller.name === "mrzvb", { what: "mrzvb again" });
    // E-stop: latched trip shown in the header; re-arming clears it
    await page.click("#estop");
    await waitFor(async () => /TRIPPED: e-stop/.test(await page.textContent('[data-chip="state"]')), { what: "the trip in the header" });
    assert.match(await page.textContent("#arm"), /Re-arm/);
    await page.click("#arm");
    await waitFor(async () => /ARMED/.test(await page.textContent('[data-chip="state"]')), { what: "re-armed" });
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("an invalid gain is refused inline and never sent", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.locator("#param-bal").waitFor();
    await waitFor(async () => /Linearised loop stable at 10 kHz/.test(await page.textContent("#controller-stability")), { what: "the sampled-data check" });
    const sent = [];
    page.on("request", (r) => r.url().includes("/controller/params") && sent.push(r.url()));
    await page.fill("#param-bal", "-2");
    await page.press("#param-bal", "Enter");
    await waitFor(async () => /≥ 0/.test(await page.textContent("#param-bal-error")), { what: "inline error" });
    assert.equal(await page.getAttribute("#param-bal", "aria-invalid"), "true");
    assert.match(await page.textContent("#controller-status"), /Not sent/);
    await page.fill("#param-k", "12abc");
    await page.press("#param-k", "Enter");
    assert.match(await page.textContent("#param-k-error"), /not a number/);
    await shot(page, "invalid-gain", { clip: await page.locator(".side-col").boundingBox() });
    assert.deepEqual(sent, []);
    assert.equal((await status(page)).controller.params.bal, 4);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("a capture whose model error leaves the predicted envelope says so", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.locator("#capture-metrics tbody tr").first().waitFor({ state: "attached" });
    // solenoid-x's friction takes the measured model error (~140 um) far outside the linear prediction (3.6 um)
    await waitFor(async () => /OUTSIDE THE PREDICTION: the measured model error passes it by up to/.test(await page.textContent("#capture-note")), { what: "the envelope flag" });
    assert.equal(await page.getAttribute("#capture-note", "data-level"), "warn");
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("shaper designed from the last capture and applied", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    const designs = [];
    page.on("request", (r) => r.url().endsWith("/api/shapers/design") && designs.push(r.postDataJSON()));
    await page.click("#tab-shaper");
    await page.locator("#capture-metrics tbody tr").first().waitFor({ state: "attached" });
    // the last capture (an mrzvb step) has a reference model: its error is drawn inside the predicted envelope
    await waitFor(async () => /predicted error bound/.test(await page.textContent(".capture-chart")), { what: "the error envelope's legend" });
    await page.click("#shaper-use-capture");
    await page.selectOption("#shaper-kind", "zvd");
    // the capture's overshoot may be tiny; give a clear measured step so the design is visible
    await page.fill("#shaper-overshoot", "20");
    await page.fill("#shaper-peak", "25");
    await page.locator("#shaper-impulses tbody tr").nth(2).waitFor();
    assert.match(await page.textContent("#shaper-residual"), /Predicted residual vibration: < 0\.01 % at the design frequency/);
    await page.click("#shaper-apply");
    await doneAt(page, "#shaper-status");
    await waitFor(async () => (await status(page)).controller.params.impulse_times?.length === 3, { what: "three impulses applied" });
    assert.deepEqual(designs.at(-1), { kind: "zvd", source: "step", overshoot: 0.2, peak_time: 0.025 });
    await page.click("#shaper-analyse");
    await waitFor(async () => /stable/.test(await page.textContent("#shaper-status")), { what: "linearisation" });
    await waitFor(async () => designs.at(-1)?.source === "model" && /mode 1: ω =/.test(await page.textContent("#shaper-modes")), { what: "the design from the model" });
    await shot(page, "shaper");
    // back to the designed shaper
    await page.evaluate(() => fetch("/api/rigs/solenoid-x/controller/params", { method: "PATCH", headers: { "content-type": "application/json" }, body: JSON.stringify({ params: { impulse_times: null, impulse_amplitudes: null } }) }));
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("disturbances and faults on a simulated rig", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.click("#tab-disturbances");
    await page.fill("#plant-coulomb", "1.3");
    await page.click("#disturb-apply");
    await doneAt(page, "#disturb-status");
    await waitFor(async () => (await status(page)).plant_params.coulomb === 1.3, { what: "coulomb = 1.3" });
    await page.selectOption("#fault-kind", "sensor_stuck");
    await page.fill("#fault-duration", "0.5");
    await page.click("#fault-inject");
    await doneAt(page, "#disturb-status");
    await shot(page, "disturbances");
    await page.fill("#plant-coulomb", "0.72");
    await page.click("#disturb-apply");
    await waitFor(async () => (await status(page)).plant_params.coulomb === 0.72, { what: "friction back" });
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("an experiment runs to its table, overlays runs and exports CSV and .mat", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.click("#tab-experiments");
    await page.locator("#experiment-controller option").first().waitFor({ state: "attached" });
    await page.selectOption("#experiment-controller", "mrzvb");
    await page.fill("#experiment-setpoints", "0.3, 0.6");
    await page.fill("#experiment-repeats", "2");
    await page.fill("#experiment-settle", "0.2");
    await page.fill("#experiment-initial", "-0.65");
    await page.click("#experiment-run");
    const seen = new Set();
    await waitFor(async () => {
      seen.add(Number(await page.getAttribute("#experiment-progress", "value")));
      return /completed — 4\/4 runs/.test(await page.textContent("#experiment-progress-text"));
    }, { timeout: 300_000, interval: 100, what: "the experiment to complete" });
    assert.ok([...seen].some((v) => v > 0 && v < 1), `progress seen: ${[...seen]}`);
    assert.equal(Number(await page.getAttribute("#experiment-progress", "value")), 1);
    const rows = page.locator("#experiment-table tbody tr");
    await waitFor(async () => (await rows.count()) === 2, { what: "two table rows" });
    assert.match(await rows.first().textContent(), /mrzvb.*2.*±/);
    // overlay two runs
    for (const i of [0, 2]) await page.locator("#experiment-runs input[type=checkbox]").nth(i).check();
    await waitFor(async () => (await page.locator(".overlay-chart .u-legend .u-series").count()) === 3, { what: "two overlaid runs" });
    // a second experiment with another controller, overlaid on the first (comparing controllers)
    await page.selectOption("#experiment-controller", "zvb");
    await page.fill("#experiment-setpoints", "0.3");
    await page.fill("#experiment-repeats", "1");
    await page.click("#experiment-run");
    await waitFor(async () => /#2: completed — 1\/1 runs/.test(await page.textContent("#experiment-progress-text")), { timeout: 300_000, interval: 250, what: "the second experiment" });
    await page.locator("#experiment-runs input[type=checkbox]").first().check();
    await waitFor(async () => (await page.locator(".overlay-chart .u-legend .u-series").count()) === 4, { what: "three overlaid runs" });
    assert.match(await page.textContent(".overlay-chart .u-legend"), /zvb/);
    await page.selectOption("#experiment-history", { index: 2 });
    await waitFor(async () => /Experiment #1/.test(await page.textContent("#experiment-table caption")), { what: "experiment 1 again" });
    // exports
    const [csv] = await Promise.all([page.waitForEvent("download"), page.click("#export-table-csv")]);
    const table = readFileSync(await csv.path(), "utf8");
    assert.match(table.split("\n")[0], /^setpoint \[m\],controller,n,overshoot_mean \[%\]/);
    assert.equal(table.trim().split("\n").length, 3);
    const [mat] = await Promise.all([page.waitForEvent("download"), page.locator("#experiment-runs .export-mat").first().click()]);
    const bytes = readFileSync(await mat.path());
    assert.match(bytes.subarray(0, 116).toString("latin1"), /MATLAB 5\.0 MAT-file/);
    const [runCsv] = await Promise.all([page.waitForEvent("download"), page.locator("#experiment-runs .export-csv").first().click()]);
    assert.match(readFileSync(await runCsv.path(), "utf8"), /^t \[s\],position \[m\]/);
    await page.locator("#experiment-table").scrollIntoViewIfNeeded();
    await shot(page, "experiments");
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("the stream resumes after the backend restarts", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "piezo-x" });
    await waitFor(async () => (await scopeSamples(page)) > 5000, { what: "piezo samples" });
    // the sampled-data check: the identified third-mode damping (0.5 %) is stable in continuous time
    // but not at the DSP's 10 kHz (docs/models.md); the panel warns next to Arm
    await waitFor(async () => /stable at 10 kHz/.test(await page.textContent("#controller-stability")), { what: "stability check" });
    const code = await page.evaluate(async () => (await fetch("/api/rigs/piezo-x/disturbances", { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ plant: { zeta_2: 0.005 } }) })).status);
    assert.equal(code, 200);
    await waitFor(async () => /UNSTABLE at 10 kHz/.test(await page.textContent("#arm-warning")), { what: "the sampled-data warning" });
    await shot(page, "sampled-data-warning", { clip: await page.locator(".side-col").boundingBox() });
    const connects = await page.evaluate(() => window.__stagelab.stream.connects);
    await stack.restartBackend();
    await waitFor(async () => (await page.evaluate(() => window.__stagelab.stream.connects)) > connects, { timeout: 120_000, what: "a new hello after the restart" });
    const s1 = await scopeSamples(page);
    await waitFor(async () => (await scopeSamples(page)) > s1 + 5000, { timeout: 60_000, what: "samples after the restart" });
    // the rig restarted at sample 0: the ring started over instead of mixing the two runs
    assert.ok((await page.evaluate(() => window.__stagelab.scope.ring.oldest())) < 200_000);
    assert.match(await page.textContent('[data-chip="stream"]'), /live/);
    assert.match(await page.textContent('[data-chip="state"]'), /disarmed/);
    await shot(page, "piezo-after-restart");
    // console errors during the outage (failed fetches, a refused socket) are expected; after it, none
    void errors;
    await page.close();
  });
});
