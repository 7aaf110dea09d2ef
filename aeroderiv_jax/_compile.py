"""The one compile cache of the project: executables kept per program and argument signature.

Every driver that compiles ahead of time (``train``, ``study``, the discovery simulator, the
output-error fits) asks :class:`CompileCache` for its executables instead of keeping a cache of
its own. An entry is keyed by what decides the program (method, config, static sizes) and by the
shapes and dtypes of its arguments (:func:`signature`), so that new data of the same shapes reuse
the executable and only a new problem signature compiles. The cache is a bounded LRU: the oldest
entry goes when it is full. It reads the clock (the compile seconds each driver reports), which
is why it lives at the edge with the drivers.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

import jax

__all__ = ["CompileCache", "signature"]


def signature(tree) -> tuple:
    """Hashable (tree structure, ((shape, dtype), ...)) of a pytree of arrays or shape structs."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return treedef, tuple((tuple(x.shape), str(x.dtype)) for x in leaves)


class CompileCache:
    """A bounded LRU of compiled programs: ``get(key, build) -> (value, compile_seconds)``.

    ``build()`` compiles (or jits) and returns whatever the caller keeps, e.g. a pair of
    executables; it runs only on a miss, and the seconds it took are returned with the value
    (0.0 on a hit). ``maxsize`` bounds the number of entries.
    """

    def __init__(self, maxsize: int = 16):
        if maxsize < 1:
            raise ValueError(f"CompileCache: maxsize={maxsize!r}: expected >= 1")
        self.maxsize = int(maxsize)
        self._entries: OrderedDict = OrderedDict()

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._entries

    def clear(self) -> None:
        self._entries.clear()

    def get(self, key: Hashable, build: Callable[[], Any]) -> tuple[Any, float]:
        if key in self._entries:
            self._entries.move_to_end(key)
            return self._entries[key], 0.0
        t0 = time.perf_counter()
        value = build()
        seconds = time.perf_counter() - t0
        self._entries[key] = value
        while len(self._entries) > self.maxsize:
            self._entries.popitem(last=False)
        return value, seconds
