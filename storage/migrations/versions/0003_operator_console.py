"""The operator's console: a run's name and notes, and why each reset was asked for.

Revision ID: 0003_console
Revises: 0002
Create Date: 2026-12-16
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0003_console'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('runs') as batch:
        batch.add_column(sa.Column('name', sa.String(length=100), nullable=True))
        batch.add_column(sa.Column('notes', sa.Text(), nullable=True))
    with op.batch_alter_table('resets') as batch:
        batch.add_column(sa.Column('reason', sa.String(length=200), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('resets') as batch:
        batch.drop_column('reason')
    with op.batch_alter_table('runs') as batch:
        batch.drop_column('notes')
        batch.drop_column('name')
