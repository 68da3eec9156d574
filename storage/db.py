"""The database connection: one engine per process, WAL mode and enforced foreign keys on SQLite,
and the schema brought to the latest Alembic revision before anything reads it (a database
written by an older version opens and upgrades)."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

ALEMBIC_INI = Path(__file__).with_name("alembic.ini")
BUSY_TIMEOUT_S = 10.0  # a writer waits this long for another transaction (thread or process) instead of failing


def _sqlite_pragmas(busy_timeout_s: float) -> Callable[[Any, Any], None]:
    def set_pragmas(dbapi_connection: Any, _record: Any) -> None:
        """WAL lets the API read while a worker thread writes; SQLite leaves foreign keys off unless asked."""
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA synchronous=NORMAL")  # with WAL: durable at every checkpoint, no fsync per commit
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_s * 1000)}")
        cursor.close()
    return set_pragmas


def make_engine(url: str, busy_timeout_s: float = BUSY_TIMEOUT_S) -> Engine:
    """An engine for `url`; for a SQLite file its directory is created (first start of `make run`).
    A write that meets another process's lock waits `busy_timeout_s`, then raises OperationalError
    ("database is locked"); the server's recorder retries it (app/runs/recorder.py)."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True)
    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    # Worker threads and the API's thread pool share the pool, so connections cross threads.
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": busy_timeout_s})
    event.listen(engine, "connect", _sqlite_pragmas(busy_timeout_s))
    return engine


def alembic_config(engine: Engine) -> Config:
    """Alembic's config for the migrations shipped inside this package, bound to `engine`."""
    config = Config(str(ALEMBIC_INI))
    config.set_main_option("script_location", str(ALEMBIC_INI.with_name("migrations")))
    config.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%"))
    config.attributes["engine"] = engine
    return config


def upgrade(engine: Engine, revision: str = "head") -> None:
    """Apply every migration up to `revision` (idempotent; run at server start-up)."""
    command.upgrade(alembic_config(engine), revision)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    # expire_on_commit=False: rows read in a short transaction stay usable after it (routes, workers).
    return sessionmaker(engine, expire_on_commit=False)
