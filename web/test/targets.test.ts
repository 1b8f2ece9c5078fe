import { describe, expect, it } from "vitest";
import { finalErrorStats, planLine, planRequest, spreadOverBound, summaryRows } from "../src/targets";
import type { PlanInfo, PlanSummary, TargetSummary } from "../src/protocol.gen";

describe("planRequest", () => {
  it("turns the names into visits in order, with the dwell and approach on each", () => {
    expect(planRequest("site-a, site-b  c", { repeat: 3, dwell_s: 2 }, "continue", true)).toEqual({
      steps: [
        { target: "site-a", approach: true, dwell_s: 2 },
        { target: "site-b", approach: true, dwell_s: 2 },
        { target: "c", approach: true, dwell_s: 2 },
      ],
      repeat: 3,
      on_failure: "continue",
    });
  });
  it("sends no dwell of 0 and no approach unchecked", () => {
    expect(planRequest("a", { dwell_s: 0 }, "stop", false)).toEqual({ steps: [{ target: "a" }], repeat: 1, on_failure: "stop" });
  });
  it("refuses an empty list and a name the server would refuse", () => {
    expect(planRequest(" , ", {}, "stop", false)).toBe("name the targets to visit, in order");
    expect(planRequest("a, -b", {}, "stop", false)).toBe('"-b" is not a target name');
    expect(planRequest("x".repeat(65), {}, "stop", false)).toMatch(/not a target name/);
  });
});

const info = (over: Partial<PlanInfo>): PlanInfo => ({
  id: 4, name: "night", state: "running", detail: "pass 2, step 1: run 9 to \"a\"", steps: 2, repeat: 5,
  pass: 2, step: 1, done: 2, total: 10, failed: 0, run_id: 9, ...over,
});

describe("planLine", () => {
  it("says where a running plan is and which run it is on", () => {
    expect(planLine(info({}))).toBe('plan 4 "night": running, 2 of 10 steps, pass 2 of 5, step 1 of 2 (run 9) — pass 2, step 1: run 9 to "a"');
  });
  it("says how an ended plan ended, with its failures", () => {
    expect(planLine(info({ state: "completed", done: 10, failed: 1, name: null, detail: "10 steps done, 1 failed" }))).toBe(
      "plan 4: completed, 10 of 10 steps, 1 failed — 10 steps done, 1 failed",
    );
  });
});

describe("summaryRows", () => {
  it("gives one row per target with σ per axis, a dash where it is unknown", () => {
    const s = {
      plan: info({ state: "completed" }),
      targets: [
        { target: "a", visits: [], converged: 5, median_iterations: 9, median_duration_s: 1,
          repeatability_std: { x_um: 0.00567, y_um: 0.1, z_um: 0, rx_deg: 0.00041, ry_deg: 0, rz_deg: 0.00003 }, repeatability_range: null, mean_final_error: null },
        { target: "b", visits: [], converged: 1, median_iterations: null, median_duration_s: null, repeatability_std: null, repeatability_range: null, mean_final_error: null },
      ],
    } as unknown as PlanSummary;
    const rows = summaryRows(s);
    // One notation down the column: 3 significant digits, no exponent (it was 4.10e-4 beside 0.1000).
    expect(rows[0]).toEqual(["a", "0", "5", "9", "—", "—", "—", "—", "0.00567", "0.100", "0", "0.000410", "0", "0.0000300", "—", "—"]);
    expect(rows[1]).toEqual(["b", "0", "1", "—", "—", "—", "—", "—", "—", "—", "—", "—", "—", "—", "—", "—"]);
  });
  it("sets the visits' σ against the bound's repeatability on the worst axis, and names the shared offset", () => {
    const bound = (v: number) => ({ x_um: v, y_um: v, z_um: v, rx_deg: v / 1000, ry_deg: v / 1000, rz_deg: null });
    const t = { target: "a", visits: [], converged: 5, median_iterations: 9, median_duration_s: 1, repeatability_range: null, mean_final_error: null,
      repeatability_std: { x_um: 0.01, y_um: 0.03, z_um: 0, rx_deg: 0.00001, ry_deg: 0, rz_deg: 0.5 },
      bound_parts: { desired: bound(0.005), current: bound(0.01), stage: bound(0.01), repeatability: bound(0.02) } } as unknown as TargetSummary;
    // y: 0.03 / 0.02 = 1.5 is the worst; θz has no bound and is not judged.
    expect(spreadOverBound(t)).toBeCloseTo(1.5, 12);
    const row = summaryRows({ plan: info({}), targets: [t] } as unknown as PlanSummary)[0]!;
    expect(row.slice(-2)).toEqual(["1.5", "x 5.0 nm, y 5.0 nm, z 5.0 nm, θx 0.0000050°, θy 0.0000050°, θz —"]);
  });
});

describe("finalErrorStats", () => {
  it("takes the mean and largest |e_t| and |e_r| over the converged visits only", () => {
    const visit = (state: string, e: Record<string, number>) => ({ run_id: 1, pass: 1, step: 1, state, iterations: 5, final_error: e });
    const t = {
      target: "a", converged: 2, visits: [
        visit("converged", { x_um: 3, y_um: 4, z_um: 0, rx_deg: 0, ry_deg: 0, rz_deg: 0.002 }),
        visit("converged", { x_um: 0, y_um: 0, z_um: 1, rx_deg: 0, ry_deg: 0, rz_deg: 0 }),
        visit("diverged", { x_um: 900, y_um: 0, z_um: 0, rx_deg: 1, ry_deg: 0, rz_deg: 0 }),
      ],
    } as unknown as TargetSummary;
    expect(finalErrorStats(t)).toEqual({ meanT: 3, maxT: 5, meanR: 0.001, maxR: 0.002 });
    expect(finalErrorStats({ ...t, visits: [] })).toBeNull();
  });
});
