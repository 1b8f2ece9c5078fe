// Where an iteration's time goes: the timing strip under the plots. One horizontal bar per
// iteration (the latest at the bottom), split into the phases the server measures (the stage's
// pose read, the frames' acquisition, the computation, the move's command, the motion until the
// stage settled), all bars on one millisecond scale; a line names the last iteration's phases
// (with, where the devices tell them, the acquisition's wait, exposure and readout, the motion's
// settle, and the stale frames refused) and the whole run's share of each. The layout is a pure
// function (tested); the drawing writes SVG.

import { sig } from "./format";
import type { TelemetryMsg } from "./protocol.gen";

/// The phases in the server's order (servo_loop::Timing::PHASES).
export const PHASES = ["pose", "acquire", "compute", "command", "motion"] as const;
/// One colour per phase (Okabe-Ito, distinguishable with colour-blindness).
export const PHASE_COLORS = ["#999999", "#0072b2", "#e69f00", "#cc79a7", "#009e73"] as const;
/// Bars kept: the last iterations of the run in view.
export const STRIP_ROWS = 30;

/// An iteration's phases, milliseconds, in PHASES' order.
export function phaseMs(t: TelemetryMsg): number[] {
  return [t.pose_ms ?? 0, t.acquire_ms ?? 0, t.compute_ms, t.command_ms ?? 0, t.motion_ms ?? 0];
}

/// The parts within phases (servo_loop::Timing::PARTS): wait, exposure, readout (of acquire),
/// settle (of motion), ms; and the frames refused as stale.
export function partsOf(t: TelemetryMsg): { wait: number; exposure: number; readout: number; settle: number; stale: number } {
  return {
    wait: t.wait_ms ?? 0,
    exposure: t.exposure_ms ?? 0,
    readout: t.readout_ms ?? 0,
    settle: t.settle_ms ?? 0,
    stale: t.stale_frames ?? 0,
  };
}

export type Parts = ReturnType<typeof partsOf>;
export type Row = { iteration: number; ms: number[]; parts?: Parts };
export type Segment = { phase: number; x: number; w: number };
export type Bar = { iteration: number; y: number; segments: Segment[] };

/// The bars of `rows` in a strip `width` wide, `rowHeight` per bar: x from 0, one scale for all
/// (the largest iteration's whole spans the width); zero-length phases are left out.
export function layout(rows: readonly Row[], width: number, rowHeight: number): Bar[] {
  const longest = Math.max(0, ...rows.map((r) => r.ms.reduce((a, b) => a + Math.max(0, b), 0)));
  const scale = longest > 0 ? width / longest : 0;
  return rows.map((r, k) => {
    let x = 0;
    const segments: Segment[] = [];
    r.ms.forEach((ms, phase) => {
      const w = Math.max(0, ms) * scale;
      if (w > 0) segments.push({ phase, x, w });
      x += w;
    });
    return { iteration: r.iteration, y: k * rowHeight, segments };
  });
}

/// A duration for a line of text: "0.003 ms", "6.6 ms", "1.16 s".
export function duration(ms: number): string {
  return ms >= 1000 ? `${sig(ms / 1000)} s` : `${sig(ms, 2)} ms`;
}

/// The last iteration's phases and each phase's share of the run's time so far.
export function timingLine(rows: readonly Row[]): string {
  const last = rows.at(-1);
  if (!last) return "—";
  const total = PHASES.map((_, p) => rows.reduce((a, r) => a + (r.ms[p] ?? 0), 0));
  const all = total.reduce((a, b) => a + b, 0);
  const detail = (p: number): string => {
    const q = last.parts;
    if (!q) return "";
    if (p === 1 && q.exposure > 0) {
      return ` (wait ${duration(q.wait)}, exposure ${duration(q.exposure)}, readout ${duration(q.readout)})`;
    }
    if (p === 4 && q.settle > 0) return ` (settle ${duration(q.settle)})`;
    return "";
  };
  const phases = PHASES.map((name, p) => `${name} ${duration(last.ms[p] ?? 0)}${detail(p)}`).join(", ");
  const stale = rows.reduce((a, r) => a + (r.parts?.stale ?? 0), 0);
  const refused = stale > 0 ? ` Stale frames refused: ${stale}.` : "";
  const share = all > 0 ? PHASES.map((name, p) => `${name} ${Math.round((100 * total[p]!) / all)} %`).join(", ") : "";
  return `iteration ${last.iteration}: ${phases}. Over the ${rows.length} iterations shown (${duration(all)}): ${share}${refused ? "." + refused : ""}`;
}

const SVG = "http://www.w3.org/2000/svg";

export class TimingStrip {
  private rows: Row[] = [];

  constructor(private readonly svg: SVGSVGElement, private readonly line: HTMLElement) {}

  push(t: TelemetryMsg): void {
    this.rows.push({ iteration: t.iteration, ms: phaseMs(t), parts: partsOf(t) });
    if (this.rows.length > STRIP_ROWS) this.rows.shift();
  }

  clear(): void {
    this.rows = [];
  }

  draw(): void {
    const width = Math.max(100, this.svg.clientWidth || 600);
    const rowHeight = 6;
    const legend = 16;
    const bars = layout(this.rows, width, rowHeight);
    this.svg.setAttribute("height", String(legend + Math.max(1, bars.length) * rowHeight));
    this.svg.setAttribute("viewBox", `0 0 ${width} ${legend + Math.max(1, bars.length) * rowHeight}`);
    this.svg.replaceChildren();
    PHASES.forEach((name, p) => {
      const x = p * 68;
      const r = document.createElementNS(SVG, "rect");
      r.setAttribute("x", String(x));
      r.setAttribute("y", "3");
      r.setAttribute("width", "10");
      r.setAttribute("height", "10");
      r.setAttribute("fill", PHASE_COLORS[p]!);
      const t = document.createElementNS(SVG, "text");
      t.setAttribute("x", String(x + 14));
      t.setAttribute("y", "12");
      t.setAttribute("font-size", "11");
      t.textContent = name;
      this.svg.append(r, t);
    });
    for (const b of bars) {
      for (const s of b.segments) {
        const r = document.createElementNS(SVG, "rect");
        r.setAttribute("x", String(s.x));
        r.setAttribute("y", String(legend + b.y));
        r.setAttribute("width", String(s.w));
        r.setAttribute("height", String(rowHeight - 1));
        r.setAttribute("fill", PHASE_COLORS[s.phase]!);
        r.dataset["phase"] = PHASES[s.phase];
        this.svg.append(r);
      }
    }
    const text = timingLine(this.rows);
    this.line.textContent = text;
    this.svg.setAttribute("aria-label", `Where each iteration's time goes. ${text}`);
  }
}
