"""What the training-seed diagnoses (`success_check.py`, `guard_check.py`) share: the controllers the benchmark
knows, a run that stops on an episode that raised, the `--out` check and the output."""

from __future__ import annotations

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "baselines"))

import benchmark as bench  # noqa: E402
import suite as suite_mod  # noqa: E402


def known_controllers(models_dir=None) -> dict:
    """{name: Controller}: the benchmark's built-in laws and every policy in `models_dir` (default: the shipped)."""
    known = {c.name: c for c in bench.builtin_controllers()}
    found = bench.discover_policies(log=lambda *a: None) if models_dir is None else \
        bench.discover_policies(models_dir, log=lambda *a: None)
    known.update({c.name: c for c in found})
    return known


def check_out(out) -> None:
    """SystemExit unless `out` (None: none) can be a Markdown file: not a directory, in an existing one."""
    if out is not None and (out.is_dir() or not out.parent.is_dir()):
        raise SystemExit(f"--out {out}: a directory, or its directory does not exist")


def check_training_seeds(seed: int, episodes: int) -> None:
    """SystemExit unless seeds seed .. seed + episodes - 1 (at least one) are all training seeds."""
    if episodes < 1:
        raise SystemExit(f"--episodes must be >= 1, got {episodes}")
    if seed < 0 or seed + episodes > suite_mod.TRAINING_SEED_LIMIT:
        raise SystemExit(f"training seeds only: need 0 <= --seed and --seed + --episodes <= {suite_mod.TRAINING_SEED_LIMIT}")


def run(cases, controllers, workers: int) -> list:
    """The benchmark's episode rows; SystemExit if any episode raised (an error is not a failure)."""
    rows, _ = bench.run(cases, controllers, workers=workers)
    errors = [r for r in rows if str(r.get("failure", "")).startswith("error")]
    if errors:
        raise SystemExit(f"{len(errors)} episodes raised, e.g. {errors[0]['failure']}")
    return rows


def command(script: str, argv) -> str:
    """The command line that made a report: this script and its arguments."""
    return f"python training/{script} " + " ".join(sys.argv[1:] if argv is None else argv)


def emit(text: str, out) -> None:
    """Print the report and, with `out`, write it there."""
    print(text)
    if out is not None:
        out.write_text(text)
