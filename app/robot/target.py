"""Which robot a run practises on, as the server resolves it from its own settings (never from a
request): a plain value that crosses to the run's worker (app/runs/messages.py)."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class RobotTarget:
    name: str  # the operator's name for it (RunConfig.robot)
    address: str  # host:port of its robot server (`dbap robot serve`)
    token: str = field(repr=False)  # the robot token, sent on every call
