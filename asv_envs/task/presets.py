"""Named scenarios: the paper's (`peng2020`, `peng2020-saturated`) and `make_scenario`."""

from __future__ import annotations

from ..core.dynamics import CYBERSHIP2_LIMITS
from .random_scenario import random_scenario
from .scenario import Disturbance, Formation, Path, Scenario

def peng2020(saturated: bool = False) -> Scenario:
    """The paper's simulation scenario (spec section 2)."""
    return Scenario(
        name="peng2020-saturated" if saturated else "peng2020",
        edges=((0, 1), (0, 2), (2, 4)),
        leader=(0, 3),
        path=Path(origin=(3.0, 3.0), direction=(0.09, 0.09)),
        formation=Formation(
            offsets=[[0, 0, 0], [-1, -1, 0], [1, -1, 0], [-2, 2, 0], [2, -2, 0]], scale="peng2020", params=(0, 0, 0)
        ),
        initial_eta=[[2, 2.5, 0], [0, 0.5, 0], [5, 0, 0], [-1, 5, 0], [7, -2, 0]],
        obstacles=[[23.0, 35.0, 6.0], [35.0, 23.0, 6.0]],
        u_s=2.0,
        duration=250.0,
        disturbance=Disturbance(kind="sinusoid"),
        actuator_limits=CYBERSHIP2_LIMITS if saturated else None,
    )



PRESET_NAMES = ("peng2020", "peng2020-saturated", "random")


def make_scenario(name: str | Scenario, seed: int | None = None, **overrides) -> Scenario:
    """Build a named scenario, optionally overriding fields (validated).

    Args:
        name: "peng2020", "peng2020-saturated", "random", or a Scenario (returned with overrides).
        seed: seed for "random".
        overrides: Scenario fields to replace, e.g. ``sensor=Sensor(position_noise=0.01)``;
            for "random" also ``n_vessels``.
    """
    if isinstance(name, Scenario):
        return name.replace(**overrides) if overrides else name
    if name == "peng2020":
        sc = peng2020(False)
    elif name == "peng2020-saturated":
        sc = peng2020(True)
    elif name == "random":
        sc = random_scenario(seed=seed, n_vessels=overrides.pop("n_vessels", None))
    else:
        raise ValueError(f"unknown scenario {name!r}; known: {list(PRESET_NAMES)}")
    return sc.replace(**overrides) if overrides else sc

