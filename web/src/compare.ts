// Run comparison: the runs ticked in the history overlaid, one colour per run, on log scales
// (the iteration too): the translation and rotation pose error norms and the image error per
// pixel, per iteration; saved as one SVG or PNG sheet headed with the runs.
// `alignRuns` (runs of different lengths on one iteration axis) and `errorNorms` are pure
// (unit-tested).
import type { Api } from "./api";
import { el } from "./dom";
import { captionSvg, chartSvg, download, sheetSvg, stackSvg } from "./export";
import { TimeChart } from "./plots";
import type { TelemetryList, TelemetryMsg } from "./protocol.gen";

/// Okabe-Ito's colours (told apart without red-green vision), then greys.
const RUN_COLORS = ["#0072b2", "#c75000", "#009e73", "#cc79a7", "#6a3d9a", "#56b4e9", "#8a6d00", "#000000", "#777777"];

/// |e_t| in µm and |e_r| in degrees of one iteration's pose error.
export function errorNorms(m: Pick<TelemetryMsg, "pose_error">): [number, number] {
  const e = m.pose_error;
  const v = (x: number | undefined): number => x ?? Number.NaN;
  return [Math.hypot(v(e.x_um), v(e.y_um), v(e.z_um)), Math.hypot(v(e.rx_deg), v(e.ry_deg), v(e.rz_deg))];
}

/// Runs' values on one iteration axis: row i holds iteration x[i] of every run, NaN where a
/// run has no such iteration (it ended sooner, or the stream skipped it).
export function alignRuns(runs: { iteration: number; value: number }[][]): { x: number[]; ys: number[][] } {
  const its = new Set<number>();
  for (const r of runs) for (const p of r) its.add(p.iteration);
  const x = [...its].sort((a, b) => a - b);
  const index = new Map(x.map((v, i) => [v, i]));
  const ys = x.map(() => runs.map(() => Number.NaN));
  runs.forEach((r, j) => {
    for (const p of r) (ys[index.get(p.iteration)!] as number[])[j] = p.value;
  });
  return { x, ys };
}

export class Compare {
  private charts: TimeChart[] = [];
  /// The runs on display, as the legend names them.
  private labels: string[] = [];

  constructor(private readonly api: Api, private readonly picked: () => number[]) {
    el("btn-compare").addEventListener("click", () => void this.show());
    for (const png of [false, true]) {
      el(png ? "btn-cmp-png" : "btn-cmp-svg").addEventListener("click", () => void download(this.sheet(), `photoservo-compare-${this.labels.map((l) => l.split(" ")[1]).join("-")}`, png));
    }
    el("btn-compare-close").addEventListener("click", () => {
      el("compare").hidden = true;
    });
  }

  async show(): Promise<void> {
    const ids = this.picked().sort((a, b) => a - b);
    const lists = await Promise.all(ids.map((id) => this.api.get<TelemetryList>(`/api/runs/${id}/telemetry.json`)));
    const runs = lists.map((l) => ({
      label: `run ${l.run_id}${l.run ? ` (${l.run.method}, ${l.run.state})` : ""}`,
      t: l.telemetry.filter((m): m is TelemetryMsg & { type: "telemetry" } => m.type === "telemetry"),
    }));
    el("compare").hidden = false;
    el("compare-title").textContent = `Comparing runs ${ids.join(", ")}`;
    const defs = runs.map((r, i) => ({ label: r.label, color: RUN_COLORS[i % RUN_COLORS.length] as string }));
    const views: [string, string, string, (m: TelemetryMsg) => number, number][] = [
      ["cmp-t", "Pose error |e_t|, translation", "|e_t| (µm)", (m) => errorNorms(m)[0], 1e-3],
      ["cmp-r", "Pose error |e_r|, rotation", "|e_r| (°)", (m) => errorNorms(m)[1], 1e-6 * (180 / Math.PI)],
      ["cmp-img", "Image error per pixel", "RMS (grey levels)", (m) => m.image_error_rms, 1e-3],
    ];
    this.charts = views.map(([id, title, y, f, floor]) => {
      el(id).innerHTML = "";
      const c = new TimeChart(el(id), title, y, defs.map((d) => ({ ...d, floor })));
      c.setLog(true);
      // Iterations on a log scale too: an 8-iteration run beside an 800-iteration one.
      c.setLogX(true);
      const a = alignRuns(runs.map((r) => r.t.map((m) => ({ iteration: m.iteration, value: f(m) }))));
      a.x.forEach((x, i) => c.push(x, a.ys[i] as number[]));
      c.redraw();
      return c;
    });
    this.labels = runs.map((r) => r.label);
    el("compare").scrollIntoView({ block: "start" });
  }

  /// The three panels two by two under a heading that names the runs.
  sheet(): string {
    const head = captionSvg([`photoservo — comparison: ${this.labels.join("; ")}`, `saved ${new Date().toLocaleString()} from ${location.host}`]);
    return stackSvg([head, sheetSvg(this.charts.map((c) => chartSvg(c.figure())), 2)]);
  }

  resize(): void {
    this.charts.forEach((c) => c.resize());
    this.charts.forEach((c) => c.redraw());
  }
}
