"""Graph edges: the posterior practice success p̂ of each counted transition (core.graph), which
learned edge weights plan on and the task-graph view shows.

Revision ID: 0005_p_hat
Revises: 0004_replay
Create Date: 2026-12-16
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0005_p_hat'
down_revision = '0004_replay'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('graph_edges') as batch:
        batch.add_column(sa.Column('p_hat', sa.Double(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('graph_edges') as batch:
        batch.drop_column('p_hat')
