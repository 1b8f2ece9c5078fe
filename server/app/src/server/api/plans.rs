//! Stored targets (named desired images) and plans (series of runs that visit them): their
//! REST handlers, on the same `ask` and `db` as the rest of [`super`].

use super::{ListQuery, acquisition, db, list_query, parse_id_of, png};
use crate::server::control::TargetCapture;
use crate::server::http::{ApiError, Body};
use crate::server::protocol::{Created, Deleted, PlanList, PlanRequest, Stopping, TargetList, TargetRequest};
use crate::server::state::AppState;
use crate::server::store;
use axum::extract::{Path, Query, State};
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};

/// `POST /api/targets`: a desired image captured at the current pose, kept under its name.
pub async fn create_target(State(st): State<AppState>, Body(req): Body<TargetRequest>) -> Result<Response, ApiError> {
    let a = acquisition(&st, req.frames, req.median_window, req.gaussian_sigma, req.accuracy)?;
    let name = match req.name {
        Some(n) if store::targets::valid_name(&n) => n,
        Some(n) => {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "name",
                format!(
                    "{n:?} is not a target name: 1 to {} letters, digits, '.', '_' or '-', starting with a letter or digit",
                    store::targets::NAME_MAX
                ),
            ));
        }
        None => return Err(ApiError::field(StatusCode::UNPROCESSABLE_ENTITY, "name", "a target needs a name")),
    };
    let request = TargetCapture { name, acquisition: a, replace: req.replace.unwrap_or(false) };
    let info = st.control.capture_target(request).await?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/api/targets/{}", info.name))], axum::Json(info))
        .into_response())
}

pub async fn list_targets(State(st): State<AppState>) -> Result<Response, ApiError> {
    let targets = db(&st, |c| Ok(store::targets::list(c)?)).await?;
    Ok(axum::Json(TargetList { targets }).into_response())
}

fn no_target(name: &str) -> ApiError {
    ApiError::not_found(format!("no target {name:?} (GET /api/targets lists them)"))
}

pub async fn get_target(State(st): State<AppState>, Path(name): Path<String>) -> Result<Response, ApiError> {
    let n = name.clone();
    let t = db(&st, move |c| Ok(store::targets::get(c, &n)?)).await?;
    t.map(|t| axum::Json(t).into_response()).ok_or_else(|| no_target(&name))
}

pub async fn target_image(State(st): State<AppState>, Path(name): Path<String>) -> Result<Response, ApiError> {
    let n = name.clone();
    let img = db(&st, move |c| Ok(store::targets::png(c, &n)?)).await?;
    img.map(png).ok_or_else(|| no_target(&name))
}

pub async fn delete_target(State(st): State<AppState>, Path(name): Path<String>) -> Result<Response, ApiError> {
    if !store::targets::valid_name(&name) {
        return Err(no_target(&name));
    }
    let n = name.clone();
    st.control.delete_target(n).await?;
    Ok(axum::Json(Deleted { deleted: name }).into_response())
}

/// `POST /api/plans`: judged here (the shape), then by the control thread (what needs the lab).
pub async fn start_plan(State(st): State<AppState>, Body(req): Body<PlanRequest>) -> Result<Response, ApiError> {
    let plan = crate::server::control::plan::judge(&req)?;
    let id = st.control.start_plan(plan).await?;
    Ok((StatusCode::CREATED, [(header::LOCATION, format!("/api/plans/{id}"))], axum::Json(Created { id }))
        .into_response())
}

pub async fn list_plans(
    State(st): State<AppState>,
    q: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let (limit, before) = list_query(q)?;
    let plans = db(&st, move |c| Ok(store::plans::list(c, limit, before)?)).await?;
    let next_before = if plans.len() == limit as usize { plans.last().map(|r| r.id) } else { None };
    Ok(axum::Json(PlanList { plans, next_before }).into_response())
}

pub async fn get_plan(State(st): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let id = parse_id_of(&id, "plan")?;
    let plan =
        db(&st, move |c| store::plans::get(c, id)?.ok_or_else(|| ApiError::not_found(format!("no plan {id}")))).await?;
    Ok(axum::Json(plan).into_response())
}

pub async fn stop_plan(State(st): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let id = parse_id_of(&id, "plan")?;
    let exists = db(&st, move |c| Ok(store::plans::get(c, id)?.is_some())).await?;
    if !exists {
        return Err(ApiError::not_found(format!("no plan {id}")));
    }
    st.control.stop_plan(id).await?;
    Ok(axum::Json(Stopping { id, stopping: true }).into_response())
}

/// `GET /api/plans/{id}/summary` (JSON) and `.../summary.csv`.
pub async fn plan_summary(State(st): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    summary(st, id, false).await
}

pub async fn plan_summary_csv(State(st): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    summary(st, id, true).await
}

async fn summary(st: AppState, id: String, csv: bool) -> Result<Response, ApiError> {
    let id = parse_id_of(&id, "plan")?;
    let s = db(&st, move |c| store::plans::summary(c, id)?.ok_or_else(|| ApiError::not_found(format!("no plan {id}"))))
        .await?;
    if !csv {
        return Ok(axum::Json(s).into_response());
    }
    Ok((
        [
            (header::CONTENT_TYPE, "text/csv; charset=utf-8"),
            (header::CONTENT_DISPOSITION, "attachment; filename=\"summary.csv\""),
        ],
        store::plans::summary_csv(&s),
    )
        .into_response())
}
