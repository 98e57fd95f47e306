"""stages.common.jax_compat: JAX's persistent compilation cache writes each entry whole."""

from __future__ import annotations

import os

import pytest


def test_cache_entries_appear_whole_and_a_failed_write_leaves_no_entry(tmp_path, monkeypatch):
    from jax._src import lru_cache

    from stages.common.jax_compat import atomic_compilation_cache

    atomic_compilation_cache()
    assert lru_cache.LRUCache.put._regrind_atomic  # (the test session's conftest installs it too)
    cache = lru_cache.LRUCache(str(tmp_path), max_size=-1)
    value = os.urandom(1 << 20)
    cache.put("k1", value)
    assert cache.get("k1") == value
    assert sorted(os.listdir(tmp_path)) == ["k1" + lru_cache._CACHE_SUFFIX]
    cache.put("k1", b"other")  # an existing entry is kept, as JAX's put does
    assert cache.get("k1") == value

    # a write that dies halfway (a kill, here an error after half the bytes) leaves no entry
    # under the key, so no reader ever deserialises a truncated executable
    real_open = open

    class Dies:
        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, b):
            self.f.write(b[: len(b) // 2])
            raise OSError("killed")

    monkeypatch.setattr("builtins.open", lambda p, m="r", *a, **k: Dies(real_open(p, m, *a, **k)) if "wb" in m else real_open(p, m, *a, **k))
    with pytest.raises(OSError, match="killed"):
        cache.put("k2", value)
    monkeypatch.undo()
    assert cache.get("k2") is None
    assert not (tmp_path / ("k2" + lru_cache._CACHE_SUFFIX)).exists()
