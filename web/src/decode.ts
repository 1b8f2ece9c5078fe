// Decoding what the server sends on /api/ws: JSON text frames (typed by the generated
// protocol) and binary image frames behind a 24-byte little-endian header:
// "PSIM" | kind u8 (1 current, 2 error, 3 desired) | format u8 (1 PNG) | 2 reserved |
// seq u32 | run id u32 | iteration u32 | scale f32 | PNG bytes.
import type { ServerMessage } from "./protocol.gen";

const TYPES = new Set(["hello", "telemetry", "run", "plan", "target", "stage", "lagged", "error", "subscribed"]);

/// A text frame as a protocol message, or null if it is not one.
export function decodeText(text: string): ServerMessage | null {
  let v: unknown;
  try {
    v = JSON.parse(text);
  } catch {
    return null;
  }
  if (typeof v !== "object" || v === null) return null;
  const t = (v as { type?: unknown }).type;
  if (typeof t !== "string" || !TYPES.has(t)) return null;
  return v as ServerMessage;
}

export type ImageKind = "current" | "error" | "desired";

export interface ImageFrame {
  kind: ImageKind;
  seq: number;
  runId: number;
  iteration: number;
  /// The error image's ± full scale in grey levels (0 for the others).
  scale: number;
  png: Uint8Array;
}

export const HEADER_BYTES = 24;
const KINDS: Record<number, ImageKind> = { 1: "current", 2: "error", 3: "desired" };

export function decodeBinary(buf: ArrayBuffer): ImageFrame | null {
  if (buf.byteLength < HEADER_BYTES) return null;
  const d = new DataView(buf);
  const magic = String.fromCharCode(d.getUint8(0), d.getUint8(1), d.getUint8(2), d.getUint8(3));
  if (magic !== "PSIM") return null;
  const kind = KINDS[d.getUint8(4)];
  if (kind === undefined || d.getUint8(5) !== 1) return null;
  return {
    kind,
    seq: d.getUint32(8, true),
    runId: d.getUint32(12, true),
    iteration: d.getUint32(16, true),
    scale: d.getFloat32(20, true),
    png: new Uint8Array(buf, HEADER_BYTES),
  };
}

/// The header for a frame (the server's format; used by the tests).
export function encodeHeader(kind: ImageKind, seq: number, runId: number, iteration: number, scale: number): ArrayBuffer {
  const b = new ArrayBuffer(HEADER_BYTES);
  const d = new DataView(b);
  "PSIM".split("").forEach((c, i) => d.setUint8(i, c.charCodeAt(0)));
  d.setUint8(4, kind === "current" ? 1 : kind === "error" ? 2 : 3);
  d.setUint8(5, 1);
  d.setUint32(8, seq, true);
  d.setUint32(12, runId, true);
  d.setUint32(16, iteration, true);
  d.setFloat32(20, scale, true);
  return b;
}
