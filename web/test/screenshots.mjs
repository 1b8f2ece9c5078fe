// An operator's day, photographed at 390 × 844 (a phone), 1440 × 900 (a desk) and 1920 × 1080 so
// that anyone can look at what the dashboard shows: the empty lab, a refused input, the desired
// image and a move, a run in flight, the converged run, the run in the history, and the
// viewer's read-only page.
//   node web/test/screenshots.mjs            (needs target/debug/photoservo and Debian's chromium)
// Writes tests/output/screenshots/<width>-<n>-<step>.png (whole pages), and the README's two
// (what the screen shows during a run, at the phone's and the desk's size) into
// docs/screenshots/, so that every run of the suite draws them again from the page as it is.
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { chromium } from "playwright-core";
import { root, startServer } from "./server.mjs";

const out = join(root, "tests/output/screenshots");
mkdirSync(out, { recursive: true });
const docs = join(root, "docs/screenshots");
mkdirSync(docs, { recursive: true });

const OPERATOR = "screenshots-operator-token-0123";
const VIEWER = "screenshots-viewer-token-01234";

function startLab() {
  return startServer({ PHOTOSERVO_TOKEN: OPERATOR, PHOTOSERVO_VIEWER_TOKEN: VIEWER });
}

const browser = await chromium.launch({ executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium", headless: true,
  args: ["--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking"] });
const written = [];
try {
  for (const width of [390, 1440, 1920]) {
    const srv = await startLab();
    try {
      const height = width === 390 ? 844 : width === 1440 ? 900 : 1080;
      const ctx = await browser.newContext({ viewport: { width, height }, deviceScaleFactor: width === 390 ? 2 : 1 });
      const page = await ctx.newPage();
      let n = 0;
      const shot = async (step) => {
        n += 1;
        const path = join(out, `${width}-${n}-${step}.png`);
        await page.screenshot({ path, fullPage: true });
        written.push(path);
      };
      const connected = () => page.waitForFunction(() => document.getElementById("conn")?.textContent === "connected", null, { timeout: 20_000 });
      await page.goto(srv.url);
      await page.waitForSelector("#token-bar:not([hidden])");
      await shot("token-prompt");
      await page.fill("#token", OPERATOR);
      await page.click("#token-bar button");
      await connected();
      await shot("empty-lab");
      await page.fill("#mv-x_um", "12,5");
      await page.click("#btn-move");
      await page.waitForFunction(() => document.getElementById("msg-move")?.textContent?.startsWith("Nothing sent"));
      await shot("refused-input");
      await page.click("#btn-capture");
      await page.waitForFunction(() => document.getElementById("msg-capture")?.textContent?.includes("captured"));
      for (const [k, v] of Object.entries({ x_um: "500", y_um: "500", z_um: "-1000", rx_deg: "2", ry_deg: "-2", rz_deg: "-2" })) await page.fill(`#mv-${k}`, v);
      await page.click("#btn-move");
      await page.waitForFunction(() => document.getElementById("msg-move")?.textContent === "At the target.", null, { timeout: 30_000 });
      await shot("moved");
      await page.click("#btn-start");
      await page.waitForFunction(() => Number(document.getElementById("plot-err-t")?.dataset.points ?? 0) >= 3, null, { timeout: 30_000 });
      await shot("run-in-flight");
      if (width !== 1920) {
        // What the screen shows, not the whole page: at 1440 × 900 the plots are in view.
        const path = join(docs, width === 390 ? "phone-390x844-run.png" : "desk-1440x900-run.png");
        await page.evaluate(() => window.scrollTo(0, 0));
        await page.screenshot({ path });
        written.push(path);
      }
      await page.waitForFunction(() => ["converged", "max_iterations", "diverged", "failed"].includes(document.getElementById("run-status")?.dataset.state ?? ""), null, { timeout: 90_000 });
      await page.check("#log-scale");
      await page.waitForTimeout(500);
      await shot("converged-log");
      await page.click("#btn-history");
      await page.waitForSelector("#history-body tr");
      await page.click("#history-body tr:first-child");
      await page.waitForFunction(() => document.getElementById("view-title")?.textContent?.startsWith("Run 1"));
      await page.waitForTimeout(500);
      await shot("history-run");
      await page.click("#btn-change-token");
      await page.fill("#token", VIEWER);
      await page.click("#token-bar button");
      await page.waitForSelector("#access:not([hidden])");
      await shot("viewer");
      await ctx.close();
    } finally {
      srv.stop();
    }
  }
} finally {
  await browser.close();
}
console.log(`${written.length} screenshots in ${out}`);
