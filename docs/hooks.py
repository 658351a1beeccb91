"""MkDocs hooks: content generated from the code at build time (scripts/build_docs.sh).

- ``on_pre_build`` writes docs/generated/ (ignored by git): the animated render
  ``formation.gif`` (60 frames of ``render_mode="rgb_array"``) and copies of the
  benchmark figures of baselines/results/.
- ``on_page_markdown`` replaces markers ``<!-- gen:NAME [ARG] -->`` in a page by generated
  Markdown: the observation, reward and keyword tables from the code
  (`observation_table`, `reward_table`, `kwargs_table`), the reproduction metrics from
  docs/img/*/metrics.json and the benchmark results of baselines/results/results.md.
  An unknown marker fails the build.

Files are rewritten only when their bytes change, so ``mkdocs serve`` does not loop.
"""

from __future__ import annotations

import io
import json
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
GEN = DOCS / "generated"
RESULTS = ROOT / "baselines" / "results"
GIF_FRAMES = 60
GIF_SIZE = 256  # px, square
GIF_DT = 2.5  # [s] agent step between frames: 60 frames cover 147.5 s of the paper's scenario


def _write(path: pathlib.Path, data: bytes) -> None:
    if path.exists() and path.read_bytes() == data:
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def formation_gif() -> bytes:
    """The paper's scenario under the reference law (the residual env with a zero correction), as a GIF."""
    import gymnasium as gym
    import numpy as np
    from PIL import Image

    import asv_envs  # noqa: F401

    env = gym.make("ASVFormationResidual-v0", render_mode="rgb_array", dt=GIF_DT)
    env.reset(seed=0)
    frames = [env.render()]
    zero = np.zeros(env.action_space.shape, np.float32)
    for _ in range(GIF_FRAMES - 1):
        env.step(zero)
        frames.append(env.render())
    env.close()
    rgb = [Image.fromarray(f).resize((GIF_SIZE, GIF_SIZE), Image.BOX) for f in frames]
    # one palette for every frame, from a strip of early, middle and late frames (no dithering: small file)
    strip = Image.new("RGB", (3 * GIF_SIZE, GIF_SIZE))
    for k, i in enumerate((0, len(rgb) // 2, len(rgb) - 1)):
        strip.paste(rgb[i], (k * GIF_SIZE, 0))
    palette = strip.quantize(colors=48, dither=Image.Dither.NONE)
    images = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in rgb]
    buf = io.BytesIO()
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:], duration=100, loop=0, optimize=True)
    return buf.getvalue()


def on_pre_build(config, **kwargs):
    GEN.mkdir(exist_ok=True)
    _write(GEN / ".gitignore", b"*\n")
    _write(GEN / "formation.gif", formation_gif())
    for png in sorted(RESULTS.glob("*.png")):
        _write(GEN / "benchmark" / png.name, png.read_bytes())


def _metrics_table(_arg) -> str:
    runs = {name: json.loads((DOCS / "img" / name / "metrics.json").read_text())
            for name in ("peng2020", "peng2020-saturated")}

    def fmt(v):
        if isinstance(v, bool):
            return "yes" if v else "**no**"
        if isinstance(v, float):
            return f"{v:.4g}"
        if isinstance(v, list):
            return ", ".join(fmt(x) for x in v)
        return "-" if v is None else str(v)

    rows = ["| quantity | peng2020 | peng2020-saturated |", "|---|---|---|"]
    first = runs["peng2020"]
    for k, v in first.items():
        if isinstance(v, dict) or k == "wall_time_s":
            continue
        rows.append(f"| {k} | {fmt(v)} | {fmt(runs['peng2020-saturated'].get(k))} |")
    for phase, stats in first["formation_error_by_phase"].items():
        other = runs["peng2020-saturated"]["formation_error_by_phase"].get(phase, {})
        rows.append(f"| formation error, {phase} ({stats['from_s']:g}-{stats['to_s']:g} s): max / rms [m] | "
                    f"{stats['max_m']:.4g} / {stats['rms_m']:.4g} | "
                    f"{other.get('max_m', float('nan')):.4g} / {other.get('rms_m', float('nan')):.4g} |")
    for group in ("claims", "informational"):
        names = list(dict.fromkeys([*first.get(group, {}), *runs["peng2020-saturated"].get(group, {})]))
        for name in names:
            a, b = first.get(group, {}).get(name), runs["peng2020-saturated"].get(group, {}).get(name)
            rows.append(f"| {group[:-1] if group == 'claims' else 'informational'}: {name} | {fmt(a)} | {fmt(b)} |")
    return "\n".join(rows)


def _benchmark_results(_arg) -> str:
    text = (RESULTS / "results.md").read_text()
    text = re.sub(r"\A# .*\n", "", text)  # the page has its own title
    return re.sub(r"\]\(([\w.-]+\.png)\)", r"](generated/benchmark/\1)", text)


def _observation_table(arg) -> str:
    from asv_envs.task.observation import observation_table

    return observation_table(residual=arg != "plain")


def _reward_table(_arg) -> str:
    from asv_envs.task.reward import reward_table

    return reward_table()


def _kwargs_table(_arg) -> str:
    from asv_envs.config import kwargs_table

    return kwargs_table() + "\n| max_cycles | None | truncate after this many agent steps (the PettingZoo convention) |"


def _dedent_doc(text: str) -> str:
    import textwrap

    return textwrap.dedent(text).strip()


def _spaces_doc(_arg) -> str:
    from asv_envs.adapters.docs import SPACES_DOC

    return _dedent_doc(SPACES_DOC)


def _version_doc(_arg) -> str:
    from asv_envs.adapters.docs import VERSION_DOC

    return _dedent_doc(VERSION_DOC)


def _env_summary(arg) -> str:
    """Farama-style summary table of an env: spaces, agents, import line (built from the env itself)."""
    import gymnasium as gym

    import asv_envs

    if arg == "parallel_env":
        env = asv_envs.parallel_env()
        a0 = env.possible_agents[0]
        rows = [("Agents", f"`{env.possible_agents[0]}` ... `{env.possible_agents[-1]}` ({len(env.possible_agents)}, "
                           "one per vessel; `n_vessels` for random scenarios)"),
                ("Action Space (per agent)", f"`{env.action_space(a0)}`"),
                ("Observation Space (per agent)", f"`{env.observation_space(a0)}` (`residual=True`: 100 entries)"),
                ("State Space", f"`{env.state_space}`"),
                ("Import", "`asv_envs.parallel_env(**kwargs)`")]
    else:
        env = gym.make(arg)
        rows = [("Action Space", f"`{env.action_space}`"), ("Observation Space", f"`{env.observation_space}`"),
                ("Agents", "the whole fleet (joint action, vessel-major)"),
                ("Import", f'`gym.make("{arg}")` (after `import asv_envs`, or `gym.make("asv_envs:{arg}")`)')]
    env.close()
    return "\n".join(["| | |", "|---|---|", *(f"| {k} | {v} |" for k, v in rows)])


GENERATORS = {"spaces_doc": _spaces_doc, "version_doc": _version_doc, "env_summary": _env_summary,
              "observation_table": _observation_table, "reward_table": _reward_table, "kwargs_table": _kwargs_table,
              "reproduction_metrics": _metrics_table, "benchmark_results": _benchmark_results}
MARKER = re.compile(r"<!-- gen:(\w+)(?: ([\w-]+))? -->")


def on_page_markdown(markdown, page, config, files, **kwargs):
    def sub(m):
        name, arg = m.group(1), m.group(2)
        if name not in GENERATORS:
            raise KeyError(f"{page.file.src_path}: unknown generator marker {name!r} (known: {sorted(GENERATORS)})")
        return GENERATORS[name](arg)

    return MARKER.sub(sub, markdown)
