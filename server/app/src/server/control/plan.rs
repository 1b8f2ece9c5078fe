//! Plans: steps (visits of stored targets, moves, waits) run in order, `repeat` times, on the
//! control thread.
//!
//! [`judge`] checks a request's shape (the handler calls it, so that a bad field is named
//! whatever the lab is doing); [`Thread::run_plan`] checks what needs the lab (the targets
//! exist, absolute moves lie in the travel, each visit's servo settings resolve), records the
//! plan, answers with its id and runs it. Each visit is a run recorded as any other and linked
//! to the plan (pass, step); the progress is recorded and streamed after every step. A stop
//! (of the plan, or of its run) ends the plan after the current run's step, a halt at once, a
//! failed step ends it unless `on_failure` is "continue"; the stage is left stopped.

use super::command::{Action, ActivePlan, Asked, CommandError, MoveOrder, Plan, Reply, Step, answer_busy};
use super::run::{RunEnded, RunOrder};
use super::thread::{Thread, armed, stage_error};
use crate::config::ranges::{DWELL_S, MOVE, PLAN_REPEAT, PLAN_STEPS, PLAN_TOTAL_STEPS};
use crate::config::{ConfigError, Method, PoseUmDeg};
use crate::server::protocol::{PlanInfo, PlanRequest, PlanState, RunState};
use crate::server::store::{RunLink, StoreMsg, targets};
use std::cell::Cell;
use std::sync::mpsc::RecvTimeoutError;
use std::time::{Duration, Instant};

fn bad(field: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError { field: field.into(), message: message.into() }
}

/// Checks the request's shape: ranges, names, one action per step. Top-level numbers first,
/// then the steps in order, so that the first bad field is the one named.
pub fn judge(req: &PlanRequest) -> Result<Plan, ConfigError> {
    let repeat = PLAN_REPEAT.check_int(req.repeat.unwrap_or(1), "repeat")?;
    if req.steps.is_empty() || req.steps.len() as f64 > PLAN_STEPS.max {
        return Err(bad("steps", format!("{} steps: a plan has {}", req.steps.len(), PLAN_STEPS.describe())));
    }
    if req.steps.len() as u64 * repeat as u64 > PLAN_TOTAL_STEPS as u64 {
        return Err(bad(
            "repeat",
            format!(
                "{} steps × {repeat} passes is more than the {PLAN_TOTAL_STEPS} steps a plan may run",
                req.steps.len()
            ),
        ));
    }
    let continue_on_failure = match req.on_failure.as_deref() {
        None | Some("stop") => false,
        Some("continue") => true,
        Some(o) => return Err(bad("on_failure", format!("must be \"stop\" or \"continue\" (got {o:?})"))),
    };
    if let Some(n) = &req.name {
        if n.chars().count() > 200 {
            return Err(bad("name", "at most 200 characters"));
        }
    }
    let mut steps = Vec::with_capacity(req.steps.len());
    for (i, s) in req.steps.iter().enumerate() {
        let f = |name: &str| format!("steps[{i}].{name}");
        let dwell_s = DWELL_S.check(s.dwell_s.unwrap_or(0.0), &f("dwell_s"))?;
        let action = match (&s.target, &s.move_to) {
            (Some(_), Some(_)) => return Err(bad(format!("steps[{i}]"), "a step visits a target or moves, not both")),
            (Some(t), None) => {
                if !targets::valid_name(t) {
                    return Err(bad(f("target"), format!("{t:?} is not a target name")));
                }
                Action::Visit {
                    target: t.clone(),
                    approach: s.approach.unwrap_or(false),
                    servo: Box::new(s.servo.clone().unwrap_or_default()),
                }
            }
            (None, m) => {
                if s.approach.is_some() || s.servo.is_some() {
                    let which = if s.approach.is_some() { "approach" } else { "servo" };
                    return Err(bad(f(which), "only a target visit takes it"));
                }
                match m {
                    Some(m) => {
                        let vals = m.target.to_array();
                        let (mut to, mut given) = ([0.0; 6], [false; 6]);
                        for a in 0..6 {
                            if let Some(v) = vals[a] {
                                to[a] = MOVE[a].check(v, &f(&format!("move.{}", PoseUmDeg::FIELDS[a])))?;
                                given[a] = true;
                            }
                        }
                        if !given.iter().any(|g| *g) {
                            return Err(bad(f("move"), "name at least one axis (x_um ... rz_deg)"));
                        }
                        Action::Move { to: PoseUmDeg::from_array(to), relative: m.relative.unwrap_or(false), given }
                    }
                    None if dwell_s > 0.0 => Action::Wait,
                    None => {
                        return Err(bad(format!("steps[{i}]"), "an empty step: name a target, a move or a dwell_s"));
                    }
                }
            }
        };
        steps.push(Step { action, dwell_s });
    }
    Ok(Plan {
        name: req.name.clone(),
        steps,
        repeat,
        continue_on_failure,
        servo: req.servo.clone().unwrap_or_default(),
        request: req.clone(),
    })
}

/// How one step went.
struct StepEnd {
    ok: bool,
    detail: String,
}

fn say(e: &CommandError) -> String {
    match e {
        CommandError::Invalid { field, message } => format!("{field}: {message}"),
        CommandError::Busy(m)
        | CommandError::Precondition(m)
        | CommandError::NotFound(m)
        | CommandError::Unavailable(m)
        | CommandError::Storage(m)
        | CommandError::Halted(m) => m.clone(),
    }
}

impl Thread {
    /// What needs the lab: each target exists, each absolute move lies in the travel, each
    /// visit's settings resolve over the server's defaults (the plan's `servo`, then the step's).
    fn check_plan(&mut self, plan: &Plan) -> Result<(), CommandError> {
        let base = self.p.servo_defaults.overlay(&plan.servo);
        base.resolve(base.method_or(Method::Default), "servo.")?;
        let limits = self.p.stage.limits();
        for (i, s) in plan.steps.iter().enumerate() {
            match &s.action {
                Action::Visit { target, servo, .. } => {
                    let merged = base.overlay(servo);
                    let prefix = format!("steps[{i}].servo.");
                    merged
                        .resolve(merged.method_or(Method::Default), &prefix)
                        .and_then(|st| st.check_bench(&self.p.lab.believed, &prefix))?;
                    if self.with_reader(|c| targets::get(c, target))?.is_none() {
                        return Err(CommandError::Invalid {
                            field: format!("steps[{i}].target"),
                            message: format!("no target named {target:?} (GET /api/targets lists them)"),
                        });
                    }
                }
                Action::Move { to, relative: false, given } => {
                    let si = to.to_pose().to_array();
                    for a in (0..6).filter(|a| given[*a]) {
                        if si[a] < limits.min[a] || si[a] > limits.max[a] {
                            let edge =
                                |q: [f64; 6]| PoseUmDeg::from_pose(&photoservo_core::Pose::from_array(q)).to_array()[a];
                            return Err(CommandError::Invalid {
                                field: format!("steps[{i}].move.{}", PoseUmDeg::FIELDS[a]),
                                message: format!(
                                    "outside the stage's travel ({} to {})",
                                    edge(limits.min),
                                    edge(limits.max)
                                ),
                            });
                        }
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Checks, records and runs a plan; answers with its id once it is recorded.
    pub(super) fn run_plan(&mut self, plan: Plan, epoch: u64, reply: Reply<i64>) {
        if let Err(e) = self.check_plan(&plan) {
            let _ = reply.send(Err(e));
            return;
        }
        if let Err(e) = crate::server::store::check_free_space(&self.p.data_dir, self.p.min_free_bytes) {
            let _ = reply.send(Err(CommandError::Storage(e)));
            return;
        }
        let steps = plan.steps.len() as u32;
        let mut info = PlanInfo {
            id: 0,
            name: plan.name.clone(),
            state: PlanState::Running,
            detail: "started".into(),
            steps,
            repeat: plan.repeat,
            pass: 0,
            step: 0,
            done: 0,
            total: steps * plan.repeat,
            failed: 0,
            run_id: None,
        };
        let (tx, rx) = std::sync::mpsc::channel();
        let msg = StoreMsg::CreatePlan { request: Box::new(plan.request.clone()), info: info.clone(), reply: tx };
        info.id = match self.p.store.send(msg).ok().and_then(|_| rx.recv().ok()) {
            Some(Ok(id)) => id,
            Some(Err(e)) => {
                let _ = reply.send(Err(CommandError::Storage(e)));
                return;
            }
            None => {
                let _ = reply.send(Err(CommandError::Unavailable("the run store is gone".into())));
                return;
            }
        };
        let _ = reply.send(Ok(info.id));
        self.plan = Some(ActivePlan { id: info.id, targets: plan.targets(), stop: Cell::new(false) });
        self.p.state.send_modify(|s| s.plan = Some(info.clone()));
        let (state, detail) = self.passes(&plan, &mut info, epoch);
        if state != PlanState::Completed {
            // Left stopped, whatever the last step was doing (a halted stage is stopped already).
            let _ = self.p.stage.stop();
        }
        info.state = state;
        info.detail = detail;
        let _ = self.p.store.send(StoreMsg::PlanProgress(info.clone()));
        self.plan = None;
        self.p.state.send_modify(|s| {
            s.plan = None;
            s.last_plan = Some(info);
        });
        self.publish_stage();
    }

    /// The passes over the steps; returns how the plan ended.
    fn passes(&mut self, plan: &Plan, info: &mut PlanInfo, epoch: u64) -> (PlanState, String) {
        for pass in 1..=plan.repeat {
            for (i, step) in plan.steps.iter().enumerate() {
                if let Some(end) = self.interrupted(epoch) {
                    return end;
                }
                (info.pass, info.step) = (pass, i as u32 + 1);
                let end = self.step(plan, step, i, info, epoch);
                // A step a stop or a halt cut short is neither done nor failed.
                if let Some(end) = self.interrupted(epoch) {
                    return end;
                }
                info.done += 1;
                if !end.ok {
                    info.failed += 1;
                }
                info.detail = format!("pass {pass}, step {}: {}", i + 1, end.detail);
                self.progress(info);
                if !end.ok && !plan.continue_on_failure {
                    return (PlanState::Failed, format!("pass {pass}, step {} failed: {}", i + 1, end.detail));
                }
                self.wait(step.dwell_s, epoch);
            }
        }
        let detail = match info.failed {
            0 => format!("{} steps done", info.done),
            n => format!("{} steps done, {n} failed", info.done),
        };
        (PlanState::Completed, detail)
    }

    /// Why the plan must end now, if it must: a halt since it was requested, a stop, the server
    /// shutting down.
    fn interrupted(&mut self, epoch: u64) -> Option<(PlanState, String)> {
        if self.shutting_down || self.p.halt.shutting_down() {
            return Some((PlanState::Stopped, "stopped: the server shut down".into()));
        }
        if armed(&self.p.halt, epoch).is_err() {
            return Some((PlanState::Stopped, "halted by the operator".into()));
        }
        if self.shutting_down {
            return Some((PlanState::Stopped, "stopped: the server shut down".into()));
        }
        if self.plan.as_ref().is_some_and(|p| p.stop.get()) {
            return Some((PlanState::Stopped, "stopped by the operator".into()));
        }
        None
    }

    fn progress(&mut self, info: &PlanInfo) {
        let _ = self.p.store.send(StoreMsg::PlanProgress(info.clone()));
        self.p.state.send_modify(|s| s.plan = Some(info.clone()));
    }

    fn step(&mut self, plan: &Plan, step: &Step, i: usize, info: &mut PlanInfo, epoch: u64) -> StepEnd {
        let settle = Duration::from_secs_f64(self.p.lab.settle_timeout_s);
        let failed = |e: CommandError| StepEnd { ok: false, detail: say(&e) };
        match &step.action {
            Action::Visit { target, approach, servo } => {
                if *approach {
                    let pose = match self.with_reader(|c| targets::get(c, target)) {
                        Ok(Some(t)) => t.pose,
                        Ok(None) => return StepEnd { ok: false, detail: format!("no target named {target:?}") },
                        Err(e) => return failed(e),
                    };
                    let moved =
                        self.do_move(MoveOrder { target: pose, relative: false, given: [true; 6] }).and_then(|_| {
                            let _ = armed(&self.p.halt, epoch);
                            self.p.stage.wait_settled(settle).map_err(stage_error)
                        });
                    if let Err(e) = moved {
                        return StepEnd { ok: false, detail: format!("the approach to {target:?}: {}", say(&e)) };
                    }
                }
                let order = RunOrder {
                    request: plan.servo.overlay(servo),
                    link: RunLink {
                        target: Some(target.clone()),
                        plan_id: Some(info.id),
                        pass: Some(info.pass),
                        step: Some(info.step),
                    },
                    target_field: format!("steps[{i}].target"),
                };
                let prepared = match self.prepare_run(&order) {
                    Ok(p) => p,
                    Err(e) => return failed(e),
                };
                info.run_id = Some(prepared.id());
                info.detail = format!("pass {}, step {}: run {} to {target:?}", info.pass, info.step, prepared.id());
                self.progress(info);
                let RunEnded { id, state, detail, .. } = self.go(prepared);
                StepEnd {
                    ok: state == RunState::Converged,
                    detail: format!("run {id} to {target:?} {state}: {detail}"),
                }
            }
            Action::Move { to, relative, given } => {
                let moved = self.do_move(MoveOrder { target: *to, relative: *relative, given: *given }).and_then(|m| {
                    self.p.stage.wait_settled(settle).map_err(stage_error)?;
                    Ok(m)
                });
                match moved {
                    Ok(m) => StepEnd { ok: true, detail: format!("moved (move {})", m.number) },
                    Err(e) => failed(e),
                }
            }
            Action::Wait => StepEnd { ok: true, detail: format!("waited {} s", step.dwell_s) },
        }
    }

    /// Waits `seconds` with the stage at rest, answering commands (at least once, so that a
    /// stop reaches a plan of moves): a stop, a halt or the shutdown end the wait.
    fn wait(&mut self, seconds: f64, epoch: u64) {
        let _ = armed(&self.p.halt, epoch);
        let end = Instant::now() + Duration::from_secs_f64(seconds);
        loop {
            let left = end.saturating_duration_since(Instant::now()).min(Duration::from_millis(50));
            match self.rx.recv_timeout(left) {
                Ok(cmd) => match answer_busy(cmd, None, self.plan.as_ref(), &mut |name, in_use| {
                    super::targets::delete(&self.p.store, name, in_use)
                }) {
                    Asked::Nothing => continue,
                    Asked::Stop => return,
                    Asked::Shutdown => {
                        self.shutting_down = true;
                        return;
                    }
                },
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    self.shutting_down = true;
                    return;
                }
            }
            if self.p.halt.halted() || Instant::now() >= end {
                return;
            }
            self.publish_stage();
        }
    }
}
