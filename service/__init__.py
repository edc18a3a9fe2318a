"""The EBM flight-test processing service: FastAPI over SQLite (SQLAlchemy, Alembic) with a durable job queue.

Layers (one module each): :mod:`settings` (environment), :mod:`db` (engine,
sessions, migrations), :mod:`models` (ORM tables), :mod:`schemas` (pydantic
request/response bodies), :mod:`convert` (the one place that turns ``ebm``
objects into rows and rows into responses), :mod:`storage` (content-addressed
uploads), :mod:`auth` (bearer tokens), :mod:`queue` (claim, lease, retry),
:mod:`worker` (runs jobs), :mod:`app` and :mod:`routes` (HTTP).
"""
