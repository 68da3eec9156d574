"""Runs on a robot: what the console asks a human besides resets (`resets.kind` "setup", with the goal
state to set and the robot's reading), the robot's faults, and the robot link a run reports.

Revision ID: 0007_robot
Revises: 0006_run_ids
Create Date: 2026-12-24
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0007_robot'
down_revision = '0006_run_ids'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('resets') as batch:
        batch.add_column(sa.Column('kind', sa.String(16), nullable=False, server_default='reset'))
        batch.add_column(sa.Column('target_state', sa.Integer(), nullable=True))
        batch.add_column(sa.Column('reading', sa.Integer(), nullable=True))
        batch.drop_constraint('uq_resets_run_number', type_='unique')
        batch.create_unique_constraint('uq_resets_run_kind_number', ['run_id', 'kind', 'number'])
    with op.batch_alter_table('runs') as batch:
        batch.add_column(sa.Column('robot', sa.JSON(), nullable=True))
    op.create_table(
        'robot_faults',
        sa.Column('id', sa.Integer(), primary_key=True),
        sa.Column('run_id', sa.Integer(), sa.ForeignKey('runs.id', ondelete='CASCADE'), nullable=False),
        sa.Column('episode', sa.Integer(), nullable=False),
        sa.Column('reason', sa.String(200), nullable=False),
        sa.Column('restarted', sa.Boolean(), nullable=False),
        sa.Column('aborted_episode', sa.Integer(), nullable=True),
        sa.Column('aborted_steps', sa.Integer(), nullable=True),
        sa.Column('started_at', sa.DateTime(), nullable=False),
        sa.Column('resolved_at', sa.DateTime(), nullable=True),
    )
    op.create_index('ix_robot_faults_run_id', 'robot_faults', ['run_id'])


def downgrade() -> None:
    op.drop_index('ix_robot_faults_run_id', 'robot_faults')
    op.drop_table('robot_faults')
    with op.batch_alter_table('runs') as batch:
        batch.drop_column('robot')
    op.execute("DELETE FROM resets WHERE kind = 'setup'")
    with op.batch_alter_table('resets') as batch:
        batch.drop_constraint('uq_resets_run_kind_number', type_='unique')
        batch.create_unique_constraint('uq_resets_run_number', ['run_id', 'number'])
        batch.drop_column('reading')
        batch.drop_column('target_state')
        batch.drop_column('kind')
