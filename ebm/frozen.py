"""An immutable, hashable, picklable mapping for the fields of frozen result objects.

``types.MappingProxyType`` cannot be pickled, which would keep results from
crossing process boundaries (worker pools, caches); :class:`FrozenMap` can.
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

__all__ = ["FrozenMap"]


class FrozenMap(Mapping):
    """A read-only mapping with a fixed copy of its items (insertion order kept)."""

    __slots__ = ("_d", "_hash")

    def __init__(self, *args, **kwargs):
        object.__setattr__(self, "_d", dict(*args, **kwargs))
        object.__setattr__(self, "_hash", None)

    def __getitem__(self, key) -> Any:
        return self._d[key]

    def __iter__(self) -> Iterator:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"FrozenMap({self._d!r})"

    def __hash__(self) -> int:
        if self._hash is None:
            object.__setattr__(self, "_hash", hash(tuple((k, _hashable(v)) for k, v in self._d.items())))
        return self._hash

    def __eq__(self, other) -> bool:
        return isinstance(other, Mapping) and dict(self._d) == dict(other)

    def __setattr__(self, name, value):
        raise AttributeError("FrozenMap is read-only")

    def __reduce__(self):
        return (FrozenMap, (self._d,))


def _hashable(v):
    if isinstance(v, Mapping):
        return tuple((k, _hashable(x)) for k, x in v.items())
    if isinstance(v, list):
        return tuple(_hashable(x) for x in v)
    try:
        hash(v)
        return v
    except TypeError:
        return id(v)
