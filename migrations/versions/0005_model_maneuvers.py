"""models: each campaign maneuver's role in the model (modeled, held out, left out) and why one was left out

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-21 22:30:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('models') as batch:
        batch.add_column(sa.Column('maneuver_status', sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('models') as batch:
        batch.drop_column('maneuver_status')
