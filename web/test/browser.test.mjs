// Browser tests: the real server on port 0, Debian's Chromium driven by playwright-core.
// An operator captures the desired image, moves the stage, starts a run, watches the plots
// update until it converges, opens it in the history and downloads its CSV; a token prompt
// appears when the server needs one. Screenshots go to ../tests/output (not committed).
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import { mkdtempSync, mkdirSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { createInterface } from "node:readline";
import { chromium } from "playwright-core";

const root = resolve(import.meta.dirname, "../..");
const bin = process.env.PHOTOSERVO_BIN ?? join(root, "target/debug/photoservo");
const out = join(root, "tests/output");
mkdirSync(out, { recursive: true });

async function startServer(env = {}) {
  const data = mkdtempSync(join(tmpdir(), "photoservo-browser-"));
  const child = spawn(bin, ["serve", "--config", join(root, "configs/sim.toml"), "--listen", "127.0.0.1:0",
    "--data-dir", data, "--static-dir", join(root, "static")], { env: { ...process.env, ...env }, stdio: ["ignore", "pipe", "inherit"] });
  const line = await new Promise((ok, fail) => {
    const rl = createInterface({ input: child.stdout });
    rl.once("line", ok);
    child.once("exit", (c) => fail(new Error(`server exited ${c}`)));
  });
  const url = String(line).split(" ").pop();
  return { child, url, stop: () => { child.kill("SIGTERM"); rmSync(data, { recursive: true, force: true }); } };
}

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

    await page.click("#btn-capture");
    await page.waitForFunction(() => document.getElementById("msg-capture")?.textContent?.includes("captured"));
    // A value outside the travel is refused by the server, naming the field beside the form.
    for (const [k, v] of Object.entries(FIG5)) await page.fill(`#mv-${k}`, String(v));
    await page.fill("#mv-rz_deg", "30");
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent?.startsWith("Stage θz (°):"));
    assert.ok(await page.$eval("#mv-rz_deg", (e) => e.classList.contains("invalid")));
    await page.fill("#mv-rz_deg", "-2");
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("pose")?.textContent?.includes("x 500.000 µm"), null, { timeout: 30_000 });
    await page.waitForFunction(() => document.getElementById("pose")?.textContent?.endsWith("stopped"), null, { timeout: 30_000 });
    await page.waitForFunction(() => document.getElementById("msg-move")?.textContent === "At the target.");

    await page.click("#btn-start");
    await page.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) > 3, null, { timeout: 30_000 });
    await page.waitForFunction(() => document.getElementById("run-status")?.dataset.state === "converged", null, { timeout: 90_000 });
    const points = await page.$eval("#plot-err-t", (e) => Number(e.dataset.points));
    assert.ok(points > 5, `pose-error plot has ${points} points`);
    assert.ok(Number(await page.$eval("#traj-xy", (e) => e.dataset.points)) > 5, "trajectory drawn");
    await page.screenshot({ path: join(out, "dashboard-live-1280x800.png"), fullPage: true });

    // The run in the history: open it, see its plots, download its CSV.
    await page.click("#btn-history");
    await page.waitForSelector("#history-body tr");
    await page.click("#history-body tr:first-child");
    await page.waitForFunction(() => document.getElementById("view-title")?.textContent?.startsWith("Run 1"));
    await page.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) > 5);
    const [download] = await Promise.all([page.waitForEvent("download"), page.click("#dl-csv")]);
    const csv = readFileSync(await download.path(), "utf8").trim().split("\n");
    assert.ok(csv[0].startsWith("iteration,t_s,pose_error_x_um"), csv[0]);
    assert.equal(csv.length - 1, points, "one CSV row per plotted iteration");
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
    // Switching to the operator's token without clearing storage by hand.
    await page.click("#btn-token");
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
