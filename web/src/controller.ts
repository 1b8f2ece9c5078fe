// The stage controller's panel: what the controller says of itself (`GET /api/state`'s
// `controller`).
import { el } from "./dom";
import type { StateResponse } from "./protocol.gen";

/// What the stage's controller says of itself: its first version line and status on one
/// line, every version and status line below it, and when they were read.
export function showController(c: StateResponse["controller"]): void {
  if (!c) return;
  const status = c.status.find((l) => l.name === "Status")?.value;
  el("controller-line").textContent = `${c.version[0] ?? "unknown"}${status ? ` — ${status}` : ""}`;
  const dl = el("controller-status");
  dl.replaceChildren();
  const row = (k: string, v: string): void => {
    const dt = document.createElement("dt");
    dt.textContent = k;
    const dd = document.createElement("dd");
    dd.textContent = v;
    dl.append(dt, dd);
  };
  c.version.forEach((v, i) => row(i === 0 ? "Version" : "", v));
  for (const l of c.status) row(l.name, l.value);
  row("Read at", new Date(c.read_at * 1000).toLocaleTimeString());
}
