"""Alembic environment: migrations run on the engine storage.db made (pragmas included), or on the
URL given as `-x url=...` / in alembic.ini when run from the command line. SQLite cannot ALTER most
things, so migrations use batch mode (copy-and-move tables)."""
from __future__ import annotations

from alembic import context

from storage.db import make_engine
from storage.models import Base

config = context.config
engine = config.attributes.get("engine") or make_engine(
    context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option("sqlalchemy.url"))

with engine.begin() as connection:
    context.configure(connection=connection, target_metadata=Base.metadata, render_as_batch=True,
                      compare_type=True)
    with context.begin_transaction():
        context.run_migrations()
