"""Telling an operator who is not looking: every reset or setup that falls due (and its
acknowledgement), and every time a run's robot stops answering (and comes back), is POSTed as JSON to
`DBAP_NOTIFY_URL`, e.g. a Slack incoming webhook or an ntfy topic.

    {"event": "reset_due", "run_id": 3, "reset_id": 7, "episode": 12, "reason": "scheduled: every 2 episodes",
     "acknowledged_by": null, "url": "http://127.0.0.1:8000/#/runs/3",
     "text": "Reset needed: run #3 waits after episode 12 (scheduled: every 2 episodes). http://127.0.0.1:8000/#/runs/3"}

`text` is one human-readable line, so a Slack-style incoming webhook shows it as it is. The bus hands
each message to `offer`, which only queues it: a thread of its own POSTs them in order, retrying a
failed POST (no answer, or a 5xx / 429) after 0.5, 1 and 2 s, so a slow or dead receiver never holds
a run, the API or the event stream. A notification that still fails is logged and dropped.
"""
from __future__ import annotations

import logging
import queue
import threading
from typing import Any

import httpx

from app.api.bus import Message

log = logging.getLogger(__name__)
EVENTS = ("reset_due", "reset_acknowledged", "robot_lost", "robot_back")
RETRY_DELAYS_S = (0.5, 1.0, 2.0)  # after the first try: four tries in about 3.5 s plus their timeouts
TIMEOUT_S = 5.0
QUEUE_LIMIT = 200  # notifications waiting to be sent; beyond, new ones are dropped (and logged)


def payload(event: str, item: dict[str, Any], dashboard_url: str) -> dict[str, Any]:
    """The JSON POSTed for one message of the bus: a reset or setup (`item` as the API shows a reset),
    or a robot fault (as the API shows a fault, with the robot's name)."""
    url = f"{dashboard_url.rstrip('/')}/#/runs/{item['run_id']}"
    if event in ("robot_lost", "robot_back"):
        robot = item.get("robot") or "the robot"
        since = str(item.get("started_at", ""))[11:16]
        text = (f"Robot {robot} unreachable since {since} UTC: run #{item['run_id']} waits, reconnecting "
                f"({item.get('reason')}). {url}" if event == "robot_lost" else
                f"Robot {robot} is back{' (restarted: a reset follows)' if item.get('restarted') else ''}: "
                f"run #{item['run_id']} goes on. {url}")
        return {"event": event, "run_id": item["run_id"], "fault_id": item.get("id"), "robot": item.get("robot"),
                "reason": item.get("reason"), "url": url, "text": text}
    why = f" ({item['reason']})" if item.get("reason") else ""
    setup = item.get("kind") == "setup"
    if event == "reset_due":
        text = (f"Setup needed: run #{item['run_id']} waits for the scene set to {item.get('target_label')}{why}. {url}"
                if setup else f"Reset needed: run #{item['run_id']} waits after episode {item['episode']}{why}. {url}")
    else:
        text = (f"{'Setup' if setup else 'Reset'} of run #{item['run_id']} after episode {item['episode']} "
                f"acknowledged by {item.get('acknowledged_by') or 'someone'}. {url}")
    return {"event": event, "run_id": item["run_id"], "reset_id": item["id"], "episode": item["episode"],
            "kind": item.get("kind", "reset"), "reason": item.get("reason"),
            "acknowledged_by": item.get("acknowledged_by"), "url": url, "text": text}


class Notifier:
    """POSTs the bus's reset messages to `url` from a thread of its own (`start`, `stop`)."""

    def __init__(self, url: str, dashboard_url: str, retry_delays_s: tuple[float, ...] = RETRY_DELAYS_S) -> None:
        self.url, self.dashboard_url, self.retry_delays_s = url, dashboard_url, retry_delays_s
        self.sent = 0  # notifications delivered (a 2xx answer)
        self._queue: queue.Queue[dict[str, Any] | None] = queue.Queue(QUEUE_LIMIT)
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    def offer(self, message: Message) -> None:
        """The bus's listener: queue a reset message's notification; never waits."""
        if message.event not in EVENTS:
            return
        try:
            self._queue.put_nowait(payload(message.event, message.data, self.dashboard_url))
        except queue.Full:
            log.warning("notification dropped: %d are waiting for %s", QUEUE_LIMIT, self.url)

    def start(self) -> None:
        self._thread = threading.Thread(target=self._send_all, name="notify", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop after the notification under way (those still queued are dropped at shutdown)."""
        self._stopping.set()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)

    def _send_all(self) -> None:
        with httpx.Client(timeout=TIMEOUT_S) as client:
            while (body := self._queue.get()) is not None and not self._stopping.is_set():
                self._send(client, body)

    def _send(self, client: httpx.Client, body: dict[str, Any]) -> None:
        for delay in (0.0, *self.retry_delays_s):
            if delay and self._stopping.wait(delay):
                return
            try:
                answer = client.post(self.url, json=body)
            except httpx.HTTPError as e:
                problem = str(e) or type(e).__name__
            else:
                if answer.is_success:
                    self.sent += 1
                    return
                problem = f"HTTP {answer.status_code}"
                if answer.status_code < 500 and answer.status_code != 429:
                    break  # the receiver refuses this notification: asking again will not help
            log.info("notification of %s for run %s to %s failed: %s", body["event"], body["run_id"], self.url, problem)
        log.warning("notification of %s for run %s not delivered to %s", body["event"], body["run_id"], self.url)
