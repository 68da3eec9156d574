"""What the browser UI needs to know about this server (e.g. where the viser 3D view is) and who signs in."""
from __future__ import annotations

from importlib.metadata import version

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import RedirectResponse

from app.api.deps import OperatorDep, RunId, SessionDep, SettingsDep, stored_run
from app.api.schemas import Estimates, Message, Operator, PresetCost, PresetFacts, ServerInfo
from app.runs.phases import measured_costs
from core.presets import PRESETS
from storage import runs as run_store

router = APIRouter(tags=["info"])
ESTIMATE_RUNS = 100  # the newest finished runs the estimates look through


@router.get("/info", response_model=ServerInfo)
def info(request: Request, settings: SettingsDep) -> ServerInfo:
    viewer = request.app.state.viewer
    port = viewer.port if viewer is not None else settings.viser_port
    return ServerInfo(version=version("dbap"), viser=viewer is not None, viser_port=port,
                      viser_url=settings.viser_address(port), max_concurrent_runs=settings.max_concurrent_runs,
                      max_concurrent_runs_reason=settings.concurrency_reason,
                      presets={name: PresetFacts(eval_every=p.eval_every, max_high_level_steps=p.max_high_level_steps)
                               for name, p in PRESETS.items()})


@router.get("/estimates", response_model=Estimates)
def estimates(session: SessionDep) -> Estimates:
    """What each preset's demos and pretraining took on this machine (the new-run form's cost), from
    the newest finished runs (app/runs/phases.py `measured_costs`)."""
    runs, _ = run_store.list_runs(session, offset=0, limit=ESTIMATE_RUNS, status="finished")
    return Estimates(presets={preset: PresetCost(**cost) for preset, cost in measured_costs(runs).items()})


@router.get("/me", response_model=Operator, responses={401: {"model": Message, "description": "no valid token"}})
def me(operator: OperatorDep) -> Operator:
    """Who the bearer token signs in (the page's header shows "signed in as NAME"); 401 if it signs in no one."""
    return Operator(name=operator)


@router.get("/runs/{run_id}/view", response_class=RedirectResponse, status_code=307,
            responses={307: {"description": "to a viser 3D view that opens showing this run"},
                       404: {"model": Message, "description": "unknown run, or the 3D view is off"}})
def view_run(run_id: RunId, request: Request, session: SessionDep, settings: SettingsDep) -> RedirectResponse:
    """The web UI's "3D view" link: redirects to the configured address (`DBAP_VISER_URL`, never to a
    host the request named) of a 3D view that opens on this run. Only the tab that follows it shows
    the run; no other viewer changes. A run with no scene (queued, starting, ended) says so there,
    and a starting run appears once its worker practises."""
    stored_run(session, run_id)
    viewer = request.app.state.viewer
    if viewer is None:
        raise HTTPException(404, "the 3D view is off on this server (started with --no-viser)")
    return RedirectResponse(viewer.link(settings.viser_address(viewer.port), viewer.run_path(str(run_id))),
                            status_code=307)
