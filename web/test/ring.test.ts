import { describe, expect, it } from "vitest";
import { Ring, SeriesSet } from "../src/ring";

describe("Ring", () => {
  it("keeps the newest values up to its capacity, oldest first", () => {
    const r = new Ring(3);
    [1, 2, 3, 4, 5].forEach((v) => r.push(v));
    expect(r.length).toBe(3);
    expect(r.toArray()).toEqual([3, 4, 5]);
    expect(r.at(0)).toBe(3);
    expect(() => r.at(3)).toThrow(RangeError);
  });

  it("matches a plain array's tail for any number of pushes", () => {
    for (const n of [0, 1, 7, 8, 9, 100]) {
      const r = new Ring(8);
      const all: number[] = [];
      for (let i = 0; i < n; i++) {
        r.push(i * 1.5);
        all.push(i * 1.5);
      }
      expect(r.toArray()).toEqual(all.slice(-8));
    }
  });

  it("clears and refuses a capacity of zero", () => {
    const r = new Ring(2);
    r.push(1);
    r.clear();
    expect(r.toArray()).toEqual([]);
    expect(() => new Ring(0)).toThrow();
  });
});

describe("SeriesSet", () => {
  it("keeps the x column and every y column aligned", () => {
    const s = new SeriesSet(2, ["a", "b"]);
    s.push(1, [10, 20]);
    s.push(2, [11, 21]);
    s.push(3, [12, 22]);
    expect(s.columns()).toEqual([
      [2, 3],
      [11, 12],
      [21, 22],
    ]);
    expect(() => s.push(4, [1])).toThrow();
  });
});
