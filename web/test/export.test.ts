import { describe, expect, it } from "vitest";
import { chartSvg, sheetSvg, ticks, trajectorySvg } from "../src/export";

describe("ticks", () => {
  it("are round values over the range, whole numbers for iterations, decades on a log scale", () => {
    expect(ticks(0, 10, false, true)).toEqual([0, 2, 4, 6, 8, 10]);
    expect(ticks(1, 3, false, true)).toEqual([1, 2, 3]);
    expect(ticks(-0.3, 0.3, false)).toEqual([-0.2, 0, 0.2]);
    expect(ticks(-0.3, 0.3, false, false, 10)).toEqual([-0.3, -0.2, -0.1, 0, 0.1, 0.2, 0.3]);
    expect(ticks(1e-3, 10, true)).toEqual([1e-3, 1e-2, 0.1, 1, 10]);
  });
});

const points = (svg: string): number[][][] =>
  [...svg.matchAll(/<polyline points="([^"]*)"/g)].map((m) => (m[1] as string).split(" ").map((p) => p.split(",").map(Number)));

describe("chartSvg", () => {
  const fig = {
    title: "Pose error <x>",
    xLabel: "iteration",
    yLabel: "error (µm)",
    log: false,
    series: [{ label: "x (µm)", color: "#0072b2" }, { label: "bound", color: "#999", dash: [4, 3] }],
    columns: [[1, 2, 3, 4], [10, 5, Number.NaN, -2], [1, 1, 1, 1]],
  };
  it("draws one line per run of values (a gap splits it), every finite value a point inside the box", () => {
    const svg = chartSvg(fig, 640, 400);
    const lines = points(svg);
    expect(lines.map((l) => l.length)).toEqual([2, 1, 4]);
    for (const l of lines) for (const [x, y] of l) {
      expect(x).toBeGreaterThanOrEqual(78);
      expect(x).toBeLessThanOrEqual(640 - 16);
      expect(y).toBeGreaterThanOrEqual(34);
      expect(y).toBeLessThanOrEqual(400 - 86);
    }
    // The first and last iterations at the box's edges; larger values higher up.
    expect(lines[2]![0]![0]).toBeCloseTo(78);
    expect(lines[2]![3]![0]).toBeCloseTo(640 - 16);
    expect(lines[0]![0]![1]).toBeLessThan(lines[0]![1]![1]!);
    expect(svg).toContain("Pose error &lt;x&gt;");
    expect(svg).toContain('stroke-dasharray="4 3"');
    expect(svg).toContain(">x (µm)</text>");
  });
  it("on a log scale leaves out what is not positive and ticks the decades", () => {
    const svg = chartSvg({ ...fig, log: true, columns: [[1, 2, 3], [100, 0, 0.01], [1, 1, 1]] });
    expect(points(svg)[0]!.length).toBe(1);
    for (const d of ["0.01", "0.1", "1", "10", "100"]) expect(svg).toContain(`>${d}</text>`);
  });
});

describe("trajectorySvg and sheetSvg", () => {
  it("marks the start and the end, at equal scales", () => {
    const svg = trajectorySvg("object", { xLabel: "x (µm)", yLabel: "y (µm)", xs: [0, 10], ys: [0, 5] }, 400);
    expect(points(svg)[0]!.length).toBe(2);
    expect(svg).toContain("<circle");
    const l = points(svg)[0]!;
    const [x0, y0] = l[0]!;
    const [x1, y1] = l[1]!;
    // 10 µm across is twice 5 µm up: one scale for both axes.
    expect(Math.abs((x1! - x0!) / (y0! - y1!))).toBeCloseTo(2);
  });
  it("puts panels side by side in one document", () => {
    const a = chartSvg({ title: "a", xLabel: "i", yLabel: "y", log: false, series: [], columns: [[]] }, 640, 400);
    const sheet = sheetSvg([a, a, a], 2);
    expect(sheet.match(/<svg /g)?.length).toBe(1);
    expect(sheet).toContain('width="1280" height="800"');
    expect(sheet.match(/<g transform/g)?.length).toBe(3);
  });
});

describe("stackSvg", () => {
  it("stacks documents, as wide as the widest, as tall as all", async () => {
    const { stackSvg } = await import("../src/export");
    const a = '<svg xmlns="http://www.w3.org/2000/svg" width="1280" height="800"><rect/></svg>';
    const b = '<svg xmlns="http://www.w3.org/2000/svg" width="1200" height="434"><circle/></svg>';
    const s = stackSvg([a, b]);
    expect(s).toContain('width="1280" height="1234"');
    expect(s).toContain('<g transform="translate(0 800)"><g><circle/></g></g>');
  });
  it("keeps each part's font on its group (the sheet's text was in the default serif)", async () => {
    const { stackSvg } = await import("../src/export");
    const a = '<svg xmlns="http://www.w3.org/2000/svg" width="10" height="10" font-family="sans-serif" font-size="12"><text/></svg>';
    expect(stackSvg([a])).toContain('<g font-family="sans-serif" font-size="12"><text/></g>');
  });
});

describe("figures", () => {
  it("heads a sheet with the run on display, else the live view's run", async () => {
    const { figureCaption } = await import("../src/export");
    const run = { id: 12, method: "default", state: "converged", iterations: 9, created_at: 0, target: "site-b" };
    const [first, second] = figureCaption(run as never, null);
    expect(first).toBe("photoservo — run 12 (default): converged after 9 iterations");
    expect(second).toMatch(/^started .+, target site-b$/);
    expect(figureCaption(null, { id: 3, method: "seed", state: "running", iteration: 4 })).toEqual(["photoservo — live view: run 3 (seed), running"]);
  });
  it("draws the iteration axis on a log scale when asked: decade ticks, an 8-iteration run spread out", async () => {
    const { chartSvg } = await import("../src/export");
    const f = { title: "t", xLabel: "iteration", yLabel: "y", log: true, logX: true, series: [{ label: "a", color: "#000" }], columns: [[1, 2, 4, 8, 800], [1, 0.5, 0.1, 0.01, 0.001]] };
    const svg = chartSvg(f, 640, 400);
    const xs = [...svg.matchAll(/<text x="([\d.]+)" y="332" text-anchor="middle">(\d+)<\/text>/g)].map((m) => m[2]);
    expect(xs).toEqual(["1", "10", "100"]);
    // Iteration 8 lies 0.9 decades in of 2.9: past a quarter of the plot's width (linear: 1 %).
    const pts = /<polyline points="([^"]+)"/.exec(svg)![1]!.split(" ").map((p) => Number(p.split(",")[0]));
    expect((pts[3]! - pts[0]!) / (640 - 78 - 16)).toBeGreaterThan(0.25);
  });
});
