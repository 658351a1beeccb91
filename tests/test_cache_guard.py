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
    cache = pathlib_cache()
    cache.mkdir(exist_ok=True)
    planted = cache / "dynamics.rk4_vessel-999.py311.nbi"  # a cache index file numba would load
    planted.write_bytes(b"stale")
    stamp = _kernels._PACKAGE / "__pycache__" / _kernels._STAMP
    old = stamp.read_text() if stamp.exists() else None
    try:
        stamp.write_text("0" * 64 + "\n")  # the hash of some other source
        assert _kernels.check_cache() is True
        assert not planted.exists()
        assert stamp.read_text().strip() == _kernels.source_hash()
        planted.write_bytes(b"fresh")
        assert _kernels.check_cache() is False  # same sources: the cache is kept
        assert planted.exists()
    finally:
        planted.unlink(missing_ok=True)
        if old is not None:
            stamp.write_text(old)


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


def pathlib_cache():
    return _kernels._module_path("asv_envs.core.dynamics").parent / "__pycache__"
