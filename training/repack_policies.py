"""Re-pack policy files of format 1 (SB3 archive nested as sb3_model.zip) into format 2.

Format 2 puts the SB3 archive's members at the top level of the policy file, so
``stable_baselines3.PPO.load(path)`` loads it directly (see asv_envs/adapters/policy_file.py).
The actor arrays and observation statistics (actor.npz) are copied byte for byte and the
metadata is unchanged except ``format_version`` (now 2) and a ``repacked`` note; so every
evaluation of the file is unchanged. Nothing in the file is unpickled: the nested SB3
archive is copied as bytes.

After writing, each file is checked: it loads with `load_policy`, its arrays equal the old
ones exactly, and its predict() equals the old file's bit for bit on random observations;
with --check-sb3 (needs SB3, unpickles: only for files you trust) also ``PPO.load`` on it
and its predictions against the numpy actor.

    python training/repack_policies.py baselines/models/*.zip            # in place
    python training/repack_policies.py old.zip --out-dir new/ --check-sb3
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import zipfile

import numpy as np

from asv_envs.adapters.policy_file import MAX_MEMBERS, load_policy, write_policy_zip

MAX_SB3_BYTES = 256 << 20


def _arrays(p):
    out = {f"W{k}": W for k, (W, b) in enumerate(p._layers)} | {f"b{k}": b for k, (W, b) in enumerate(p._layers)}
    for k in ("_log_std", "obs_mean", "obs_var"):
        if getattr(p, k) is not None:
            out[k.lstrip("_")] = getattr(p, k)
    return out


def same_predictions(a, b, n: int = 256, seed: int = 0) -> bool:
    """a.predict == b.predict bit for bit on n random observations (wide range: the clip is exercised)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, a.obs_dim)) * rng.choice([0.1, 1.0, 10.0, 1e3], size=(n, 1))
    return (a.obs_dim == b.obs_dim and np.array_equal(a.predict(x), b.predict(x))
            and np.array_equal(a.predict(x.reshape(-1)[: 5 * a.obs_dim]), b.predict(x.reshape(-1)[: 5 * b.obs_dim])))


def repack(src, dst, check_sb3: bool = False) -> str:
    """Re-pack one file; returns a one-line report. Raises ValueError if it cannot or a check fails."""
    old = load_policy(src)  # validates the old file (numpy only)
    if old.format_version >= 2:
        return f"{src}: already format {old.format_version}, left alone"
    with zipfile.ZipFile(src) as z:
        infos = {i.filename: i for i in z.infolist()}
        if len(infos) > MAX_MEMBERS or "sb3_model.zip" not in infos:
            raise ValueError(f"{src}: no sb3_model.zip member: nothing to re-pack")
        if infos["sb3_model.zip"].file_size > MAX_SB3_BYTES:
            raise ValueError(f"{src}: sb3_model.zip larger than {MAX_SB3_BYTES} bytes")
        meta_raw, actor_raw, sb3_raw = (z.read(n) for n in ("metadata.json", "actor.npz", "sb3_model.zip"))
    meta = json.loads(meta_raw)
    meta["format_version"] = 2
    meta["repacked"] = {"from_format_version": old.format_version, "by": "training/repack_policies.py",
                        "note": "SB3 archive members moved to the top level; actor.npz byte-identical"}
    write_policy_zip(dst, json.dumps(meta, indent=2), actor_raw, sb3_raw)
    new = load_policy(dst)
    with zipfile.ZipFile(dst) as z:
        if z.read("actor.npz") != actor_raw:
            raise ValueError(f"{dst}: actor.npz changed")
    a_old, a_new = _arrays(old), _arrays(new)
    if a_old.keys() != a_new.keys() or not all(np.array_equal(a_old[k], a_new[k]) for k in a_old):
        raise ValueError(f"{dst}: arrays differ from {src}")
    drop = ("format_version", "repacked")
    if ({k: v for k, v in new.metadata.items() if k not in drop}
            != {k: v for k, v in old.metadata.items() if k not in drop}):
        raise ValueError(f"{dst}: metadata differs from {src}")
    if not same_predictions(old, new):
        raise ValueError(f"{dst}: predictions differ from {src}")
    msg = f"{src} -> {dst}: format {old.format_version} -> 2, arrays and predictions identical"
    if check_sb3:
        import stable_baselines3

        model = getattr(stable_baselines3, new.algo.upper()).load(str(dst), device="cpu")
        x = np.random.default_rng(1).standard_normal((64, new.obs_dim))
        ref, _ = model.predict(new.normalize_obs(x).astype(np.float32), deterministic=True)
        err = float(np.abs(ref - new.predict(x)).max())
        if err > 1e-5:
            raise ValueError(f"{dst}: SB3 prediction differs from the numpy actor by {err}")
        msg += f"; {type(model).__name__}.load works (max |SB3 - numpy| = {err:.1e})"
    return msg


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="+", type=pathlib.Path)
    ap.add_argument("--out-dir", type=pathlib.Path, help="write here (same file names) instead of in place")
    ap.add_argument("--check-sb3", action="store_true",
                    help="also PPO.load each new file (unpickles: trusted files only)")
    args = ap.parse_args(argv)
    rc = 0
    for f in args.files:
        dst = args.out_dir / f.name if args.out_dir else f
        try:
            print(repack(f, dst, check_sb3=args.check_sb3))
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            rc = 1
    return rc


if __name__ == "__main__":
    sys.exit(main())
