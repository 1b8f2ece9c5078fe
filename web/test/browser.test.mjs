// Browser tests: the real server on port 0 (./server.mjs), Debian's Chromium driven by playwright-core.
// An operator captures the desired image, moves the stage, starts a run, watches the plots
// update until it converges, opens it in the history and downloads its CSV; a token prompt
// appears when the server needs one. Screenshots go to ../tests/output (not committed).
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { mkdirSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { chromium } from "playwright-core";
import { root, startServer } from "./server.mjs";

const out = join(root, "tests/output");
mkdirSync(out, { recursive: true });

let browser;
before(async () => {
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
      "--disable-component-update", "--disable-sync"],
  });
});
after(async () => { await browser?.close(); });

const FIG5 = { x_um: 500, y_um: 500, z_um: -1000, rx_deg: 2, ry_deg: -2, rz_deg: -2 };

test("an operator runs the seed-fig5 task from the dashboard and finds it in the history", { timeout: 180_000 }, async () => {
  const srv = await startServer();
  try {
    const ctx = await browser.newContext({ viewport: { width: 1280, height: 800 }, acceptDownloads: true });
    const page = await ctx.newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    assert.ok(await page.isVisible("#btn-halt"), "the halt button is visible");
    // What the stage's controller says of itself (GET /api/state's `controller`).
    await page.waitForFunction(() => document.getElementById("controller-line")?.textContent?.startsWith("photoservo simulated hexapod"));
    assert.match(await page.textContent("#controller-line"), /— ready$/);

    await page.click("#btn-capture");
    await page.waitForFunction(() => document.getElementById("msg-capture")?.textContent?.includes("captured"));
    // A value outside the travel is refused before it is sent, in the travel's own numbers, naming the field.
    for (const [k, v] of Object.entries(FIG5)) await page.fill(`#mv-${k}`, String(v));
    await page.fill("#mv-rz_deg", "30");
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent?.includes("Stage θz (°): must be −20 to 20"));
    assert.ok(await page.$eval("#mv-rz_deg", (e) => e.classList.contains("invalid")));
    await page.fill("#mv-rz_deg", "-2");
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("pose")?.textContent?.includes("x 500.000 µm"), null, { timeout: 30_000 });
    await page.waitForFunction(() => document.getElementById("pose")?.textContent?.endsWith("stopped"), null, { timeout: 30_000 });
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent === "At the target.");

    await page.click("#btn-start");
    await page.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) >= 1, null, { timeout: 30_000 });
    await page.waitForFunction(() => document.getElementById("run-status")?.dataset.state === "converged", null, { timeout: 90_000 });
    // One point per iteration of the run's record (GET /api/runs/1), however few the law needs.
    const rec = await fetch(`${srv.url}/api/runs/1`).then((r) => r.json());
    assert.ok(rec.iterations >= 2, `the run moved the stage: ${rec.iterations} iterations`);
    await page.waitForFunction((n) => Number(document.getElementById("plot-err-t")?.dataset.points) === n, rec.iterations, { timeout: 10_000 });
    const points = rec.iterations;
    assert.ok(Number(await page.$eval("#traj-xy", (e) => e.dataset.points)) >= points, "trajectory drawn");
    assert.ok(Number(await page.$eval("#traj-yz", (e) => e.dataset.points)) >= points, "the third projection drawn");
    // Metric axes in the unit the motion reads best in (a 0.5 mm move: micrometres).
    assert.match(await page.getAttribute("#traj-xy", "aria-label"), /^trajectory, y \(µm\) against x \(µm\), \d+ points/);
    // Where the time went, as the server measured it: a bar per iteration split into its phases
    // (the paced lab's frames and the stage's 0.5 mm moves take time), the last one named.
    const phases = await page.$$eval("#timing-strip rect[data-phase]", (rs) => [...new Set(rs.map((r) => r.dataset.phase))]);
    for (const p of ["acquire", "compute", "motion"]) assert.ok(phases.includes(p), JSON.stringify(phases));
    // The paced camera says when it exposed: the acquisition's parts are named.
    assert.match(await page.textContent("#timing-line"), /^iteration \d+: pose [^,]+ ms, acquire [^,(]+ \(wait [^,]+, exposure [^,]+, readout [^)]+\), compute .* Over the \d+ iterations shown \([^)]+\): pose \d+ %, .*, motion \d+ %(\. Stale frames refused: \d+\.)?$/);
    await page.screenshot({ path: join(out, "dashboard-live-1280x800.png"), fullPage: true });

    // The run in the history: open it, see its plots, download its CSV.
    await page.click("#btn-history");
    await page.waitForSelector("#history-body tr");
    await page.click("#history-body tr:first-child");
    await page.waitForFunction(() => document.getElementById("view-title")?.textContent?.startsWith("Run 1"));
    await page.waitForFunction((n) => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) === n, points);
    // The history view says it is the run's: captions, the row marked, the view scrolled to it.
    assert.equal(await page.textContent("#cap-current"), "initial (run 1)");
    assert.ok(!(await page.isVisible("#img-error")), "the live error image is not shown beside a past run");
    assert.match(await page.textContent("#desired-info"), /^run 1's/);
    assert.equal(await page.$eval("#history-body tr:first-child", (e) => e.getAttribute("aria-selected")), "true");
    assert.ok(await page.$eval("#view-title", (e) => { const r = e.getBoundingClientRect(); const h = document.querySelector("header").getBoundingClientRect(); return r.top >= h.bottom && r.bottom <= window.innerHeight; }), "the run's title is in view, below the sticky header");
    const [download] = await Promise.all([page.waitForEvent("download"), page.click("#dl-csv")]);
    const csv = readFileSync(await download.path(), "utf8").trim().split("\n");
    assert.ok(csv[0].startsWith("iteration,t_s,t_unix,pose_error_x_um"), csv[0]);
    for (const col of ["pose_x_um", "bound_x_um", "desired_rz_deg"]) assert.ok(csv[0].split(",").includes(col), `CSV has ${col}`);
    assert.equal(csv.length - 1, points, "one CSV row per plotted iteration");
    const [jd] = await Promise.all([page.waitForEvent("download"), page.click("#dl-json")]);
    const record = JSON.parse(readFileSync(await jd.path(), "utf8"));
    assert.equal(record.run.id, 1);
    assert.ok(record.run.params && record.run.desired_pose, "the JSON carries the run's settings and desired pose");
    // Keyboard: Tab reaches the rows, Enter opens one; back to live restores the live captions.
    await page.click("#btn-live");
    assert.equal(await page.textContent("#cap-current"), "current");
    await page.focus("#history-body tr:first-child");
    await page.keyboard.press("Enter");
    await page.waitForFunction(() => document.getElementById("view-title")?.textContent?.startsWith("Run 1"));
    await page.screenshot({ path: join(out, "dashboard-history-1280x800.png"), fullPage: true });

    // Tablet width: one column, nothing wider than the screen.
    await page.setViewportSize({ width: 800, height: 1100 });
    await page.waitForTimeout(300);
    const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
    assert.ok(overflow <= 0, `page overflows the tablet width by ${overflow}px`);
    await page.screenshot({ path: join(out, "dashboard-tablet-800.png"), fullPage: true });
    assert.deepEqual(errors, [], "no script errors");
    await ctx.close();
  } finally {
    srv.stop();
  }
});

test("a token prompt appears when the server needs one", { timeout: 60_000 }, async () => {
  const token = "browser-test-token-0123456789";
  const srv = await startServer({ PHOTOSERVO_TOKEN: token });
  try {
    const page = await browser.newPage();
    const sockets = [];
    page.on("websocket", (ws) => sockets.push(ws.url()));
    await page.goto(srv.url);
    await page.waitForSelector("#token-bar:not([hidden])");
    await page.fill("#token", token);
    await page.click("#token-bar button");
    // Chromium drops a WebSocket whose requested subprotocol is not echoed: "connected" proves
    // the server names `bearer.<token>` back, and the URL carries no token.
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected", null, { timeout: 20_000 });
    await page.waitForFunction(() => document.getElementById("token-bar")?.hidden === true);
    assert.ok(sockets.length > 0 && sockets.every((u) => !u.includes("token=")), `WebSocket URLs: ${sockets}`);
    await page.close();
  } finally {
    srv.stop();
  }
});

test("a viewer's page is read-only but can halt; the operator's token enables the controls", { timeout: 60_000 }, async () => {
  const operator = "browser-operator-token-0123456789";
  const viewer = "browser-viewer-token-0123456789";
  const srv = await startServer({ PHOTOSERVO_TOKEN: operator, PHOTOSERVO_VIEWER_TOKEN: viewer });
  try {
    const page = await browser.newPage();
    await page.goto(srv.url);
    await page.waitForSelector("#token-bar:not([hidden])");
    await page.fill("#token", viewer);
    await page.click("#token-bar button");
    await page.waitForSelector("#access:not([hidden])");
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected", null, { timeout: 20_000 });
    for (const id of ["btn-move", "btn-capture", "btn-start", "mv-x_um", "run-method"]) {
      assert.ok(await page.$eval(`#${id}`, (e) => e.disabled), `#${id} is disabled for a viewer`);
      assert.match(await page.$eval(`#${id}`, (e) => e.title), /read-only/, `#${id} says why`);
    }
    assert.match(await page.textContent("#access"), /Read-only/);
    assert.ok(!(await page.$eval("#btn-halt", (e) => e.disabled)), "HALT stays enabled");
    await page.click("#btn-halt");
    await page.waitForFunction(() => document.getElementById("msg-halt")?.textContent === "halted");
    await page.screenshot({ path: join(out, "dashboard-viewer-1280.png"), fullPage: true });
    // Switching to the operator's token without clearing storage by hand; the prompt stays
    // open across the page's periodic refresh until a token is used.
    await page.click("#btn-token");
    await page.waitForTimeout(2500);
    assert.ok(await page.isVisible("#token-bar"), "the prompt the operator opened stays open");
    await page.fill("#token", operator);
    await page.click("#token-bar button");
    await page.waitForSelector("#access[hidden]", { state: "attached" });
    await page.waitForFunction(() => !document.getElementById("btn-move")?.disabled);
    assert.equal(await page.$eval("#btn-move", (e) => e.title), "");
    await page.close();
  } finally {
    srv.stop();
  }
});

async function state(url, token) {
  const r = await fetch(`${url}/api/state`, { headers: token ? { authorization: `Bearer ${token}` } : {} });
  return r.json();
}

async function waitFor(f, what, ms = 30_000) {
  const t = Date.now();
  for (;;) {
    const v = await f();
    if (v) return v;
    if (Date.now() - t > ms) throw new Error(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 100));
  }
}

test("number fields refuse what does not parse: nothing is sent, the field is named and outlined", { timeout: 90_000 }, async () => {
  const srv = await startServer();
  try {
    const page = await browser.newPage({ locale: "en-US" });
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    for (const bad of ["1e", "12,5", "1.2.3", "5 0"]) {
      await page.evaluate(() => { document.getElementById("msg-move").textContent = ""; });
      await page.fill("#mv-x_um", bad);
      await page.fill("#mv-y_um", "10");
      await page.press("#mv-y_um", "Enter");
      await page.waitForFunction(() => document.getElementById("msg-move")?.textContent?.startsWith("Nothing sent"));
      assert.match(await page.textContent("#msg-move"), /Stage x \(µm\)/, bad);
      assert.ok(await page.$eval("#mv-x_um", (e) => e.classList.contains("invalid")), `${bad} outlined`);
      await page.waitForTimeout(200);
      const s = await state(srv.url);
      assert.equal(s.pose.x_um, 0, `${bad}: the stage did not move`);
      assert.equal(s.pose.y_um, 0, `${bad}: not even the valid axis`);
    }
    // Run and capture fields follow the server's rules before anything is sent.
    await page.fill("#run-frames", "2.5");
    await page.fill("#run-median", "4");
    await page.click("#btn-start");
    await page.waitForFunction(() => document.getElementById("msg-run")?.textContent?.startsWith("Nothing sent"));
    const runMsg = await page.textContent("#msg-run");
    assert.match(runMsg, /Run: frames: must be a whole number/);
    assert.match(runMsg, /Run: median window: must be 0 \(none\) or odd/);
    assert.ok(await page.$eval("#run-median", (e) => e.classList.contains("invalid")));
    assert.ok(!(await page.$eval("#cap-median", (e) => e.classList.contains("invalid"))), "the other median field is not outlined");
    // The server's refusals in the operator's words: no desired image yet.
    await page.fill("#run-frames", "");
    await page.fill("#run-median", "3");
    await page.click("#btn-start");
    await page.waitForFunction(() => document.getElementById("msg-run")?.textContent === "Capture a desired image first.");
    await page.close();
    // A decimal-comma locale reads 12,5 as 12.5 (never 125).
    const de = await browser.newPage({ locale: "de-DE" });
    await de.goto(srv.url);
    await de.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    await de.fill("#mv-x_um", "12,5");
    await de.click("#btn-move");
    await waitFor(async () => (await state(srv.url)).pose.x_um === 12.5, "x = 12.5 µm");
    await de.close();
  } finally {
    srv.stop();
  }
});

test("targets are cleared after a motion the form did not send; current and desired poses fill the form", { timeout: 90_000 }, async () => {
  const srv = await startServer();
  try {
    const page = await browser.newPage();
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    await page.click("#btn-capture");
    await page.waitForFunction(() => document.getElementById("msg-capture")?.textContent?.includes("captured"));
    await page.check("#mv-relative");
    await page.fill("#mv-x_um", "100");
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent === "At the target.", null, { timeout: 20_000 });
    // HALT (by Escape): the relative target would move again by 100 µm; it is cleared.
    await page.keyboard.press("Escape");
    await page.waitForFunction(() => document.getElementById("msg-halt")?.textContent === "halted");
    assert.equal(await page.inputValue("#mv-x_um"), "");
    assert.match(await page.textContent("#msg-move"), /Targets cleared: the stage was halted/);
    await page.click("#btn-fill-current");
    assert.equal(await page.inputValue("#mv-x_um"), "100");
    assert.ok(!(await page.isChecked("#mv-relative")), "filled targets are absolute");
    await page.click("#btn-fill-desired");
    assert.equal(await page.inputValue("#mv-x_um"), "0");
    await page.click("#btn-move");
    await waitFor(async () => (await state(srv.url)).pose.x_um === 0, "back at the desired pose");
    // A move too short for the stream to show it moving still ends, by its number.
    await page.check("#mv-relative");
    await page.fill("#mv-x_um", "0.002");
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent === "At the target.", null, { timeout: 20_000 });
    // Another client's move makes the form's targets stale.
    await page.fill("#mv-y_um", "5");
    const other = await fetch(`${srv.url}/api/stage/move`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ y_um: 30 }) });
    assert.equal(other.status, 200);
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent?.startsWith("Targets cleared: another client moved the stage"));
    assert.equal(await page.inputValue("#mv-y_um"), "");
    await page.close();
  } finally {
    srv.stop();
  }
});

test("a page reloaded mid-run shows the run, its method and its whole plot, then how it ended", { timeout: 120_000 }, async () => {
  const srv = await startServer();
  try {
    const post = (path, body) => fetch(`${srv.url}${path}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body ?? {}) }).then((r) => r.json());
    await post("/api/desired", { frames: 2 });
    await post("/api/stage/move", { x_um: 40 });
    await waitFor(async () => (await state(srv.url)).motion === "stopped", "stage stopped");
    // The seed's law at a small gain: hundreds of iterations at 30 frames per second.
    const run = await post("/api/runs", { method: "seed", lambda: 0.02, max_iterations: 5000 });
    await waitFor(async () => ((await state(srv.url)).run?.iteration ?? 0) >= 25, "25 iterations");
    const page = await browser.newPage();
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    await page.waitForFunction((id) => document.getElementById("run-status")?.textContent === `run ${id} (seed): running`, run.id);
    assert.equal(await page.inputValue("#run-method"), "seed");
    // Backfilled from iteration 1, then live, without a gap or a duplicate.
    await page.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) >= 30, null, { timeout: 20_000 });
    await page.click("#btn-stop");
    await page.waitForFunction((id) => document.getElementById("msg-run")?.textContent?.startsWith(`Run ${id} stopped`), run.id, { timeout: 20_000 });
    const rec = await fetch(`${srv.url}/api/runs/${run.id}`).then((r) => r.json());
    await page.waitForFunction((n) => Number(document.getElementById("plot-err-t")?.dataset.points) === n, rec.iterations, { timeout: 10_000 });
    await page.reload();
    await page.waitForFunction((id) => document.getElementById("run-status")?.textContent === `last run ${id} (seed): stopped`, run.id);
    assert.equal(await page.textContent("#iteration"), `after ${rec.iterations} iterations`);
    await page.close();
  } finally {
    srv.stop();
  }
});

test("a divergence raises an alarm that stays until acknowledged, and the page title tells a background tab", { timeout: 90_000 }, async () => {
  const srv = await startServer();
  try {
    const post = (path, body) => fetch(`${srv.url}${path}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(body ?? {}) }).then((r) => r.json());
    const page = await browser.newPage();
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    await page.waitForFunction(() => document.title === "photoservo — idle");
    assert.equal(await page.isHidden("#alarm"), true, "no alarm before anything happened");
    await post("/api/desired", { frames: 2 });
    await post("/api/stage/move", { x_um: 40 });
    await waitFor(async () => (await state(srv.url)).motion === "stopped", "stage stopped");
    // An allowed box far smaller than the start: the run diverges at its first iteration.
    const tiny = { x_um: 0.5, y_um: 0.5, z_um: 0.5, rx_deg: 0.001, ry_deg: 0.001, rz_deg: 0.001 };
    const run = await post("/api/runs", { allowed_box: tiny });
    await page.waitForFunction(() => !document.getElementById("alarm")?.hidden, null, { timeout: 20_000 });
    const text = await page.textContent("#alarm-text");
    assert.match(text, new RegExp(`Run ${run.id} diverged: pose error on x`), text);
    await page.waitForFunction((id) => document.title === `photoservo — last run ${id} diverged`, run.id);
    // It stays: a reload and the server's later states do not clear it, only the operator does.
    await page.reload();
    await page.waitForFunction((id) => document.title === `photoservo — last run ${id} diverged`, run.id);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    await page.evaluate(() => new Promise((ok) => setTimeout(ok, 1500)));
    assert.equal(await page.isHidden("#alarm"), false, "the alarm survives a reload");
    assert.equal(await page.textContent("#alarm-text"), text);
    await page.click("#alarm-ack");
    assert.equal(await page.isHidden("#alarm"), true);
    await page.reload();
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    assert.equal(await page.isHidden("#alarm"), true, "an acknowledged alarm stays acknowledged");
    // A converged run raises none: a run from where the stage already is.
    await post("/api/stage/move", { x_um: 0 });
    await waitFor(async () => (await state(srv.url)).motion === "stopped", "stage stopped");
    await post("/api/desired", { frames: 2 });
    const ok = await post("/api/runs", {});
    await waitFor(async () => (await state(srv.url)).last_run?.id === ok.id, "the converged run ended", 60_000);
    await page.waitForFunction((id) => document.title === `photoservo — last run ${id} converged`, ok.id);
    assert.equal(await page.isHidden("#alarm"), true, "no alarm for a converged run");
    await page.close();
  } finally {
    srv.stop();
  }
});

test("a wrong token is said to be wrong and not kept", { timeout: 60_000 }, async () => {
  const token = "browser-test-token-0123456789";
  const srv = await startServer({ PHOTOSERVO_TOKEN: token });
  try {
    const page = await browser.newPage();
    await page.goto(srv.url);
    await page.waitForSelector("#token-bar:not([hidden])");
    await page.fill("#token", "not-the-token-000000000");
    await page.click("#token-bar button");
    await page.waitForFunction(() => document.getElementById("msg-token")?.textContent === "Wrong token: not saved.");
    assert.equal(await page.evaluate(() => localStorage.getItem("photoservo.token")), null);
    await page.fill("#token", token);
    await page.click("#token-bar button");
    await page.waitForFunction(() => document.getElementById("token-bar")?.hidden === true);
    assert.equal(await page.evaluate(() => localStorage.getItem("photoservo.token")), token);
    await page.close();
  } finally {
    srv.stop();
  }
});

/// WCAG relative luminance contrast of a CSS rgb() colour against white.
function contrastOnWhite(rgb) {
  const [r, g, b] = rgb.match(/\d+(\.\d+)?/g).slice(0, 3).map(Number).map((c) => {
    const s = c / 255;
    return s <= 0.03928 ? s / 12.92 : ((s + 0.055) / 1.055) ** 2.4;
  });
  const l = 0.2126 * r + 0.7152 * g + 0.0722 * b;
  return 1.05 / (l + 0.05);
}

test("plots, keyboard and layout: axes before a run, whole iterations, the log tail kept, one colour per axis, 390 to 1920 px", { timeout: 150_000 }, async () => {
  const srv = await startServer();
  try {
    const ctx = await browser.newContext({ viewport: { width: 1280, height: 800 } });
    const page = await ctx.newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    // Before the first run: axes with whole-number iteration ticks, framed trajectories.
    await page.waitForFunction(() => (document.getElementById("plot-err-t")?.dataset.xTicks ?? "") !== "");
    assert.match(await page.getAttribute("#traj-xy", "aria-label"), /trajectory.*no data/);
    assert.equal(await page.getAttribute("#run-status", "aria-live"), "polite");
    // One colour per axis in every plot, each at least 3:1 on white.
    const markers = async (id) => page.$$eval(`#${id} .u-legend .u-series .u-marker`, (ms) => ms.map((m) => getComputedStyle(m).borderColor));
    const velR = await markers("plot-vel-r");
    const errR = await markers("plot-err-r");
    assert.deepEqual(errR.slice(0, 3), velR.slice(0, 3), "θx, θy, θz keep their colours");
    assert.deepEqual(velR.slice(0, 3), (await markers("plot-vel-t")).slice(0, 3), "x and θx share a colour");
    for (const c of velR.slice(0, 3)) assert.ok(contrastOnWhite(c) >= 3, `${c}: ${contrastOnWhite(c).toFixed(2)}:1`);
    const dashes = await page.$$eval("#plot-err-t .u-legend .u-series .u-marker", (ms) => ms.map((m) => getComputedStyle(m).borderStyle));
    assert.deepEqual(dashes, ["solid", "solid", "solid", "dashed", "dashed", "dashed"], "bounds have their own (dashed) legend mark");
    // A run to convergence; then the log scale keeps every point, converged tail included.
    await page.click("#btn-capture");
    await page.waitForFunction(() => document.getElementById("msg-capture")?.textContent?.includes("captured"));
    for (const [k, v] of Object.entries({ x_um: 30, y_um: -20, rz_deg: 0.2 })) await page.fill(`#mv-${k}`, String(v));
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent === "At the target.", null, { timeout: 20_000 });
    await page.click("#btn-start");
    await page.waitForFunction(() => document.getElementById("run-status")?.dataset.state === "converged", null, { timeout: 60_000 });
    await page.check("#log-scale");
    const logRun = await page.$eval("#run-status", (e) => e.dataset.run);
    const logRec = await fetch(`${srv.url}/api/runs/${logRun}`).then((r) => r.json());
    assert.ok(logRec.iterations >= 2, `the run moved the stage: ${logRec.iterations} iterations`);
    await page.waitForFunction((n) => {
      const e = document.getElementById("plot-err-t");
      return Number(e?.dataset.points) === n && e?.dataset.drawable === e?.dataset.points;
    }, logRec.iterations);
    const ticks = (await page.$eval("#plot-err-t", (e) => e.dataset.xTicks)).split(",").filter(Boolean);
    assert.ok(ticks.length > 1 && ticks.every((t) => /^\d+$/.test(t)), `iteration ticks ${ticks}`);
    // One number format per line.
    for (const id of ["bound", "desired-info"]) {
      const text = await page.textContent(`#${id}`);
      const nums = text.match(/-?\d+(\.\d+)?(e[+-]\d+)?/g) ?? [];
      const sci = nums.filter((n) => n.includes("e")).length;
      assert.ok(sci === 0 || sci >= 6, `${id} mixes formats: ${text}`);
      assert.ok(!/_um|_deg/.test(text), `${id} shows raw field names: ${text}`);
    }
    // Keyboard: a legend toggle with Enter.
    await page.focus("#plot-vel-t .u-legend .u-series:nth-child(2)");
    await page.keyboard.press("Enter");
    assert.ok(await page.$eval("#plot-vel-t .u-legend .u-series:nth-child(2)", (e) => e.classList.contains("u-off")), "toggled off by keyboard");
    // Wide screens: taller plots.
    await page.setViewportSize({ width: 1920, height: 1080 });
    await page.waitForFunction(() => (document.querySelector("#plot-err-t canvas")?.getBoundingClientRect().height ?? 0) > 280, null, { timeout: 10_000 })
      .catch(async () => assert.fail(`plot height at 1920 px: ${await page.$eval("#plot-err-t canvas", (c) => c.getBoundingClientRect().height)}`));
    // Phones: no sideways scroll, a one-line header with HALT, the outcome column in view.
    await page.setViewportSize({ width: 390, height: 844 });
    await page.waitForTimeout(400);
    const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
    assert.ok(overflow <= 0, `page scrolls sideways by ${overflow}px at 390`);
    const header = await page.$eval("header", (e) => e.getBoundingClientRect().height);
    assert.ok(header <= 64, `header is ${header}px tall at 390`);
    assert.ok(await page.isVisible("#btn-halt"));
    const outcome = await page.$eval("#history th:nth-child(2)", (e) => e.getBoundingClientRect().right);
    assert.ok(outcome <= 390, `the outcome column ends at ${outcome}px`);
    assert.deepEqual(errors, [], "no script errors");
    await ctx.close();
  } finally {
    srv.stop();
  }
});

test("the calibration button fits the camera's geometry from the specimen and shows it, with the flat field when ticked; a bad box is refused before sending", { timeout: 120_000 }, async () => {
  const srv = await startServer();
  try {
    const page = await (await browser.newContext({ viewport: { width: 1280, height: 900 } })).newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    assert.match(await page.textContent("#cal-summary"), /not calibrated/);
    await page.fill("#cal-box-um", "0");
    await page.click("#btn-calibrate");
    await page.waitForFunction(() => document.getElementById("msg-calibrate")?.textContent?.startsWith("Nothing sent."));
    assert.ok(await page.$eval("#cal-box-um", (e) => e.classList.contains("invalid")));
    await page.fill("#cal-box-um", "");
    await page.fill("#cal-frames", "2");
    await page.click("#btn-calibrate");
    await page.waitForFunction(() => document.getElementById("msg-calibrate")?.textContent?.startsWith("Calibrated"), null, { timeout: 90_000 });
    // The simulated lab's camera is the default bench: 3° about its axis, 20 µm pixels.
    const text = await page.textContent("#cal-result");
    const rot = Number(/Rotation about the axis([-\d.]+)°/.exec(text)?.[1]);
    assert.ok(Math.abs(rot - 3) < 0.2, `rotation ${rot} in ${text}`);
    assert.match(text, /Pixel pitch \(object side\)(19\.9|20\.0)\d* µm ± /);
    assert.match(text, /Runs use ityes/);
    // A reload shows it again (the state keeps the last calibration).
    await page.reload();
    await page.waitForFunction(() => document.getElementById("cal-result")?.textContent?.includes("Rotation about the axis"));
    assert.doesNotMatch(await page.textContent("#cal-result"), /Flat field/);
    // With the flat-field box ticked the same calibration measures the optics' vignetting too:
    // the simulated lab has none, and the panel says how little it found.
    await page.fill("#cal-frames", "2");
    await page.check("#cal-flat");
    await page.click("#btn-calibrate");
    await page.waitForFunction(() => document.getElementById("msg-calibrate")?.textContent?.startsWith("Calibrated"), null, { timeout: 90_000 });
    const flat = /Flat fieldthe darkest corner ([\d.]+) % below the centre/.exec(await page.textContent("#cal-result"));
    assert.ok(flat && Number(flat[1]) < 2, `flat field row: ${flat?.[0]}`);
    assert.deepEqual(errors, []);
  } finally {
    srv.stop();
  }
});

test("the noise map is measured from the page and shown with its summary; too few frames are refused before sending", { timeout: 90_000 }, async () => {
  const srv = await startServer();
  try {
    const page = await (await browser.newContext({ viewport: { width: 1280, height: 900 } })).newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    assert.equal(await page.textContent("#noise-summary"), "no noise map yet");
    await page.fill("#noise-frames", "1");
    await page.click("#btn-noise");
    await page.waitForFunction(() => document.getElementById("msg-noise")?.textContent?.startsWith("Nothing sent."));
    await page.fill("#noise-frames", "6");
    await page.click("#btn-noise");
    await page.waitForFunction(() => document.getElementById("msg-noise")?.textContent === "Noise map measured.", null, { timeout: 60_000 });
    // The simulated camera's σ is 1 grey level (configs/sim.toml).
    const line = await page.textContent("#noise-summary");
    const mean = Number(/mean ([\d.]+)/.exec(line)?.[1]);
    assert.ok(Math.abs(mean - 1.0) < 0.3, line);
    await page.waitForFunction(() => !document.getElementById("fig-noise")?.hidden && (document.getElementById("img-noise")?.naturalWidth ?? 0) > 0);
    await page.reload();
    await page.waitForFunction(() => document.getElementById("noise-summary")?.textContent?.startsWith("σ per pixel over 6 frames"));
    assert.deepEqual(errors, []);
  } finally {
    srv.stop();
  }
});

test("targets are stored, run to and deleted from the page; a plan over them runs, stops, and shows its repeatability", { timeout: 180_000 }, async () => {
  const srv = await startServer();
  try {
    const page = await (await browser.newContext({ viewport: { width: 1280, height: 900 } })).newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    assert.equal(await page.isVisible("#targets-empty"), true);
    // A bad name is refused before sending.
    await page.fill("#tgt-name", "-x");
    await page.click("#btn-target");
    await page.waitForFunction(() => document.getElementById("msg-target")?.textContent?.startsWith("Nothing sent."));
    assert.ok(await page.$eval("#tgt-name", (e) => e.classList.contains("invalid")));
    await page.fill("#tgt-name", "site-a");
    await page.fill("#tgt-frames", "2");
    await page.click("#btn-target");
    await page.waitForFunction(() => document.getElementById("msg-target")?.textContent === "Target site-a stored.");
    await page.waitForFunction(() => (document.querySelector('tr[data-target="site-a"] img.thumb')?.naturalWidth ?? 0) > 0);
    assert.match(await page.textContent('tr[data-target="site-a"]'), /x 0\.000 µm/);
    assert.equal(await page.isVisible("#targets-empty"), false);
    // The second target 40 µm away; the stage left there.
    await fetch(`${srv.url}/api/stage/move`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ x_um: 40 }) });
    await waitFor(async () => (await state(srv.url)).motion === "stopped", "the move's end");
    await page.fill("#tgt-name", "site-b");
    await page.click("#btn-target");
    await page.waitForFunction(() => document.querySelectorAll("#targets-body tr").length === 2);
    assert.match(await page.textContent('tr[data-target="site-b"]'), /x 40\.000 µm/);
    // A taken name is refused naming the page's checkbox, not the request's field, and the
    // refusal goes once the name changes.
    await page.click("#btn-target");
    await page.waitForFunction(() => document.getElementById("msg-target")?.classList.contains("error"));
    assert.match(await page.textContent("#msg-target"), /tick "replace" to overwrite it/);
    assert.doesNotMatch(await page.textContent("#msg-target"), /"replace": true/);
    await page.fill("#tgt-name", "site-c");
    assert.equal(await page.textContent("#msg-target"), "");
    // Run to site-a with a click: the run servos back to x = 0.
    await page.click('tr[data-target="site-a"] button:has-text("Run to")');
    const run = await waitFor(async () => { const s = await state(srv.url); return s.last_run?.target === "site-a" && !s.run && s.last_run; }, "the run to site-a", 60_000);
    assert.equal(run.state, "converged");
    assert.ok(Math.abs((await state(srv.url)).pose.x_um) < 1);
    // A plan of two passes over both, from the form; its summary appears when it ends.
    await page.fill("#plan-steps", "site-b, site-a");
    await page.fill("#plan-repeat", "2");
    await page.click("#btn-plan");
    await page.waitForFunction(() => /^plan 1: completed, 4 of 4 steps — 4 steps done$/.test(document.getElementById("plan-progress")?.textContent ?? ""), null, { timeout: 90_000 });
    await page.waitForFunction(() => document.getElementById("plan-summary")?.dataset["plan"] === "1" && document.querySelectorAll("#summary-body tr").length === 2);
    const rows = await page.$$eval("#summary-body tr", (trs) => trs.map((tr) => [...tr.children].map((td) => td.textContent)));
    assert.deepEqual(rows.map((r) => r.slice(0, 3)), [["site-b", "2", "2"], ["site-a", "2", "2"]]);
    // The errors, σ and σ over the bound are numbers; the last cell names the offset every visit shares.
    assert.ok(rows.every((r) => r.slice(4, -1).every((v) => v !== "—" && Number.isFinite(Number(v)))), JSON.stringify(rows));
    assert.ok(rows.every((r) => /^x [0-9.]+ nm, y .*, θz [0-9.]+°$/.test(r.at(-1))), JSON.stringify(rows));
    await page.waitForFunction(() => document.querySelector('#plans-body tr[data-plan="1"]')?.textContent?.includes("completed"));
    // A long plan stopped from the page: the plan says stopped, the stage is at rest.
    await page.fill("#plan-repeat", "200");
    await page.click("#btn-plan");
    await page.waitForFunction(() => / running, /.test(document.getElementById("plan-progress")?.textContent ?? ""), null, { timeout: 30_000 });
    await page.click("#btn-plan-stop");
    await page.waitForFunction(() => /^plan 2: stopped/.test(document.getElementById("plan-progress")?.textContent ?? ""), null, { timeout: 60_000 });
    assert.match(await page.textContent("#plan-progress"), /stopped by the operator/);
    await page.waitForFunction(() => /^Plan 2 stopped: stopped by the operator$/.test(document.getElementById("msg-plan")?.textContent ?? ""));
    await waitFor(async () => (await state(srv.url)).motion === "stopped", "the stage at rest");
    // Delete takes two clicks.
    const del = 'tr[data-target="site-b"] button:has-text("Delete")';
    await page.click(del);
    assert.equal((await (await fetch(`${srv.url}/api/targets`)).json()).targets.length, 2, "one click only asks");
    await page.click('tr[data-target="site-b"] button:has-text("click again")');
    await page.waitForFunction(() => document.querySelectorAll("#targets-body tr").length === 1);
    await page.screenshot({ path: join(out, "targets-and-plans.png"), fullPage: true });
    assert.deepEqual(errors, []);
  } finally {
    srv.stop();
  }
});

test("the history filters by method, outcome and date; two ticked runs are overlaid for comparison", { timeout: 180_000 }, async () => {
  const srv = await startServer();
  const post = (p, b) => fetch(`${srv.url}${p}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(b) }).then((r) => r.json());
  try {
    await post("/api/desired", { frames: 2 });
    const ids = [];
    for (const body of [{}, { method: "seed", max_iterations: 15 }]) {
      await post("/api/stage/move", { x_um: 30, relative: true });
      await waitFor(async () => (await state(srv.url)).motion === "stopped", "the move's end");
      ids.push((await post("/api/runs", body)).id);
      await waitFor(async () => { const s = await state(srv.url); return !s.run && s.last_run?.id === ids.at(-1); }, "the run's end", 90_000);
    }
    const page = await (await browser.newContext({ viewport: { width: 1280, height: 900 }, acceptDownloads: true })).newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => document.querySelectorAll("#history-body tr").length === 2);
    const shown = () => page.$$eval("#history-body tr", (trs) => trs.map((tr) => Number(tr.dataset.run)));
    await page.selectOption("#flt-method", "seed");
    await page.waitForFunction(() => document.querySelectorAll("#history-body tr").length === 1);
    assert.deepEqual(await shown(), [ids[1]]);
    await page.selectOption("#flt-method", "");
    await page.selectOption("#flt-state", "converged");
    await page.waitForFunction((id) => [...document.querySelectorAll("#history-body tr")].every((tr) => tr.dataset.run === String(id)), ids[0]);
    await page.selectOption("#flt-state", "diverged");
    await page.waitForFunction(() => !document.getElementById("history-empty")?.hidden);
    await page.selectOption("#flt-state", "");
    // Tomorrow onwards holds nothing; today holds both.
    const day = (d) => `${d.getFullYear()}-${String(d.getMonth() + 1).padStart(2, "0")}-${String(d.getDate()).padStart(2, "0")}`;
    await page.fill("#flt-since", day(new Date(Date.now() + 86_400_000)));
    await page.dispatchEvent("#flt-since", "change");
    await page.waitForFunction(() => document.querySelectorAll("#history-body tr").length === 0);
    await page.fill("#flt-since", day(new Date()));
    await page.dispatchEvent("#flt-since", "change");
    await page.waitForFunction(() => document.querySelectorAll("#history-body tr").length === 2);
    // Tick both and compare: three charts, one series per run, every iteration of each.
    assert.equal(await page.isDisabled("#btn-compare"), true);
    for (const id of ids) await page.check(`#history-body input.pick[data-run="${id}"]`);
    assert.equal(await page.textContent("#btn-compare"), "Compare 2 runs");
    await page.click("#btn-compare");
    await page.waitForFunction(() => !document.getElementById("compare")?.hidden);
    const runs = await Promise.all(ids.map((id) => fetch(`${srv.url}/api/runs/${id}`).then((r) => r.json())));
    const longest = Math.max(...runs.map((r) => r.iterations));
    for (const id of ["cmp-t", "cmp-r", "cmp-img"]) {
      await page.waitForFunction((id) => Number(document.getElementById(id)?.dataset.points) > 0, id);
      assert.equal(Number(await page.getAttribute(`#${id}`, "data-points")), longest, id);
      const legend = await page.textContent(`#${id} .u-legend`);
      for (const r of runs) assert.ok(legend.includes(`run ${r.id} (${r.method}, ${r.state})`), legend);
    }
    assert.equal(await page.textContent("#compare-title"), `Comparing runs ${ids.join(", ")}`);
    // The iteration axis is logarithmic: only 1, 2, 5 × 10^k are named, from 1.
    const xTicks = (await page.getAttribute("#cmp-t", "data-x-ticks")).split(",").filter(Boolean);
    assert.ok(xTicks.length > 0 && xTicks.every((t) => /^[125]0*$/.test(t)) && xTicks[0] === "1", `log iteration ticks: ${xTicks}`);
    // Its sheet is saved with the runs named at its head.
    const [cmpDl] = await Promise.all([page.waitForEvent("download"), page.click("#btn-cmp-svg")]);
    const cmp = readFileSync(await cmpDl.path(), "utf8");
    for (const r of runs) assert.ok(cmp.includes(`run ${r.id} (${r.method}, ${r.state})`), cmp.slice(0, 400));
    assert.equal((cmp.match(/<polyline /g) ?? []).length >= 6, true, "three panels, a line per run");
    // Ticking did not open a run in place of the live view.
    assert.equal(await page.textContent("#view-title"), "Live");
    // A run opened from the history exports its panels: SVG drawn from its data, PNG from that.
    await page.click(`#history-body tr[data-run="${ids[0]}"] td:nth-child(2)`);
    await page.waitForFunction((id) => document.getElementById("view-title")?.textContent?.startsWith(`Run ${id} `), ids[0]);
    // The run's own evidence on its bound, as the record says it, beside the bound.
    if (runs[0].end_check) assert.ok((await page.textContent("#bound")).includes(runs[0].end_check.detail), await page.textContent("#bound"));
    // And the bound's parts as its record has them: the accuracy every visit shares, the repeatability.
    const parts = await page.textContent("#bound-parts");
    assert.match(parts, /^accuracy x [0-9.]+ nm, .*the same offset on every visit\); repeatability x [0-9.]+ nm, .* per visit/);
    const [svgDl] = await Promise.all([page.waitForEvent("download"), page.click('#plot-err-t .plot-save button[data-panel="err-t"]:has-text("SVG")')]);
    assert.equal(svgDl.suggestedFilename(), `photoservo-run-${ids[0]}-err-t.svg`);
    const svg = readFileSync(await svgDl.path(), "utf8");
    assert.ok(svg.startsWith("<svg") && svg.includes("Pose error, translation (dashed: precision bound)"), svg.slice(0, 200));
    const first = /<polyline points="([^"]*)"/.exec(svg)[1].split(" ");
    assert.equal(first.length, runs[0].iterations, "one point per iteration of the run");
    const [pngDl] = await Promise.all([page.waitForEvent("download"), page.click("#btn-save-png")]);
    assert.equal(pngDl.suggestedFilename(), `photoservo-run-${ids[0]}-figures.png`);
    const png = readFileSync(await pngDl.path());
    assert.equal(png.subarray(1, 4).toString(), "PNG");
    assert.equal(png.readUInt32BE(16), 2 * 1280, "the set, two panels wide, at twice its size");
    // The sheet is headed with the run it shows, and each trajectory panel with its own view.
    const [sheetDl] = await Promise.all([page.waitForEvent("download"), page.click("#btn-save-svg")]);
    const sheet = readFileSync(await sheetDl.path(), "utf8");
    assert.ok(sheet.includes(`photoservo — run ${ids[0]} (${runs[0].method}): ${runs[0].state} after ${runs[0].iterations} iterations`), sheet.slice(0, 600));
    for (const v of ["y against x", "z against x", "z against y"]) assert.ok(sheet.includes(`object in the camera frame: ${v}`), v);
    assert.deepEqual(errors, []);
  } finally {
    srv.stop();
  }
});

test("an image opens at full resolution with zoom, pan and the pixel values under the cursor; the error scale is the operator's", { timeout: 120_000 }, async () => {
  const srv = await startServer();
  const post = (p, b) => fetch(`${srv.url}${p}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(b) }).then((r) => r.json());
  try {
    await post("/api/desired", { frames: 2 });
    await post("/api/stage/move", { x_um: 20 });
    await waitFor(async () => (await state(srv.url)).motion === "stopped", "the move's end");
    await post("/api/noise-map", { frames: 4 });
    const page = await (await browser.newContext({ viewport: { width: 1280, height: 900 } })).newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => ["img-current", "img-desired", "img-noise"].every((id) => (document.getElementById(id)?.naturalWidth ?? 0) > 0));
    await page.click("#img-current");
    await page.waitForFunction(() => document.getElementById("inspector")?.open);
    // Fit shows the whole 512² image; 1:1 is one image pixel per canvas pixel; the wheel zooms.
    assert.ok(Math.abs(Number(await page.getAttribute("#insp-canvas", "data-zoom")) - 600 / 512) < 1e-6);
    await page.click("#insp-one");
    assert.equal(await page.getAttribute("#insp-canvas", "data-zoom"), "1");
    const box = await page.locator("#insp-canvas").boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.wheel(0, -100);
    await page.waitForFunction(() => document.getElementById("insp-canvas")?.dataset.zoom === "1.25");
    // The readout: current, desired and their difference, integers in grey levels.
    await page.mouse.move(box.x + box.width / 2 + 3, box.y + box.height / 2 + 2);
    const line = await page.textContent("#insp-readout");
    const m = /^x (\d+), y (\d+): current (\d+), desired (\d+), error (-?\d+) grey levels$/.exec(line);
    assert.ok(m, line);
    assert.equal(Number(m[5]), Number(m[3]) - Number(m[4]), line);
    // Dragging pans: the same screen point shows another pixel.
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2 + 83, box.y + box.height / 2 + 42, { steps: 4 });
    await page.mouse.up();
    await page.mouse.move(box.x + box.width / 2 + 3, box.y + box.height / 2 + 2);
    const moved = /^x (\d+), y (\d+)/.exec(await page.textContent("#insp-readout"));
    assert.ok(Number(moved[1]) < Number(m[1]) - 50, `${moved} after ${m}`);
    // The error image in the operator's scale.
    await page.selectOption("#insp-kind", "error");
    assert.match(await page.textContent("#insp-scale-said"), /^± \d+\.\d grey levels \(the largest \|error\|\)$/);
    await page.fill("#insp-scale", "10");
    assert.equal(await page.textContent("#insp-scale-said"), "± 10.0 grey levels");
    // The noise map: σ under the cursor.
    await page.selectOption("#insp-kind", "noise");
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    assert.match(await page.textContent("#insp-readout"), /^x \d+, y \d+: σ \d+\.\d\d grey levels$/);
    assert.match(await page.textContent("#insp-stats"), /^σ per pixel over 4 frames: mean /);
    await page.click("#insp-close");
    await page.waitForFunction(() => !document.getElementById("inspector")?.open);
    assert.deepEqual(errors, []);
  } finally {
    srv.stop();
  }
});

test("a monitor on a phone with the viewer's token watches an overnight plan: its place in the header, no controls, no sideways scroll", { timeout: 120_000 }, async () => {
  const token = "phone-operator-token-0123456789";
  const viewer = "phone-viewer-token-0123456789ab";
  const srv = await startServer({ PHOTOSERVO_TOKEN: token, PHOTOSERVO_VIEWER_TOKEN: viewer });
  const post = (p, b) => fetch(`${srv.url}${p}`, { method: "POST", headers: { "content-type": "application/json", authorization: `Bearer ${token}` }, body: JSON.stringify(b) }).then((r) => r.json());
  try {
    await post("/api/targets", { name: "a", frames: 2 });
    await post("/api/stage/move", { x_um: 30 });
    await waitFor(async () => (await state(srv.url, token)).motion === "stopped", "the move's end");
    await post("/api/targets", { name: "b", frames: 2 });
    const plan = await post("/api/plans", { steps: [{ target: "a" }, { target: "b", dwell_s: 0.5 }], repeat: 100 });
    const ctx = await browser.newContext({ viewport: { width: 390, height: 844 }, deviceScaleFactor: 2, isMobile: true, hasTouch: true });
    await ctx.addInitScript((t) => localStorage.setItem("photoservo.token", t), viewer);
    const page = await ctx.newPage();
    const errors = [];
    page.on("pageerror", (e) => errors.push(String(e)));
    await page.goto(srv.url);
    await page.waitForFunction(() => document.body.classList.contains("read-only") && document.getElementById("conn")?.textContent === "connected");
    await page.waitForFunction((id) => new RegExp(`^plan ${id}: \\d+ of 200 steps$`).test(document.getElementById("plan-head")?.textContent ?? ""), plan.id, { timeout: 30_000 });
    const done = async () => Number(/: (\d+) of/.exec(await page.textContent("#plan-head"))[1]);
    const first = await done();
    await page.waitForFunction((n) => Number(/: (\d+) of/.exec(document.getElementById("plan-head")?.textContent ?? "")?.[1]) > n, first, { timeout: 30_000 });
    assert.equal(await page.isVisible("#controls"), false, "a viewer's phone shows no controls");
    assert.equal(await page.isVisible("#form-plan"), false);
    assert.equal(await page.isVisible("#plot-err-t"), true);
    assert.equal(await page.isVisible("#btn-halt"), true, "HALT stays");
    const wide = await page.evaluate(() => document.documentElement.scrollWidth);
    assert.ok(wide <= 390, `no sideways scroll: ${wide} px`);
    // A target's "Run to" and "Delete" on the screen, beside its name (the pose pushed them off).
    await page.waitForSelector('tr[data-target="b"] button.acts');
    const edges = await page.$$eval('tr[data-target="b"] button.acts', (bs) => bs.map((b) => b.getBoundingClientRect().right));
    assert.ok(edges.length === 2 && edges.every((r) => r <= 390), `the target's buttons end at ${edges}`);
    // The viewer's token may halt: the plan ends, stopped, and the header says so no more.
    await page.click("#btn-halt");
    await page.waitForFunction(() => document.getElementById("plan-head")?.hidden === true, null, { timeout: 30_000 });
    assert.match(await page.textContent("#plan-progress"), /stopped, .* halted by the operator$/);
    // How the last run ended is read whole in the header (it was cut: "last run 9 (seed… h…").
    await page.waitForFunction(() => /^last run \d+/.test(document.getElementById("run-status")?.textContent ?? ""), null, { timeout: 10_000 });
    assert.ok(await page.$eval("#run-status", (e) => e.scrollWidth <= e.clientWidth + 1), "the outcome is not cut");
    assert.ok(await page.$eval("#btn-halt", (e) => { const r = e.getBoundingClientRect(); return r.right <= window.innerWidth && r.top >= 0; }), "HALT stays on the screen");
    await page.screenshot({ path: join(out, "phone-viewer-plan.png"), fullPage: false });
    assert.deepEqual(errors, []);
  } finally {
    srv.stop();
  }
});

test("the page tells the truth of the reference and the halt: a target run's reference, Esc in a dialog, HALT above it, the last run after opening", { timeout: 180_000 }, async () => {
  const srv = await startServer();
  const api = async (method, path, body) => {
    const r = await fetch(srv.url + path, { method, headers: body ? { "Content-Type": "application/json" } : {}, body: body ? JSON.stringify(body) : undefined });
    return [r.status, await r.json().catch(() => null)];
  };
  const stopped = async () => {
    for (let i = 0; i < 300; i++) {
      const [, s] = await api("GET", "/api/state");
      if (s.motion === "stopped" && !s.run) return s;
      await new Promise((ok) => setTimeout(ok, 100));
    }
    throw new Error("the stage never stopped");
  };
  try {
    // A desired image at 0 in memory, a target stored elsewhere, the stage back at 0.
    assert.equal((await api("POST", "/api/desired", { frames: 1 }))[0], 201);
    assert.equal((await api("POST", "/api/stage/move", { x_um: 200, y_um: -150, rz_deg: 1 }))[0], 200);
    await stopped();
    assert.equal((await api("POST", "/api/targets", { name: "site-b", frames: 1 }))[0], 201);
    assert.equal((await api("POST", "/api/stage/move", { x_um: 0, y_um: 0, rz_deg: 0 }))[0], 200);
    await stopped();
    const ctx = await browser.newContext({ viewport: { width: 1280, height: 800 } });
    const page = await ctx.newPage();
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    await page.waitForFunction(() => !document.getElementById("desired-info")?.textContent?.startsWith("target"));
    // During the run to site-b the state, and the page, name site-b and its pose.
    // (Held for 90 iterations, 3 s at 30 fps: the stop rule never fires, so the page has time to see it.)
    const hold = { x_um: 1e-9, y_um: 1e-9, z_um: 1e-9, rx_deg: 1e-12, ry_deg: 1e-12, rz_deg: 1e-12 };
    const [s, run] = await api("POST", "/api/runs", { target: "site-b", max_iterations: 90, bound_factor: 0, rising_iterations: 0, step_threshold: hold });
    assert.equal(s, 201);
    const [, during] = await api("GET", "/api/state");
    assert.equal(during.desired?.target, "site-b", JSON.stringify(during.desired));
    assert.ok(Math.abs(during.desired.pose.x_um - 200) < 0.01, JSON.stringify(during.desired));
    await page.waitForFunction(() => document.getElementById("desired-info")?.textContent?.startsWith("target site-b"), null, { timeout: 5_000 });
    assert.match(await page.textContent("#desired-info"), /x 200\.000 µm/);
    await page.waitForFunction((id) => document.getElementById("run-status")?.dataset.run === String(id) && document.getElementById("run-status")?.dataset.state !== "running", run.id, { timeout: 90_000 });
    // After it, the reference is the desired image in memory again.
    const [, after] = await api("GET", "/api/state");
    assert.equal(after.desired?.target, undefined, JSON.stringify(after.desired));
    await page.waitForFunction(() => !document.getElementById("desired-info")?.textContent?.startsWith("target"), null, { timeout: 5_000 });

    // Esc in the inspector closes it and does not halt; its own HALT halts. Each check comes
    // right after its own long move (the whole x travel, 2.4 s at 5 mm/s), whatever the load.
    assert.equal((await api("POST", "/api/stage/move", { x_um: -5900 }))[0], 200);
    await stopped();
    await page.click("#img-current");
    await page.waitForSelector("#inspector[open]");
    assert.ok(await page.isVisible("#insp-halt"), "HALT is in the dialog");
    assert.equal((await api("POST", "/api/stage/move", { x_um: 5900 }))[0], 200);
    await page.keyboard.press("Escape");
    await page.waitForFunction(() => !document.getElementById("inspector")?.open);
    const [, moving] = await api("GET", "/api/state");
    assert.equal(moving.motion, "moving", "Esc closed the dialog and did not halt the move");
    await stopped();
    await page.click("#img-current");
    await page.waitForSelector("#inspector[open]");
    assert.equal((await api("POST", "/api/stage/move", { x_um: -5900 }))[0], 200);
    await page.click("#insp-halt");
    await page.waitForFunction(() => document.getElementById("msg-halt")?.textContent?.toLowerCase().includes("halted"), null, { timeout: 5_000 });
    const [, halted] = await api("GET", "/api/state");
    assert.ok(halted.pose.x_um > -5899, `halted on the way: ${halted.pose.x_um}`);
    await page.keyboard.press("Escape");
    await ctx.close();

    // A page opened after the run shows that run's plots, as its header says how it ended.
    const ctx2 = await browser.newContext({ viewport: { width: 1280, height: 800 } });
    const page2 = await ctx2.newPage();
    await page2.goto(srv.url);
    await page2.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) > 1, null, { timeout: 10_000 });
    // And so does "Back to live" from a past run, on a page that never saw the run live.
    await page2.reload();
    await page2.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    await page2.click("#btn-history");
    await page2.waitForSelector("#history-body tr");
    await page2.click("#history-body tr:first-child");
    await page2.waitForFunction(() => document.getElementById("view-title")?.textContent?.startsWith("Run"));
    await page2.click("#btn-live");
    await page2.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) > 1, null, { timeout: 10_000 });
    await ctx2.close();
  } finally {
    srv.stop();
  }
});

// axe-core (Deque's rules, not ours) on the page as an operator sees it after a run, at both
// sizes, and with the image inspector open: no WCAG 2.1 A or AA violation.
const AXE = readFileSync(join(root, "web/node_modules/axe-core/axe.min.js"), "utf8");
async function axeViolations(page) {
  await page.addScriptTag({ content: AXE });
  return page.evaluate(async () => {
    const r = await window.axe.run(document, { runOnly: { type: "tag", values: ["wcag2a", "wcag2aa", "wcag21a", "wcag21aa"] } });
    return r.violations.map((v) => `${v.id} (${v.impact}): ${v.help} — ${v.nodes.slice(0, 4).map((n) => n.target.join(" ")).join(", ")}`);
  });
}

test("axe-core finds no WCAG A or AA violation on the page after a run, on a desk and a phone, nor in the inspector", { timeout: 180_000 }, async () => {
  const srv = await startServer();
  try {
    const post = (p, b) => fetch(`${srv.url}${p}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(b ?? {}) }).then((r) => r.json());
    await post("/api/desired", { frames: 2 });
    await post("/api/stage/move", { x_um: 20, relative: true });
    const run = await post("/api/runs", {});
    for (let i = 0; i < 600 && (await (await fetch(`${srv.url}/api/runs/${run.id}`)).json()).state === "running"; i++) await new Promise((r) => setTimeout(r, 100));
    for (const viewport of [{ width: 1440, height: 900 }, { width: 390, height: 844 }]) {
      const ctx = await browser.newContext({ viewport });
      const page = await ctx.newPage();
      await page.goto(srv.url);
      await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
      await page.waitForFunction(() => document.querySelectorAll("#history-body tr").length > 0);
      await page.waitForFunction(() => (document.getElementById("img-desired")?.naturalWidth ?? 0) > 0);
      const v = await axeViolations(page);
      assert.deepEqual(v, [], `at ${viewport.width}×${viewport.height}:\n${v.join("\n")}`);
      if (viewport.width > 1000) {
        await page.click("#img-current");
        await page.waitForSelector("#inspector[open]");
        const d = await axeViolations(page);
        assert.deepEqual(d, [], `the inspector:\n${d.join("\n")}`);
      }
      await ctx.close();
    }
  } finally {
    srv.stop();
  }
});

test("at 1440 × 900 a run's plots and the Run form are in view, HALT keeps its place, the error scale holds, and a noise map and a calibration show their progress", { timeout: 180_000 }, async () => {
  const srv = await startServer();
  const api = async (method, path, body) => {
    const r = await fetch(srv.url + path, { method, headers: body ? { "Content-Type": "application/json" } : {}, body: body ? JSON.stringify(body) : undefined });
    return [r.status, await r.json().catch(() => null)];
  };
  try {
    const ctx = await browser.newContext({ viewport: { width: 1440, height: 900 } });
    const page = await ctx.newPage();
    await page.goto(srv.url);
    await page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected");
    // No desired image yet: said in words, not a broken image.
    assert.equal(await page.isVisible("#img-desired"), false);
    assert.match(await page.textContent("#img-desired + .ph"), /no desired image yet/);
    assert.ok(await page.isVisible("#img-desired + .ph"));
    // HALT at the header's top right at every width (it moved between three places).
    for (const width of [1440, 720, 390]) {
      await page.setViewportSize({ width, height: 900 });
      const r = await page.$eval("#btn-halt", (e) => { const b = e.getBoundingClientRect(); const h = document.querySelector("header").getBoundingClientRect(); return { right: b.right, top: b.top - h.top, w: window.innerWidth }; });
      assert.ok(r.w - r.right <= 16 && r.top <= 12, `HALT at ${width}: ${JSON.stringify(r)}`);
    }
    await page.setViewportSize({ width: 1440, height: 900 });
    assert.equal((await api("POST", "/api/desired", { frames: 1 }))[0], 201);
    await page.waitForFunction(() => (document.getElementById("img-desired")?.naturalWidth ?? 0) > 0);
    assert.equal((await api("POST", "/api/stage/move", { x_um: 300, rz_deg: 1 }))[0], 200);
    await page.waitForFunction(() => document.getElementById("pose")?.textContent?.endsWith("stopped") && document.getElementById("pose")?.textContent?.includes("x 300.000 µm"), null, { timeout: 20_000 });
    // A run held for 60 iterations (the stop rule never fires), started from the page.
    const hold = { x_um: 1e-9, y_um: 1e-9, z_um: 1e-9, rx_deg: 1e-12, ry_deg: 1e-12, rz_deg: 1e-12 };
    const [s, run] = await api("POST", "/api/runs", { max_iterations: 60, bound_factor: 0, rising_iterations: 0, step_threshold: hold });
    assert.equal(s, 201);
    await page.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) >= 3, null, { timeout: 20_000 });
    const inView = (sel) => page.$eval(sel, (e) => { const b = e.getBoundingClientRect(); return b.top >= 0 && b.top < window.innerHeight - 40; });
    assert.ok(await inView("#plot-vel-t canvas"), "a plot is in view during a run, without scrolling");
    assert.ok(await inView("#btn-start"), "the Run form is in view");
    // The error image's scale is held through the run: never smaller than a frame before.
    const scales = [];
    while ((await api("GET", `/api/runs/${run.id}`))[1].state === "running") {
      scales.push(Number((await page.textContent("#error-scale-pos")).replace("+", "")));
      await page.waitForTimeout(100);
    }
    const seen = scales.filter(Number.isFinite);
    assert.ok(seen.length >= 3 && seen.every((v, i) => i === 0 || v >= seen[i - 1]), `held: ${seen}`);

    // A noise map: its progress in the header and on its bar, then a thumbnail that leaves
    // the Stage form in view.
    await page.fill("#noise-frames", "40");
    await page.click("#btn-noise");
    await page.waitForFunction(() => /^noise map: frame \d+ of 40$/.test(document.getElementById("busy-head")?.textContent ?? ""), null, { timeout: 10_000 });
    assert.ok(await page.isVisible("#noise-progress"));
    await page.waitForFunction(() => document.getElementById("msg-noise")?.textContent === "Noise map measured.", null, { timeout: 30_000 });
    assert.equal(await page.isVisible("#busy-head"), false, "the progress ends with the map");
    await page.waitForFunction(() => (document.getElementById("img-noise")?.naturalWidth ?? 0) > 0);
    assert.ok((await page.$eval("#img-noise", (e) => e.getBoundingClientRect().width)) <= 200, "a thumbnail");
    assert.ok(await inView("#form-move"), "Stage stays in view after a noise map");

    // A calibration: its moves counted in the header, each value beside what it replaced,
    // and undone by "Revert to configured".
    await page.fill("#cal-frames", "2");
    await page.click("#btn-calibrate");
    await page.waitForFunction(() => /^calibration \d+: move \d+ of \d+$/.test(document.getElementById("busy-head")?.textContent ?? ""), null, { timeout: 10_000 });
    assert.ok(await page.isVisible("#cal-progress"));
    await page.waitForFunction(() => document.getElementById("msg-calibrate")?.textContent?.startsWith("Calibrated"), null, { timeout: 60_000 });
    assert.match(await page.textContent("#cal-result"), /Rotation about the axis[\d.]+° ± [\d.]+° \(was 3\.000°\)/);
    assert.equal(await page.isDisabled("#btn-cal-revert"), false);
    await page.click("#btn-cal-revert");
    await page.waitForFunction(() => document.getElementById("msg-calibrate")?.textContent?.startsWith("Reverted"));
    assert.match(await page.textContent("#cal-result"), /Runs use itno \(reverted to the configured geometry\)/);
    assert.equal((await api("GET", "/api/state"))[1].calibration.applied, false);
    await ctx.close();
  } finally {
    srv.stop();
  }
});
