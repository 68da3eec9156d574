"""Episode replay: every practice episode's trajectory (a table of its own) and an operator's flag
and note on an episode.

Revision ID: 0004_replay
Revises: 0003_console
Create Date: 2026-12-16
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0004_replay'
down_revision = '0003_console'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('episodes', schema=None) as batch_op:
        batch_op.add_column(sa.Column('flagged', sa.Boolean(), server_default=sa.false(), nullable=False))
        batch_op.add_column(sa.Column('note', sa.Text(), nullable=True))
    op.create_table('episode_trajectories',
    sa.Column('episode_id', sa.Integer(), nullable=False),
    sa.Column('stride', sa.Integer(), nullable=False),
    sa.Column('frames', sa.LargeBinary(), nullable=False),
    sa.ForeignKeyConstraint(['episode_id'], ['episodes.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('episode_id')
    )


def downgrade() -> None:
    op.drop_table('episode_trajectories')
    with op.batch_alter_table('episodes', schema=None) as batch_op:
        batch_op.drop_column('note')
        batch_op.drop_column('flagged')
