// End-to-end: the 3D view tab embeds the backend's viser scene (through its /scene/ proxy) and it draws
// live; leaving the tab removes the view (a hidden view does no work) while the scope keeps drawing; the
// header shows an e-stop with the view open; with the view switched off on the service, the tab says so.
import assert from "node:assert/strict";
import { mkdirSync, mkdtempSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { after, before, describe, test } from "node:test";
import { TOKEN, freePort, openPanel, root, scopeDraws, startBackend, startStack, waitFor } from "./harness.mjs";

const shots = join(root, "docs", "screenshots");
mkdirSync(shots, { recursive: true });

describe("3D view in headless Chromium", { timeout: 900_000 }, () => {
  let stack;
  before(async () => {
    stack = await startStack();
  });
  after(async () => {
    await stack?.close();
  });

  test("the tab embeds the viser scene, live, with the rig's exaggeration beside it", async () => {
    const { page, errors } = await openPanel(stack, { rig: "piezo-x" });
    assert.equal(await page.locator("#scene-frame").count(), 0, "the view loads only once its tab is shown");
    await page.click("#tab-scene");
    const frame = page.frameLocator("#scene-frame");
    await waitFor(async () => /piezo-x: displacement along x drawn ×2,?000/.test(await page.textContent("#scene-factor")), { what: "the factor beside the view" });
    assert.equal(await page.getAttribute("#scene-frame", "src"), "/scene/");
    // viser's client runs in the frame, its canvas sized, and its WebSocket (through the proxy) brought the
    // scene's read-only text: every rig with its position and factor
    await frame.locator("canvas").first().waitFor({ state: "visible" });
    const box = await frame.locator("canvas").first().boundingBox();
    assert.ok(box.width > 300 && box.height > 300, `canvas ${box.width} x ${box.height}`);
    await waitFor(async () => /piezo-x: x = [+-]\d+\.\d+ µm \(drawn ×2000\)/.test(await frame.locator("body").textContent()), { what: "viser's live text" });
    assert.match(await frame.locator("body").textContent(), /solenoid-x: x = -0\.6\d\d mm \(drawn ×10\)/);
    // the piezo moved to 4 µm: the view follows (8 mm in the scene)
    const command = (path, body) =>
      page.evaluate(
        async ([path, body, token]) => (await fetch(path, { method: "POST", headers: { Authorization: `Bearer ${token}`, "Content-Type": "application/json" }, body: JSON.stringify(body) })).status,
        [path, body, TOKEN],
      );
    assert.equal(await command("/api/rigs/piezo-x/arm", {}), 200);
    assert.equal(await command("/api/rigs/piezo-x/setpoint", { position: 4e-6 }), 200);
    await waitFor(async () => /piezo-x: x = \+(3\.9[5-9]|4\.0[0-5])\d µm/.test(await frame.locator("body").textContent()), { what: "the piezo at 4 µm in the view" });
    await page.locator("#scene-frame").scrollIntoViewIfNeeded();
    const notices = frame.locator(".mantine-Notification-closeButton"); // e.g. "Software WebGL rendering detected"
    for (let n = await notices.count(); n > 0; n--) await notices.first().click();
    await page.waitForTimeout(1500); // let the software WebGL renderer draw a few frames for the picture
    await page.locator("section[aria-labelledby=scene-title]").screenshot({ path: join(shots, "scene.png") });
    assert.deepEqual(errors.filter((e) => !/WebGL|GPU/i.test(e)), []);
    assert.equal(await command("/api/rigs/piezo-x/setpoint", { position: 0 }), 200);
    assert.equal(await command("/api/rigs/piezo-x/disarm", {}), 200);
    await page.close();
  });

  /** Shows the 3D tab and waits for viser's live text in its frame. */
  async function showScene(page) {
    await page.click("#tab-scene");
    await waitFor(async () => /solenoid-x: x = /.test((await page.frameLocator("#scene-frame").locator("body").textContent({ timeout: 5000 })) ?? ""), { what: "viser's live text" });
  }
  const sceneFrames = (page) => page.frames().filter((f) => new URL(f.url(), "http://x").pathname.startsWith("/scene"));

  test("leaving the 3D tab removes the view, the scope keeps drawing, and the view comes back live", async (t) => {
    const { page, errors } = await openPanel(stack, { rig: "solenoid-x" });
    await waitFor(async () => (await scopeDraws(page)) > 10, { what: "the scope drawing" });
    await showScene(page);
    assert.equal(sceneFrames(page).length, 1);
    await page.click("#tab-captures");
    // nothing of the view is left to render or to hold a connection: its frame is detached
    await waitFor(async () => (await page.locator("#scene-frame").count()) === 0, { timeout: 5000, what: "the frame removed" });
    await waitFor(() => sceneFrames(page).length === 0, { timeout: 5000, what: "viser's page detached" });
    await page.click("#tab-scene");
    await page.click("#tab-captures");
    assert.match(await page.textContent("#scene-paused"), /stopped while its tab is hidden/);
    const d0 = await scopeDraws(page);
    const t0 = Date.now();
    await waitFor(async () => (await scopeDraws(page)) > d0 + 60, { what: "60 scope frames after leaving the 3D view" });
    t.diagnostic(`scope after leaving the 3D view: ${(((await scopeDraws(page)) - d0) / ((Date.now() - t0) / 1000)).toFixed(1)} fps (npm run bench measures it)`);
    await showScene(page);
    assert.equal(sceneFrames(page).length, 1);
    assert.deepEqual(errors.filter((e) => !/WebGL|GPU/i.test(e)), []);
    await page.close();
  });

  test("with the 3D view open, the header shows an e-stop's latched state, then the re-arm", async (t) => {
    const { page, errors } = await openPanel(stack, { login: true, rig: "solenoid-x" });
    await showScene(page);
    const after = (command, source) =>
      page.evaluate(
        async ([command, source, token]) => {
          const chip = document.querySelector('[data-chip="state"]');
          const r = await fetch(`/api/rigs/solenoid-x/${command}`, { method: "POST", headers: { Authorization: `Bearer ${token}`, "Content-Type": "application/json" }, body: "{}" });
          const t0 = performance.now();
          if (!r.ok) return { status: r.status };
          await new Promise((resolve) => {
            const check = () => (new RegExp(source, "i").test(chip.textContent) ? resolve() : requestAnimationFrame(check));
            check();
          });
          return { status: r.status, ms: performance.now() - t0, text: chip.textContent };
        },
        [command, source, TOKEN],
      );
    const stop = await after("estop", "TRIPPED|ESTOP");
    assert.equal(stop.status, 200);
    assert.match(stop.text, /TRIPPED|ESTOP/i);
    const arm = await after("arm", "^ARMED");
    assert.equal(arm.status, 200);
    t.diagnostic(`header after the response, 3D view open: latched state ${stop.ms.toFixed(1)} ms, armed ${arm.ms.toFixed(1)} ms (npm run bench measures it)`);
    assert.equal((await page.evaluate(async (token) => (await fetch("/api/rigs/solenoid-x/disarm", { method: "POST", headers: { Authorization: `Bearer ${token}` } })).status, TOKEN)), 200);
    assert.deepEqual(errors.filter((e) => !/WebGL|GPU/i.test(e)), []);
    await page.close();
  });

  test("the view's page may connect to its own origin only", async () => {
    // viser's client connects to whatever server a ?websocket= URL parameter names; the page's
    // Content-Security-Policy refuses every origin but its own (here: the same backend under another
    // host name, which the browser treats as another site)
    const page = await stack.context.newPage();
    await page.goto(`${stack.url}/scene/`);
    const seen = await page.evaluate(
      ([own, other]) =>
        new Promise((resolve) => {
          const events = new Set();
          const note = (e) => {
            events.add(e);
            if (events.has("own open") && events.has("other refused")) resolve([...events].sort());
          };
          document.addEventListener("securitypolicyviolation", (e) => e.violatedDirective === "connect-src" && e.blockedURI === other && note("other refused"));
          const foreign = new WebSocket(other);
          foreign.onopen = () => note("other open");
          const own_ = new WebSocket(own);
          own_.onopen = () => note("own open");
          setTimeout(() => resolve([...events, "timed out"].sort()), 30_000);
        }),
      [stack.url.replace("http://", "ws://") + "/scene", stack.url.replace("http://127.0.0.1", "ws://localhost") + "/scene"],
    );
    assert.deepEqual(seen, ["other refused", "own open"]);
    await page.close();
  });

  test("with the view switched off, the tab says so", async () => {
    const dataDir = mkdtempSync(join(tmpdir(), "stagelab-e2e-noscene-"));
    process.env.STAGELAB_SCENE = "false";
    const backend = await startBackend({ port: await freePort(), dataDir }).finally(() => delete process.env.STAGELAB_SCENE);
    try {
      const page = await stack.context.newPage();
      await page.goto(`${backend.url}/`);
      await page.click("#tab-scene");
      await page.waitForSelector("#scene-disabled");
      assert.match(await page.textContent("#scene-disabled"), /3D view is switched off.*STAGELAB_SCENE/);
      assert.equal(await page.locator("#scene-frame").count(), 0);
      await page.close();
    } finally {
      await backend.stop();
      rmSync(dataDir, { recursive: true, force: true });
    }
  });
});
