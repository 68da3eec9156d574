"""What the browser UI needs to know about this server (e.g. where the viser 3D view is)."""
from __future__ import annotations

from importlib.metadata import version

from fastapi import APIRouter, Request

from app.api.deps import SettingsDep
from app.api.schemas import ServerInfo

router = APIRouter(tags=["info"])


@router.get("/info", response_model=ServerInfo)
def info(request: Request, settings: SettingsDep) -> ServerInfo:
    viewer = request.app.state.viewer
    return ServerInfo(version=version("dbap"), viser=viewer is not None,
                      viser_port=viewer.port if viewer is not None else settings.viser_port,
                      max_concurrent_runs=settings.max_concurrent_runs)
