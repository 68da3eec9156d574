"""The server's book of human resets (paper, Algorithm 2: a reset every `reset_every` episodes).

A run's reset gate lives in its worker (app/runs/worker.py): when the loop needs a reset the worker asks
over its pipe, and the runner opens the reset here — recorded pending, the run `waiting_for_reset`,
announced on SSE — and tells the worker once the operator (or "auto", for `auto_reset` runs)
acknowledges it."""
from __future__ import annotations

from sqlalchemy.orm import Session

from app.runs.recorder import Recorder
from core.events import ResetDue, SetupDue
from storage import resets
from storage import runs as run_store
from storage.resets import AckResult


class ResetLedger:
    """Writes through the recorder, so a reset asked for while the database is locked waits, in order."""

    def __init__(self, recorder: Recorder) -> None:
        self._recorder = recorder

    def open(self, run_id: int, number: int, request: ResetDue | SetupDue) -> tuple[int, str]:
        """The run's `number`-th reset, or a setup: (its id, its status). A run resumed from a checkpoint
        that asks again for a reset it had asked for gets the same one (still pending, or already done);
        every setup is new."""
        def write(s: Session) -> tuple[int, str]:
            if isinstance(request, SetupDue):
                reset = resets.request_setup(s, run_id, request.episode, request.goal_state, request.reading,
                                             request.reason)
            else:
                reset = resets.request_reset(s, run_id, number, request.episode, request.episodes_since_last,
                                             request.reason)
            if reset.status == "pending":
                run_store.transition(s, run_id, "waiting_for_reset", only_from=("running", "waiting_for_robot"))
            return reset.id, reset.status

        reset_id, status = self._recorder.store(f"run {run_id}'s {type(request).__name__}", write)
        if status == "pending":
            self._recorder.publish_reset("reset_due", reset_id)
            self._recorder.publish_run(run_id)
        return reset_id, status

    def acknowledge(self, run_id: int, reset_id: int, by: str) -> AckResult:
        """The reset is done (`by` names who did it); a run waiting for it is `running` again."""
        result = self._recorder.store(f"reset {reset_id}'s acknowledgement",
                                      lambda s: resets.acknowledge(s, run_id, reset_id, by))
        if result is AckResult.ACKNOWLEDGED:
            self._recorder.publish_reset("reset_acknowledged", reset_id)
            self._recorder.publish_run(run_id)
        return result
