"""Notifications against real local receivers (http.server in a thread) through the real server:
the settings page's channels and test (GET /api/notifications, POST /api/notifications/test), the
delivery deadline (a receiver that answers late, one that drip-feeds), retries only when a notice
surely did not arrive, an apprise json:// URL, a closed port logged with its reason, and a real run
with auto_reset that sends nothing."""
from __future__ import annotations

import json
import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from fastapi.testclient import TestClient

from app.api.application import create_app
from tests.api_support import SMOKE_RUN, demo_cache_dir, free_port, operator_headers, settings_for, wait_for

START_S = 180  # a run's worker imports torch and MuJoCo: slow on loaded cores


class Receiver(ThreadingHTTPServer):
    """A webhook receiver. `mode`: "ok" answers 204 at once; "late" answers after `late_s`; "drip"
    sends its answer one byte a second for a minute (and notes when the client hung up); "fail" answers
    500 to the first `fails` requests, then 204."""

    daemon_threads = True
    block_on_close = False

    def __init__(self, mode: str = "ok", late_s: float = 30.0, fails: int = 0) -> None:
        self.mode, self.late_s, self.fails = mode, late_s, fails
        self.requests: list[dict] = []  # every body that reached it, answered or not
        self.hung_up: list[float] = []  # drip: seconds from the request to the client's hang-up
        receiver = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 (http.server's name)
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                arrived = time.monotonic()
                receiver.requests.append(body)
                if receiver.mode == "late":
                    time.sleep(receiver.late_s)
                elif receiver.mode == "drip":
                    try:
                        for byte in b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\n\r\nok" + b" " * 60:
                            self.wfile.write(bytes([byte]))
                            self.wfile.flush()
                            time.sleep(1.0)
                    except OSError:  # the client closed the connection
                        receiver.hung_up.append(time.monotonic() - arrived)
                    self.close_connection = True
                    return
                elif receiver.mode == "fail" and receiver.fails > 0:
                    receiver.fails -= 1
                    self._answer(500)
                    return
                self._answer(204)

            def _answer(self, status: int) -> None:
                try:
                    self.send_response(status)
                    self.end_headers()
                except OSError:
                    pass

            def log_message(self, *_: object) -> None:
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_port}/hook"

    def close(self) -> None:
        self.shutdown()
        self.server_close()


@pytest.fixture
def receivers():
    made: list[Receiver] = []

    def make(*args, **kwargs) -> Receiver:
        made.append(Receiver(*args, **kwargs))
        return made[-1]

    yield make
    for receiver in made:
        receiver.close()


def _server(tmp_path, tmp_path_factory, **settings) -> TestClient:
    config = settings_for(tmp_path, demo_cache_dir(tmp_path_factory), **settings)
    return TestClient(create_app(config), headers=operator_headers(config))


def _test_notice(client: TestClient) -> dict:
    started = time.monotonic()
    answer = client.post("/api/notifications/test")
    assert answer.status_code == 200, answer.text
    return {**answer.json(), "took_s": time.monotonic() - started}


def test_settings_show_the_channels_masked_and_the_test_needs_a_token(tmp_path, tmp_path_factory, receivers):
    hook = receivers()
    with _server(tmp_path, tmp_path_factory, notify="ntfy://my-secret-topic tgram://123456:SECRETTOKEN/98765",
                 notify_url=hook.url + "?token=hidden") as client:
        shown = client.get("/api/notifications").json()
        assert [(c["service"], c["source"]) for c in shown["channels"]] == [
            ("ntfy", "DBAP_NOTIFY"), ("Telegram", "DBAP_NOTIFY"), ("JSON webhook", "DBAP_NOTIFY_URL")]
        text = json.dumps(shown)
        for secret in ("my-secret-topic", "SECRETTOKEN", "123456", "hidden"):
            assert secret not in text
        assert shown["channels"][0]["url"] == "ntfys://m...c"
        assert shown["channels"][2]["url"] == f"http://127.0.0.1:{hook.server_port}/h...k"
        assert shown["events"] == ["reset_due", "robot_lost", "run_failed", "run_stuck"]
        assert shown["deadline_s"] == 10
        assert client.post("/api/notifications/test", headers={"Authorization": ""}).status_code == 401
        assert hook.requests == []


def test_a_receiver_that_answers_after_30_s_gets_exactly_one(tmp_path, tmp_path_factory, receivers):
    """The request was sent and nothing came back: it may have arrived, so it is not sent again;
    the delivery ends at its deadline."""
    late = receivers("late", late_s=30)
    with _server(tmp_path, tmp_path_factory, notify_url=late.url, notify_deadline_s=2) as client:
        result = _test_notice(client)
        last = result["channels"][0]["last"]
        assert not last["delivered"] and last["tries"] == 1
        assert last["reason"].startswith("deadline 2 s exceeded"), last
        assert 1.9 < result["took_s"] < 4
        time.sleep(3)  # the retries of before came after 5 s each
        assert len(late.requests) == 1 and late.requests[0]["event"] == "test"
        assert late.requests[0]["event_id"].startswith("test:")


def test_a_drip_feeding_receiver_is_cut_at_the_deadline(tmp_path, tmp_path_factory, receivers):
    drip = receivers("drip")
    with _server(tmp_path, tmp_path_factory, notify_url=drip.url, notify_deadline_s=2) as client:
        result = _test_notice(client)
        assert result["channels"][0]["last"]["reason"] == "deadline 2 s exceeded"
        assert result["took_s"] < 4
        hung_up = wait_for(lambda: drip.hung_up, "the receiver to see the connection closed", 5)
        assert hung_up[0] < 4.5  # closed at the deadline (seen at the receiver's next byte), not after a minute
        assert len(drip.requests) == 1


def test_a_drip_feeding_receiver_of_an_apprise_url_is_cut_at_the_deadline(tmp_path, tmp_path_factory, receivers):
    """apprise's own timeouts are per read, so a byte a second would hold it for a minute: the
    delivery's child process is killed at the deadline, and its connection with it."""
    drip = receivers("drip")
    with _server(tmp_path, tmp_path_factory, notify=f"json://127.0.0.1:{drip.server_port}/hook",
                 notify_deadline_s=4) as client:
        result = _test_notice(client)
        assert result["channels"][0]["last"]["reason"] == "deadline 4 s exceeded"
        assert result["took_s"] < 6
        hung_up = wait_for(lambda: drip.hung_up, "the receiver to see the connection closed", 5)
        assert hung_up[0] < 6 and len(drip.requests) == 1


def test_a_5xx_is_tried_again_and_arrives_once(tmp_path, tmp_path_factory, receivers):
    flaky = receivers("fail", fails=1)
    with _server(tmp_path, tmp_path_factory, notify_url=flaky.url, notify_deadline_s=5) as client:
        last = _test_notice(client)["channels"][0]["last"]
        assert last["delivered"] and last["tries"] == 2 and last["reason"] is None
        assert len(flaky.requests) == 2 and flaky.requests[0]["event_id"] == flaky.requests[1]["event_id"]
        assert client.get("/api/notifications").json()["sent"] == 1


def test_an_apprise_json_url_delivers(tmp_path, tmp_path_factory, receivers):
    hook = receivers()
    with _server(tmp_path, tmp_path_factory, notify=f"json://127.0.0.1:{hook.server_port}/hook") as client:
        last = _test_notice(client)["channels"][0]["last"]
        assert last["delivered"], last
        assert len(hook.requests) == 1
        assert hook.requests[0]["title"] == "dbap: test notification"
        assert "sent by tester" in hook.requests[0]["message"]


def test_an_apprise_url_at_a_late_receiver_is_cut_and_not_sent_again(tmp_path, tmp_path_factory, receivers):
    late = receivers("late", late_s=30)
    with _server(tmp_path, tmp_path_factory, notify=f"json://127.0.0.1:{late.server_port}/hook",
                 notify_deadline_s=5) as client:  # room for the child's start on loaded cores
        result = _test_notice(client)
        last = result["channels"][0]["last"]
        # apprise's own read timeout (4 s) or the deadline, whichever comes first: the request was sent
        assert last["reason"] in ("deadline 5 s exceeded", "no answer (read timeout after the request was sent)")
        assert not last["delivered"] and last["tries"] == 1 and result["took_s"] < 7
        time.sleep(1)
        assert len(late.requests) == 1


def test_a_closed_port_is_tried_again_and_logged_with_its_reason(tmp_path, tmp_path_factory, caplog):
    port = free_port()  # nothing listens there
    with caplog.at_level(logging.INFO, logger="app.api.notify"), _server(
            tmp_path, tmp_path_factory, notify_url=f"http://127.0.0.1:{port}/hook",
            notify=f"json://127.0.0.1:{port}/hook") as client:  # 10 s: room for every retry on loaded cores
        channels = _test_notice(client)["channels"]
    for channel in channels:
        assert not channel["last"]["delivered"] and channel["last"]["reason"] == "connection refused", channel
        assert channel["last"]["tries"] >= 2  # surely not delivered: tried again
    failed = [r.getMessage() for r in caplog.records if "not delivered" in r.getMessage()]
    assert len(failed) == 2 and all(m.endswith(": connection refused") for m in failed), failed
    assert any(f"127.0.0.1:{port}" in m for m in failed)


def test_a_slow_channel_holds_back_no_other(tmp_path, tmp_path_factory, receivers):
    """Notices reach a quick receiver at once while another channel's receiver holds every one."""
    late, quick = receivers("late", late_s=30), receivers()
    with _server(tmp_path, tmp_path_factory, notify_url=late.url, notify=f"json://127.0.0.1:{quick.server_port}/q",
                 notify_deadline_s=8, notify_events="reset_due,run_finished") as client:
        notifier = client.app.state.notifier
        started = time.monotonic()
        for reset_id in range(1, 4):  # three resets fall due at once, as the bus hands them over
            client.app.state.bus.publish("reset_due", {"id": reset_id, "run_id": 1, "episode": reset_id, "kind": "reset",
                                                       "reason": None, "acknowledged_by": None})
        assert time.monotonic() - started < 0.2  # offering never waits
        wait_for(lambda: notifier.sent == 3, "the quick channel's three deliveries", 8)
        assert len(quick.requests) == 3 and time.monotonic() - started < 7.5  # before the late one's deadline
        assert len(late.requests) == 3  # sent all three at once, not one after another's deadline


def test_an_auto_reset_run_sends_nothing_and_a_human_reset_sends_one(tmp_path, tmp_path_factory, receivers):
    """A real run with auto_reset: its scheduled resets (acknowledged by "auto") send nothing. A
    second run without it: its reset sends one notice with an event_id, and its acknowledgement none."""
    hook, apprised = receivers(), receivers()
    with _server(tmp_path, tmp_path_factory, notify_url=hook.url,
                 notify=f"json://127.0.0.1:{apprised.server_port}/a") as client:
        auto = client.post("/api/runs", json={**SMOKE_RUN, "auto_reset": True}).json()["id"]
        run = wait_for(lambda: (r := client.get(f"/api/runs/{auto}").json())["status"] == "finished" and r,
                       "the auto_reset run to finish", START_S)
        resets = client.get("/api/resets", params={"run_id": auto}).json()["items"]
        assert run["human_resets"] >= 1 and resets and all(r["acknowledged_by"] == "auto" for r in resets)
        time.sleep(0.5)
        assert hook.requests == [] and apprised.requests == []

        human = client.post("/api/runs", json=SMOKE_RUN).json()["id"]
        reset = wait_for(lambda: client.get("/api/resets", params={"status": "pending", "run_id": human}).json()["items"],
                         "the human run's reset", START_S)[0]
        body = wait_for(lambda: hook.requests and hook.requests[0], "the reset's notice", 10)
        assert body["event"] == "reset_due" and body["event_id"] == f"reset_due:{reset['id']}"
        assert body["text"].startswith(f"Reset needed: run #{human} waits after episode 2")
        wait_for(lambda: apprised.requests, "the reset's notice through apprise", 10)
        assert apprised.requests[0]["title"] == f"dbap: Reset needed (run #{human})"
        for pending in range(2):  # acknowledge its resets until it finishes
            client.post(f"/api/runs/{human}/resets/{reset['id']}/ack")
            nxt = wait_for(lambda: (r := client.get(f"/api/runs/{human}").json())["status"] in ("finished", "waiting_for_reset")
                           and r, "the run to go on", 120)
            if nxt["status"] == "finished" or nxt["pending_reset"] is None:
                break
            reset = nxt["pending_reset"]
        wait_for(lambda: client.get(f"/api/runs/{human}").json()["status"] == "finished", "the run to finish", 120)
        time.sleep(0.5)
        due = [b for b in hook.requests if b["event"] == "reset_due"]
        assert len(hook.requests) == len(due) == len({b["event_id"] for b in due})  # one per reset, no acknowledgement
        assert len(apprised.requests) == len(due)


def _run_status(run_id: int, status: str, **fields) -> dict:
    """A run_status message's data as the recorder publishes it (the run as the API shows it), in brief."""
    return {"id": run_id, "status": status, "phase": fields.pop("phase", status), "episodes": 3, "name": None,
            "error": None, "finished_at": None, "config": {"auto_reset": True}, **fields}


def test_a_failed_run_and_a_stuck_one_are_sent_once(tmp_path, tmp_path_factory, receivers):
    hook = receivers()
    with _server(tmp_path, tmp_path_factory, notify_url=hook.url, notify_stuck_s=1.0) as client:
        bus = client.app.state.bus
        bus.publish("run_status", _run_status(41, "running", phase="practising"))
        bus.publish("run_status", _run_status(41, "failed", error="RuntimeError: boom", finished_at="2026-12-24T10:00:00"))
        bus.publish("run_status", _run_status(41, "failed", error="RuntimeError: boom", name="renamed"))  # no news
        bus.publish("run_status", _run_status(42, "failed"))  # first seen failed (a restart): no news
        bus.publish("run_status", _run_status(43, "running", phase="practising"))  # then silent
        wait_for(lambda: len(hook.requests) >= 2, "the failure and the stuck run", 10)
        time.sleep(1.5)  # a second stuck notice would come by now
        events = sorted((b["event"], b["run_id"]) for b in hook.requests)
        assert events == [("run_failed", 41), ("run_stuck", 43)], hook.requests
        failed = next(b for b in hook.requests if b["event"] == "run_failed")
        assert failed["text"].startswith("Run #41 failed: RuntimeError: boom.") and failed["event_id"] == (
            "run_failed:41:2026-12-24T10:00:00")
        stuck = next(b for b in hook.requests if b["event"] == "run_stuck")
        assert "looks stuck" in stuck["text"] and stuck["phase"] == "practising"
        bus.publish("episode_ended", {"run_id": 43, "index": 4})  # it moves again: a later silence is told again
        wait_for(lambda: len(hook.requests) == 3, "the second silence", 10)
