// End-to-end: a capture on piezo-x replayed on the rig's model and its error's spectrum at rest, against
// a real `stagelab serve` in headless Chromium. The simulated trace is overlaid on the measured one with
// the model error on the right axis, the metrics of both side by side with units; the PSD is drawn
// log-log in nm²/Hz, for the chosen channel and segment.
// Every wait is for a condition with a generous deadline (busy 2-core machines), never a fixed sleep.
import assert from "node:assert/strict";
import { after, before, describe, test } from "node:test";
import { openPanel, scopeSamples, startStack, TOKEN, waitFor } from "./harness.mjs";

const status = (page) => page.evaluate(() => window.__stagelab.ctx.status);
const service = (stack, method, url) => fetch(`${stack.backend.url}${url}`, { method, headers: { authorization: `Bearer ${TOKEN}` } });

describe("replay and spectrum of a capture in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  before(async () => {
    stack = await startStack();
  });
  after(async () => {
    await stack?.close();
  });

  test("a 1 µm step on piezo-x: replayed on the nominal model, overlaid, tabulated; the error's PSD at rest", async (t) => {
    t.after(() => service(stack, "POST", "/api/rigs/piezo-x/disarm"));
    const { page, errors } = await openPanel(stack, { login: true, rig: "piezo-x" });
    await page.click("#tab-captures");
    await waitFor(async () => (await status(page))?.id === "piezo-x" && !(await page.locator("#arm").isDisabled()), { what: "the rig shown, Arm enabled" });
    // (asked again while the loop process is slow to take a command on a busy machine)
    await waitFor(async () => {
      if ((await status(page)).armed) return true;
      if (!/Arm…$/.test(await page.textContent("#command-status"))) await page.click("#arm");
      return Promise.reject(new Error(await page.textContent("#command-status")));
    }, { interval: 1000, what: "armed" });
    // at rest long enough for the capture's pre-trigger window (the error before the step is noise)
    const seen = await scopeSamples(page);
    await waitFor(async () => (await scopeSamples(page)) > seen + 5000, { what: "0.5 s at rest" });
    await page.fill("#setpoint", "1");
    await page.click("#setpoint-go");
    await page.locator("#capture-metrics tbody tr").first().waitFor();
    await waitFor(async () => /replay capture #\d+ on model/i.test(await page.textContent("#capture-replay")), { what: "the replay button" });
    assert.equal(await page.locator("#capture-replay-model option").count(), 1, "no identification fitted parameters yet: only the nominal model");
    assert.equal(await page.inputValue("#capture-replay-model"), "");

    // replay on the nominal model: measured and simulated overlaid, the model error on the right axis
    await waitFor(async () => {
      await page.click("#capture-replay");
      return waitFor(async () => /replayed on|No replay/.test(await page.textContent("#capture-replay-status")), { what: "the replay's answer" }).then(async () =>
        /replayed on nominal/.test(await page.textContent("#capture-replay-status")),
      );
    }, { timeout: 60_000, interval: 500, what: "the replay (the capture stored)" });
    assert.equal(await page.getAttribute("#capture-replay-status", "data-kind"), "ok");
    const plot = await page.evaluate(() => {
      const u = window.__stagelab.captures.replay.plot;
      return { series: u.series.slice(1).map((s) => s.label), axes: u.axes.map((a) => a.label), n: u.data[0].length, data: u.data.map((d) => Array.from(d)) };
    });
    assert.deepEqual(plot.series, ["measured [µm]", "simulated [µm]", "model error, measured − simulated [nm]"]);
    assert.deepEqual(plot.axes, ["time after the step [ms]", "position [µm]", "model error [nm]"]);
    assert.ok(plot.n > 100, `${plot.n} points`);
    const [tms, measured, simulated, error] = plot.data;
    assert.equal(tms[0], 0);
    // both reach the 1 µm set point; the error is measured minus simulated, in nm
    assert.ok(Math.abs(measured.at(-1) - 1) < 0.05 && Math.abs(simulated.at(-1) - 1) < 0.05, `ends ${measured.at(-1)}, ${simulated.at(-1)} µm`);
    const k = Math.floor(plot.n / 3);
    assert.ok(Math.abs((measured[k] - simulated[k]) * 1000 - error[k]) < 1e-6 * Math.max(1, Math.abs(error[k])), `error at ${k}`);
    const rms = Math.sqrt(error.reduce((s, e) => s + e * e, 0) / error.length);
    console.log(`replay of a 1 µm step on piezo-x's nominal model: rms model error ${rms.toFixed(2)} nm`);
    assert.ok(rms < 50, `rms model error ${rms} nm: the rig's own model replays its step`);
    // the metrics side by side, each with its unit
    const cells = await page.evaluate(() =>
      [...document.querySelectorAll("#capture-replay-table tbody tr")].map((tr) => [tr.dataset.metric, ...[...tr.querySelectorAll("th, td")].map((c) => c.textContent)]),
    );
    assert.deepEqual(cells.map((c) => c[0]), ["overshoot_percent", "settling_time", "steady_state_error", "rmse"]);
    assert.match(cells[1][2], /^[\d.]+ (ms|µs|s)$/);
    assert.match(cells[1][3], /^[\d.]+ (ms|µs|s)$/);
    assert.match(cells[3][2], /^[\d.]+ (nm|µm|pm)$/);
    assert.match(await page.textContent("#capture-replay-table tfoot"), /^model errorrms [\d.]+ (nm|pm), largest [\d.]+ (nm|pm)$/);

    // the error's PSD at rest (before the trigger), log-log in nm²/Hz
    assert.equal(await page.inputValue("#capture-psd-channel"), "error");
    assert.equal(await page.inputValue("#capture-psd-part"), "before");
    await page.click("#capture-psd");
    await waitFor(async () => /^error, at rest \(before the trigger\): rms [\d.]+ (nm|pm) about the mean/.test(await page.textContent("#capture-psd-summary")), { what: "the spectrum" });
    const psd = () =>
      page.evaluate(() => {
        const u = window.__stagelab.captures.spectrum.plot;
        return { axes: u.axes.map((a) => a.label), x: u.scales.x.distr, y: u.scales.y.distr, f: Array.from(u.data[0]), p: Array.from(u.data[1]), series: u.series[1].label };
      });
    const rest = await psd();
    assert.deepEqual(rest.axes, ["frequency [Hz]", "PSD [nm²/Hz]"]);
    assert.deepEqual([rest.x, rest.y], [3, 3], "log-log");
    assert.ok(rest.f[0] > 0 && Math.abs(rest.f.at(-1) - 5000) < 1e-6, `${rest.f[0]} to ${rest.f.at(-1)} Hz`);
    assert.ok(rest.p.filter((v) => v !== null && v > 0).length > rest.p.length / 2, "a density at most frequencies");
    // the channel chooser lists the record's channels; another channel and segment redraw it
    const channels = await page.locator("#capture-psd-channel option").evaluateAll((o) => o.map((e) => e.value));
    assert.ok(["position", "command", "error"].every((c) => channels.includes(c)), channels.join(", "));
    await page.selectOption("#capture-psd-channel", "position");
    await page.selectOption("#capture-psd-part", "after");
    await waitFor(async () => /^position, from the trigger on: rms [\d.]+ (nm|µm)/.test(await page.textContent("#capture-psd-summary")), { what: "the position's spectrum after the step" });
    const step = await psd();
    assert.equal(step.series, "position [nm²/Hz]");
    // the step's density at low frequency is far above the noise at rest
    assert.ok(step.p[0] > 100 * rest.p[0], `${step.p[0]} vs ${rest.p[0]} nm²/Hz`);
    assert.deepEqual(errors, []);
    await page.close();
  });
});
