import { describe, expect, it } from "vitest";
import { planLine, planRequest, summaryRows } from "../src/targets";
import type { PlanInfo, PlanSummary } from "../src/protocol.gen";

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
    expect(rows[0]).toEqual(["a", "0", "5", "9", "0.0057", "0.1000", "0.0000", "4.10e-4", "0.00000", "3.00e-5"]);
    expect(rows[1]).toEqual(["b", "0", "1", "—", "—", "—", "—", "—", "—", "—"]);
  });
});
