"""Telling an operator who is not looking, on their phone or in their chat: only what needs a human.

Channels: every apprise URL in `DBAP_NOTIFY` (ntfy://topic, tgram://bot/chat, slack://…, discord://…,
mailto://…, matrix://…, json://host/path, ~100 more) gets a title and one line of text; the JSON
webhook `DBAP_NOTIFY_URL` gets a JSON body:

    {"event": "reset_due", "run_id": 3, "reset_id": 7, "episode": 12, "kind": "reset",
     "reason": "scheduled: every 2 episodes", "acknowledged_by": null, "url": "http://127.0.0.1:8000/#/runs/3",
     "text": "Reset needed: run #3 waits after episode 12 (scheduled: every 2 episodes). http://…/#/runs/3",
     "event_id": "reset_due:7"}

`event_id` is the same for every delivery of one event (a resumed run that asks again for the same
reset, a retry), so a receiver can drop duplicates. `text` is one readable line, so a Slack-style
incoming webhook shows it as it is.

What is sent (`DBAP_NOTIFY_EVENTS`, by default those that need a human): `reset_due` (a reset or a
setup of a run without auto_reset / auto_setup), `robot_lost` (the run's robot stopped answering),
`run_failed`, `run_stuck` (a running run published nothing for `DBAP_NOTIFY_STUCK_S`). On request
also `reset_acknowledged`, `robot_back`, `run_finished`, and `auto_resets` (the resets of auto_reset
runs too, which nobody has to do).

Delivery: the bus hands each message to `offer`, which decides and queues (a bounded queue per
channel; when it is full the notice is dropped and logged) and never waits. An asyncio loop in a
thread of its own delivers, up to `CONCURRENT` notices per channel at once, so one slow receiver
delays no other channel and few notices. Each delivery has a total deadline (`DBAP_NOTIFY_DEADLINE_S`,
10 s), retries included: at the deadline the connection is closed (an apprise delivery runs in a
child process, app/api/notify_apprise.py, which is killed). It is tried again only when it surely did
not arrive: no connection was made, or the receiver answered 5xx or 429; never after a read timeout,
when the receiver may have it. A notice not delivered is logged with why ("connection refused",
"HTTP 404", "deadline 10 s exceeded").
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx

from app.api.bus import Message
from app.config import HUMAN_EVENTS, NOTIFY_EVENTS, split_urls

log = logging.getLogger(__name__)
RETRY_DELAYS_S = (0.5, 1.0, 2.0)  # between tries, within the deadline
DEADLINE_S = 10.0
STUCK_S = 1800.0
CONCURRENT = 4  # deliveries under way at once per channel
QUEUE_LIMIT = 100  # notices waiting per channel; beyond, new ones are dropped (and logged)
PROGRESS_EVENTS = ("episode_ended", "evaluation", "checkpoint", "pretrained", "run_status", "reset_due",
                   "reset_acknowledged", "robot_back")  # a running run that publishes these is not stuck
APPRISE_CHILD = Path(__file__).with_name("notify_apprise.py")


def _mask_part(part: str) -> str:
    if "..." in part or "*" in part or len(part) <= 2:
        return part if "..." in part or "*" in part else "*" * len(part)
    return f"{part[0]}...{part[-1]}"


def _looks_like_host(netloc: str) -> bool:
    host = netloc.rsplit("@", 1)[-1]
    return host == "localhost" or "." in host or ":" in host or host.startswith("[")


def masked(url: str) -> str:
    """A notification URL as the settings page shows it: its scheme and host, every token, topic,
    password and path part masked (apprise's privacy form, query left out)."""
    try:
        import apprise

        plugin = apprise.Apprise.instantiate(url) if "://" in url and not url.startswith(("http://", "https://")) else None
        shown = plugin.url(privacy=True) if plugin else url
    except Exception:  # noqa: BLE001 (a URL apprise cannot read is still shown, masked)
        shown = url
    parts = urlsplit(shown)
    netloc = parts.netloc
    userinfo, _, host = netloc.rpartition("@")
    if userinfo:
        user, _, password = userinfo.partition(":")
        userinfo = f"{_mask_part(user)}{':****' if password else ''}@"
    if not _looks_like_host(host):
        host = _mask_part(host)  # ntfy://topic, tgram://token: no host, a secret
    path = "/".join(_mask_part(p) if p else p for p in parts.path.split("/"))
    return f"{parts.scheme}://{userinfo}{host}{path}"


def service_of(url: str) -> str:
    """The service a URL reaches, in words ("ntfy", "Telegram", "JSON webhook")."""
    if url.startswith(("http://", "https://")):
        return "JSON webhook"
    try:
        import apprise

        plugin = apprise.Apprise.instantiate(url)
    except Exception:  # noqa: BLE001
        plugin = None
    return str(getattr(plugin, "service_name", None) or url.split("://", 1)[0])


@dataclass(frozen=True)
class Notice:
    """One event to tell: `body` is the JSON webhook's; apprise gets `title` and `body['text']`."""

    event: str
    event_id: str
    run_id: int | None
    title: str
    body: dict[str, Any]


def payload(event: str, item: dict[str, Any], dashboard_url: str) -> dict[str, Any]:
    """The JSON POSTed for one message of the bus: a reset or setup (`item` as the API shows a reset),
    a robot fault (as the API shows a fault, with the robot's name), or a run (as the API shows it)."""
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
    if event in ("run_failed", "run_finished", "run_stuck"):
        name = f" ({item['name']})" if item.get("name") else ""
        text = {"run_failed": f"Run #{item['run_id']}{name} failed: {item.get('error') or 'no reason recorded'}. {url}",
                "run_finished": f"Run #{item['run_id']}{name} finished after {item.get('episodes')} episodes. {url}",
                "run_stuck": f"Run #{item['run_id']}{name} looks stuck: nothing new for "
                             f"{item.get('silent_s', 0) / 60:.0f} min ({item.get('phase')}, episode "
                             f"{item.get('episodes')}). {url}"}[event]
        return {"event": event, "run_id": item["run_id"], "status": item.get("status"), "phase": item.get("phase"),
                "episodes": item.get("episodes"), "error": item.get("error"), "url": url, "text": text}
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


TITLES = {"reset_due": "Reset needed", "reset_acknowledged": "Reset done", "robot_lost": "Robot unreachable",
          "robot_back": "Robot back", "run_failed": "Run failed", "run_finished": "Run finished",
          "run_stuck": "Run stuck", "test": "Test"}


@dataclass
class _Run:
    """What the notifier keeps of a run from its run_status messages."""

    auto_reset: bool = False
    auto_setup: bool = False
    status: str | None = None
    phase: str | None = None
    episodes: int = 0
    name: str | None = None
    moved_at: float = field(default_factory=time.monotonic)  # its last sign of progress
    stuck_told: bool = False


class Events:
    """Which bus messages become notices (`notice`), from what the notifier saw of each run; and
    which running runs have gone quiet for `stuck_s` (`stuck`). Thread-safe."""

    def __init__(self, wanted: tuple[str, ...], dashboard_url: str, stuck_s: float) -> None:
        self.wanted, self.dashboard_url, self.stuck_s = set(wanted), dashboard_url, stuck_s
        self._runs: dict[int, _Run] = {}
        self._lock = threading.Lock()

    def notice(self, message: Message) -> Notice | None:
        event, data = message.event, message.data
        run_id = data.get("run_id") if event != "run_status" else data.get("id")
        if not isinstance(run_id, int):
            return None
        with self._lock:
            if event == "run_deleted":
                self._runs.pop(run_id, None)
                return None
            run = self._runs.setdefault(run_id, _Run())
            if event in PROGRESS_EVENTS:
                run.moved_at, run.stuck_told = time.monotonic(), False
            if event == "run_status":
                return self._run_changed(run, run_id, data)
        if event in ("reset_due", "reset_acknowledged"):
            automatic = (run.auto_setup if data.get("kind") == "setup" else run.auto_reset) or (
                data.get("acknowledged_by") == "auto")
            if automatic and "auto_resets" not in self.wanted:
                return None
            return self._make(event, f"{event}:{data['id']}", data)
        if event in ("robot_lost", "robot_back"):
            return self._make(event, f"{event}:{data.get('id')}", data)
        return None

    def _run_changed(self, run: _Run, run_id: int, data: dict[str, Any]) -> Notice | None:
        config = data.get("config") or {}
        before = run.status
        run.auto_reset, run.auto_setup = bool(config.get("auto_reset")), bool(config.get("auto_setup"))
        run.status, run.phase, run.name = data.get("status"), data.get("phase"), data.get("name")
        run.episodes = int(data.get("episodes") or 0)
        if before is None or before in ("failed", "finished") or run.status not in ("failed", "finished"):
            return None  # not a change seen here (a failed run renamed after a restart is no news)
        event = f"run_{run.status}"
        item = {"run_id": run_id, "status": run.status, "phase": run.phase, "episodes": run.episodes,
                "error": data.get("error"), "name": run.name}
        return self._make(event, f"{event}:{run_id}:{data.get('finished_at')}", item)

    def _make(self, event: str, event_id: str, item: dict[str, Any]) -> Notice | None:
        if event not in self.wanted:
            return None
        body = {**payload(event, item, self.dashboard_url), "event_id": event_id}
        return Notice(event, event_id, item.get("run_id"), f"dbap: {TITLES[event]} (run #{item['run_id']})", body)

    def stuck(self, now: float | None = None) -> list[Notice]:
        """A notice for each running run that has published nothing for `stuck_s` (once per silence)."""
        if not self.stuck_s or "run_stuck" not in self.wanted:
            return []
        now = time.monotonic() if now is None else now
        notices = []
        with self._lock:
            for run_id, run in self._runs.items():
                silent = now - run.moved_at
                if run.status == "running" and not run.stuck_told and silent >= self.stuck_s:
                    run.stuck_told = True
                    since = datetime.fromtimestamp(time.time() - silent, timezone.utc).isoformat(timespec="seconds")
                    notices.append((run_id, run, silent, since))
        return [n for run_id, run, silent, since in notices if (n := self._make(
            "run_stuck", f"run_stuck:{run_id}:{since}", {"run_id": run_id, "status": run.status, "phase": run.phase,
                                                           "episodes": run.episodes, "name": run.name,
                                                           "silent_s": silent}))]


@dataclass(frozen=True)
class Attempt:
    delivered: bool
    reason: str | None = None
    resend: bool = False  # surely not delivered: trying again cannot make a duplicate


class WebhookChannel:
    """DBAP_NOTIFY_URL: the notice's JSON body, POSTed."""

    source = "DBAP_NOTIFY_URL"

    def __init__(self, url: str) -> None:
        self.url, self.shown, self.service = url, masked(url), "JSON webhook"
        self.last: Outcome | None = None
        self._client: httpx.AsyncClient | None = None

    async def send(self, notice: Notice, remaining_s: float) -> Attempt:
        if self._client is None:
            self._client = httpx.AsyncClient()
        try:
            answer = await self._client.post(self.url, json=notice.body, timeout=max(0.1, remaining_s))
        except (httpx.ConnectError, httpx.ConnectTimeout, httpx.PoolTimeout) as e:
            return Attempt(False, _connect_reason(e), resend=True)
        except httpx.ReadTimeout:
            return Attempt(False, "no answer (read timeout after the request was sent)")
        except httpx.HTTPError as e:
            return Attempt(False, f"{type(e).__name__}: {e}" if str(e) else type(e).__name__)
        if answer.is_success:
            return Attempt(True)
        return Attempt(False, f"HTTP {answer.status_code}", resend=answer.status_code >= 500 or answer.status_code == 429)

    async def close(self) -> None:
        if self._client is not None:
            await self._client.aclose()


def _connect_reason(error: Exception) -> str:
    if isinstance(error, httpx.ConnectTimeout):
        return "connect timeout"
    cause: BaseException | None = error
    while cause is not None:  # httpx wraps anyio's "All connection attempts failed", which wraps the socket's
        if isinstance(cause, OSError) and cause.errno:
            return os.strerror(cause.errno).lower()
        cause = cause.__cause__ or cause.__context__
    text = str(error).lower()
    for known in ("connection refused", "name or service not known", "network is unreachable", "no route to host",
                  "temporary failure in name resolution"):
        if known in text:
            return known
    return f"no connection: {error}" if str(error) else "no connection"


class AppriseChannel:
    """One DBAP_NOTIFY URL: the notice's title and text through apprise, in a child process that
    the deadline kills."""

    source = "DBAP_NOTIFY"

    def __init__(self, url: str) -> None:
        self.url, self.shown, self.service = url, masked(url), service_of(url)
        self.last: Outcome | None = None

    async def send(self, notice: Notice, remaining_s: float) -> Attempt:
        job = json.dumps({"url": self.url, "title": notice.title, "body": notice.body["text"]}).encode()
        child = await asyncio.create_subprocess_exec(
            sys.executable, "-s", str(APPRISE_CHILD), stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        try:
            out, err = await child.communicate(job)
        finally:
            if child.returncode is None:  # the deadline: the child and its connection go
                child.kill()
                await child.wait()
        try:
            answer = json.loads(out.decode().strip().splitlines()[-1])
        except (ValueError, IndexError):
            tail = err.decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            return Attempt(False, f"apprise failed: {tail[0][:200]}")
        return Attempt(bool(answer["delivered"]), answer.get("reason"), bool(answer.get("resend")))

    async def close(self) -> None:
        pass


@dataclass
class Outcome:
    """How a notice's delivery to one channel went (the settings page shows each channel's last)."""

    channel: str
    event: str
    event_id: str
    delivered: bool
    reason: str | None
    tries: int
    took_s: float
    at: str = field(default_factory=lambda: datetime.now(timezone.utc).isoformat(timespec="seconds"))


class Notifier:
    """Delivers the bus's notices to every channel from a thread of its own (`start`, `stop`)."""

    def __init__(self, apprise_urls: list[str], webhook_url: str | None, dashboard_url: str,
                 events: tuple[str, ...] = HUMAN_EVENTS, deadline_s: float = DEADLINE_S, stuck_s: float = STUCK_S,
                 retry_delays_s: tuple[float, ...] = RETRY_DELAYS_S) -> None:
        self.channels: list[WebhookChannel | AppriseChannel] = [AppriseChannel(u) for u in apprise_urls]
        if webhook_url:
            self.channels.append(WebhookChannel(webhook_url))
        self.events = Events(events, dashboard_url, stuck_s)
        self.deadline_s, self.retry_delays_s = deadline_s, retry_delays_s
        self.sent = 0  # deliveries that arrived (one per channel and notice)
        self.failed = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queues: list[asyncio.Queue[Notice]] = []
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._tasks: set[asyncio.Task[Any]] = set()
        self._testing = threading.Lock()  # one test at a time (each spawns a delivery per channel)

    # -- the bus's side: decide and queue, never wait ---------------------------------------------
    def offer(self, message: Message) -> None:
        """The bus's listener: queue the message's notice, if it makes one; never waits."""
        notice = self.events.notice(message)
        if notice is not None:
            self._submit(notice)

    def _submit(self, notice: Notice) -> None:
        loop = self._loop
        if loop is None:
            return
        try:
            loop.call_soon_threadsafe(self._enqueue, notice)
        except RuntimeError:  # the loop is closed: the server stops
            pass

    def _enqueue(self, notice: Notice) -> None:
        for channel, waiting in zip(self.channels, self._queues):
            try:
                waiting.put_nowait(notice)
            except asyncio.QueueFull:
                log.warning("notification %s (%s) dropped for %s: %d are waiting", notice.event, notice.event_id,
                            channel.shown, QUEUE_LIMIT)

    # -- the delivering thread -------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._serve, name="notify", daemon=True)
        self._thread.start()
        self._ready.wait(5)

    def _serve(self) -> None:
        loop = asyncio.new_event_loop()
        self._queues = [asyncio.Queue(QUEUE_LIMIT) for _ in self.channels]
        self._loop = loop
        for channel, waiting in zip(self.channels, self._queues):
            self._spawn(loop, self._drain(channel, waiting))
        self._spawn(loop, self._watch_stuck())
        loop.call_soon(self._ready.set)
        try:
            loop.run_forever()
        finally:
            loop.run_until_complete(self._close_channels())
            loop.close()

    def _spawn(self, loop: asyncio.AbstractEventLoop, work: Any) -> asyncio.Task[Any]:
        task = loop.create_task(work)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def _close_channels(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for channel in self.channels:
            await channel.close()

    async def _drain(self, channel: WebhookChannel | AppriseChannel, waiting: asyncio.Queue[Notice]) -> None:
        slots = asyncio.Semaphore(CONCURRENT)
        while True:
            notice = await waiting.get()
            await slots.acquire()
            task = self._spawn(asyncio.get_running_loop(), self.deliver(channel, notice))
            task.add_done_callback(lambda _: slots.release())

    async def _watch_stuck(self) -> None:
        every = max(0.05, min(30.0, self.events.stuck_s / 4)) if self.events.stuck_s else None
        while every:
            await asyncio.sleep(every)
            for notice in self.events.stuck():
                self._enqueue(notice)

    async def deliver(self, channel: WebhookChannel | AppriseChannel, notice: Notice) -> Outcome:
        """Deliver `notice` to `channel` within the deadline, trying again only when it surely did
        not arrive; log why if it was not delivered."""
        loop = asyncio.get_running_loop()
        started, tries, attempt = loop.time(), 0, Attempt(False, "not tried")
        deadline = started + self.deadline_s
        try:
            async with asyncio.timeout_at(deadline):
                for delay in (0.0, *self.retry_delays_s):
                    if delay:
                        if loop.time() + delay >= deadline:
                            break
                        await asyncio.sleep(delay)
                    tries += 1
                    attempt = await channel.send(notice, deadline - loop.time())
                    if attempt.delivered or not attempt.resend:
                        break
                    log.info("notification %s (%s) to %s: try %d failed: %s", notice.event, notice.event_id,
                             channel.shown, tries, attempt.reason)
        except TimeoutError:
            attempt = Attempt(False, f"deadline {self.deadline_s:g} s exceeded"
                              + (f" (try {tries - 1}: {attempt.reason})" if tries > 1 else ""))
        outcome = Outcome(channel.shown, notice.event, notice.event_id, attempt.delivered, attempt.reason, tries,
                          round(loop.time() - started, 3))
        channel.last = outcome
        if attempt.delivered:
            self.sent += 1
            log.info("notification %s (%s) delivered to %s", notice.event, notice.event_id, channel.shown)
        else:
            self.failed += 1
            log.warning("notification %s (%s) for run %s not delivered to %s after %d %s: %s", notice.event,
                        notice.event_id, notice.run_id, channel.shown, tries, "try" if tries == 1 else "tries",
                        attempt.reason)
        return outcome

    def test(self, by: str, dashboard_url: str) -> list[Outcome]:
        """Send a test notice to every channel now and wait for how each went (at most the deadline)."""
        if self._loop is None:
            return []
        event_id = f"test:{uuid.uuid4().hex[:12]}"
        text = f"Test from the dbap supervisor, sent by {by}: notifications reach you here. {dashboard_url}"
        notice = Notice("test", event_id, None, "dbap: test notification",
                        {"event": "test", "run_id": None, "url": dashboard_url, "text": text, "event_id": event_id})

        async def all_channels() -> list[Outcome]:
            return list(await asyncio.gather(*(self.deliver(c, notice) for c in self.channels)))

        with self._testing:
            return asyncio.run_coroutine_threadsafe(all_channels(), self._loop).result(self.deadline_s + 5)

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop now: deliveries under way are cut, those still queued are dropped (at shutdown)."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(loop.stop)
            except RuntimeError:
                pass
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)


def notifier_from(settings: Any) -> Notifier | None:
    """The server's notifier from its settings (None: no channel set)."""
    urls = split_urls(settings.notify)
    if not urls and not settings.notify_url:
        return None
    events = tuple(e for e in NOTIFY_EVENTS if e in {x.strip() for x in settings.notify_events.split(",")})
    return Notifier(urls, settings.notify_url, settings.dashboard_url, events=events,
                    deadline_s=settings.notify_deadline_s, stuck_s=settings.notify_stuck_s)


def channels_shown(notifier: Notifier | None) -> list[dict[str, Any]]:
    return [] if notifier is None else [
        {"service": c.service, "url": c.shown, "source": c.source,
         "last": c.last.__dict__ if c.last else None} for c in notifier.channels]

