import { describe, expect, it } from "vitest";
import { autoScale, fit, pixelAt, sigmaFromGrey, zoomAbout } from "../src/inspector";

describe("the inspector's view", () => {
  it("zooms about the cursor: the image point under it stays under it", () => {
    const v = { zoom: 2, ox: 10, oy: -4 };
    const before = pixelAt(v, 301, 207, 1000, 1000)!;
    const z = zoomAbout(v, 1.25, 301, 207);
    expect(z.zoom).toBe(2.5);
    expect(pixelAt(z, 301, 207, 1000, 1000)).toEqual(before);
  });
  it("keeps the zoom between 1/16 and 64", () => {
    expect(zoomAbout({ zoom: 60, ox: 0, oy: 0 }, 2, 0, 0).zoom).toBe(64);
    expect(zoomAbout({ zoom: 0.07, ox: 0, oy: 0 }, 0.5, 0, 0).zoom).toBe(1 / 16);
  });
  it("fits a 512² image centred in 900 × 600", () => {
    const v = fit(512, 512, 900, 600);
    expect(v.zoom).toBeCloseTo(600 / 512);
    expect(v.oy).toBeCloseTo(0);
    expect(v.ox).toBeCloseTo((900 - 600) / 2);
  });
  it("names the pixel under a screen point, none outside the image", () => {
    const v = { zoom: 4, ox: 100, oy: 50 };
    expect(pixelAt(v, 100, 50, 512, 512)).toEqual([0, 0]);
    expect(pixelAt(v, 107.9, 53.9, 512, 512)).toEqual([1, 0]);
    expect(pixelAt(v, 99, 50, 512, 512)).toBeNull();
    expect(pixelAt(v, 100 + 512 * 4, 60, 512, 512)).toBeNull();
  });
});

describe("readouts", () => {
  it("reads σ back from the noise map's grey (255 is 0, 0 the largest σ)", () => {
    expect(sigmaFromGrey(255, 3)).toBe(0);
    expect(sigmaFromGrey(0, 3)).toBe(3);
    expect(sigmaFromGrey(51, 5)).toBeCloseTo(4);
  });
  it("scales the error image by its largest |error|, at least one grey level", () => {
    expect(autoScale(new Float32Array([0, -7, 3]))).toBe(7);
    expect(autoScale(new Float32Array([0, 0.2]))).toBe(1);
  });
});
