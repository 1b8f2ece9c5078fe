// Axes, units and conversions at the dashboard's edge. The server speaks µm and degrees with
// the unit in every field name; the trajectory is in mm.
import type { PoseUmDeg, VelocityUmDeg, BoundUmDeg } from "./protocol.gen";

export const AXES = ["x", "y", "z", "rx", "ry", "rz"] as const;
export type Axis = (typeof AXES)[number];
export const POSE_FIELDS = ["x_um", "y_um", "z_um", "rx_deg", "ry_deg", "rz_deg"] as const;
export type PoseField = (typeof POSE_FIELDS)[number];
export const VELOCITY_FIELDS = ["x_um_s", "y_um_s", "z_um_s", "rx_deg_s", "ry_deg_s", "rz_deg_s"] as const;

/// The unit of axis i (0..5): µm for translations, degrees for rotations.
export function unitOf(i: number): string {
  return i < 3 ? "µm" : "°";
}

/// A pose as six numbers in field order; absent fields are 0.
export function poseArray(p: PoseUmDeg | null | undefined): number[] {
  return POSE_FIELDS.map((f) => p?.[f] ?? 0);
}

export function velocityArray(v: VelocityUmDeg): number[] {
  return VELOCITY_FIELDS.map((f) => v[f]);
}

/// A bound as six numbers; unobservable (null) axes are NaN.
export function boundArray(b: BoundUmDeg | null | undefined): number[] {
  return POSE_FIELDS.map((f) => {
    const v = b?.[f];
    return v === null || v === undefined ? Number.NaN : v;
  });
}

export function poseFromArray(a: readonly number[]): PoseUmDeg {
  const p: PoseUmDeg = {};
  POSE_FIELDS.forEach((f, i) => {
    p[f] = a[i] ?? 0;
  });
  return p;
}

export const mmFromUm = (um: number): number => um / 1000;
export const umFromMm = (mm: number): number => mm * 1000;
export const radFromDeg = (deg: number): number => (deg * Math.PI) / 180;
export const degFromRad = (rad: number): number => (rad * 180) / Math.PI;
