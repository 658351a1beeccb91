"""The stale-compiled-code guard (asv_envs._kernels): a source change clears the package's numba cache."""

import importlib

from asv_envs import _kernels


def test_every_module_with_cached_kernels_is_guarded():
    import pathlib

    pkg = pathlib.Path(_kernels.__file__).parent
    with_kernels = set()
    for f in pkg.rglob("*.py"):
        if f.name != "_kernels.py" and "@njit(cache=True" in f.read_text():
            with_kernels.add("asv_envs." + ".".join(f.relative_to(pkg).with_suffix("").parts))
    assert with_kernels == set(_kernels.KERNEL_MODULES)
    for name in _kernels.KERNEL_MODULES:
        importlib.import_module(name)


def test_a_changed_source_hash_clears_the_cache_and_an_unchanged_one_does_not(tmp_path, monkeypatch):
    """On a stamp and a cache folder of its own: the package's are shared with the other test workers (-n 2),
    whose subprocesses would see a planted stale stamp and clear the real cache."""
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    monkeypatch.setattr(_kernels, "_cache_dirs", lambda: [cache])
    stamp = tmp_path / "stamp" / _kernels._STAMP
    monkeypatch.setattr(_kernels, "_stamp_path", lambda: stamp)
    planted = cache / "dynamics.rk4_vessel-999.py311.nbi"  # a cache index file numba would load
    other = cache / "unrelated_module.f-1.py311.nbi"  # not one of the package's kernel modules: kept
    planted.write_bytes(b"stale")
    other.write_bytes(b"kept")
    assert _kernels.check_cache() is True  # no stamp yet: the cache's sources are unknown
    assert not planted.exists() and other.exists()
    assert stamp.read_text() == _kernels.source_hash() + "\n"
    assert [f.name for f in stamp.parent.iterdir()] == [stamp.name]  # no temporary file left
    planted.write_bytes(b"fresh")
    assert _kernels.check_cache() is False  # same sources: the cache is kept
    assert planted.exists()
    stamp.write_text("0" * 64 + "\n")  # the hash of some other source
    assert _kernels.check_cache() is True
    assert not planted.exists() and other.exists()
    assert stamp.read_text().strip() == _kernels.source_hash()


def test_the_hash_changes_with_any_kernel_module(monkeypatch):
    h0 = _kernels.source_hash()
    path = _kernels._module_path("asv_envs.core.kinematics")
    real = path.read_bytes
    orig_read = type(path).read_bytes

    def fake(self):
        data = orig_read(self)
        return data + b"# edited\n" if self == path else data

    monkeypatch.setattr(type(path), "read_bytes", fake)
    assert _kernels.source_hash() != h0
    monkeypatch.setattr(type(path), "read_bytes", orig_read)
    assert _kernels.source_hash() == h0
    assert real  # unused

