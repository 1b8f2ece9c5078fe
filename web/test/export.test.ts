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
    expect(s).toContain('<g transform="translate(0 800)"><circle/></g>');
  });
});
