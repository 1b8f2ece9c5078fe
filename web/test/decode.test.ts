import { describe, expect, it } from "vitest";
import { HEADER_BYTES, decodeBinary, decodeText, encodeHeader } from "../src/decode";

describe("decodeText", () => {
  it("accepts protocol messages by their type", () => {
    const m = decodeText('{"type":"run","run_id":3,"state":"converged","detail":"ok"}');
    expect(m?.type).toBe("run");
    if (m?.type === "run") expect(m.run_id).toBe(3);
  });

  it("rejects what is not a protocol message", () => {
    for (const t of ["", "{", "null", "42", '"x"', "[]", '{"type":"gossip"}', '{"kind":"run"}']) expect(decodeText(t)).toBeNull();
  });
});

describe("decodeBinary", () => {
  it("round-trips the image header the server writes", () => {
    const h = new Uint8Array(encodeHeader("error", 7, 12, 345, 12.5));
    const png = new Uint8Array([0x89, 0x50, 0x4e, 0x47]);
    const buf = new Uint8Array(HEADER_BYTES + png.length);
    buf.set(h);
    buf.set(png, HEADER_BYTES);
    const f = decodeBinary(buf.buffer);
    expect(f).not.toBeNull();
    expect(f?.kind).toBe("error");
    expect([f?.seq, f?.runId, f?.iteration, f?.scale]).toEqual([7, 12, 345, 12.5]);
    expect(Array.from(f?.png ?? [])).toEqual(Array.from(png));
  });

  it("matches the server's byte layout", () => {
    // Bytes as images.rs writes them: "PSIM", kind 1, format 1, 0, 0, seq 1, run 2, iteration 3, scale 0.
    const bytes = [80, 83, 73, 77, 1, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0, 0, 0, 0, 0, 0, 9];
    const f = decodeBinary(new Uint8Array(bytes).buffer);
    expect(f?.kind).toBe("current");
    expect([f?.seq, f?.runId, f?.iteration, f?.png.length]).toEqual([1, 2, 3, 1]);
  });

  it("rejects short, foreign or unknown frames", () => {
    expect(decodeBinary(new ArrayBuffer(10))).toBeNull();
    const b = new Uint8Array(encodeHeader("current", 1, 0, 0, 0));
    b[0] = 88;
    expect(decodeBinary(b.buffer)).toBeNull();
    const c = new Uint8Array(encodeHeader("current", 1, 0, 0, 0));
    c[4] = 9;
    expect(decodeBinary(c.buffer)).toBeNull();
  });
});

describe("decodeText knows every message the server sends", () => {
  it("accepts each `type` of the generated ServerMessage union (a new message cannot be dropped unseen)", async () => {
    // Node's fs by a computed name: the dashboard's TypeScript has no Node types.
    const fs = "node:fs";
    const { readFileSync } = (await import(/* @vite-ignore */ fs)) as { readFileSync(p: URL, enc: string): string };
    const gen = readFileSync(new URL("../src/protocol.gen.ts", import.meta.url), "utf8");
    const union = /export type ServerMessage = (.*);/.exec(gen)?.[1] ?? "";
    const types = [...union.matchAll(/type: "([a-z_]+)"/g)].map((m) => m[1]);
    expect(types).toContain("plan");
    expect(types.length).toBeGreaterThanOrEqual(9);
    for (const t of types) expect(decodeText(JSON.stringify({ type: t })), t).not.toBeNull();
  });
});
