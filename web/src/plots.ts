// The dashboard's plots, as in the seed's Fig. 4, 5 and 8: joint velocities, pose errors with
// the precision bound beside them (linear, or |error| on a log scale), the image error per
// pixel (uPlot), and the object's trajectory in the camera frame (x-y and x-z views).
import uPlot from "uplot";
import { SeriesSet } from "./ring";

const COLORS = ["#d62728", "#2ca02c", "#1f77b4", "#ff7f0e", "#9467bd", "#17becf"];
export const CAPACITY = 20_000;

export interface SeriesDef {
  label: string;
  color: string;
  dash?: number[];
}

/// A time chart: the x column is the iteration.
export class TimeChart {
  readonly data: SeriesSet;
  private plot: uPlot | null = null;
  private log = false;

  constructor(private readonly el: HTMLElement, private readonly title: string, private readonly yLabel: string, private readonly defs: SeriesDef[]) {
    this.data = new SeriesSet(CAPACITY, defs.map((d) => d.label));
    this.build();
  }

  private build(): void {
    this.plot?.destroy();
    const width = Math.max(240, this.el.clientWidth || 360);
    const opts: uPlot.Options = {
      title: this.title,
      width,
      height: 200,
      scales: { x: { time: false }, y: this.log ? { distr: 3 } : {} },
      axes: [{ label: "iteration" }, { label: this.yLabel, size: 70 }],
      series: [{ label: "iteration" }, ...this.defs.map((d) => ({ label: d.label, stroke: d.color, width: 1.5, dash: d.dash ?? [], spanGaps: true }))],
      legend: { live: false },
    };
    this.plot = new uPlot(opts, this.columns() as uPlot.AlignedData, this.el);
    this.el.dataset["points"] = String(this.data.length);
  }

  private columns(): number[][] {
    const cols = this.data.columns();
    if (!this.log) return cols;
    // |value| on the log scale; zeros have no logarithm.
    return cols.map((c, i) => (i === 0 ? c : c.map((v) => (Number.isFinite(v) && v !== 0 ? Math.abs(v) : Number.NaN))));
  }

  setLog(on: boolean): void {
    if (on !== this.log) {
      this.log = on;
      this.build();
    }
  }

  push(x: number, ys: number[]): void {
    this.data.push(x, ys);
  }

  redraw(): void {
    this.plot?.setData(this.columns() as uPlot.AlignedData);
    this.el.dataset["points"] = String(this.data.length);
  }

  clear(): void {
    this.data.clear();
    this.redraw();
  }

  resize(): void {
    this.build();
  }
}

export function axisSeries(names: string[], unit: string): SeriesDef[] {
  return names.map((n, i) => ({ label: `${n} (${unit})`, color: COLORS[i % COLORS.length] as string }));
}

/// Error series followed by dashed ±bound series of the same colours.
export function errorWithBound(names: string[], unit: string, offset: number): SeriesDef[] {
  const e = names.map((n, i) => ({ label: `${n} (${unit})`, color: COLORS[(i + offset) % COLORS.length] as string }));
  const b = names.map((n, i) => ({ label: `bound ${n}`, color: COLORS[(i + offset) % COLORS.length] as string, dash: [4, 4] }));
  return [...e, ...b];
}

/// A 2-D trajectory drawn on a canvas with labelled, equal-scale axes.
export class Trajectory {
  private xs: number[] = [];
  private ys: number[] = [];

  constructor(private readonly canvas: HTMLCanvasElement, private readonly xLabel: string, private readonly yLabel: string) {}

  push(x: number, y: number): void {
    if (this.xs.length >= CAPACITY) {
      this.xs.shift();
      this.ys.shift();
    }
    this.xs.push(x);
    this.ys.push(y);
  }

  clear(): void {
    this.xs = [];
    this.ys = [];
    this.draw();
  }

  get length(): number {
    return this.xs.length;
  }

  draw(): void {
    const c = this.canvas;
    const w = (c.width = Math.max(200, c.clientWidth || 260));
    const h = (c.height = 200);
    const g = c.getContext("2d");
    if (!g) return;
    g.fillStyle = "#fff";
    g.fillRect(0, 0, w, h);
    g.fillStyle = "#333";
    g.font = "11px sans-serif";
    g.fillText(`${this.yLabel} vs ${this.xLabel}`, 6, 12);
    c.dataset["points"] = String(this.xs.length);
    if (this.xs.length === 0) return;
    const pad = 36;
    let [x0, x1, y0, y1] = [Math.min(...this.xs), Math.max(...this.xs), Math.min(...this.ys), Math.max(...this.ys)];
    const span = Math.max(x1 - x0, y1 - y0, 1e-6);
    const [cx, cy] = [(x0 + x1) / 2, (y0 + y1) / 2];
    [x0, x1, y0, y1] = [cx - span / 2, cx + span / 2, cy - span / 2, cy + span / 2];
    const k = Math.min(w - 2 * pad, h - 2 * pad) / span;
    const px = (x: number): number => pad + (x - x0) * k;
    const py = (y: number): number => h - pad - (y - y0) * k;
    g.strokeStyle = "#bbb";
    g.strokeRect(pad, pad - 10, span * k, span * k);
    g.fillText(`${x0.toFixed(3)}`, pad, h - pad + 14);
    g.fillText(`${x1.toFixed(3)} ${this.xLabel}`, pad + span * k - 60, h - pad + 14);
    g.fillText(`${y1.toFixed(3)} ${this.yLabel}`, 2, pad - 14);
    g.strokeStyle = "#1f77b4";
    g.lineWidth = 1.5;
    g.beginPath();
    this.xs.forEach((x, i) => (i === 0 ? g.moveTo(px(x), py(this.ys[i] as number)) : g.lineTo(px(x), py(this.ys[i] as number))));
    g.stroke();
    g.fillStyle = "#2ca02c";
    g.fillRect(px(this.xs[0] as number) - 3, py(this.ys[0] as number) - 3, 6, 6);
    g.fillStyle = "#d62728";
    g.fillRect(px(this.xs[this.xs.length - 1] as number) - 3, py(this.ys[this.ys.length - 1] as number) - 3, 6, 6);
  }
}
