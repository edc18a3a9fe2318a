"""teams: a campaign may belong to a team, a token may belong to one (issue 10, access)

A campaign with a team is seen only by that team's tokens and by admin tokens of no team; campaigns and
tokens from before this revision have no team, so nothing changes for them.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16 21:00:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('campaigns') as batch:
        batch.add_column(sa.Column('team', sa.String(length=64), nullable=True))
    with op.batch_alter_table('tokens') as batch:
        batch.add_column(sa.Column('team', sa.String(length=64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('tokens') as batch:
        batch.drop_column('team')
    with op.batch_alter_table('campaigns') as batch:
        batch.drop_column('team')
