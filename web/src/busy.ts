// A calibration or noise map under way (the state's and the stream's `busy`): its progress in
// the header (for every viewer) and on its form's bar, so that seconds of stage motion are not
// hidden behind a grey button. `busyLine` is pure (unit-tested).
import { el } from "./dom";
import type { StateResponse } from "./protocol.gen";

export type Busy = NonNullable<StateResponse["busy"]>;

/// The operation and how far it is, in an operator's words.
export function busyLine(b: Busy): string {
  if (b.kind === "calibration") {
    const rec = b.id !== null && b.id !== undefined ? ` ${b.id}` : "";
    return b.done >= b.total
      ? `calibration${rec}: moves done, returning to the start and fitting`
      : `calibration${rec}: move ${b.done + 1} of ${b.total}`;
  }
  return `noise map: frame ${Math.min(b.done + 1, b.total)} of ${b.total}`;
}

/// Shows `b` (or its end) in the header and on its form's progress bar.
export function showBusy(b: Busy | null | undefined): void {
  const head = el("busy-head");
  head.hidden = !b;
  head.textContent = b ? busyLine(b) : "";
  for (const [kind, id] of [["calibration", "cal-progress"], ["noise_map", "noise-progress"]] as const) {
    const bar = el<HTMLProgressElement>(id);
    const on = b?.kind === kind;
    bar.hidden = !on;
    if (on) {
      bar.max = Math.max(1, b.total);
      bar.value = b.done;
      bar.textContent = busyLine(b);
    }
  }
}
