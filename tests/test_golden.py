"""The same seed gives the same progress.txt as the golden files (tests/golden/, under the AE
attack): every column but the wall-clock ones. duel and td3 were recorded before the layering
refactor, sac before the step recorder (one env step, NaN guard and attacker hook for both loops)
replaced the loops' own copies. ppo's was written again when its rollout moved to numpy acting
(``ppo.StackedActing``, for PPO packs): the same run, every attack decision, episode length and
count equal, the floats within 2e-7 relative of the old file but for the approximate KL (1.6e-5)
and LossPi, a mean of normalised advantages whose value is rounding noise about 0 (docs/benchmarks.md).

The golden files were written on this project's CI machine kinds, which are not one CPU: duel and
td3 on an Intel Xeon with AVX-512, sac and ppo on an AMD EPYC. Since the seed packs (member-batched
networks: ``bmm`` sums in another order than ``mm``) and across those CPUs (their BLAS kernels
reassociate sums differently), values differ from the golden ones by up to about 1e-6 relative, so
floats are compared to 1e-5 relative: any change of behaviour (an option, a seed, an attack
decision, an update rule) moves them by far more.
"""

import os

import numpy as np
import pytest

from spinup_poison.algos import train
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

RTOL = 1e-5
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
    "sac_ae": dict(
        name="sac",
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
    "ppo_ae": dict(
        name="ppo",
        env="Hopper-v5",
        attack="ae",
        preset="paper",
        epochs=2,
        steps_per_epoch=400,
        train_pi_iters=10,
        train_v_iters=10,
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
        np.testing.assert_allclose(got[c], want[c], rtol=RTOL, atol=1e-12, err_msg=c)
