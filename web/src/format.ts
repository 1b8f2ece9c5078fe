// One number format for the page, its figures and its messages. Two kinds of number:
//
// - a position (a pose, a target's place, a travel limit): fixed decimals at the stage's
//   resolution, 3 in µm (1 nm) and 4 in degrees, so that a column of poses lines up;
// - a magnitude (an error, a bound, a σ, a scale): three significant digits in plain decimals
//   ("0.0262", "1.75", "812"), an exponent only outside 10^-6 .. 10^6 (never "3.20e-2" in one
//   row and "0.026" in the next). A length in a line of text takes the unit it reads best in
//   (nm below 1 µm, mm from 1000 µm); in a table the column's header names the unit.
//
// The CSVs the server writes hold the shortest round-trip form (see server/app/src/server/
// store/csv.rs); the page never writes one itself.

/// The axes as the operator reads them.
export const AXIS_SYMBOLS = ["x", "y", "z", "θx", "θy", "θz"] as const;

/// A magnitude with `digits` significant digits, plain decimals from 10^-6 to 10^6; "—" when
/// absent or not a number.
export function sig(v: number | null | undefined, digits = 3): string {
  if (v === null || v === undefined || Number.isNaN(v)) return "—";
  if (!Number.isFinite(v)) return v > 0 ? "∞" : "−∞";
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a < 1e-6 || a >= 1e6) return v.toExponential(digits - 1).replace("e+", "e").replace(/-/g, "−");
  // Decimals that keep `digits` significant ones (none past the units for large values).
  const decimals = Math.max(0, digits - 1 - Math.floor(Math.log10(a)));
  let s = v.toFixed(decimals);
  // 9.996 at 3 digits rounds up to "10.00": one decimal too many.
  if (decimals > 0 && Math.abs(Number(s)) >= 10 ** (digits - decimals)) s = v.toFixed(decimals - 1);
  return s.replace(/-/g, "−");
}

/// The length unit a magnitude in µm reads best in, and the factor from µm to it.
export function lengthUnit(umAbs: number): { unit: string; perUm: number } {
  if (umAbs > 0 && umAbs < 1) return { unit: "nm", perUm: 1e3 };
  if (umAbs >= 1000) return { unit: "mm", perUm: 1e-3 };
  return { unit: "µm", perUm: 1 };
}

/// A length magnitude given in µm, with its unit: "17.5 nm", "3.20 µm", "1.25 mm".
export function length(um: number | null | undefined, digits = 3): string {
  if (um === null || um === undefined || !Number.isFinite(um)) return sig(um, digits);
  const u = lengthUnit(Math.abs(um));
  return `${sig(um * u.perUm, digits)} ${u.unit}`;
}

/// An angle magnitude in degrees: "0.00120°".
export function angle(deg: number | null | undefined, digits = 3): string {
  const s = sig(deg, digits);
  return s === "—" ? s : `${s}°`;
}

/// Six error-like magnitudes (x, y, z in µm; θx, θy, θz in degrees) on one line, one length
/// unit for the three translations (the largest picks it): "x 26.0 nm, y −3.10 nm, ...".
export function magnitudeLine(a: readonly number[], digits = 3): string {
  const t = a.slice(0, 3).filter(Number.isFinite).map(Math.abs);
  const u = lengthUnit(t.length ? Math.max(...t) : 1);
  return a
    .map((v, i) => {
      if (!Number.isFinite(v)) return `${AXIS_SYMBOLS[i]} —`;
      return i < 3 ? `${AXIS_SYMBOLS[i]} ${sig(v * u.perUm, digits)} ${u.unit}` : `${AXIS_SYMBOLS[i]} ${sig(v, digits)}°`;
    })
    .join(", ");
}

/// A position on one axis (0..5): fixed decimals, the unit after it: "1250.000 µm", "0.5000°".
export function position(v: number | null | undefined, axis: number): string {
  if (v === null || v === undefined || !Number.isFinite(v)) return "—";
  const s = v.toFixed(axis < 3 ? 3 : 4).replace(/^-(?=0\.0*$)/, "").replace("-", "−");
  return axis < 3 ? `${s} µm` : `${s}°`;
}

/// A pose on one line: "x 0.000 µm, y 200.000 µm, ..., θz 1.0000°".
export function positionLine(a: readonly number[]): string {
  return a.map((v, i) => `${AXIS_SYMBOLS[i]} ${position(v, i)}`).join(", ");
}

/// An axis tick (the page's charts and the exported figures alike): plain where it reads well,
/// with an exponent below 10^-3 and from 10^5; uPlot's missing log ticks (null) are blank.
export function tick(v: number | null): string {
  if (v === null || !Number.isFinite(v)) return "";
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a < 1e-3 || a >= 1e5) return v.toExponential(0);
  return String(Number(v.toPrecision(4)));
}
