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
    await page.waitForFunction(() => document.getElementById("message")?.textContent?.includes("captured"));
    for (const [k, v] of Object.entries(FIG5)) await page.fill(`#mv-${k}`, String(v));
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("pose")?.textContent?.includes("x_um 500.000"), null, { timeout: 30_000 });
    await page.waitForFunction(() => document.getElementById("pose")?.textContent?.endsWith("stopped"), null, { timeout: 30_000 });
    // A value outside the travel is refused, naming the field.
    await page.fill("#mv-rz_deg", "30");
    await page.click("#btn-move");
    await page.waitForFunction(() => document.getElementById("message")?.textContent?.startsWith("422"));
    assert.ok(await page.$eval("#mv-rz_deg", (e) => e.classList.contains("invalid")));
    await page.fill("#mv-rz_deg", "-2");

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
    await page.waitForFunction(() => document.getElementById("message")?.textContent === "halted");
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
