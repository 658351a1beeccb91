#!/usr/bin/env bash
# Build the wheel and sdist, install the wheel (not editable) into a fresh venv and smoke-test it
# from outside the source tree, so only what the wheel ships is imported.
#
#   bash scripts/check_wheel.sh              # work dir: a new temporary directory, removed at the end
#   KEEP=1 bash scripts/check_wheel.sh       # keep it (prints its path)
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
WORK=$(mktemp -d /tmp/asv_wheel.XXXXXX)
[ "${KEEP:-0}" = 1 ] || trap 'rm -rf "$WORK"' EXIT
echo "== build (wheel + sdist) in $WORK"
python3 -m venv "$WORK/build-venv"
"$WORK/build-venv/bin/python" -m pip install -q build
"$WORK/build-venv/bin/python" -m build --outdir "$WORK/dist" "$ROOT" > "$WORK/build.log" 2>&1 \
    || { tail -40 "$WORK/build.log"; exit 1; }
WHEEL=$(ls "$WORK"/dist/*.whl)
SDIST=$(ls "$WORK"/dist/*.tar.gz)
echo "   $(basename "$WHEEL"), $(basename "$SDIST")"

echo "== contents"
"$WORK/build-venv/bin/python" - "$WHEEL" "$SDIST" "$ROOT" <<'PY'
import pathlib, sys, tarfile, zipfile
wheel, sdist, root = sys.argv[1], sys.argv[2], pathlib.Path(sys.argv[3])
names = zipfile.ZipFile(wheel).namelist()
pkg = sorted(n for n in names if n.startswith("asv_envs/"))
# every file of the package in the source tree (sources and any data) must be in the wheel
src = sorted(str(p.relative_to(root)) for p in (root / "asv_envs").rglob("*")
             if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".nbi", ".nbc"))
missing = sorted(set(src) - set(pkg))
assert not missing, f"files of asv_envs/ missing from the wheel: {missing}"
stray = sorted(n for n in names if not n.startswith(("asv_envs/", "asv_envs-")))
assert not stray, f"files outside the package in the wheel: {stray}"
data = [n for n in pkg if not n.endswith(".py")]
print(f"   wheel: {len(pkg)} package files ({len(data)} non-Python: {data})")
meta = [n for n in names if n.endswith(".dist-info/METADATA")][0]
text = zipfile.ZipFile(wheel).read(meta).decode()
version = [line for line in text.splitlines() if line.startswith("Version:")][0]
lic = [n for n in names if "/licenses/" in n or n.endswith("LICENSE")]
print(f"   {version}; license files in the wheel: {lic or 'none'}")
with tarfile.open(sdist) as t:
    top = {n.split("/", 1)[1] for n in t.getnames() if "/" in n}
for f in ("pyproject.toml", "README.md", "LICENSE"):
    assert f in top, f"{f} missing from the sdist"
print(f"   sdist: {len(top)} entries, pyproject.toml, README.md and LICENSE present")
PY

echo "== install the wheel into a fresh venv"
python3 -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -q "$WHEEL"
cd "$WORK"  # not the source tree: import what the wheel installed
"$WORK/venv/bin/python" -c "import asv_envs, pathlib; p = pathlib.Path(asv_envs.__file__); \
assert 'site-packages' in p.parts, p; print('   asv_envs', asv_envs.__version__, 'from', p.parent)"
echo "== smoke test"
NUMBA_NUM_THREADS=${NUMBA_NUM_THREADS:-1} "$WORK/venv/bin/python" -c "import gymnasium as gym, asv_envs; \
e = gym.make('ASVFormation-v0'); e.reset(seed=0); e.step(e.action_space.sample()); print('   gym.make/reset/step ok')"
NUMBA_NUM_THREADS=${NUMBA_NUM_THREADS:-1} "$WORK/venv/bin/asv-envs" reproduce peng2020 --out "$WORK/x" --duration 5
test -f "$WORK/x/metrics.json" && test -f "$WORK/x/trajectory.npz"
echo "wheel check passed"
