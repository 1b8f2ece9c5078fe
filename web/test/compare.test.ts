import { describe, expect, it } from "vitest";
import { alignRuns, errorNorms } from "../src/compare";
import { filterQuery } from "../src/history";

describe("alignRuns", () => {
  it("puts runs of different lengths on one iteration axis, NaN where a run has no such iteration", () => {
    const a = alignRuns([
      [{ iteration: 1, value: 10 }, { iteration: 2, value: 5 }, { iteration: 3, value: 1 }],
      [{ iteration: 1, value: 7 }, { iteration: 3, value: 2 }],
    ]);
    expect(a.x).toEqual([1, 2, 3]);
    expect(a.ys).toEqual([[10, 7], [5, Number.NaN], [1, 2]]);
  });
  it("is empty for no iterations", () => {
    expect(alignRuns([[], []])).toEqual({ x: [], ys: [] });
  });
});

describe("errorNorms", () => {
  it("is the Euclidean norm of the translation (µm) and of the rotation (°)", () => {
    expect(errorNorms({ pose_error: { x_um: 3, y_um: 4, z_um: 12, rx_deg: 0, ry_deg: -0.6, rz_deg: 0.8 } })).toEqual([13, 1]);
  });
});

describe("filterQuery", () => {
  it("sends only what is set; dates are local midnights, 'to' includes its whole day", () => {
    expect(filterQuery({ method: "", state: "", since: "", until: "" })).toBe("");
    expect(filterQuery({ method: "seed", state: "max_iterations", since: "", until: "" })).toBe("&method=seed&state=max_iterations");
    const q = filterQuery({ method: "", state: "", since: "2026-12-17", until: "2026-12-17" });
    const since = new Date(2026, 11, 17).getTime() / 1000;
    expect(q).toBe(`&since=${since}&until=${since + 86400}`);
    expect(filterQuery({ method: "a b&c", state: "", since: "17/12/2026", until: "" })).toBe("&method=a%20b%26c");
  });
});
