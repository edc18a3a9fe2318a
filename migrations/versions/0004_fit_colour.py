"""fits: the structure-selection rule and the residual colour behind the corrected standard errors

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-21 19:40:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('fits') as batch:
        batch.add_column(sa.Column('mean_se_nominal', sa.Float(), nullable=True))
        batch.add_column(sa.Column('selection', sa.String(length=16), nullable=False, server_default='nominal'))
        batch.add_column(sa.Column('runs', sa.Integer(), nullable=False, server_default='0'))
        batch.add_column(sa.Column('tau', sa.Float(), nullable=True))
        batch.add_column(sa.Column('n_eff', sa.Float(), nullable=True))
        batch.add_column(sa.Column('lags', sa.Integer(), nullable=False, server_default='0'))
    with op.batch_alter_table('fit_terms') as batch:
        batch.add_column(sa.Column('se_nominal', sa.Float(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('fit_terms') as batch:
        batch.drop_column('se_nominal')
    with op.batch_alter_table('fits') as batch:
        batch.drop_column('lags')
        batch.drop_column('n_eff')
        batch.drop_column('tau')
        batch.drop_column('runs')
        batch.drop_column('selection')
        batch.drop_column('mean_se_nominal')
