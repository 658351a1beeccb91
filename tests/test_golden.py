"""The paper reproduction equals the first release's trajectories (commit 2710a36) to 1e-9.

tests/data holds every 20th sample (1 s apart) of the golden trajectories in
../shared/golden; `scripts/check_golden.py` compares every sample of the full files.
"""

import pathlib

import numpy as np
import pytest

from asv_envs.tools.reproduce import simulate

DATA = pathlib.Path(__file__).parent / "data"


@pytest.mark.parametrize("fname, limits", [("golden_peng2020.npz", None), ("golden_peng2020_saturated.npz", (2.0, 2.0, 1.5))])
def test_reproduction_equals_the_first_release(fname, limits):
    gold = np.load(DATA / fname)
    traj, _, _ = simulate("peng2020", actuator_limits=limits, progress=False)
    for k in gold.files:
        got = np.asarray(traj[k])[::20]
        assert got.shape == gold[k].shape, k
        np.testing.assert_allclose(got, gold[k], rtol=0, atol=1e-9, err_msg=k)
