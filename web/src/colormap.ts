// The signed error image: grey 128 is zero, 0 and 255 are ∓scale grey levels. Shown through a
// diverging map: blue for negative (current darker than desired), white at zero, red positive.

/// RGB for t in [-1, 1].
export function diverging(t: number): [number, number, number] {
  const u = Math.max(-1, Math.min(1, Number.isFinite(t) ? t : 0));
  if (u < 0) {
    const k = -u;
    return [Math.round(255 * (1 - k) + 33 * k), Math.round(255 * (1 - k) + 102 * k), Math.round(255 * (1 - k) + 172 * k)];
  }
  return [Math.round(255 * (1 - u) + 178 * u), Math.round(255 * (1 - u) + 24 * u), Math.round(255 * (1 - u) + 43 * u)];
}

/// Grey level of the encoded error image → signed error in grey levels.
export function errorFromGrey(grey: number, scale: number): number {
  return ((grey - 128) / 127) * scale;
}

/// Colours an RGBA buffer holding the grey error image, in place.
export function colorizeError(rgba: Uint8ClampedArray): void {
  for (let i = 0; i + 3 < rgba.length; i += 4) {
    const [r, g, b] = diverging(((rgba[i] as number) - 128) / 127);
    rgba[i] = r;
    rgba[i + 1] = g;
    rgba[i + 2] = b;
    rgba[i + 3] = 255;
  }
}
