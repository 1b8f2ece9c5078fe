// The real server for the browser harnesses (browser.test.mjs, screenshots.mjs): started on a
// socket bound by tests/lib/listen.py (port 0, handed over as descriptor 3), its address read
// from the port file that helper writes, ready once GET /api/health answers. Nothing is read
// from the server's output.
import { spawn } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import { setTimeout as sleep } from "node:timers/promises";

export const root = resolve(import.meta.dirname, "../..");
export const bin = process.env.PHOTOSERVO_BIN ?? join(root, "target/debug/photoservo");

/** The simulated lab (configs/sim.toml) on a fresh data directory, with `env` added. */
export async function startServer(env = {}) {
  const data = mkdtempSync(join(tmpdir(), "photoservo-browser-"));
  const portfile = join(data, "port");
  const child = spawn("python3", [join(root, "tests/lib/listen.py"), portfile, bin, "serve", "--config",
    join(root, "configs/sim.toml"), "--data-dir", join(data, "records"), "--static-dir", join(root, "static")],
  { env: { ...process.env, ...env }, stdio: ["ignore", "inherit", "inherit"] });
  let exited = null; // "code N" or "signal S" once the server has exited
  child.once("exit", (code, signal) => { exited = code === null ? `signal ${signal}` : `code ${code}`; });
  // The records are removed once the server has shut down (not under it).
  const remove = () => rmSync(data, { recursive: true, force: true });
  const stop = () => {
    if (exited !== null) return remove();
    child.once("exit", remove);
    child.kill("SIGTERM");
  };
  const deadline = Date.now() + 30_000;
  let port = null;
  while (Date.now() < deadline && exited === null) {
    try {
      port = port ?? Number(readFileSync(portfile, "utf8"));
      const r = await fetch(`http://127.0.0.1:${port}/api/health`);
      if (r.status === 200) return { child, url: `http://127.0.0.1:${port}`, stop };
    } catch {
      // Not bound yet, or not answering yet.
    }
    await sleep(50);
  }
  stop();
  throw new Error(exited === null ? "the server did not answer its health check within 30 s" : `the server exited (${exited})`);
}
