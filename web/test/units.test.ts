import { describe, expect, it } from "vitest";
import { colorizeError, diverging, errorFromGrey } from "../src/colormap";
import { boundArray, degFromRad, mmFromUm, poseArray, poseFromArray, radFromDeg, umFromMm, unitOf } from "../src/units";

describe("units", () => {
  it("converts lengths and angles both ways", () => {
    expect(mmFromUm(1500)).toBe(1.5);
    expect(umFromMm(mmFromUm(123.456))).toBeCloseTo(123.456, 12);
    expect(radFromDeg(180)).toBeCloseTo(Math.PI, 15);
    expect(degFromRad(radFromDeg(-2))).toBeCloseTo(-2, 12);
  });

  it("orders pose fields x, y, z, rx, ry, rz with their units", () => {
    const p = poseFromArray([1, 2, 3, 4, 5, 6]);
    expect(p).toEqual({ x_um: 1, y_um: 2, z_um: 3, rx_deg: 4, ry_deg: 5, rz_deg: 6 });
    expect(poseArray(p)).toEqual([1, 2, 3, 4, 5, 6]);
    expect(poseArray({ rz_deg: 2 })).toEqual([0, 0, 0, 0, 0, 2]);
    expect([0, 2, 3, 5].map(unitOf)).toEqual(["µm", "µm", "°", "°"]);
  });

  it("shows unobservable bound axes as NaN", () => {
    expect(boundArray({ x_um: 0.1, z_um: null })).toEqual([0.1, NaN, NaN, NaN, NaN, NaN]);
  });

});

describe("error colour map", () => {
  it("is white at zero, red positive, blue negative", () => {
    expect(diverging(0)).toEqual([255, 255, 255]);
    const [r1, , b1] = diverging(1);
    const [r2, , b2] = diverging(-1);
    expect(r1).toBeGreaterThan(b1);
    expect(b2).toBeGreaterThan(r2);
  });

  it("decodes the server's signed encoding", () => {
    expect(errorFromGrey(128, 10)).toBe(0);
    expect(errorFromGrey(255, 10)).toBeCloseTo(10, 12);
    expect(errorFromGrey(1, 10)).toBeCloseTo(-10, 12);
    const px = new Uint8ClampedArray([128, 128, 128, 255]);
    colorizeError(px);
    expect(Array.from(px)).toEqual([255, 255, 255, 255]);
  });
});

import { trajectoryUnit } from "../src/plots";

describe("trajectoryUnit", () => {
  it("reads a span in mm from 1 mm, in µm from 1 µm, in nm below", () => {
    expect(trajectoryUnit(2.5)).toEqual({ unit: "mm", scale: 1 });
    expect(trajectoryUnit(1)).toEqual({ unit: "mm", scale: 1 });
    expect(trajectoryUnit(0.5)).toEqual({ unit: "µm", scale: 1e3 });
    expect(trajectoryUnit(1e-3)).toEqual({ unit: "µm", scale: 1e3 });
    expect(trajectoryUnit(1.1e-5)).toEqual({ unit: "nm", scale: 1e6 });
  });
});
