import { describe, expect, it } from "vitest";
import { chartSummary } from "../src/plots";

describe("chartSummary", () => {
  it("says the iterations and each series' last value, skipping the gaps at its end", () => {
    const defs = [{ label: "x (µm)", color: "#000" }, { label: "x bound (dashed)", color: "#000" }];
    expect(chartSummary("Pose error", defs, [[1, 2, 3], [5, 0.5, 0.0123], [1, 0.1, Number.NaN]])).toBe(
      "Pose error: 3 iterations, up to iteration 3; last x (µm) 0.0123, x bound (dashed) 0.100",
    );
    expect(chartSummary("Pose error", defs, [[], [], []])).toBe("Pose error: no iterations yet");
  });
});
