"""The same seed gives the same progress.txt as the golden files recorded before the layering
refactor (tests/golden/, duel and td3 under the AE attack): every column but the wall-clock ones.

The golden files were written on this project's CI machine kind. Since the seed packs (member-
batched networks: ``bmm`` sums in another order than ``mm``), TD3's values differ from the golden
ones by up to 4e-7 relative, so floats are compared to 1e-5 relative: any change of behaviour (an
option, a seed, an attack decision, an update rule) moves them by far more. duel still matches to
1e-9 (its acting and its hand-written update reduce in the same order as before).
"""

import os

import numpy as np
import pytest

from spinup_poison.algos import train
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

RTOL = {"duel_ae": 1e-9, "td3_ae": 1e-5}
GOLDEN_DIR = os.path.join(os.path.dirname(__file__), "golden")
GOLDEN = {
    "duel_ae": dict(
        name="duel",
        env="CartPole-v1",
        attack="ae",
        preset="paper",
        C=0.05,
        epochs=3,
        steps_per_epoch=400,
        num_test_episodes=2,
        seed=0,
        verbose=False,
    ),
    "td3_ae": dict(
        name="td3",
        env="Hopper-v5",
        attack="ae",
        preset="paper",
        epochs=2,
        steps_per_epoch=300,
        start_steps=100,
        update_after=100,
        update_every=50,
        hidden_sizes=(32, 32),
        num_test_episodes=1,
        max_ep_len=150,
        seed=0,
        verbose=False,
    ),
}


@pytest.mark.parametrize("key", sorted(GOLDEN))
def test_progress_equals_golden(key, tmp_path):
    opts = dict(GOLDEN[key])
    name = opts.pop("name")
    train(name, output_dir=str(tmp_path), **opts)
    got = read_progress(str(tmp_path))
    want = read_progress(os.path.join(GOLDEN_DIR, f"{key}.progress.txt"))
    columns = [c for c in want if c not in TIME_COLUMNS]
    assert set(columns) <= set(got), sorted(set(columns) - set(got))
    assert want["CorruptedTotal"][-1] > 0  # the attack is really on in the golden run
    for c in columns:
        np.testing.assert_allclose(got[c], want[c], rtol=RTOL[key], atol=1e-12, err_msg=c)
