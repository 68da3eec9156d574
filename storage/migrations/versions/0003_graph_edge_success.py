"""Graph edges: the posterior practice success p̂ of each counted transition (core.graph), which
learned edge weights plan on and the task-graph view shows.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('graph_edges') as batch:
        batch.add_column(sa.Column('p_hat', sa.Double(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('graph_edges') as batch:
        batch.drop_column('p_hat')
