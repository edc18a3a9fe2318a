"""models: the diagnosis asked for and its result, and the report page

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 09:30:00
"""
import sqlalchemy as sa
from alembic import op

revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('models') as batch:
        batch.add_column(sa.Column('diagnose', sa.Boolean(), nullable=False, server_default=sa.false()))
        batch.add_column(sa.Column('diagnosis_json', sa.Text(), nullable=True))
        batch.add_column(sa.Column('report_html', sa.Text(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('models') as batch:
        batch.drop_column('report_html')
        batch.drop_column('diagnosis_json')
        batch.drop_column('diagnose')
