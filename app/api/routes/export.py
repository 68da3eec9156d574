"""A run's download: its history as a zip (app/api/run_export.py), optionally with its latest checkpoint."""
from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse

from app.api.deps import ExportDep, RunId, SessionsDep, SettingsDep, stored_run
from app.api.export_review import export_name
from app.api.limits import StallingFileResponse
from app.api.routes.runs import density_public, graph_public
from app.api.run_export import add_checkpoint, export_file, write_records
from app.api.schemas import Message
from storage import runs as run_store

router = APIRouter(prefix="/runs", tags=["runs"], responses={404: {"model": Message}})


@router.get("/{run_id}/export", response_class=FileResponse,
            responses={200: {"content": {"application/zip": {}}, "description": "the run's zip"},
                       404: {"model": Message, "description": "unknown run, or no checkpoint to include"},
                       409: {"model": Message, "description": "the checkpoint was replaced while it was read"},
                       429: {"model": Message, "description": "too many exports at once (see Retry-After)"}})
def export_run(run_id: RunId, sessions: SessionsDep, settings: SettingsDep, files: ExportDep,
               checkpoint: bool = False) -> FileResponse:
    """README.md, config.json, resolved_config.json, summary.json, episodes.jsonl, trajectories.jsonl,
    goal_states.json, evaluations.jsonl, resets.jsonl, graph.json and density.json, in a zip named
    after the run (`dbap-run-3-slider-baseline.zip`); with `?checkpoint=true` also the latest
    checkpoint's files under checkpoint/.
    At most `max_exports_per_client` per client (and `max_exports` in all) at once: 429 beyond; a
    download whose client takes nothing for `export_stall_s` is ended."""
    with sessions() as session:  # one short read; closed before checkpoint files are copied and anything is sent
        run = stored_run(session, run_id)
        filename = export_name(run)
        latest = None
        if checkpoint:
            row = run_store.latest_checkpoint(session, run_id)
            if row is None:
                raise HTTPException(404, f"run {run_id} has no checkpoint on disk")
            latest = Path(row.path)
        graph, density = graph_public(session, run_id), density_public(session, run_id)
        path = export_file(lambda out: write_records(session, run, graph, density, out), settings.data_dir / "exports")
    files.append(path)  # deleted once the response has been sent, or its client left (app/api/deps.py)
    if latest is not None:
        try:
            add_checkpoint(path, latest)
        except FileNotFoundError:  # a training run rotated its checkpoints meanwhile (core/checkpoint.py keeps 2)
            raise HTTPException(409, f"run {run_id}'s checkpoint was replaced while it was exported; "
                                     "try again") from None
    return StallingFileResponse(path, media_type="application/zip", filename=filename,
                                stall_s=settings.export_stall_s)
