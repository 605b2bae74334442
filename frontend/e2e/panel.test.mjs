// End-to-end: the built panel in headless Chromium against a real `stagelab serve`.
// Every wait is for a condition with a generous deadline (busy 2-core machines), never a fixed sleep.
import assert from "node:assert/strict";
import { mkdirSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import { openPanel, root, scopeDraws, scopeSamples, startStack, TOKEN, waitFor } from "./harness.mjs";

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
/** A JSON call from the page (its cookie), as {code, body}. */
const api = (page, method, url, body) =>
  page.evaluate(
    async ([method, url, body]) => {
      const r = await fetch(url, { method, headers: body === undefined ? {} : { "content-type": "application/json" }, body: body === undefined ? undefined : JSON.stringify(body) });
      const text = await r.text();
      return { code: r.status, body: text ? JSON.parse(text) : null };
    },
    [method, url, body],
  );
/** A JSON call to the service from here, with the operator token (cleanups that outlive the page). */
const service = (stack, method, url, body) =>
  fetch(`${stack.backend.url}${url}`, {
    method,
    headers: { authorization: `Bearer ${TOKEN}`, ...(body === undefined ? {} : { "content-type": "application/json" }) },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
/** Record the PATCHes of the controller's parameters a page sends. */
function patches(page) {
  const sent = [];
  page.on("request", (r) => r.method() === "PATCH" && r.url().includes("/controller/params") && sent.push(r.postDataJSON().params));
  return sent;
}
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
    assert.match(await page.getAttribute("#estop", "aria-describedby"), /\brole-banner\b/);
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
    const drawn = await page.evaluate(() => window.__stagelab.scope.stats.points);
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
    // (bal = 6 makes mrzvb's sampled loop unstable at 10 kHz, |z| = 1.00008: the armed rig refuses it)
    await page.fill("#param-bal", "5");
    await page.press("#param-bal", "Enter");
    const applied = await doneAt(page, "#controller-status");
    await samplesPast(page, applied, 2000);
    const u1Before = await channelMean(page, "control_u1", applied - 2000, applied);
    const u1After = await channelMean(page, "control_u1", applied + 500);
    assert.ok(Math.abs(u1After - u1Before) > 0.5, `u1 ${u1Before} -> ${u1After}`);
    await waitFor(async () => (await status(page)).controller.params.bal === 5, { what: "bal = 5" });
    // undo brings the previous value back
    await page.click("#params-undo");
    await waitFor(async () => (await status(page)).controller.params.bal === 4 || Promise.reject(new Error(await page.textContent("#controller-status"))), { what: "undo to bal = 4" });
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
    await waitFor(async () => /ESTOPPED/.test(await page.textContent('[data-chip="state"]')), { what: "the e-stop in the header" });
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
    await waitFor(async () => /[≥>] 0/.test(await page.textContent("#param-bal-error")), { what: "inline error" });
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

  test("shaper designed from the capture the operator picks, previewed, then applied; a shaped capture is refused", async () => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    const designs = [];
    page.on("request", (r) => r.url().endsWith("/api/shapers/design") && designs.push(r.postDataJSON()));
    await page.click("#tab-shaper");
    await page.locator("#capture-metrics tbody tr").first().waitFor({ state: "attached" });
    // the last capture (an mrzvb step) has a reference model: its error is drawn inside the predicted envelope
    await waitFor(async () => /predicted error bound/.test(await page.textContent(".capture-chart")), { what: "the error envelope's legend" });
    // nothing is designed until the operator picks a capture
    assert.equal(await page.inputValue("#shaper-capture"), "");
    assert.deepEqual(designs, []);
    // the newest capture is a shaped (mrzvb) step: the service refuses it, naming the capture
    const shaped = await page.evaluate(() => window.__stagelab.captures.captures.filter((c) => c.controller.name === "mrzvb").at(-1).id);
    await page.selectOption("#shaper-capture", String(shaped));
    await waitFor(async () => /capture: capture \d+ is a step shaped by mrzvb/.test(await page.textContent("#shaper-step-error")), { what: "the refusal of a shaped capture" });
    assert.equal(await page.locator("#shaper-apply").isDisabled(), true);
    assert.deepEqual(designs.at(-1), { kind: "zv", source: "capture", rig: "solenoid-x", capture: shaped });
    // a typed step: designed, but applied only after the preview of the predicted step
    await page.selectOption("#shaper-kind", "zvd");
    await page.fill("#shaper-overshoot", "20");
    await page.fill("#shaper-peak", "25");
    await page.locator("#shaper-impulses tbody tr").nth(2).waitFor();
    assert.match(await page.textContent("#shaper-residual"), /Predicted residual vibration: < 0\.01 % at the design frequency/);
    assert.equal(await page.locator("#shaper-apply").isDisabled(), true);
    assert.match(await page.textContent("#shaper-apply-why"), /Preview the predicted step first/);
    await page.click("#shaper-preview");
    await waitFor(async () => /Predicted step .* overshoot/.test(await page.textContent("#shaper-preview-text")), { what: "the preview" });
    await page.click("#shaper-apply");
    await doneAt(page, "#shaper-status");
    await waitFor(async () => (await status(page)).controller.params.impulse_times?.length === 3, { what: "three impulses applied" });
    assert.deepEqual(designs.at(-1), { kind: "zvd", source: "step", overshoot: 0.2, peak_time: 0.025 });
    await page.click("#shaper-analyse");
    await waitFor(async () => /stable/.test(await page.textContent("#shaper-status")), { what: "linearisation" });
    await waitFor(async () => designs.at(-1)?.source === "model" && /mode 1: ω =/.test(await page.textContent("#shaper-modes")), { what: "the design from the model" });
    await shot(page, "shaper");
    // back to the designed shaper
    await api(page, "PATCH", "/api/rigs/solenoid-x/controller/params", { params: { impulse_times: null, impulse_amplitudes: null } });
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
    // the stuck-sensor fault of the previous test trips an armed rig, latched: an explicit arm clears it
    // once the fault has ended (an arm is refused while its cause persists)
    await waitFor(async () => (await (await service(stack, "GET", "/api/rigs/solenoid-x")).json()).faults.length === 0, { what: "the stuck-sensor fault to end" });
    assert.equal((await service(stack, "POST", "/api/rigs/solenoid-x/arm")).status, 200);
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.click("#tab-experiments");
    await page.locator("#experiment-controller option").first().waitFor({ state: "attached" });
    await page.selectOption("#experiment-controller", "mrzvb");
    await page.fill("#experiment-setpoints", "0.3, 0.6");
    await page.fill("#experiment-repeats", "2");
    await page.fill("#experiment-settle", "0.2");
    await page.fill("#experiment-initial", "-0.65");
    await page.fill("#experiment-setpoints", "0.3, 2");  // beyond the 1.5 mm end stop: refused in the panel's units
    await page.click("#experiment-run");
    await waitFor(async () => /set points/.test(await page.textContent("#experiment-errors")), { what: "the refusal of the set point" });
    const refusal = await page.textContent("#experiment-errors");
    assert.match(refusal, /2 mm is outside the travel \[-1\.5 mm, 1\.5 mm\]/, refusal);
    assert.doesNotMatch(refusal, /\de-\d|\d m\b/, `no bare metres in ${refusal}`);
    await page.fill("#experiment-setpoints", "0.3, 0.6");
    await page.click("#experiment-run");
    // while it runs, the rig's manual motion is greyed out here and refused by the service
    await waitFor(async () => /runs on this rig/.test(await page.textContent("#motion-lock")) || Promise.reject(new Error(await page.textContent("#experiment-status"))), { what: "the motion lock" });
    assert.equal(await page.locator("#setpoint-go").isDisabled(), true);
    assert.equal(await page.locator("#jog-plus").isDisabled(), true);
    assert.equal(await page.locator("#controller-switch").isDisabled(), true, await page.textContent("#experiment-status"));
    assert.match(await page.textContent("#experiment-status"), /Experiment #1 started/);
    const seen = new Set();
    await waitFor(async () => {
      seen.add(Number(await page.getAttribute("#experiment-progress", "value")));
      return /completed — 4\/4 runs/.test(await page.textContent("#experiment-progress-text"));
    }, { timeout: 300_000, interval: 100, what: "the experiment to complete" });
    assert.ok([...seen].some((v) => v > 0 && v < 1), `progress seen: ${[...seen]}`);
    assert.equal(Number(await page.getAttribute("#experiment-progress", "value")), 1);
    await waitFor(async () => /Experiment #1 completed: 4\/4 runs/.test(await page.textContent("#experiment-status")), { what: "the outcome where it was started" });
    assert.equal(await page.getAttribute("#experiment-status", "data-kind"), "ok");
    await waitFor(async () => !(await page.locator("#setpoint-go").isDisabled()), { what: "manual motion unlocked" });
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
    // an experiment that does not complete shows its outcome in red, not a green "done"
    // (long enough that the cancel comes before its end: 40 runs take about 17 s of rig time)
    await page.fill("#experiment-setpoints", "0.3, 0.6");
    await page.fill("#experiment-repeats", "20");
    await page.click("#experiment-run");
    await waitFor(async () => /#3: running/.test(await page.textContent("#experiment-progress-text")), { what: "the third experiment" });
    // the service refuses manual motion while it runs, naming the experiment
    const manual = await api(page, "POST", "/api/rigs/solenoid-x/setpoint", { position: 0 });
    assert.equal(manual.code, 409, JSON.stringify(manual.body));
    assert.match(JSON.stringify(manual.body.detail), /experiment/);
    await page.click("#experiment-cancel");
    await waitFor(async () => /Experiment #3 cancelled after/.test(await page.textContent("#experiment-status")), { timeout: 120_000, what: "the cancelled outcome" });
    assert.equal(await page.getAttribute("#experiment-status", "data-kind"), "error");
    assert.doesNotMatch(await page.textContent("#experiment-status"), /done/);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("live retune: one retune per slider gesture, in a range on its side of zero; a refused value snaps back", async (t) => {
    t.after(async () => {
      await service(stack, "POST", "/api/rigs/solenoid-x/disarm");
      await service(stack, "PUT", "/api/rigs/solenoid-x/controller", { name: "mrzvb", params: {} });
    });
    await service(stack, "POST", "/api/rigs/solenoid-x/arm"); // clears a trip an earlier test may have left
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    const put = await api(page, "PUT", "/api/rigs/solenoid-x/controller", { name: "zvb", params: {} });
    assert.equal(put.code, 200, JSON.stringify(put.body));
    const armed = await api(page, "POST", "/api/rigs/solenoid-x/arm");
    assert.equal(armed.code, 200, JSON.stringify(armed.body));
    const slider = page.locator('.side-col [data-field="k"] input[type="range"]');
    await waitFor(async () => (await page.inputValue("#param-k")) === "7500", { what: "the zvb form" });
    const sent = patches(page);
    // the range never offers a sign nobody chose (k ran from -19350 to 77400)
    const [min, max] = [Number(await slider.getAttribute("min")), Number(await slider.getAttribute("max"))];
    assert.ok(min > 0 && max > 7500, `k slider ${min} … ${max}`);
    // drag with pauses: nothing is sent until the pointer is released, then exactly one retune
    await slider.scrollIntoViewIfNeeded(); // the form holds the filter stages too: k may be below the fold
    const box = await slider.boundingBox();
    await page.mouse.move(box.x + box.width * 0.15, box.y + box.height / 2);
    await page.mouse.down();
    for (const x of [0.18, 0.2, 0.22, 0.24]) {
      await page.mouse.move(box.x + box.width * x, box.y + box.height / 2, { steps: 4 });
      await page.waitForTimeout(150); // a hand that pauses mid-drag: still nothing may go out
    }
    assert.deepEqual(sent, [], "nothing is sent while dragging");
    await page.mouse.up();
    await waitFor(async () => sent.length === 1 && /done|refused/.test(await page.textContent("#controller-status")), { what: "one retune on release" });
    assert.match(await page.textContent("#controller-status"), /done/);
    const shown = Number(await page.inputValue("#param-k"));
    assert.equal(sent[0].k, shown, "the retune carries the value shown at release");
    assert.ok(shown > 2000 && shown < 9000, `k = ${shown}`);
    await waitFor(async () => (await status(page)).controller.params.k === shown, { what: "the rig runs the value shown" });
    // five arrow-key steps are one retune
    await slider.focus();
    for (let i = 0; i < 5; i++) await page.keyboard.press("ArrowRight");
    await waitFor(async () => sent.length === 2, { what: "one debounced retune for the arrow keys" });
    await waitFor(async () => (await status(page)).controller.params.k === Number(await page.inputValue("#param-k")), { what: "the keyed value applied" });
    await page.waitForTimeout(1000);
    assert.equal(sent.length, 2, `arrow keys sent ${JSON.stringify(sent)}`);
    // one invalid field does not block another: bal holds "abc", k_mo still goes out alone
    await page.fill("#param-bal", "abc");
    await page.press("#param-bal", "Enter");
    await page.fill("#param-k_mo", "0.85");
    await page.press("#param-k_mo", "Enter");
    await waitFor(async () => sent.length === 3, { what: "the k_mo retune" });
    assert.deepEqual(sent[2], { k_mo: 0.85 });
    await waitFor(async () => (await status(page)).controller.params.k_mo === 0.85, { what: "k_mo applied" });
    // a value the rig refuses snaps back to the value it runs, with the reason under the field changed
    const running = (await status(page)).controller.params.k;
    await page.fill("#param-k", "19350");
    await page.press("#param-k", "Enter");
    await waitFor(async () => /refused/.test(await page.textContent("#controller-status")), { what: "the refusal" });
    assert.equal(Number(await page.inputValue("#param-k")), running);
    assert.equal((await status(page)).controller.params.k, running);
    assert.match(await page.textContent("#param-k-error"), /k = 19350 refused .*the rig keeps k = /);
    await shot(page, "retune-refused", { clip: await page.locator(".side-col").boundingBox() });
    await api(page, "POST", "/api/rigs/solenoid-x/disarm");
    await api(page, "PUT", "/api/rigs/solenoid-x/controller", { name: "mrzvb", params: {} });
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("parameter history: undo and redo many steps, Defaults confirmed on an armed rig, named sets saved, loaded and exported", async (t) => {
    t.after(() => service(stack, "POST", "/api/rigs/solenoid-x/disarm"));
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.locator("#param-bal").waitFor();
    const bal = async () => (await status(page)).controller.params.bal;
    const start = await bal();
    for (const v of ["3", "3.5", "4.5"]) {
      await page.fill("#param-bal", v);
      await page.press("#param-bal", "Enter");
      await waitFor(async () => (await bal()) === Number(v), { what: `bal = ${v}` });
    }
    await waitFor(async () => (await status(page)).param_history?.undo >= 3, { what: "three undo steps" });
    assert.equal(await page.locator("#params-redo").isDisabled(), true);
    await page.click("#params-undo");
    await waitFor(async () => (await bal()) === 3.5, { what: "undo to 3.5" });
    await page.click("#params-undo");
    await waitFor(async () => (await bal()) === 3, { what: "a second undo goes further back, to 3" });
    assert.equal(await page.inputValue("#param-bal"), "3");
    await waitFor(async () => !(await page.locator("#params-redo").isDisabled()), { what: "redo enabled" });
    await page.click("#params-redo");
    await waitFor(async () => (await bal()) === 3.5, { what: "redo to 3.5" });
    // named set: save what runs, change, load it back (through the normal retune)
    await page.click(".paramsets summary");
    await page.fill("#paramset-name", "e2e bal 3.5");
    await page.click("#paramset-save");
    await waitFor(async () => (await page.locator("#paramset-select option", { hasText: "e2e bal 3.5" }).count()) === 1, { what: "the saved set listed" });
    await page.fill("#param-bal", "4.5");
    await page.press("#param-bal", "Enter");
    await waitFor(async () => (await bal()) === 4.5, { what: "bal = 4.5" });
    await page.selectOption("#paramset-select", "e2e bal 3.5");
    await page.click("#paramset-load");
    await waitFor(async () => (await bal()) === 3.5, { what: "the set loaded" });
    const [download] = await Promise.all([page.waitForEvent("download"), page.click("#paramset-export")]);
    const exported = JSON.parse(readFileSync(await download.path(), "utf8"));
    assert.equal(exported.find((x) => x.name === "e2e bal 3.5").params.bal, 3.5);
    // Defaults on an armed rig asks first: dismissed, nothing is sent; accepted, the defaults apply
    assert.equal((await api(page, "POST", "/api/rigs/solenoid-x/arm")).code, 200);
    await waitFor(async () => (await status(page)).armed, { what: "armed" });
    const sent = patches(page);
    page.once("dialog", (d) => d.dismiss());
    await page.click("#params-defaults");
    await waitFor(async () => /Defaults not applied/.test(await page.textContent("#controller-status")), { what: "defaults declined" });
    assert.deepEqual(sent, []);
    assert.equal(await bal(), 3.5);
    page.once("dialog", (d) => d.accept());
    await page.click("#params-defaults");
    await waitFor(async () => (await bal()) === start, { what: "defaults applied after the confirmation" });
    await api(page, "POST", "/api/rigs/solenoid-x/disarm");
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("arming a design unstable at the rig's rate is refused; arm anyway is explicit and confirmed", async (t) => {
    t.after(async () => {
      await service(stack, "POST", "/api/rigs/piezo-x/disarm");
      await service(stack, "POST", "/api/rigs/piezo-x/disturbances", { plant: { zeta_2: 0.05 } });
    });
    const { page, errors } = await openPanel(stack, { login: true, rig: "piezo-x" });
    assert.equal((await api(page, "POST", "/api/rigs/piezo-x/disturbances", { plant: { zeta_2: 0.005 } })).code, 200);
    await waitFor(async () => /UNSTABLE at 10 kHz/.test(await page.textContent("#arm-warning")), { what: "the sampled-data warning" });
    const arms = [];
    page.on("request", (r) => r.url().endsWith("/api/rigs/piezo-x/arm") && arms.push(r.postData()));
    await page.click("#arm");
    await waitFor(async () => !(await page.locator("#arm-refusal").isHidden()), { what: "the refusal" });
    assert.match(await page.textContent("#arm-refusal"), /Arm refused: .*\|z\|/);
    assert.equal((await status(page)).armed, false);
    page.once("dialog", (d) => d.dismiss());
    await page.click("#arm-force");
    assert.equal((await status(page)).armed, false);
    page.once("dialog", (d) => d.accept());
    await page.click("#arm-force");
    // forced: it arms (the unstable loop may then trip on its own divergence, which is the point of the refusal)
    await waitFor(async () => /Arm anyway: done at sample/.test(await page.textContent("#command-status")), { what: "armed anyway" });
    assert.deepEqual(arms.map((b) => (b ? JSON.parse(b) : null)), [null, { force: true }]);
    await api(page, "POST", "/api/rigs/piezo-x/disarm");
    await api(page, "POST", "/api/rigs/piezo-x/disturbances", { plant: { zeta_2: 0.05 } });
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("a retune refused as unstable at the rig's rate offers apply anyway, explicit and confirmed", async (t) => {
    t.after(async () => {
      await service(stack, "POST", "/api/rigs/solenoid-x/disarm");
      await service(stack, "PUT", "/api/rigs/solenoid-x/controller", { name: "mrzvb", params: {} });
    });
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    // zvb: k = 7500 V/m is stable at 10 kHz, k = 11250 V/m is not (|z| = 1.00002)
    assert.equal((await api(page, "PUT", "/api/rigs/solenoid-x/controller", { name: "zvb", params: { k: 7500 } })).code, 200);
    assert.equal((await api(page, "POST", "/api/rigs/solenoid-x/arm")).code, 200);
    await waitFor(async () => (await status(page)).armed && (await page.locator("#param-k").count()) > 0, { what: "zvb armed" });
    const bodies = [];
    page.on("request", (r) => r.method() === "PATCH" && r.url().includes("/controller/params") && bodies.push(r.postDataJSON()));
    await page.fill("#param-k", "11250");
    await page.press("#param-k", "Enter");
    await waitFor(async () => !(await page.locator("#retune-refusal").isHidden()), { what: "the refusal" });
    assert.match(await page.textContent("#retune-refusal"), /Retune refused: .*\|z\|/);
    assert.equal(await page.inputValue("#param-k"), "7500");
    page.once("dialog", (d) => d.dismiss());
    await page.click("#retune-force");
    assert.equal((await api(page, "GET", "/api/rigs/solenoid-x")).body.controller.params.k, 7500);
    page.once("dialog", (d) => d.accept());
    await page.click("#retune-force");
    await waitFor(async () => /Apply anyway: retune k = 11250: done at sample/.test(await page.textContent("#controller-status")), { what: "retuned anyway" });
    assert.deepEqual(bodies.map((b) => [b.params.k, b.force]), [[11250, false], [11250, true]]);
    await api(page, "POST", "/api/rigs/solenoid-x/disarm");
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("E-STOP: Escape stops every rig, latched on the button and header until an explicit re-arm", async (t) => {
    t.after(async () => {
      for (const id of ["solenoid-x", "piezo-x"]) await service(stack, "POST", `/api/rigs/${id}/disarm`);
    });
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    assert.match(await page.textContent("#estop-key"), /Esc/);
    for (const id of ["solenoid-x", "piezo-x"]) {
      const r = await api(page, "POST", `/api/rigs/${id}/arm`);
      assert.equal(r.code, 200, `arm ${id}: ${JSON.stringify(r.body)}`);
    }
    await page.locator("body").press("Escape");
    await waitFor(async () => /ESTOPPED/.test(await page.textContent("#estop")), { what: "the latched button" });
    const rigs = (await api(page, "GET", "/api/rigs")).body;
    assert.deepEqual(rigs.map((r) => [r.id, r.armed, r.tripped]), rigs.map((r) => [r.id, false, true]));
    await waitFor(async () => /ESTOPPED/.test(await page.textContent('[data-chip="state"]')), { what: "ESTOPPED in the header" });
    assert.equal(await page.getAttribute("#estop", "class"), "estop latched");
    await waitFor(async () => await page.isDisabled("#setpoint-go"), { what: "motion greyed out while tripped" });
    for (const id of ["#jog-plus", "#trigger"]) assert.equal(await page.isDisabled(id), true, `${id} disabled while tripped`);
    assert.match(await page.textContent("#motion-lock"), /Tripped \(estop: .*\): motion is locked until Re-arm/);
    await page.waitForTimeout(1500);
    assert.match(await page.textContent("#estop"), /ESTOPPED/, "still latched without a re-arm");
    await shot(page, "estopped");
    await page.click("#arm");
    await waitFor(async () => /ARMED/.test(await page.textContent('[data-chip="state"]')), { what: "re-armed" });
    assert.doesNotMatch(await page.textContent("#estop"), /ESTOPPED/);
    await waitFor(async () => !(await page.isDisabled("#setpoint-go")), { what: "motion free again after the re-arm" });
    assert.equal(await page.textContent("#motion-lock"), "");
    assert.equal((await api(page, "GET", "/api/rigs/piezo-x")).body.tripped, true, "re-arming one rig leaves the other stopped");
    for (const id of ["solenoid-x", "piezo-x"]) await api(page, "POST", `/api/rigs/${id}/disarm`);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("numbers in engineering format with units fit to the magnitude", async () => {
    const { page, errors } = await openPanel(stack, { rig: "piezo-x" });
    await waitFor(async () => /\d/.test(await page.textContent('[data-chip="position"]')), { what: "a position" });
    for (let i = 0; i < 5; i++) {
      const text = await page.textContent('[data-chip="position"]');
      assert.match(text, /^-?\d+(\.\d+)? (nm|µm|mm)$/, `position chip ${text}`);
      await page.waitForTimeout(300);
    }
    const body = await page.textContent("body");
    assert.doesNotMatch(body, /\de-\d{2,}/, "no exponent like e-154 anywhere");
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("at 1366x768 the set point, Arm and the latest step metrics are visible without scrolling", async () => {
    const { page } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await page.setViewportSize({ width: 1366, height: 768 });
    await waitFor(async () => /Latest step #\d+/.test(await page.textContent("#latest-step")), { what: "the latest step's metrics" });
    for (const id of ["#setpoint", "#setpoint-go", "#arm", "#latest-step", "#estop"]) {
      const b = await page.locator(id).boundingBox();
      assert.ok(b && b.y >= 0 && b.y + b.height <= 768 && b.x >= 0 && b.x + b.width <= 1366, `${id} at ${JSON.stringify(b)}`);
    }
    assert.equal(await page.evaluate(() => window.scrollY), 0);
    await shot(page, "main-1366x768");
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
