// The dashboard's plots, as in the seed's Fig. 4, 5 and 8: joint velocities, pose errors with
// the precision bound beside them (linear, or |error| on a log scale), the image error per
// pixel (uPlot), and the object's trajectory in the camera frame (x-y and x-z views).
import uPlot from "uplot";
import { sig, tick } from "./format";
import { SeriesSet } from "./ring";

/// One colour per axis, the same in every plot (x and θx alike): blue, vermillion, purple, each
/// at least 3:1 against white and told apart without red-green vision (Okabe-Ito based).
export const AXIS_COLORS = ["#0072b2", "#c75000", "#6a3d9a"] as const;
export const CAPACITY = 20_000;
/// Iteration ticks: whole numbers only.
const ITERATION_INCRS = [1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000, 2000, 2500, 5000, 10000, 20000];

export interface SeriesDef {
  label: string;
  color: string;
  dash?: number[];
  /// On the log scale, |value| is drawn no lower than this (a converged axis at exactly zero,
  /// e.g. the stage's resolution, stays visible instead of vanishing).
  floor?: number;
}

/// A chart's content, as exported (`export.ts`).
export interface ChartFigure {
  title: string;
  xLabel: string;
  yLabel: string;
  log: boolean;
  /// The iteration axis on a log scale (Compare: an 8-iteration run beside an 800-iteration one).
  logX?: boolean;
  series: SeriesDef[];
  /// x first, then one column per series (NaN: no value).
  columns: number[][];
}

/// A time chart: the x column is the iteration.
export class TimeChart {
  readonly data: SeriesSet;
  private plot: uPlot | null = null;
  private log = false;
  private logX = false;

  constructor(private readonly el: HTMLElement, private readonly title: string, private readonly yLabel: string, private readonly defs: SeriesDef[]) {
    this.data = new SeriesSet(CAPACITY, defs.map((d) => d.label));
    this.el.setAttribute("role", "figure");
    this.el.setAttribute("aria-label", title);
    this.el.dataset["title"] = title;
    this.build();
  }

  private build(): void {
    this.plot?.destroy();
    const width = Math.max(240, this.el.clientWidth || 360);
    // Taller on wide screens: 200 px on a phone, up to 360 px at 1920.
    const height = Math.round(Math.min(360, Math.max(200, width * 0.42)));
    const empty = (min: number | null, max: number | null, fallback: [number, number]): uPlot.Range.MinMax =>
      min === null || max === null || !Number.isFinite(min) || !Number.isFinite(max) ? fallback : [min, max];
    const opts: uPlot.Options = {
      title: this.title,
      width,
      height,
      scales: {
        // Before the first iteration the axes are drawn over a default range.
        x: this.logX
          ? { time: false, distr: 3, range: (_u, min, max) => empty(min, max === min ? (min ?? 1) * 10 : max, [1, 10]) }
          : { time: false, range: (_u, min, max) => empty(min, max === min ? min + 1 : max, [0, 10]) },
        y: this.log
          ? { distr: 3, range: (_u, min, max) => empty(min, max, [1e-4, 1]) }
          : { range: (_u, min, max) => (min === null || max === null ? [-1, 1] : uPlot.rangeNum(min, max, 0.1, true)) },
      },
      axes: [
        {
          label: "iteration",
          incrs: ITERATION_INCRS,
          values: (_u, vals) => {
            // On a log axis only 1, 2 and 5 × 10^k are named (uPlot ticks every integer).
            const named = (v: number): boolean => Number.isInteger(v) && (!this.logX || /^[125]0*$/.test(String(v)));
            const labels = vals.map((v) => (named(v) ? String(v) : ""));
            this.el.dataset["xTicks"] = labels.join(",");
            return labels;
          },
        },
        { label: this.yLabel, size: 78, values: (_u, vals) => vals.map(tick) },
      ],
      series: [{ label: "iteration" }, ...this.defs.map((d) => ({ label: d.label, stroke: d.color, width: d.dash ? 1.25 : 2, dash: d.dash ?? [], spanGaps: true }))],
      legend: { live: false, markers: { dash: (u, i) => ((u.series[i]?.dash?.length ?? 0) > 0 ? "dashed" : "solid") } },
    };
    this.plot = new uPlot(opts, this.columns() as uPlot.AlignedData, this.el);
    this.el.dataset["points"] = String(this.data.length);
    // Legend toggles usable from the keyboard, one Tab stop per chart (a roving tab index:
    // the arrow keys move between its series), not one per series (about 40 on the page).
    const rows = [...this.el.querySelectorAll<HTMLElement>(".u-legend .u-series")].slice(1);
    rows.forEach((row, i) => {
      row.tabIndex = i === 0 ? 0 : -1;
      row.setAttribute("role", "button");
      row.setAttribute("aria-label", `show or hide ${row.textContent?.trim() ?? "series"}`);
      row.addEventListener("keydown", (e) => {
        if (e.key === "Enter" || e.key === " ") {
          e.preventDefault();
          (row.querySelector("th") ?? row).dispatchEvent(new MouseEvent("click", { bubbles: true }));
        } else if (e.key === "ArrowRight" || e.key === "ArrowDown" || e.key === "ArrowLeft" || e.key === "ArrowUp") {
          e.preventDefault();
          const next = rows[(i + (e.key === "ArrowRight" || e.key === "ArrowDown" ? 1 : rows.length - 1)) % rows.length]!;
          row.tabIndex = -1;
          next.tabIndex = 0;
          next.focus();
        }
      });
    });
  }

  private columns(): number[][] {
    let cols = this.data.columns();
    if (this.logX) {
      // A log axis has no 0: iterations count from 1.
      const keep = (cols[0] ?? []).map((x) => x > 0);
      cols = cols.map((c) => c.filter((_v, i) => keep[i]));
    }
    if (!this.log) return cols;
    // |value| on the log scale, floored so that an exact zero stays on the chart.
    return cols.map((c, i) => {
      if (i === 0) return c;
      const floor = this.defs[i - 1]?.floor ?? 0;
      return c.map((v) => (Number.isFinite(v) ? (Math.abs(v) > floor ? Math.abs(v) : floor > 0 ? floor : Number.NaN) : Number.NaN));
    });
  }

  /// What the chart shows, for an export: title, labels, the series and their columns (x first),
  /// as drawn (|value| floored on the log scale).
  figure(): ChartFigure {
    return { title: this.title, xLabel: "iteration", yLabel: this.yLabel, log: this.log, logX: this.logX, series: this.defs, columns: this.columns() };
  }

  setLogX(on: boolean): void {
    if (on !== this.logX) {
      this.logX = on;
      this.build();
      this.redraw();
    }
  }

  setLog(on: boolean): void {
    if (on !== this.log) {
      this.log = on;
      this.build();
      this.redraw();
    }
  }

  push(x: number, ys: number[]): void {
    this.data.push(x, ys);
  }

  redraw(): void {
    const cols = this.columns();
    this.plot?.setData(cols as uPlot.AlignedData);
    this.el.dataset["points"] = String(this.data.length);
    this.el.setAttribute("aria-label", chartSummary(this.title, this.defs, cols));
    // How many points of the first series are drawable (the log scale must not drop the tail).
    this.el.dataset["drawable"] = String((cols[1] ?? []).filter((v) => Number.isFinite(v)).length);
  }

  clear(): void {
    this.data.clear();
    this.redraw();
  }

  resize(): void {
    this.build();
  }
}

/// A chart's text alternative: its title, how many iterations, and each series' last value.
export function chartSummary(title: string, defs: readonly SeriesDef[], cols: readonly number[][]): string {
  const x = cols[0] ?? [];
  if (x.length === 0) return `${title}: no iterations yet`;
  const last = defs.map((d, i) => {
    const c = cols[i + 1] ?? [];
    let k = c.length - 1;
    while (k >= 0 && !Number.isFinite(c[k])) k--;
    return `${d.label} ${k >= 0 ? sig(c[k]) : "—"}`;
  });
  return `${title}: ${x.length} iterations, up to iteration ${x[x.length - 1]}; last ${last.join(", ")}`;
}

export function axisSeries(names: string[], unit: string): SeriesDef[] {
  return names.map((n, i) => ({ label: `${n} (${unit})`, color: AXIS_COLORS[i % 3] as string }));
}

/// Error series (solid) followed by their precision bounds (dashed, same colour, labelled so),
/// floored on the log scale at `floor` (the stage's resolution).
export function errorWithBound(names: string[], unit: string, floor: number): SeriesDef[] {
  const e = names.map((n, i) => ({ label: `${n} (${unit})`, color: AXIS_COLORS[i % 3] as string, floor }));
  const b = names.map((n, i) => ({ label: `${n} bound (dashed)`, color: AXIS_COLORS[i % 3] as string, dash: [5, 4], floor }));
  return [...e, ...b];
}

/// A 2-D trajectory drawn on a canvas with labelled, equal-scale axes.
type Axis = "x" | "y" | "z";

/// The unit a trajectory's axes read best in: mm from a span of 1 mm, µm from 1 µm, nm below;
/// `scale` turns millimetres into it.
export function trajectoryUnit(spanMm: number): { unit: string; scale: number } {
  if (spanMm >= 1) return { unit: "mm", scale: 1 };
  if (spanMm >= 1e-3) return { unit: "µm", scale: 1e3 };
  return { unit: "nm", scale: 1e6 };
}

export class Trajectory {
  private xs: number[] = [];
  private ys: number[] = [];
  private xLabel: string;
  private yLabel: string;

  /// One projection of the object's points in the camera frame (millimetres as streamed).
  constructor(private readonly canvas: HTMLCanvasElement, private readonly xAxis: Axis, private readonly yAxis: Axis) {
    [this.xLabel, this.yLabel] = [xAxis, yAxis];
  }

  push(p: { x_mm: number; y_mm: number; z_mm: number }): void {
    if (this.xs.length >= CAPACITY) {
      this.xs.shift();
      this.ys.shift();
    }
    this.xs.push(p[`${this.xAxis}_mm`]);
    this.ys.push(p[`${this.yAxis}_mm`]);
  }

  clear(): void {
    this.xs = [];
    this.ys = [];
    this.draw();
  }

  get length(): number {
    return this.xs.length;
  }

  /// The points, for an export: in the unit the span reads best in.
  figure(): { title: string; xLabel: string; yLabel: string; xs: number[]; ys: number[] } {
    const range = (a: number[]): number => (a.length > 0 ? Math.max(...a) - Math.min(...a) : 0);
    const u = trajectoryUnit(Math.max(range(this.xs), range(this.ys), 1e-5) * 1.1);
    return { title: `object in the camera frame: ${this.yAxis} against ${this.xAxis}`, xLabel: `${this.xAxis} (${u.unit})`, yLabel: `${this.yAxis} (${u.unit})`, xs: this.xs.map((v) => v * u.scale), ys: this.ys.map((v) => v * u.scale) };
  }

  /// Equal scales on both axes, both ends of each axis labelled, the start (hollow circle) and
  /// the end (filled square) marked and named, drawn at the screen's pixel density.
  draw(): void {
    const c = this.canvas;
    const dpr = typeof window !== "undefined" ? window.devicePixelRatio || 1 : 1;
    const w = Math.max(200, c.clientWidth || 260);
    const h = Math.max(200, c.clientHeight || 220);
    c.width = Math.round(w * dpr);
    c.height = Math.round(h * dpr);
    const g = c.getContext("2d");
    if (!g) return;
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff";
    g.fillRect(0, 0, w, h);
    g.fillStyle = "#222";
    g.font = "12px system-ui, sans-serif";
    g.fillText(`${this.yLabel} against ${this.xLabel}`, 8, 14);
    c.dataset["points"] = String(this.xs.length);
    const n = this.xs.length;
    c.setAttribute("role", "img");
    const box = { left: 62, right: 12, top: 42, bottom: 40 };
    const side = Math.max(40, Math.min(w - box.left - box.right, h - box.top - box.bottom));
    g.strokeStyle = "#999";
    g.strokeRect(box.left, box.top, side, side);
    if (n === 0) {
      g.fillStyle = "#666";
      g.fillText("no run yet", box.left + 8, box.top + side / 2);
      c.setAttribute("aria-label", `trajectory, ${this.yLabel} against ${this.xLabel}: no data`);
      return;
    }
    let [x0, x1, y0, y1] = [Math.min(...this.xs), Math.max(...this.xs), Math.min(...this.ys), Math.max(...this.ys)];
    // A single point still spans 10 nm, so that its axes have a scale.
    const span = Math.max(x1 - x0, y1 - y0, 1e-5) * 1.1;
    const [cx, cy] = [(x0 + x1) / 2, (y0 + y1) / 2];
    [x0, x1, y0, y1] = [cx - span / 2, cx + span / 2, cy - span / 2, cy + span / 2];
    const k = side / span;
    const px = (x: number): number => box.left + (x - x0) * k;
    const py = (y: number): number => box.top + side - (y - y0) * k;
    // Labels in the unit the span reads best in, with the digits it needs.
    const u = trajectoryUnit(span);
    [this.xLabel, this.yLabel] = [`${this.xAxis} (${u.unit})`, `${this.yAxis} (${u.unit})`];
    const digits = Math.max(0, Math.min(3, Math.ceil(-Math.log10(span * u.scale)) + 2));
    const f = (v: number): string => (v * u.scale).toFixed(digits);
    g.fillStyle = "#222";
    g.textAlign = "left";
    g.fillText(f(x0), box.left, box.top + side + 14);
    g.textAlign = "right";
    g.fillText(f(x1), box.left + side, box.top + side + 14);
    g.textAlign = "center";
    g.fillText(this.xLabel, box.left + side / 2, box.top + side + 30);
    g.textAlign = "right";
    g.fillText(f(y1), box.left - 4, box.top + 10);
    g.fillText(f(y0), box.left - 4, box.top + side);
    g.save();
    g.translate(14, box.top + side / 2);
    g.rotate(-Math.PI / 2);
    g.textAlign = "center";
    g.fillText(this.yLabel, 0, 0);
    g.restore();
    g.textAlign = "left";
    g.strokeStyle = AXIS_COLORS[0];
    g.lineWidth = 1.5;
    g.beginPath();
    this.xs.forEach((x, i) => (i === 0 ? g.moveTo(px(x), py(this.ys[i] as number)) : g.lineTo(px(x), py(this.ys[i] as number))));
    g.stroke();
    const [sx, sy] = [px(this.xs[0] as number), py(this.ys[0] as number)];
    const [ex, ey] = [px(this.xs[n - 1] as number), py(this.ys[n - 1] as number)];
    g.strokeStyle = "#222";
    g.lineWidth = 1.5;
    g.beginPath();
    g.arc(sx, sy, 4, 0, 2 * Math.PI);
    g.stroke();
    g.fillStyle = AXIS_COLORS[1];
    g.fillRect(ex - 3.5, ey - 3.5, 7, 7);
    // The legend on its own line under the title (they overlapped on narrow canvases), each
    // marker drawn as on the path.
    const ly = 30;
    g.strokeStyle = "#222";
    g.beginPath();
    g.arc(box.left + 4, ly - 4, 4, 0, 2 * Math.PI);
    g.stroke();
    g.fillStyle = "#222";
    g.fillText("start", box.left + 12, ly);
    g.fillStyle = AXIS_COLORS[1];
    g.fillRect(box.left + 52, ly - 7.5, 7, 7);
    g.fillStyle = "#222";
    g.fillText("end", box.left + 64, ly);
    c.setAttribute(
      "aria-label",
      `trajectory, ${this.yLabel} against ${this.xLabel}, ${n} points, from (${f(this.xs[0] as number)}, ${f(this.ys[0] as number)}) to (${f(this.xs[n - 1] as number)}, ${f(this.ys[n - 1] as number)})`,
    );
  }
}
