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
