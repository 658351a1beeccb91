"""The package's numba kernel modules, and a guard against running stale compiled code.

numba's `cache=True` keys each cached function on its own source file only: a
kernel that inlines `body_accel` from another module keeps the old machine code
after `body_accel` changes. `check_cache()` hashes the source of every kernel
module together and, when the hash differs from the one recorded beside the
cache, deletes the package's numba cache files before any kernel is loaded.
`import asv_envs` calls it once.
"""

from __future__ import annotations

import hashlib
import os
import pathlib

# every module that defines @njit(cache=True) functions, in import order
KERNEL_MODULES = (
    "asv_envs.core.kinematics",
    "asv_envs.core.dynamics",
    "asv_envs.core.disturbances",
    "asv_envs.core.actuation",
    "asv_envs.core.neighbours",
    "asv_envs.core.plant",
    "asv_envs.core.comm",
    "asv_envs.core.waves",
    "asv_envs.core.actuators",
    "asv_envs.task.guidance",
    "asv_envs.task.faults",
    "asv_envs.task.safety",
    "asv_envs.task.observation",
    "asv_envs.task.reward",
    "asv_envs.control.potentials",
    "asv_envs.control.law", "asv_envs.control.los",
    "asv_envs.sim.step",
    "asv_envs.adapters.gym_vector_env",
)

_PACKAGE = pathlib.Path(__file__).resolve().parent
_STAMP = "asv_envs_kernel_sources.sha256"


def _module_path(name: str) -> pathlib.Path:
    return _PACKAGE.joinpath(*name.split(".")[1:]).with_suffix(".py")


def source_hash() -> str:
    """SHA-256 over the source files of every kernel module (and of this list)."""
    h = hashlib.sha256()
    for name in KERNEL_MODULES:
        h.update(name.encode())
        h.update(_module_path(name).read_bytes())
    return h.hexdigest()


def _cache_dirs() -> list[pathlib.Path]:
    """Where numba keeps this package's cache files: __pycache__ beside each module, or NUMBA_CACHE_DIR."""
    dirs = {_module_path(n).parent / "__pycache__" for n in KERNEL_MODULES}
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        # numba mirrors the source directory's absolute path under NUMBA_CACHE_DIR
        for n in KERNEL_MODULES:
            parent = _module_path(n).parent
            dirs.add(pathlib.Path(root) / str(parent).lstrip(os.sep))
    return sorted(dirs)


def _stamp_path() -> pathlib.Path:
    """The file holding the source hash the cache was built from (the package's own __pycache__)."""
    return _PACKAGE / "__pycache__" / _STAMP


def clear_cache() -> int:
    """Delete this package's numba cache files (*.nbi, *.nbc); returns how many were removed."""
    stems = {n.rsplit(".", 1)[1] for n in KERNEL_MODULES}
    removed = 0
    for d in _cache_dirs():
        if not d.is_dir():
            continue
        for f in d.iterdir():
            if f.suffix in (".nbi", ".nbc") and f.name.split(".", 1)[0] in stems:
                try:
                    f.unlink()
                    removed += 1
                except OSError:
                    pass
    return removed


def check_cache() -> bool:
    """Clear the numba cache when any kernel module's source changed; True if it was cleared.

    The stamp lives in the package's own __pycache__ (next to the cache it guards);
    a read-only install simply skips the guard, since its sources cannot change.
    """
    stamp = _stamp_path()
    digest = source_hash()
    try:
        old = stamp.read_text().strip() if stamp.exists() else None
    except OSError:
        old = None
    if old == digest:
        return False
    clear_cache()
    try:  # written whole or not at all: test workers importing the package at once read one or the other
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(f"{stamp.name}.{os.getpid()}.tmp")
        tmp.write_text(digest + "\n")
        os.replace(tmp, stamp)
    except OSError:
        pass
    return True

