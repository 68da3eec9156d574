"""Initial schema: runs, episodes, resets, graph edges, evaluations, long-horizon jobs, checkpoints.

Revision ID: 0001
Revises:
Create Date: 2026-12-12
"""
from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('runs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('status', sa.String(length=32), nullable=False),
    sa.Column('config', sa.JSON(), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.Column('started_at', sa.DateTime(), nullable=True),
    sa.Column('finished_at', sa.DateTime(), nullable=True),
    sa.Column('episodes', sa.Integer(), nullable=False),
    sa.Column('human_resets', sa.Integer(), nullable=False),
    sa.Column('current_state', sa.Integer(), nullable=True),
    sa.Column('commanded_goal', sa.Integer(), nullable=True),
    sa.Column('success_rate', sa.Double(), nullable=True),
    sa.Column('path_length', sa.Double(), nullable=True),
    sa.Column('stop_requested', sa.Boolean(), nullable=False),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('progress', sa.JSON(), nullable=True),
    sa.Column('pretrain', sa.JSON(), nullable=True),
    sa.Column('summary', sa.JSON(), nullable=True),
    sa.Column('goal_labels', sa.JSON(), nullable=True),
    sa.Column('work_dir', sa.String(length=4096), nullable=True),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_runs_status'), ['status'], unique=False)

    op.create_table('checkpoints',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('episode', sa.Integer(), nullable=False),
    sa.Column('path', sa.String(length=4096), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('run_id', 'episode', name='uq_checkpoints_run_episode')
    )
    with op.batch_alter_table('checkpoints', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_checkpoints_run_id'), ['run_id'], unique=False)

    op.create_table('episodes',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('index', sa.Integer(), nullable=False),
    sa.Column('commanded_goal', sa.Integer(), nullable=False),
    sa.Column('start_state', sa.Integer(), nullable=False),
    sa.Column('end_state', sa.Integer(), nullable=False),
    sa.Column('reached', sa.Boolean(), nullable=False),
    sa.Column('ret', sa.Double(), nullable=False),
    sa.Column('steps', sa.Integer(), nullable=False),
    sa.Column('entropy', sa.Double(), nullable=False),
    sa.Column('density', sa.JSON(), nullable=False),
    sa.Column('human_resets', sa.Integer(), nullable=False),
    sa.Column('env_steps', sa.Integer(), nullable=False),
    sa.Column('updates', sa.Integer(), nullable=False),
    sa.Column('wall_s', sa.Double(), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('run_id', 'index', name='uq_episodes_run_index')
    )
    op.create_table('evaluations',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('episode', sa.Integer(), nullable=False),
    sa.Column('success_rate', sa.Double(), nullable=False),
    sa.Column('path_length', sa.Double(), nullable=False),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('run_id', 'episode', name='uq_evaluations_run_episode')
    )
    op.create_table('graph_edges',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('source', sa.Integer(), nullable=False),
    sa.Column('target', sa.Integer(), nullable=False),
    sa.Column('demo_count', sa.Integer(), nullable=False),
    sa.Column('practice_count', sa.Integer(), nullable=False),
    sa.Column('in_graph', sa.Boolean(), nullable=False),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('run_id', 'source', 'target', name='uq_graph_edges_run_edge')
    )
    op.create_table('long_horizon_jobs',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('start', sa.Integer(), nullable=False),
    sa.Column('goal', sa.Integer(), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('success', sa.Boolean(), nullable=True),
    sa.Column('path', sa.JSON(), nullable=True),
    sa.Column('subgoals', sa.JSON(), nullable=True),
    sa.Column('path_length', sa.Integer(), nullable=True),
    sa.Column('error', sa.Text(), nullable=True),
    sa.Column('created_at', sa.DateTime(), nullable=False),
    sa.Column('finished_at', sa.DateTime(), nullable=True),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('long_horizon_jobs', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_long_horizon_jobs_run_id'), ['run_id'], unique=False)

    op.create_table('resets',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('run_id', sa.Integer(), nullable=False),
    sa.Column('number', sa.Integer(), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('episode', sa.Integer(), nullable=False),
    sa.Column('episodes_since_last', sa.Integer(), nullable=False),
    sa.Column('requested_at', sa.DateTime(), nullable=False),
    sa.Column('acknowledged_at', sa.DateTime(), nullable=True),
    sa.Column('acknowledged_by', sa.String(length=200), nullable=True),
    sa.ForeignKeyConstraint(['run_id'], ['runs.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id'),
    sa.UniqueConstraint('run_id', 'number', name='uq_resets_run_number')
    )
    with op.batch_alter_table('resets', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_resets_run_id'), ['run_id'], unique=False)
        batch_op.create_index(batch_op.f('ix_resets_status'), ['status'], unique=False)

    op.create_table('evaluation_tasks',
    sa.Column('id', sa.Integer(), nullable=False),
    sa.Column('evaluation_id', sa.Integer(), nullable=False),
    sa.Column('start', sa.Integer(), nullable=False),
    sa.Column('goal', sa.Integer(), nullable=False),
    sa.Column('success', sa.Boolean(), nullable=False),
    sa.Column('path', sa.JSON(), nullable=False),
    sa.Column('subgoals', sa.JSON(), nullable=False),
    sa.Column('path_length', sa.Integer(), nullable=False),
    sa.ForeignKeyConstraint(['evaluation_id'], ['evaluations.id'], ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id')
    )
    with op.batch_alter_table('evaluation_tasks', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_evaluation_tasks_evaluation_id'), ['evaluation_id'], unique=False)



def downgrade() -> None:
    with op.batch_alter_table('evaluation_tasks', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_evaluation_tasks_evaluation_id'))

    op.drop_table('evaluation_tasks')
    with op.batch_alter_table('resets', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_resets_status'))
        batch_op.drop_index(batch_op.f('ix_resets_run_id'))

    op.drop_table('resets')
    with op.batch_alter_table('long_horizon_jobs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_long_horizon_jobs_run_id'))

    op.drop_table('long_horizon_jobs')
    op.drop_table('graph_edges')
    op.drop_table('evaluations')
    op.drop_table('episodes')
    with op.batch_alter_table('checkpoints', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_checkpoints_run_id'))

    op.drop_table('checkpoints')
    with op.batch_alter_table('runs', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_runs_status'))

    op.drop_table('runs')
