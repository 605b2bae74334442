// End-to-end: the Sweeps tab against a real `stagelab serve` in headless Chromium, as a reader (no token).
// A misspelt field is refused naming it; a 2 x 2 corner of Table 5.2's PI grid on the piezo stage runs to
// completion, its heatmap shows one cell per gain pair marked as the service's rows say (unstable cells
// apart), the table shows units, and the export links download the same rows. A 10,000-scenario Monte
// Carlo is cancelled while it runs: it reads cancelled, with the rows computed so far (fewer than the
// total) in the panel's table and in the service.
// Every wait is for a condition with a generous deadline (busy 2-core machines), never a fixed sleep.
import assert from "node:assert/strict";
import { after, before, describe, test } from "node:test";
import { openPanel, startStack, waitFor } from "./harness.mjs";

/** Long enough to be running when Cancel is pressed (the same plant, so the workers' kernel is compiled); a
 * Monte Carlo, so the panel draws no 10,000-cell heatmap on every poll. */
const LONG = {
  base: { plant: { model: "piezo_cruciform" }, controller: { name: "pi", params: {} }, setpoint: 1e-6, duration: 0.2 },
  random: { n: 10000, seed: 1, vary: { "controller.params.ki": { uniform: [100, 1000] } } },
  metrics: ["rmse"],
  workers: 1,
};
const SPEC = {
  base: { plant: { model: "piezo_cruciform" }, controller: { name: "pi", params: {} }, setpoint: 1e-6, duration: 0.02 },
  grid: { "controller.params.kp": [0.3, 5], "controller.params.ki": [333, 3000] },
  metrics: ["rmse", "overshoot_percent"],
  workers: 1,
};

describe("the Sweeps tab in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  before(async () => {
    stack = await startStack();
  });
  after(async () => {
    await stack?.close();
  });

  test("a bad field is named; a 2 x 2 PI grid runs, its heatmap cells are marked, its table exported", async () => {
    const { page, errors } = await openPanel(stack);
    await page.click("#tab-sweeps");
    assert.match(await page.inputValue("#sweep-spec"), /"controller.params.kp"/, "the Table 5.2 preset is loaded");

    const bad = structuredClone(SPEC);
    bad.grid = { "controller.params.kpp": [0.3] };
    await page.fill("#sweep-spec", JSON.stringify(bad));
    await page.click("#sweep-start");
    await waitFor(async () => /Refused/.test(await page.textContent("#sweep-status")), { what: "the refusal" });
    assert.match(await page.textContent("#sweep-status"), /grid\.controller\.params\.kpp: 'kpp' is not a field of controller\.params/);
    assert.equal(await page.getAttribute("#sweep-status", "data-kind"), "error");

    await page.fill("#sweep-spec", JSON.stringify(SPEC));
    await page.click("#sweep-start");
    // the first sweep of a service waits for its pool's workers to compile the loop kernel
    await waitFor(async () => /completed/.test(await page.textContent("#sweep-progress-text")), { timeout: 600_000, interval: 500, what: "the sweep completed" });
    const id = Number((await page.textContent("#sweep-progress-text")).match(/#(\d+)/)[1]);
    assert.match(await page.textContent("#sweep-progress-text"), /4\/4 scenarios/);
    assert.ok(await page.isDisabled("#sweep-cancel"));

    const rows = await (await fetch(`${stack.url}/api/sweeps/${id}/rows`)).json();
    assert.equal(rows.length, 4);
    // x: ki, y: kp (the grid's first field on x); a cell per row, unstable where the row is
    await page.selectOption("#sweep-x", "controller.params.ki");
    await page.selectOption("#sweep-y", "controller.params.kp");
    const cells = await page.$$eval("#sweep-heatmap rect.cell", (rs) => rs.map((r) => ({ i: Number(r.dataset.i), j: Number(r.dataset.j), state: r.dataset.state, title: r.textContent })));
    assert.equal(cells.length, 4);
    for (const r of rows) {
      const cell = cells.find((c) => c.i === [333, 3000].indexOf(r["controller.params.ki"]) && c.j === [0.3, 5].indexOf(r["controller.params.kp"]));
      assert.equal(cell.state, r.error ? "error" : r.stable ? "ok" : "unstable", JSON.stringify(r));
      assert.match(cell.title, /rmse .* (nm|µm|mm|m)\b/);
    }
    assert.ok(cells.some((c) => c.state === "ok"), "the thesis's kp 0.3, ki 333 is stable");
    assert.match(await page.textContent("#sweep-heatmap .x-label"), /^controller\.params\.ki \[1\/s\]/);
    assert.match(await page.textContent("#sweep-heatmap .scale-label"), /^rmse \[m\]/);
    const headings = await page.$$eval("#sweep-table th", (ths) => ths.map((t) => t.textContent));
    assert.deepEqual(headings, ["#", "controller.params.kp", "controller.params.ki [1/s]", "stable", "rmse [m]", "overshoot_percent [%]", "error"]);
    assert.equal(await page.locator("#sweep-table tbody tr").count(), 4);

    // the export links: the same four rows as CSV, JSON lines and Parquet
    const links = await page.$$eval("#sweep-export a", (as) => as.map((a) => [a.dataset.kind, a.getAttribute("href")]));
    assert.deepEqual(links.map(([k]) => k), ["csv", "jsonl", "parquet"]);
    const csv = await (await fetch(`${stack.url}${links[0][1]}`)).text();
    assert.equal(csv.trim().split(/\r?\n/).length, 5, csv);
    const jsonl = await (await fetch(`${stack.url}${links[1][1]}`)).text();
    assert.deepEqual(jsonl.trim().split("\n").map((l) => JSON.parse(l)["controller.params.ki"]), rows.map((r) => r["controller.params.ki"]));
    const parquet = new Uint8Array(await (await fetch(`${stack.url}${links[2][1]}`)).arrayBuffer());
    assert.equal(new TextDecoder().decode(parquet.slice(0, 4)), "PAR1");
    // the past sweeps: only the started one (the refused spec made none)
    assert.deepEqual(await page.$$eval("#sweep-history option", (os) => os.map((o) => o.value).filter(Boolean)), [String(id)]);
    assert.deepEqual(errors, []);
  });

  test("a running sweep is cancelled: it keeps the rows computed, in the panel and in the service", async () => {
    const { page, errors } = await openPanel(stack);
    await page.click("#tab-sweeps");
    await page.fill("#sweep-spec", JSON.stringify(LONG));
    await page.click("#sweep-start");
    const done = async () => Number(((await page.textContent("#sweep-progress-text")).match(/running — (\d+)\/10000 scenarios/) ?? [])[1] ?? 0);
    await waitFor(async () => (await done()) > 0, { timeout: 300_000, interval: 200, what: "the first rows of the long sweep" });
    assert.ok(await page.isEnabled("#sweep-cancel"));
    await page.click("#sweep-cancel");
    await waitFor(async () => /cancelled/.test(await page.textContent("#sweep-progress-text")), { timeout: 120_000, interval: 200, what: "the sweep cancelled" });
    const id = Number((await page.textContent("#sweep-progress-text")).match(/#(\d+)/)[1]);
    const sweep = await (await fetch(`${stack.url}/api/sweeps/${id}`)).json();
    assert.equal(sweep.status, "cancelled");
    assert.equal(sweep.progress.total, 10000);
    assert.ok(sweep.progress.stored > 0 && sweep.progress.stored < 10000, JSON.stringify(sweep.progress));
    const rows = await (await fetch(`${stack.url}/api/sweeps/${id}/rows`)).json();
    assert.equal(rows.length, sweep.progress.stored);
    // the panel shows the same rows: their count in the pager, the first page in the table, the progress text
    await waitFor(async () => (await page.textContent("#sweep-page")).includes(`(${rows.length} rows)`), { what: "the kept rows in the table" });
    assert.equal(await page.locator("#sweep-table tbody tr").count(), Math.min(rows.length, 50));
    assert.match(await page.textContent("#sweep-progress-text"), new RegExp(`cancelled — \\d+/10000 scenarios`));
    assert.ok(await page.isDisabled("#sweep-cancel"));
    assert.deepEqual(errors, []);
  });
});
