import { describe, expect, it } from "vitest";
import { noiseLine } from "../src/noisemap";

describe("noiseLine", () => {
  it("says the noise per pixel and what the bound assumes", () => {
    expect(noiseLine({ frames: 50, mean_sigma: 1.014, median_sigma: 1.0, max_sigma: 1.52, sigma_for_bound: 1.04, image: "/api/images/noise.png" })).toBe(
      "σ per pixel over 50 frames: mean 1.01, median 1.00, max 1.52 grey levels; the precision bound assumes 1.04",
    );
  });
  it("is empty without a map", () => {
    expect(noiseLine(null)).toBe("");
    expect(noiseLine(undefined)).toBe("");
  });
});
