"""Robots: the ones this server's settings declare (a run names one; its address never comes from a
request), and a robot run's faults."""
from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel, Field

from app.api.deps import Limit, Offset, RunId, SessionDep, SettingsDep, stored_run
from app.api.schemas import Message, Page, RobotFaultPublic
from storage import faults

router = APIRouter(tags=["robots"], responses={404: {"model": Message}})


class RobotPublic(BaseModel):
    name: str = Field(description="what a run's `robot` names")
    address: str = Field(description="host:port of its robot server")


@router.get("/robots", response_model=list[RobotPublic])
def list_robots(settings: SettingsDep) -> list[RobotPublic]:
    """The robots runs may practise on (DBAP_ROBOTS), by name; tokens are never shown."""
    return [RobotPublic(name=name, address=robot.address) for name, robot in sorted(settings.robots.items())]


@router.get("/runs/{run_id}/faults", response_model=Page[RobotFaultPublic])
def run_faults(run_id: RunId, session: SessionDep, offset: Offset = 0, limit: Limit = 100) -> Page[RobotFaultPublic]:
    """The times the run's robot stopped answering or restarted, newest first, each with the practice
    episode it aborted and how long the run waited."""
    stored_run(session, run_id)
    rows, total = faults.list_faults(session, run_id, offset=offset, limit=limit)
    return Page(items=[RobotFaultPublic.model_validate(f) for f in rows], total=total)
