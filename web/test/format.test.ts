import { describe, expect, it } from "vitest";
import { angle, length, magnitudeLine, position, positionLine, sig } from "../src/format";

describe("sig", () => {
  it("keeps three significant digits in plain decimals from 1e-6 to 1e6", () => {
    expect(sig(0.026)).toBe("0.0260");
    expect(sig(0.032)).toBe("0.0320");
    expect(sig(3.24e-4)).toBe("0.000324");
    expect(sig(0.00117)).toBe("0.00117");
    expect(sig(1.75)).toBe("1.75");
    expect(sig(812.4)).toBe("812");
    expect(sig(12345.6)).toBe("12346");
    expect(sig(-0.5)).toBe("−0.500");
  });
  it("reads back within half a unit of the last digit, rounding up a decade without a digit too many", () => {
    for (const v of [9.996, 0.0009996, 99.96, 1.005, 123.45, 0.1234567, 7e-6]) {
      const s = sig(v);
      const back = Number(s.replace("−", "-"));
      const digits = s.replace(/^[−0.]+/, "").replace(".", "").length;
      expect(digits).toBeLessThanOrEqual(Math.max(3, String(Math.round(Math.abs(v))).length));
      expect(Math.abs(back - v) / Math.abs(v)).toBeLessThan(5e-3);
    }
    expect(sig(9.996)).toBe("10.0");
    expect(sig(0.0009996)).toBe("0.00100");
  });
  it("uses an exponent only outside 1e-6 .. 1e6, a dash when absent, 0 as 0", () => {
    expect(sig(6.0521e-33)).toBe("6.05e−33");
    expect(sig(1e308)).toBe("1.00e308");
    expect(sig(0)).toBe("0");
    expect(sig(null)).toBe("—");
    expect(sig(Number.NaN)).toBe("—");
    expect(sig(Number.POSITIVE_INFINITY)).toBe("∞");
  });
});

describe("units", () => {
  it("gives a length the unit it reads best in", () => {
    expect(length(0.0175)).toBe("17.5 nm");
    expect(length(3.2)).toBe("3.20 µm");
    expect(length(1250)).toBe("1.25 mm");
    expect(angle(0.0012)).toBe("0.00120°");
  });
  it("puts one length unit on a line of six (the largest picks it) and dashes unobservable axes", () => {
    expect(magnitudeLine([0.026, -0.0031, 0.5, 0.0012, Number.NaN, 0])).toBe("x 26.0 nm, y −3.10 nm, z 500 nm, θx 0.00120°, θy —, θz 0°");
    expect(magnitudeLine([2, 0.5, 0, 0, 0, 0])).toBe("x 2.00 µm, y 0.500 µm, z 0 µm, θx 0°, θy 0°, θz 0°");
  });
  it("writes positions with fixed decimals at the stage's resolution, never −0", () => {
    expect(position(200, 0)).toBe("200.000 µm");
    expect(position(-0.0001, 1)).toBe("0.000 µm");
    expect(position(-0.5, 3)).toBe("−0.5000°");
    expect(positionLine([0, 0, 0, 0, 0, 1])).toBe("x 0.000 µm, y 0.000 µm, z 0.000 µm, θx 0.0000°, θy 0.0000°, θz 1.0000°");
  });
});
