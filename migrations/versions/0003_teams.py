"""teams: a campaign may belong to a team, a token may belong to one (issue 10, access)

A campaign with a team is seen only by that team's tokens and by admin tokens of no team; campaigns and
tokens from before this revision have no team, so nothing changes for them.  Campaign names become unique
per team.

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


#: 0001's unnamed UNIQUE (name): PostgreSQL names it campaigns_name_key; SQLite gives it no name, so batch
#: mode finds it by this naming convention
_NAMES = {"uq": "uq_%(table_name)s_%(column_0_name)s"}


def _old_unique() -> str:
    return "campaigns_name_key" if op.get_bind().dialect.name == "postgresql" else "uq_campaigns_name"


def upgrade() -> None:
    # a campaign's name is unique within its team (and among those of no team), not across teams: a name
    # taken in another team must not be told from a free one
    with op.batch_alter_table('campaigns', naming_convention=_NAMES) as batch:
        batch.add_column(sa.Column('team', sa.String(length=64), nullable=True))
        batch.drop_constraint(_old_unique(), type_='unique')
        batch.create_unique_constraint('uq_campaigns_team_name', ['team', 'name'])
    op.create_index('uq_campaigns_name_no_team', 'campaigns', ['name'], unique=True,
                    sqlite_where=sa.text('team IS NULL'), postgresql_where=sa.text('team IS NULL'))
    with op.batch_alter_table('tokens') as batch:
        batch.add_column(sa.Column('team', sa.String(length=64), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('tokens') as batch:
        batch.drop_column('team')
    op.drop_index('uq_campaigns_name_no_team', table_name='campaigns')
    with op.batch_alter_table('campaigns', naming_convention=_NAMES) as batch:
        batch.drop_constraint('uq_campaigns_team_name', type_='unique')
        batch.drop_column('team')
        batch.create_unique_constraint(_old_unique(), ['name'])
