"""Alembic environment: migrations run on the engine storage.db made (pragmas included), or on the
URL given as `-x url=...` / in alembic.ini when run from the command line. SQLite cannot ALTER most
things, so migrations use batch mode (copy-and-move tables). On SQLite, foreign keys are off while
they run: dropping the old copy of a table others refer to (runs) would otherwise delete, through ON
DELETE CASCADE, every row that refers to it. They are checked before the upgrade commits, and on
again afterwards (the pragma is a no-op inside a transaction, hence outside it)."""
from __future__ import annotations

from alembic import context
from sqlalchemy import text

from storage.db import make_engine
from storage.models import Base

config = context.config
engine = config.attributes.get("engine") or make_engine(
    context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option("sqlalchemy.url"))

sqlite = engine.dialect.name == "sqlite"
with engine.connect() as connection:
    if sqlite:
        connection.execute(text("PRAGMA foreign_keys=OFF"))
        connection.commit()
    try:
        with connection.begin():
            context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True,
                              compare_type=True)
            with context.begin_transaction():
                context.run_migrations()
            if sqlite and (broken := connection.execute(text("PRAGMA foreign_key_check")).fetchall()):
                raise RuntimeError(f"the migrated database has rows that refer to none: {broken[:5]}")
    finally:
        if sqlite:
            connection.execute(text("PRAGMA foreign_keys=ON"))
            connection.commit()
