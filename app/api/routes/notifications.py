"""The settings page's notifications: which channels are set (their secrets masked), what is sent,
and a test sent to each (app/api/notify.py)."""
from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, Field

from app.api.deps import OperatorDep, SettingsDep
from app.api.notify import channels_shown
from app.config import NOTIFY_EVENTS

router = APIRouter(tags=["notifications"])


class DeliveryPublic(BaseModel):
    event: str
    event_id: str
    delivered: bool
    reason: str | None = Field(description='why it was not delivered: "connection refused", "HTTP 404", '
                               '"deadline 10 s exceeded", ...')
    tries: int
    took_s: float
    at: str


class ChannelPublic(BaseModel):
    service: str = Field(description='"ntfy", "Telegram", "JSON webhook", ...')
    url: str = Field(description="the URL with every token, topic, password and path part masked")
    source: str = Field(description="the setting that names it: DBAP_NOTIFY (apprise) or DBAP_NOTIFY_URL")
    last: DeliveryPublic | None = Field(None, description="its latest delivery since the server started")


class NotificationsPublic(BaseModel):
    channels: list[ChannelPublic]
    events: list[str] = Field(description="what is sent (DBAP_NOTIFY_EVENTS)")
    known_events: list[str]
    deadline_s: float = Field(description="a delivery's total deadline, retries included")
    stuck_s: float = Field(description="a running run quiet this long is notified as stuck (0: never)")
    sent: int = Field(description="deliveries that arrived since the server started")
    failed: int


def _shown(request: Request, settings: SettingsDep) -> NotificationsPublic:
    notifier = request.app.state.notifier
    wanted = {e.strip() for e in settings.notify_events.split(",")}
    return NotificationsPublic(
        channels=[ChannelPublic(**c) for c in channels_shown(notifier)],
        events=[e for e in NOTIFY_EVENTS if e in wanted], known_events=list(NOTIFY_EVENTS),
        deadline_s=settings.notify_deadline_s, stuck_s=settings.notify_stuck_s,
        sent=notifier.sent if notifier else 0, failed=notifier.failed if notifier else 0)


@router.get("/notifications", response_model=NotificationsPublic)
def notifications(request: Request, settings: SettingsDep) -> NotificationsPublic:
    """The notification channels set (DBAP_NOTIFY, DBAP_NOTIFY_URL), masked, with each one's latest delivery."""
    return _shown(request, settings)


@router.post("/notifications/test", response_model=NotificationsPublic)
async def send_test(request: Request, settings: SettingsDep, operator: OperatorDep) -> NotificationsPublic:
    """Send a test notification to every channel now; answers once each has been delivered or has
    failed (within the delivery deadline), with how it went in each channel's `last`."""
    notifier = request.app.state.notifier
    if notifier is not None:
        await run_in_threadpool(notifier.test, operator, settings.dashboard_url)
    return _shown(request, settings)
