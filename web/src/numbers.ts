// Numbers typed by the operator, parsed strictly: a field that is not a number in the user's
// notation refuses the whole action (it is never dropped, truncated or read with its comma
// removed, which turned "12,5" into 125 and "1e" into nothing).
//
// Accepted: an optional sign, digits with at most one decimal mark, an optional exponent with
// digits ("1e-3", "2.5E4"). The decimal mark is the point or the user's locale's own (the comma
// in de-DE, fr-FR, ...). Digit grouping is refused: "1,250" in en-US could mean 1.25 to a
// colleague in Berlin, and a stage move must not depend on who typed it; so where the comma is
// the decimal mark, a point followed by groups of three digits ("1.250", a German reader's
// 1250) is refused as ambiguous, not read as 1.25. A number too small to tell from 0 ("1e-400")
// or too large for a double is refused, never sent as 0 or infinity.

export type Parsed = { ok: true; value: number | undefined } | { ok: false; reason: string };

/// The locale's decimal mark ("." or ",").
export function localeDecimal(locale?: string): string {
  try {
    const part = new Intl.NumberFormat(locale).formatToParts(1.5).find((p) => p.type === "decimal");
    return part?.value ?? ".";
  } catch {
    return ".";
  }
}

/// Parses `text`; blank is `undefined` (the field was left empty).
export function parseDecimal(text: string, decimal = "."): Parsed {
  const t = text.trim().replace(/\u2212/g, "-");
  if (t === "") return { ok: true, value: undefined };
  if (decimal === "," && /^[+-]?\d{1,3}(\.\d{3})+$/.test(t)) {
    return { ok: false, reason: `"${t}" is ambiguous here: the point groups thousands in this locale; write ${t.replace(/\./g, "")}${t.split(".").length === 2 ? ` or ${t.replace(".", ",")}` : ""}` };
  }
  const marks = decimal === "," ? "[.,]" : "[.]";
  const re = new RegExp(`^[+-]?(\\d+(${marks}\\d*)?|${marks}\\d+)([eE][+-]?\\d+)?$`);
  if (!re.test(t)) {
    if (decimal !== "," && /^[+-]?\d*,\d+$/.test(t)) {
      return { ok: false, reason: `"${t}" is not a number here: write decimals with a point, and no digit grouping` };
    }
    if (/[eE][+-]?$/.test(t)) return { ok: false, reason: `"${t}" is not a number: the exponent has no digits` };
    return { ok: false, reason: `"${t}" is not a number` };
  }
  const v = Number(t.replace(",", "."));
  if (!Number.isFinite(v)) return { ok: false, reason: `"${t}" is too large` };
  if (v === 0 && /[1-9]/.test(t.split(/[eE]/)[0]!)) return { ok: false, reason: `"${t}" is too small to tell from 0` };
  return { ok: true, value: v };
}

/// A bound in a message and beside its field (one spelling for both): as written for the
/// ordinary ones, in exponent form past 1e6 or below 1e-3 (never 309 digits), with a true minus.
export function bound(v: number): string {
  const a = Math.abs(v);
  return (a !== 0 && (a >= 1e6 || a < 1e-3) ? v.toExponential().replace("e+", "e") : String(v)).replace(/-/g, "−");
}

/// What one form field must hold.
export interface FieldSpec {
  /// The input's element id.
  id: string;
  /// The request field it fills.
  key: string;
  /// How the operator knows it ("Stage x (µm)").
  label: string;
  integer?: boolean;
  min?: number;
  /// An exclusive minimum (λ > 0).
  above?: number;
  max?: number;
  /// Extra rule, e.g. the median window's oddness: a message when broken.
  check?: (v: number) => string | null;
}

export interface FieldError {
  id: string;
  label: string;
  reason: string;
}

/// Reads every field: the request body when all parse and satisfy their specs, else every
/// field's error (the caller outlines them and sends nothing).
export function readFields(
  specs: readonly FieldSpec[],
  value: (id: string) => string,
  decimal = ".",
): { ok: true; body: Record<string, number> } | { ok: false; errors: FieldError[] } {
  const body: Record<string, number> = {};
  const errors: FieldError[] = [];
  for (const s of specs) {
    const p = parseDecimal(value(s.id), decimal);
    if (!p.ok) {
      errors.push({ id: s.id, label: s.label, reason: p.reason });
      continue;
    }
    if (p.value === undefined) continue;
    const v = p.value;
    let reason: string | null = null;
    const range = (): string =>
      s.above !== undefined
        ? `must be greater than ${bound(s.above)}${s.max !== undefined ? ` and at most ${bound(s.max)}` : ""}`
        : s.min !== undefined && s.max !== undefined
          ? `must be ${bound(s.min)} to ${bound(s.max)}`
          : s.min !== undefined
            ? `must be at least ${bound(s.min)}`
            : `must be at most ${bound(s.max!)}`;
    if (s.integer && !Number.isInteger(v)) reason = "must be a whole number";
    else if (s.above !== undefined && !(v > s.above)) reason = range();
    else if (s.min !== undefined && v < s.min) reason = range();
    else if (s.max !== undefined && v > s.max) reason = range();
    else if (s.check) reason = s.check(v);
    if (reason) errors.push({ id: s.id, label: s.label, reason });
    else body[s.key] = v;
  }
  return errors.length ? { ok: false, errors } : { ok: true, body };
}

/// The median window's rule, as the server has it: 0 or 1 (none), or odd from 3 to 9.
export function medianRule(v: number): string | null {
  return v === 0 || v === 1 || (v % 2 === 1 && v >= 3 && v <= 9) ? null : "must be 0 (none) or odd: 3, 5, 7 or 9";
}
