"""Datasets: the files in the server's datasets folder (app/api/dataset_folder.py), and uploads into it."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request, status
from starlette.requests import ClientDisconnect

from app.api import dataset_folder
from app.api.deps import Limit, Offset, OperatorDep, SettingsDep
from app.api.schemas import DatasetPublic, Message, Page

router = APIRouter(prefix="/datasets", tags=["datasets"])

UPLOAD_BODY = {"requestBody": {"required": True, "description": "the file's bytes (an .npz, or HDF5: Minari or D4RL)",
                               "content": {"application/octet-stream": {"schema": {"type": "string",
                                                                                   "format": "binary"}}}}}


@router.get("", response_model=Page[DatasetPublic])
def list_datasets(settings: SettingsDep, offset: Offset = 0, limit: Limit = 100) -> Page[DatasetPublic]:
    """The dataset files a run may name (by `name`), in name order."""
    found = dataset_folder.list_datasets(settings.datasets_folder, dataset_folder.database_file(settings.db_url))
    return Page(items=[_public(d) for d in found[offset:offset + limit]], total=len(found))


@router.post("", status_code=status.HTTP_201_CREATED, response_model=DatasetPublic, openapi_extra=UPLOAD_BODY,
             responses={409: {"model": Message, "description": "a dataset of that name exists"},
                        413: {"model": Message, "description": "larger than DBAP_MAX_DATASET_BYTES"},
                        422: {"model": Message, "description": "a bad name, or not the format the name says"}})
async def upload_dataset(request: Request, settings: SettingsDep, _: OperatorDep,
                         name: Annotated[str, Query(max_length=256, description="file name, e.g. play.hdf5")]
                         ) -> DatasetPublic:
    """Store the request body as dataset `name` in the datasets folder. It appears there whole or not
    at all (written beside it, then linked in), and never replaces a dataset that runs may use."""
    try:
        dataset_folder.check_upload_name(name)
    except dataset_folder.DatasetRefused as e:
        raise HTTPException(422, str(e)) from None
    folder = settings.datasets_folder
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / name
    if final.exists() or final.is_symlink():
        raise HTTPException(409, f"name: a dataset {name!r} exists; delete it from the folder or choose another name")
    fd, part = tempfile.mkstemp(dir=folder, prefix=".upload-", suffix=".part")
    try:
        size = 0
        with os.fdopen(fd, "wb") as f:
            async for chunk in request.stream():  # app.api.body_limit caps it at max_dataset_bytes
                size += len(chunk)
                f.write(chunk)
        if size == 0:
            raise HTTPException(422, "body: the upload is empty")
        try:
            dataset_folder.check_format(Path(part), name)
        except dataset_folder.DatasetRefused as e:
            raise HTTPException(422, str(e)) from None
        try:
            os.link(part, final)  # fails if the name was taken meanwhile: no dataset is ever replaced
        except FileExistsError:
            raise HTTPException(409, f"name: a dataset {name!r} exists") from None
    except ClientDisconnect:  # the client went away, or the body limit cut it off (answered 413 already)
        raise HTTPException(400, "the upload was cut off") from None
    finally:
        os.unlink(part)
    return _public(dataset_folder.describe(final, name))


def _public(found: dataset_folder.DatasetFile) -> DatasetPublic:
    return DatasetPublic(name=found.name, bytes=found.bytes, modified_at=found.modified_at)
