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
floats are compared to 1e-5 relative (columns that cancel, ``progress_compare.CANCELLING``, to 1e-5
of the loss they come from): any change of behaviour (an option, a seed, an attack decision, an
update rule) moves them by far more.

Where a learner's run is more sensitive than that, a CPU kind has a file of its own and a run must
match one of its key's files: ``sac_ae.xeon-avx512.progress.txt`` is SAC's run on an Intel Xeon with
AVX-512 (a Sapphire Rapids kind, 2026-12-17), from the code that gave ``sac_ae.progress.txt`` on the
AMD EPYC (SAC's sampled, tanh-squashed actions carry the last-digit differences into the env: on
the Xeon its first epoch's training return differs by 5e-4 relative, its test return by 30%).
"""

import os

import pytest
from progress_compare import RTOL, golden_files, progress_mismatches

from spinup_poison.algos import train
from spinup_poison.utils.logger import read_progress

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


def assert_matches_a_golden(key: str, run_dir: str) -> None:
    """The run's progress.txt matches one of ``key``'s golden files (``progress_compare``)."""
    got = read_progress(run_dir)
    tried = {}
    for path in golden_files(GOLDEN_DIR, key):
        want = read_progress(path)
        assert want["CorruptedTotal"][-1] > 0  # the attack is really on in the golden run
        tried[os.path.basename(path)] = progress_mismatches(got, want, RTOL)
        if not tried[os.path.basename(path)]:
            return
    pytest.fail("; ".join(f"{name}: {', '.join(lines[:3])}" for name, lines in tried.items()))


@pytest.mark.parametrize("key", sorted(GOLDEN))
def test_progress_equals_golden(key, tmp_path):
    opts = dict(GOLDEN[key])
    name = opts.pop("name")
    train(name, output_dir=str(tmp_path), **opts)
    assert_matches_a_golden(key, str(tmp_path))


def test_a_changed_run_matches_no_golden(tmp_path):
    """The rule says "not" for a change of behaviour: another seed of ppo_ae matches none of its files."""
    opts = dict(GOLDEN["ppo_ae"], seed=1)
    name = opts.pop("name")
    train(name, output_dir=str(tmp_path), **opts)
    with pytest.raises(pytest.fail.Exception, match="ppo_ae.progress.txt"):
        assert_matches_a_golden("ppo_ae", str(tmp_path))
