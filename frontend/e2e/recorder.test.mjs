// End-to-end: the Recorder tab and an experiment of two controllers on solenoid-x, against a real
// `stagelab serve` in headless Chromium. A single trigger on the position (its level typed in the display
// unit, mm) fires a capture listed with source "trigger"; a recording of every channel starts, stops and
// offers its downloads; an experiment of mrzvb and a labelled zvb gives a table row per controller, the
// refusal of an unstable second controller shown next to it. Readers see the operator controls disabled.
// Every wait is for a condition with a generous deadline (busy 2-core machines), never a fixed sleep.
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { after, before, describe, test } from "node:test";
import { openPanel, startStack, TOKEN, waitFor } from "./harness.mjs";

const RIG = "solenoid-x";
const status = (page) => page.evaluate(() => window.__stagelab.ctx.status);
const service = async (stack, method, url) => (await fetch(`${stack.backend.url}${url}`, { method, headers: { authorization: `Bearer ${TOKEN}` } })).json();

describe("the recorder and a two-controller experiment in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  before(async () => {
    stack = await startStack();
  });
  after(async () => {
    await stack?.close();
  });

  test("a reader sees the recorder's controls disabled", async () => {
    const { page, errors } = await openPanel(stack, { rig: RIG });
    await page.click("#tab-recorder");
    await page.locator("#trigger-channel option").first().waitFor({ state: "attached" });
    for (const id of ["#trigger-set", "#trigger-clear", "#recording-start", "#experiment-add-controller"]) assert.equal(await page.locator(id).isDisabled(), true, id);
    assert.deepEqual(errors, []);
    await page.close();
  });

  test("a trigger fires a capture, a recording is kept, two controllers give two table rows", async (t) => {
    t.after(() => service(stack, "POST", `/api/rigs/${RIG}/disarm`));
    const { page, errors } = await openPanel(stack, { login: true, rig: RIG });
    await waitFor(async () => (await status(page))?.id === RIG && !(await page.locator("#arm").isDisabled()), { what: "the rig shown, Arm enabled" });
    await waitFor(async () => {
      if ((await status(page)).armed) return true;
      if (!/Arm…$/.test(await page.textContent("#command-status"))) await page.click("#arm");
      return Promise.reject(new Error(await page.textContent("#command-status")));
    }, { interval: 1000, what: "armed" });
    const start = (await status(page)).position;

    // the trigger: the position rising through a level typed in mm, once
    await page.click("#tab-recorder");
    const channels = await page.locator("#trigger-channel option").evaluateAll((o) => o.map((e) => e.value));
    assert.deepEqual(channels, (await status(page)).channels);
    await page.selectOption("#trigger-channel", "position");
    assert.equal(await page.textContent("#trigger-level-unit"), "[mm]");
    const s = await status(page);
    await page.selectOption("#trigger-channel", `control_${s.inputs[0]}`);
    assert.equal(await page.textContent("#trigger-level-unit"), `[${s.input_units[0]}]`);
    await page.selectOption("#trigger-channel", "position");
    const level = start * 1e3 + 0.1; // mm: crossed by a 0.2 mm step
    await page.fill("#trigger-level", String(level));
    await page.selectOption("#trigger-mode", "single");
    await page.fill("#trigger-pre", "5");
    await page.fill("#trigger-post", "20");
    await page.click("#trigger-set");
    await waitFor(async () => /waiting/.test(await page.textContent("#trigger-state")) || Promise.reject(new Error(await page.textContent("#trigger-status"))), { what: "the trigger waiting" });
    const config = await service(stack, "GET", `/api/rigs/${RIG}/trigger/config`);
    assert.ok(Math.abs(config.level - level / 1e3) < 1e-12, `level ${config.level} m`);
    assert.deepEqual([config.channel, config.edge, config.mode, config.pre, config.post], ["position", "rising", "single", 0.005, 0.02]);
    await page.fill("#setpoint", String(start * 1e3 + 0.2));
    await page.click("#setpoint-go");
    await waitFor(async () => /done.*1 firing, last trigger sample/.test(await page.textContent("#trigger-state")), { what: "the single trigger done" });
    await page.click("#tab-captures");
    const triggered = page.locator('#capture-metrics td[data-source="trigger"]');
    await triggered.first().waitFor();
    assert.match(await triggered.first().textContent(), /^trigger: position rising #1$/);
    await page.locator('#capture-metrics td[data-source="step"]').first().waitFor();
    await page.click("#tab-recorder");
    await page.click("#trigger-clear");
    await waitFor(async () => (await page.textContent("#trigger-state")) === "Trigger off.", { what: "the trigger cleared" });

    // a recording of every channel (all selected by default), stopped by hand
    assert.equal(await page.locator("#recording-channels option:checked").count(), channels.length);
    await page.fill("#recording-max-duration", "60");
    await page.click("#recording-start");
    const row = page.locator("#recording-list tbody tr").first();
    await waitFor(async () => (await row.getAttribute("data-status")) === "running" && Number((await row.locator("td").nth(4).textContent()).replace(/\D/g, "")) > 0, { what: "a recording with samples" });
    assert.equal(await page.locator("#recording-stop").isDisabled(), false);
    await page.click("#recording-stop");
    await waitFor(async () => (await row.getAttribute("data-status")) === "completed", { what: "the recording stopped" });
    assert.equal(await page.locator("#recording-stop").isDisabled(), true);
    assert.match(await row.textContent(), /stopped by/);
    assert.match(await row.locator("td").nth(6).textContent(), /^[\d.]+ (k|M)?B$/);
    const id = await row.getAttribute("data-recording");
    for (const kind of ["parquet", "csv", "mat"]) assert.equal(await row.locator(`.export-${kind}`).getAttribute("href"), `/api/recordings/${id}/data.${kind}`);
    const [parquet] = await Promise.all([page.waitForEvent("download"), row.locator(".export-parquet").click()]);
    assert.equal(readFileSync(await parquet.path()).subarray(0, 4).toString("latin1"), "PAR1");

    // an experiment of two controllers: an unstable second one is refused next to its entry
    await page.click("#tab-experiments");
    await page.selectOption("#experiment-controller", "mrzvb");
    await page.click("#experiment-add-controller");
    await page.selectOption("#experiment-controller-2", "zvb");
    await page.fill("#experiment-setpoints", "0.3");
    await page.fill("#experiment-repeats", "1");
    await page.fill("#experiment-settle", "0.1");
    await page.fill("#experiment-initial", "-0.65");
    await page.click('.controller-entry[data-entry="1"] summary');
    await page.fill("#exp-param-2-k", "11250");
    await page.click("#experiment-run");
    await waitFor(async () => /unstable/.test(await page.textContent("#experiment-controller-errors-2")), { what: "the refusal next to controller 2" });
    assert.equal(await page.textContent("#experiment-controller-errors"), "");
    await page.fill("#exp-param-2-k", "6000");
    await page.fill("#experiment-label-2", "ZVB (K = 6000)");
    await page.click("#experiment-run");
    const seen = new Set();
    await waitFor(async () => {
      seen.add(await page.getAttribute("#experiment-progress", "data-controller"));
      return /completed — 2\/2 runs/.test(await page.textContent("#experiment-progress-text"));
    }, { timeout: 300_000, interval: 100, what: "the experiment to complete" });
    // (polled every 0.5 s, these short runs may all pass unseen; what shows is one of the two)
    seen.delete("");
    seen.delete(null);
    assert.ok([...seen].every((c) => ["mrzvb", "ZVB (K = 6000)"].includes(c)), `controllers seen running: ${[...seen]}`);
    const groups = await page.locator("#experiment-table tbody").evaluateAll((b) => b.map((e) => [e.dataset.controller, e.querySelectorAll("tr").length]));
    assert.deepEqual(groups, [["mrzvb", 1], ["ZVB (K = 6000)", 1]]);
    assert.match(await page.locator("#experiment-table tbody tr").nth(1).textContent(), /^ZVB \(K = 6000\)0\.3.*±/);
    const detail = await service(stack, "GET", "/api/experiments?limit=1");
    assert.equal(await page.getAttribute("#export-zip", "href"), `/api/experiments/${detail[0].id}/data.zip`);
    const [zip] = await Promise.all([page.waitForEvent("download"), page.click("#export-zip")]);
    assert.equal(readFileSync(await zip.path()).subarray(0, 2).toString("latin1"), "PK");
    assert.deepEqual(errors, []);
    await page.close();
  });
});
