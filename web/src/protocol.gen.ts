// Generated from the Rust protocol types (server/app/src/server/protocol.rs) by
// `photoservo protocol-ts`. Do not edit: a test fails when this file is stale.

export type BoundUmDeg = { rx_deg?: number | null; ry_deg?: number | null; rz_deg?: number | null; x_um?: number | null; y_um?: number | null; z_um?: number | null; };
export type Controller = { read_at: number; status: Array<ControllerStatus>; version: Array<string>; };
export type ControllerStatus = { name: string; value: string; };
export type DesiredInfo = { captured_at: number; frames: number; gaussian_sigma?: number | null; median_window?: number | null; pose: PoseUmDeg; precision_bound?: BoundUmDeg | null; };
export type Limits = { max: PoseUmDeg; min: PoseUmDeg; resolution: PoseUmDeg; };
export type PointMm = { x_mm: number; y_mm: number; z_mm: number; };
export type PoseUmDeg = { rx_deg?: number; ry_deg?: number; rz_deg?: number; x_um?: number; y_um?: number; z_um?: number; };
export type RunInfo = { id: number; iteration: number; method: string; state: string; };
export type RunRecord = { created_at: number; desired_pose?: PoseUmDeg | null; detail?: string | null; ended_at?: number | null; final_error?: PoseUmDeg | null; id: number; initial_pose?: PoseUmDeg | null; iterations: number; method: string; ms_per_iteration_median?: number | null; params: unknown; precision_bound?: BoundUmDeg | null; result?: unknown; state: string; };
export type TelemetryMsg = { compute_ms: number; cost: number; image_error_rms: number; iteration: number; level: number; motion_px: number; mu: number; object_camera: PointMm; pose: PoseUmDeg; pose_error: PoseUmDeg; precision_bound: BoundUmDeg; run_id: number; t_s: number; t_unix: number; total_ms: number; velocity: VelocityUmDeg; };
export type Topic = "telemetry" | "runs" | "stage" | "images";
export type VelocityUmDeg = { rx_deg_s: number; ry_deg_s: number; rz_deg_s: number; x_um_s: number; y_um_s: number; z_um_s: number; };
export type ServerMessage = { image_header: string; image_rate_hz: number; type: "hello"; version: string; } | TelemetryMsg & { type: "telemetry"; } | { detail: string; run_id: number; state: string; type: "run"; } | { motion?: string | null; moves: number; pose?: PoseUmDeg | null; run?: RunInfo | null; type: "stage"; } | { skipped: number; type: "lagged"; } | { error: string; type: "error"; } | { topics: Array<Topic>; type: "subscribed"; };
export type ClientMessage = { subscribe: Array<Topic>; };
export type StateResponse = { access?: string | null; calibration?: unknown; controller?: Controller | null; desired?: DesiredInfo | null; last_run?: RunInfo | null; limits?: Limits | null; motion?: string | null; moves?: number; noise?: unknown; pose?: PoseUmDeg | null; precision_bound?: BoundUmDeg | null; run?: RunInfo | null; };
export type RunList = { next_before?: number | null; runs: Array<RunRecord>; };
export type TelemetryList = { run?: RunRecord | null; run_id: number; telemetry: Array<ServerMessage>; };
export type MoveRequest = { relative?: boolean | null; rx_deg?: number | null; ry_deg?: number | null; rz_deg?: number | null; x_um?: number | null; y_um?: number | null; z_um?: number | null; };
export type MoveResponse = { move: number; target: PoseUmDeg; };
export type DesiredRequest = { frames?: number | null; gaussian_sigma?: number | null; median_window?: number | null; };
export type RunRequest = { allowed_box?: PoseUmDeg | null; border_px?: number | null; bound_factor?: number | null; coarse_blur_sigma?: number | null; consecutive?: number | null; cost_threshold?: number | null; damping?: string | null; defocus?: boolean | null; depth?: string | null; desired_frames?: number | null; frames?: number | null; frames_fine?: number | null; gaussian_sigma?: number | null; global_steps?: number | null; gradient?: string | null; lambda?: number | null; law?: string | null; level_max_iterations?: number | null; level_switch_px?: number | null; matrix?: string | null; max_iterations?: number | null; max_step?: PoseUmDeg | null; median_window?: number | null; method?: string | null; mu?: number | null; mu_adaptive?: boolean | null; mu_final?: number | null; mu_switch_after?: number | null; noise_sigma?: number | null; period_s?: number | null; photometric?: boolean | null; pyramid_levels?: number | null; rising_iterations?: number | null; robust?: boolean | null; step_threshold?: PoseUmDeg | null; };
