// The strict number reader against a table of what an operator may type, in a point locale
// and a comma locale: what it must accept, with its value, and what it must refuse.
import { describe, expect, it } from "vitest";
import { localeDecimal, medianRule, parseDecimal, readFields } from "../src/numbers";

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
