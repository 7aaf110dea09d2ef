"""The one compile cache: hits return the kept value without building, the LRU bound holds."""

import jax.numpy as jnp
import pytest

from aeroderiv_jax._compile import CompileCache, signature


def test_hit_does_not_rebuild_and_reports_zero_seconds():
    cache = CompileCache(maxsize=2)
    calls = []

    def build():
        calls.append(1)
        return object()

    v1, s1 = cache.get("a", build)
    v2, s2 = cache.get("a", build)
    assert v1 is v2 and len(calls) == 1
    assert s1 >= 0.0 and s2 == 0.0


def test_least_recently_used_entry_goes_first():
    cache = CompileCache(maxsize=2)
    cache.get("a", lambda: 1)
    cache.get("b", lambda: 2)
    cache.get("a", lambda: 1)  # a is now the most recent
    cache.get("c", lambda: 3)
    assert "a" in cache and "c" in cache and "b" not in cache
    assert len(cache) == 2


def test_signature_tells_shapes_and_dtypes_apart_not_values():
    a = (jnp.zeros((3, 2)), jnp.ones(4))
    b = (jnp.ones((3, 2)), jnp.zeros(4))
    assert signature(a) == signature(b)
    assert signature(a) != signature((jnp.zeros((3, 3)), jnp.ones(4)))
    assert signature(a) != signature((jnp.zeros((3, 2), jnp.int32), jnp.ones(4)))
    assert signature(a) != signature([jnp.zeros((3, 2)), jnp.ones(4)])


def test_bad_size_is_an_error():
    with pytest.raises(ValueError):
        CompileCache(maxsize=0)
