// The strict number reader against a table of what an operator may type, in a point locale
// and a comma locale: what it must accept, with its value, and what it must refuse.
import { describe, expect, it } from "vitest";
import { localeDecimal, medianRule, parseDecimal, readFields, bound } from "../src/numbers";

describe("parseDecimal", () => {
  it("accepts plain, signed, decimal and exponent forms", () => {
    const ok: [string, number][] = [["12.5", 12.5], ["-3", -3], ["+0.25", 0.25], [".5", 0.5], ["5.", 5], ["1e-3", 0.001], ["2.5E4", 25000], [" 7 ", 7], ["\u22124", -4]];
    for (const [t, v] of ok) expect(parseDecimal(t, "."), t).toEqual({ ok: true, value: v });
  });
  it("treats blank as absent", () => {
    expect(parseDecimal("  ")).toEqual({ ok: true, value: undefined });
  });
  it("refuses what the browser used to drop or misread", () => {
    for (const t of ["1e", "12,5", "1,250", "1.2.3", "12 5", "0x10", "abc", "--1", "1e5e", "Infinity", "NaN", "1e999"]) {
      expect(parseDecimal(t, ".").ok, t).toBe(false);
    }
  });
  it("takes the comma as the decimal mark where the locale does, never as grouping", () => {
    expect(parseDecimal("12,5", ",")).toEqual({ ok: true, value: 12.5 });
    expect(parseDecimal("12.5", ",")).toEqual({ ok: true, value: 12.5 });
    expect(parseDecimal("1.250,5", ",").ok).toBe(false);
    expect(parseDecimal("1,2,3", ",").ok).toBe(false);
  });
  it("knows the locales' marks", () => {
    expect(localeDecimal("en-US")).toBe(".");
    expect(localeDecimal("de-DE")).toBe(",");
  });
});

describe("readFields", () => {
  const specs = [
    { id: "a", key: "x_um", label: "x (µm)" },
    { id: "b", key: "frames", label: "frames", integer: true, min: 1, max: 1000 },
    { id: "c", key: "median_window", label: "median w", integer: true, check: medianRule },
  ];
  it("builds the body when every field parses", () => {
    const v: Record<string, string> = { a: "12.5", b: "4", c: "" };
    expect(readFields(specs, (id) => v[id] ?? "")).toEqual({ ok: true, body: { x_um: 12.5, frames: 4 } });
  });
  it("refuses the whole form and names every bad field", () => {
    const v: Record<string, string> = { a: "1e", b: "2.5", c: "4" };
    const r = readFields(specs, (id) => v[id] ?? "");
    expect(r.ok).toBe(false);
    if (!r.ok) expect(r.errors.map((e) => e.id)).toEqual(["a", "b", "c"]);
  });
  it("knows the median rule: 0, 1, 3, 5, 7, 9", () => {
    expect([0, 1, 2, 3, 4, 5, 9, 11].map((w) => medianRule(w) === null)).toEqual([true, true, false, true, false, true, true, false]);
  });
});

describe("what an outside tester typed", () => {
  it("refuses a point followed by thousands groups where the comma is the decimal mark (de-DE's 1.250 is 1250)", () => {
    for (const t of ["1.250", "12.500", "1.250.000", "-1.000"]) {
      const p = parseDecimal(t, ",");
      expect(p.ok, t).toBe(false);
      if (!p.ok) expect(p.reason).toMatch(/ambiguous/);
    }
    expect(parseDecimal("1.25", ",")).toEqual({ ok: true, value: 1.25 });
    expect(parseDecimal("1,250", ",")).toEqual({ ok: true, value: 1.25 });
    expect(parseDecimal("1.250", ".")).toEqual({ ok: true, value: 1.25 });
  });
  it("refuses what is too small to tell from 0, and keeps a real 0", () => {
    expect(parseDecimal("1e-400").ok).toBe(false);
    expect(parseDecimal("0.000e-400")).toEqual({ ok: true, value: 0 });
    expect(parseDecimal("-0")).toEqual({ ok: true, value: -0 });
  });
  it("says the range with the bounds the page shows: greater than 0 for λ, no 309-digit numbers", () => {
    const lambda = [{ id: "l", key: "lambda", label: "λ", above: 0, max: 100 }];
    const r = readFields(lambda, () => "-0");
    expect(r.ok).toBe(false);
    if (!r.ok) expect(r.errors[0]!.reason).toBe("must be greater than 0 and at most 100");
    const x = [{ id: "x", key: "x_um", label: "x", min: -6000, max: 6000 }];
    const big = readFields(x, () => "1e308");
    expect(big.ok).toBe(false);
    if (!big.ok) expect(big.errors[0]!.reason).toBe("must be −6000 to 6000");
    expect(bound(1e308)).toBe("1e308");
    expect(bound(5e-324)).toBe("5e−324");
  });
});
