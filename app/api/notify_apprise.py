"""One apprise delivery in a process of its own (app/api/notify.py runs it, and kills it at the
delivery's deadline: no slow or drip-feeding receiver can hold a server thread or socket past it).

Reads {"url", "title", "body"} as JSON on stdin, sends it with apprise and writes one JSON line:
{"delivered": bool, "reason": str | null, "resend": bool}. `resend` is true only when the message
surely did not arrive (no connection was made, or the receiver answered 5xx / 429): every HTTP
request apprise makes goes through requests.Session.send, which is watched here to tell a refused
connection from a read timeout after the request was sent. Imports nothing of dbap.
"""
from __future__ import annotations

import json
import logging
import sys
from typing import Any


def _reason(error: BaseException) -> tuple[str, bool]:
    """(a short reason, whether the request surely never reached the receiver)."""
    import requests
    from urllib3.exceptions import NewConnectionError

    cause: BaseException | None = error
    while cause is not None:  # requests wraps urllib3's MaxRetryError, which wraps the socket's error
        reason = getattr(cause, "reason", None)
        if isinstance(cause, NewConnectionError) or isinstance(reason, NewConnectionError):
            found = reason if isinstance(reason, NewConnectionError) else cause
            text = str(found).lower()
            for known in ("connection refused", "name or service not known", "network is unreachable",
                          "no route to host", "temporary failure in name resolution"):
                if known in text:
                    return known, True
            return "no connection: " + str(found).split(": ", 1)[-1], True
        cause = cause.args[0] if cause.args and isinstance(cause.args[0], BaseException) else cause.__cause__
    if isinstance(error, requests.ConnectTimeout):
        return "connect timeout", True
    if isinstance(error, requests.ReadTimeout):
        return "no answer (read timeout after the request was sent)", False
    return f"{type(error).__name__}: {error}", False


def main() -> None:
    job = json.loads(sys.stdin.read())
    import apprise
    import requests

    seen: list[dict[str, Any]] = []
    send = requests.Session.send

    def watched(self: requests.Session, request: Any, **kwargs: Any) -> Any:
        try:
            answer = send(self, request, **kwargs)
        except Exception as e:
            reason, unsent = _reason(e)
            seen.append({"reason": reason, "resend": unsent})
            raise
        seen.append({"status": answer.status_code, "reason": f"HTTP {answer.status_code}",
                     "resend": answer.status_code >= 500 or answer.status_code == 429})
        return answer

    requests.Session.send = watched  # type: ignore[method-assign]
    logging.disable(logging.CRITICAL)  # apprise's own log lines stay here; the parent logs the reason
    notify = apprise.Apprise()
    if not notify.add(job["url"]):
        print(json.dumps({"delivered": False, "reason": "not an apprise URL apprise can use", "resend": False}))
        return
    delivered = bool(notify.notify(title=job["title"], body=job["body"]))
    failed = [s for s in seen if s.get("status") is None or not 200 <= s["status"] < 300]
    reason = None if delivered else (failed[-1]["reason"] if failed else "apprise reported a failure")
    resend = not delivered and bool(failed) and all(s["resend"] for s in failed)
    print(json.dumps({"delivered": delivered, "reason": reason, "resend": resend}))


if __name__ == "__main__":
    main()
