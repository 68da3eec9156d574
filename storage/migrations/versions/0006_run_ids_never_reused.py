"""Run ids are never reused: `runs.id` becomes AUTOINCREMENT, so the id of a deleted run (in a
bookmark, an exported zip's name, a log) never names another run. SQLite takes AUTOINCREMENT only
when a table is created, so the table is rebuilt (batch mode, with foreign keys off: env.py) and its
rows copied with their ids; the next id is then one past the highest kept. Ids of runs deleted
before this upgrade that were higher than every kept one are not known to the database, and may
be given once more.

Revision ID: 0006_run_ids
Revises: 0005_p_hat
Create Date: 2026-12-18
"""
from __future__ import annotations

from alembic import op

revision = '0006_run_ids'
down_revision = '0005_p_hat'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('runs', recreate='always', table_kwargs={'sqlite_autoincrement': True}):
        pass


def downgrade() -> None:
    with op.batch_alter_table('runs', recreate='always', table_kwargs={'sqlite_autoincrement': False}):
        pass
