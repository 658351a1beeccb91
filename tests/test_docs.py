"""The README's Python examples run as written."""

import pathlib
import re

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) >= 2
    namespace = {}
    exec(compile("\n".join(blocks), str(README), "exec"), namespace)
    # the reference-policy example drives the saturated scenario for 10 s: the formation is converging
    assert namespace["info"]["t"] > 9.99
    assert namespace["info"]["formation_error"].max() < 2.0


def test_readme_tables_are_generated_from_the_code():
    """The observation, reward and keyword tables are the code's (scripts/update_readme.py)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("update_readme", README.parent / "scripts" / "update_readme.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text = README.read_text()
    assert mod.render(text) == text, "README tables drifted from the code: run python scripts/update_readme.py"
    for name, table in mod.tables().items():
        assert table in text, name


def test_env_docstrings_carry_the_generated_tables():
    from asv_envs.adapters.gymnasium_env import ASVFormationEnv
    from asv_envs.adapters.pettingzoo_env import ASVFormationParallelEnv
    from asv_envs.config import kwargs_table
    from asv_envs.task.observation import observation_table
    from asv_envs.task.reward import reward_table

    for cls in (ASVFormationEnv, ASVFormationParallelEnv):
        doc = "\n".join(line.strip() for line in cls.__doc__.splitlines())
        for table in (observation_table(), reward_table(), kwargs_table()):
            for row in table.splitlines():
                assert row.strip() in doc, (cls.__name__, row)
