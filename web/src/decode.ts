// Decoding what the server sends on /api/ws: JSON text frames (typed by the generated
// protocol) and binary image frames behind the header the server defines once
// (server/app/src/server/protocol/image_frame.rs; its magic, length, kinds and offsets are
// generated into protocol.gen.ts).
import type { ServerMessage } from "./protocol.gen";
import { IMAGE_FORMAT_PNG, IMAGE_HEADER_BYTES, IMAGE_KINDS, IMAGE_MAGIC, IMAGE_OFFSETS } from "./protocol.gen";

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

export const HEADER_BYTES = IMAGE_HEADER_BYTES;
const O = IMAGE_OFFSETS;
const KINDS: Record<number, ImageKind> = IMAGE_KINDS;

export function decodeBinary(buf: ArrayBuffer): ImageFrame | null {
  if (buf.byteLength < HEADER_BYTES) return null;
  const d = new DataView(buf);
  const magic = String.fromCharCode(d.getUint8(0), d.getUint8(1), d.getUint8(2), d.getUint8(3));
  if (magic !== IMAGE_MAGIC) return null;
  const kind = KINDS[d.getUint8(O.kind)];
  if (kind === undefined || d.getUint8(O.format) !== IMAGE_FORMAT_PNG) return null;
  return {
    kind,
    seq: d.getUint32(O.seq, true),
    runId: d.getUint32(O.run, true),
    iteration: d.getUint32(O.iteration, true),
    scale: d.getFloat32(O.scale, true),
    png: new Uint8Array(buf, HEADER_BYTES),
  };
}

/// The header for a frame (the server's format; used by the tests).
export function encodeHeader(kind: ImageKind, seq: number, runId: number, iteration: number, scale: number): ArrayBuffer {
  const b = new ArrayBuffer(HEADER_BYTES);
  const d = new DataView(b);
  IMAGE_MAGIC.split("").forEach((c, i) => d.setUint8(i, c.charCodeAt(0)));
  const code = Object.entries(KINDS).find(([, k]) => k === kind)?.[0];
  d.setUint8(O.kind, Number(code));
  d.setUint8(O.format, IMAGE_FORMAT_PNG);
  d.setUint32(O.seq, seq, true);
  d.setUint32(O.run, runId, true);
  d.setUint32(O.iteration, iteration, true);
  d.setFloat32(O.scale, scale, true);
  return b;
}
