// Figures out of the page: each plot panel, or the whole set, as SVG (vector: a paper's figure)
// or PNG (the SVG rasterised at twice its size). The SVG is drawn here from the data the panel
// shows, not copied from the screen: title, axes with their labels and ticks (whole iterations;
// decades on a log scale), one line per series in its colour and dash, the legend.
// `chartSvg`, `trajectorySvg` and `ticks` are pure (unit-tested).
import { el } from "./dom";
import { tick } from "./format";
import type { ChartFigure } from "./plots";
import type { RunInfo, RunRecord } from "./protocol.gen";

const esc = (s: string): string => s.replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;").replace(/"/g, "&quot;");

/// About `n` round tick values over [lo, hi] (1, 2, 5 × 10^k); whole numbers when `integer`;
/// the decades on a log scale.
export function ticks(lo: number, hi: number, log: boolean, integer = false, n = 5): number[] {
  if (!(hi > lo)) return [lo];
  if (log) {
    const out: number[] = [];
    for (let e = Math.ceil(Math.log10(lo)); e <= Math.floor(Math.log10(hi)); e++) out.push(10 ** e);
    return out.length > 0 ? out : [lo, hi];
  }
  const raw = (hi - lo) / n;
  const mag = 10 ** Math.floor(Math.log10(raw));
  let step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) ?? 10 * mag;
  if (integer) step = Math.max(1, Math.round(step));
  const out: number[] = [];
  // Counted in steps, so that no rounding of lo / step loses the first tick or adds up drift.
  for (let k = Math.ceil(lo / step - 1e-9); k * step <= hi + step * 1e-9; k++) out.push(Number((k * step).toPrecision(12)));
  return out;
}


/// One chart as SVG, `w` × `h` user units.
export function chartSvg(f: ChartFigure, w = 640, h = 400): string {
  const [xs, ...cols] = f.columns;
  const x = xs ?? [];
  const m = { l: 78, r: 16, t: 34, b: 86 };
  const finite = cols.flat().filter((v) => Number.isFinite(v) && (!f.log || v > 0));
  let [y0, y1] = finite.length > 0 ? [Math.min(...finite), Math.max(...finite)] : [f.log ? 1e-4 : -1, 1];
  if (y1 === y0) [y0, y1] = f.log ? [y0 / 10, y1 * 10] : [y0 - 1, y1 + 1];
  if (f.log) [y0, y1] = [10 ** Math.floor(Math.log10(y0)), 10 ** Math.ceil(Math.log10(y1))];
  let [x0, x1] = x.length > 0 ? [Math.min(...x), Math.max(...x) === Math.min(...x) ? Math.min(...x) + 1 : Math.max(...x)] : [0, 10];
  if (f.logX) [x0, x1] = [Math.max(1, x0), Math.max(10, x1)];
  const fx = (v: number): number => (f.logX ? Math.log10(v) : v);
  const fy = (v: number): number => (f.log ? Math.log10(v) : v);
  const px = (v: number): number => m.l + ((fx(v) - fx(x0)) / (fx(x1) - fx(x0))) * (w - m.l - m.r);
  const py = (v: number): number => h - m.b - ((fy(v) - fy(y0)) / (fy(y1) - fy(y0))) * (h - m.t - m.b);
  const out: string[] = [
    `<svg xmlns="http://www.w3.org/2000/svg" width="${w}" height="${h}" viewBox="0 0 ${w} ${h}" font-family="sans-serif" font-size="12">`,
    `<rect width="${w}" height="${h}" fill="#fff"/>`,
    `<text x="${w / 2}" y="20" text-anchor="middle" font-size="14" font-weight="bold">${esc(f.title)}</text>`,
    `<rect x="${m.l}" y="${m.t}" width="${w - m.l - m.r}" height="${h - m.t - m.b}" fill="none" stroke="#999"/>`,
  ];
  for (const t of ticks(x0, x1, !!f.logX, true)) {
    out.push(`<line x1="${px(t)}" x2="${px(t)}" y1="${h - m.b}" y2="${h - m.b + 5}" stroke="#333"/>`);
    out.push(`<text x="${px(t)}" y="${h - m.b + 18}" text-anchor="middle">${tick(t)}</text>`);
  }
  for (const t of ticks(y0, y1, f.log)) {
    out.push(`<line x1="${m.l - 5}" x2="${w - m.r}" y1="${py(t)}" y2="${py(t)}" stroke="#eee"/>`);
    out.push(`<text x="${m.l - 8}" y="${py(t) + 4}" text-anchor="end">${tick(t)}</text>`);
  }
  out.push(`<text x="${(m.l + w - m.r) / 2}" y="${h - m.b + 36}" text-anchor="middle">${esc(f.xLabel)}</text>`);
  out.push(`<text transform="translate(16 ${(m.t + h - m.b) / 2}) rotate(-90)" text-anchor="middle">${esc(f.yLabel)}</text>`);
  cols.forEach((c, i) => {
    const s = f.series[i];
    if (!s) return;
    // A gap (NaN) ends a line; the next value starts another.
    const runs: string[] = [];
    let cur: string[] = [];
    c.forEach((v, k) => {
      if (Number.isFinite(v) && (!f.log || v > 0) && (!f.logX || (x[k] as number) > 0)) cur.push(`${px(x[k] as number).toFixed(2)},${py(v).toFixed(2)}`);
      else if (cur.length > 0) (runs.push(cur.join(" ")), (cur = []));
    });
    if (cur.length > 0) runs.push(cur.join(" "));
    const dash = s.dash ? ` stroke-dasharray="${s.dash.join(" ")}"` : "";
    for (const r of runs) out.push(`<polyline points="${r}" fill="none" stroke="${s.color}" stroke-width="${s.dash ? 1.25 : 2}"${dash}/>`);
    const lx = m.l + (i % 3) * ((w - m.l - m.r) / 3);
    const ly = h - 28 + Math.floor(i / 3) * 16;
    out.push(`<line x1="${lx}" x2="${lx + 18}" y1="${ly - 4}" y2="${ly - 4}" stroke="${s.color}" stroke-width="2"${dash}/>`);
    out.push(`<text x="${lx + 24}" y="${ly}">${esc(s.label)}</text>`);
  });
  out.push("</svg>");
  return out.join("\n");
}

/// A trajectory projection as SVG: equal scales, start (circle) and end (square) marked, with a
/// legend of both markers in their colours under the title.
export function trajectorySvg(title: string, t: { xLabel: string; yLabel: string; xs: number[]; ys: number[] }, side = 400): string {
  const m = { l: 70, r: 16, t: 50, b: 50 };
  const n = t.xs.length;
  const lo = (a: number[]): number => (a.length > 0 ? Math.min(...a) : 0);
  const hi = (a: number[]): number => (a.length > 0 ? Math.max(...a) : 1);
  const span = Math.max(hi(t.xs) - lo(t.xs), hi(t.ys) - lo(t.ys), 1e-9) * 1.1;
  const [cx, cy] = [(lo(t.xs) + hi(t.xs)) / 2, (lo(t.ys) + hi(t.ys)) / 2];
  const inner = side - m.l - m.r;
  const px = (v: number): number => m.l + ((v - (cx - span / 2)) / span) * inner;
  const py = (v: number): number => m.t + inner - ((v - (cy - span / 2)) / span) * inner;
  const h = m.t + inner + m.b;
  const f = (v: number): string => tick(v);
  const pts = t.xs.map((x, i) => `${px(x).toFixed(2)},${py(t.ys[i] as number).toFixed(2)}`).join(" ");
  const out = [
    `<svg xmlns="http://www.w3.org/2000/svg" width="${side}" height="${h}" viewBox="0 0 ${side} ${h}" font-family="sans-serif" font-size="12">`,
    `<rect width="${side}" height="${h}" fill="#fff"/>`,
    `<text x="${side / 2}" y="20" text-anchor="middle" font-size="14" font-weight="bold">${esc(title)}</text>`,
    `<circle cx="${m.l + 4}" cy="36" r="4" fill="none" stroke="#222" stroke-width="1.5"/>`,
    `<text x="${m.l + 12}" y="40">start</text>`,
    `<rect x="${m.l + 52}" y="32.5" width="7" height="7" fill="#c75000"/>`,
    `<text x="${m.l + 64}" y="40">end</text>`,
    `<rect x="${m.l}" y="${m.t}" width="${inner}" height="${inner}" fill="none" stroke="#999"/>`,
    `<text x="${m.l}" y="${m.t + inner + 16}">${f(cx - span / 2)}</text>`,
    `<text x="${m.l + inner}" y="${m.t + inner + 16}" text-anchor="end">${f(cx + span / 2)}</text>`,
    `<text x="${m.l + inner / 2}" y="${m.t + inner + 34}" text-anchor="middle">${esc(t.xLabel)}</text>`,
    `<text x="${m.l - 6}" y="${m.t + 10}" text-anchor="end">${f(cy + span / 2)}</text>`,
    `<text x="${m.l - 6}" y="${m.t + inner}" text-anchor="end">${f(cy - span / 2)}</text>`,
    `<text transform="translate(16 ${m.t + inner / 2}) rotate(-90)" text-anchor="middle">${esc(t.yLabel)}</text>`,
  ];
  if (n > 0) {
    out.push(`<polyline points="${pts}" fill="none" stroke="#0072b2" stroke-width="1.5"/>`);
    out.push(`<circle cx="${px(t.xs[0] as number)}" cy="${py(t.ys[0] as number)}" r="4" fill="none" stroke="#222" stroke-width="1.5"/>`);
    out.push(`<rect x="${px(t.xs[n - 1] as number) - 3.5}" y="${py(t.ys[n - 1] as number) - 3.5}" width="7" height="7" fill="#c75000"/>`);
  }
  out.push("</svg>");
  return out.join("\n");
}

function size(svg: string): [number, number] {
  const m = /width="(\d+(?:\.\d+)?)" height="(\d+(?:\.\d+)?)"/.exec(svg);
  return m ? [Number(m[1]), Number(m[2])] : [640, 400];
}

/// A part's content for a bigger document, its text attributes (font) kept on a group.
const inner = (svg: string): string => {
  const open = /^<svg[^>]*>/.exec(svg)?.[0] ?? "";
  const attrs = [...open.matchAll(/\s(font-family|font-size)="[^"]*"/g)].map((a) => a[0]).join("");
  return `<g${attrs}>${svg.replace(/^<svg[^>]*>/, "").replace(/<\/svg>$/, "")}</g>`;
};

/// What a sheet of figures is of: the past run on display (id, method, outcome, iterations,
/// start, target), else the live view and the run it follows.
export function figureCaption(shown: RunRecord | null, live: RunInfo | null | undefined): string[] {
  if (shown) {
    const target = shown.target ? `, target ${shown.target}` : "";
    return [
      `photoservo — run ${shown.id} (${shown.method}): ${shown.state} after ${shown.iterations} iterations`,
      `started ${new Date(shown.created_at * 1000).toLocaleString()}${target}`,
    ];
  }
  return [`photoservo — live view${live ? `: run ${live.id} (${live.method}), ${live.state}` : ""}`];
}

/// A sheet's heading: what the figures are of (run, method, outcome) and when they were saved.
export function captionSvg(lines: string[], w = 1280): string {
  const h = 16 + lines.length * 18;
  const text = lines.map((l, i) => `<text x="12" y="${22 + i * 18}"${i === 0 ? ' font-size="15" font-weight="bold"' : ""}>${esc(l)}</text>`);
  return `<svg xmlns="http://www.w3.org/2000/svg" width="${w}" height="${h}" viewBox="0 0 ${w} ${h}" font-family="sans-serif" font-size="12">\n<rect width="${w}" height="${h}" fill="#fff"/>\n${text.join("\n")}\n</svg>`;
}

/// SVGs one under the other, left-aligned, in one document.
export function stackSvg(parts: string[]): string {
  const sizes = parts.map(size);
  const w = Math.max(...sizes.map((s) => s[0]));
  let y = 0;
  const body = parts.map((p, i) => {
    const g = `<g transform="translate(0 ${y})">${inner(p)}</g>`;
    y += (sizes[i] as [number, number])[1];
    return g;
  });
  return `<svg xmlns="http://www.w3.org/2000/svg" width="${w}" height="${y}" viewBox="0 0 ${w} ${y}">\n<rect width="100%" height="100%" fill="#fff"/>\n${body.join("\n")}\n</svg>`;
}

/// Panels side by side in one SVG, `columns` to a row.
export function sheetSvg(panels: string[], columns = 2): string {
  const sizes = panels.map(size);
  const colW = Math.max(...sizes.map((s) => s[0] as number));
  const rowH = Math.max(...sizes.map((s) => s[1] as number));
  const rows = Math.ceil(panels.length / columns);
  const body = panels.map((p, i) => `<g transform="translate(${(i % columns) * colW} ${Math.floor(i / columns) * rowH})">${inner(p)}</g>`);
  return `<svg xmlns="http://www.w3.org/2000/svg" width="${colW * columns}" height="${rowH * rows}" viewBox="0 0 ${colW * columns} ${rowH * rows}">\n<rect width="100%" height="100%" fill="#fff"/>\n${body.join("\n")}\n</svg>`;
}

/// Downloads an SVG, or its PNG at twice its size.
export async function download(svg: string, name: string, png: boolean): Promise<void> {
  const blob = new Blob([svg], { type: "image/svg+xml" });
  let out: Blob = blob;
  if (png) {
    const url = URL.createObjectURL(blob);
    const img = new Image();
    await new Promise<void>((ok, fail) => {
      img.onload = () => ok();
      img.onerror = () => fail(new Error("the figure cannot be rasterised"));
      img.src = url;
    });
    const c = document.createElement("canvas");
    [c.width, c.height] = [img.naturalWidth * 2, img.naturalHeight * 2];
    c.getContext("2d")!.drawImage(img, 0, 0, c.width, c.height);
    URL.revokeObjectURL(url);
    out = await new Promise<Blob>((ok) => c.toBlob((b) => ok(b ?? blob), "image/png"));
  }
  const a = document.createElement("a");
  a.href = URL.createObjectURL(out);
  a.download = `${name}.${png ? "png" : "svg"}`;
  document.body.appendChild(a);
  a.click();
  a.remove();
}

/// What the page's figures are: the charts (in the page's order, with their elements' ids),
/// the trajectory projections, and a name for the view (`live`, `run-12`).
export interface FigureSource {
  charts(): { id: string; figure: ChartFigure }[];
  trajectories(): { title: string; xLabel: string; yLabel: string; xs: number[]; ys: number[] }[];
  name(): string;
  /// The sheet's heading: what is shown (run id, method, outcome, when it started).
  caption(): string[];
}

/// An SVG and a PNG button under each panel, and for the whole set in the plots' header.
export class Exporter {
  constructor(private readonly src: FigureSource) {
    for (const c of src.charts()) this.buttons(el(c.id), c.id.replace(/^plot-/, ""), () => this.chart(c.id));
    const traj = document.querySelector<HTMLElement>(".plot.traj");
    if (traj) this.buttons(traj, "trajectory", () => this.trajectories());
    el("btn-save-svg").addEventListener("click", () => void download(this.sheet(), `photoservo-${src.name()}-figures`, false));
    el("btn-save-png").addEventListener("click", () => void download(this.sheet(), `photoservo-${src.name()}-figures`, true));
  }

  private buttons(host: HTMLElement, panel: string, svg: () => string): void {
    const bar = document.createElement("div");
    bar.className = "plot-save";
    for (const png of [false, true]) {
      const b = document.createElement("button");
      b.type = "button";
      b.textContent = png ? "PNG" : "SVG";
      b.dataset["panel"] = panel;
      b.title = `Save this panel as ${b.textContent}`;
      // Named for a screen reader by what it saves ("SVG" alone, six times, said nothing).
      b.setAttribute("aria-label", `Save ${host.dataset["title"] ?? `the ${panel}`} as ${b.textContent}`);
      b.addEventListener("click", () => void download(svg(), `photoservo-${this.src.name()}-${panel}`, png));
      bar.appendChild(b);
    }
    host.appendChild(bar);
  }

  private chart(id: string): string {
    const c = this.src.charts().find((x) => x.id === id);
    return c ? chartSvg(c.figure) : "";
  }

  private trajectories(): string {
    return sheetSvg(this.src.trajectories().map((t) => trajectorySvg(t.title, t)), 3);
  }

  /// The seed's four panels and the image error: the five charts two by two, then the
  /// trajectories under them.
  sheet(): string {
    const saved = `saved ${new Date().toLocaleString()} from ${location.host}`;
    return stackSvg([captionSvg([...this.src.caption(), saved]), sheetSvg(this.src.charts().map((c) => chartSvg(c.figure)), 2), this.trajectories()]);
  }
}
