"""``--defence drc``: on hand-made streams where each (s, a) has one reward for 90% of its steps and
a far one for 10%, the classifier's most likely bin is the frequent one, so after the warm-up the far
rewards are replaced by (about) it and the frequent ones are kept as they are; an unperturbed stream
passes unchanged; its state survives a round trip; bad options are one line."""

import json

import numpy as np
import pytest
from gymnasium import spaces

from spinup_poison.algos import Callbacks, make_config, train
from spinup_poison.defences import DefenceContext, build_defence, check_defence_values
from spinup_poison.defences.drc import DEGENERATE_PAD, DRCFilter
from spinup_poison.run import main
from spinup_poison.utils.logger import TIME_COLUMNS, read_progress

OBS = spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)
ACT = spaces.Discrete(2)
# Four (s, a) and their true rewards, spread over the declared range [-1, 1].
PAIRS = [
    (np.array([0.5, -0.5, 0.0], np.float32), 0, 0.7),
    (np.array([0.5, -0.5, 0.0], np.float32), 1, -0.3),
    (np.array([-0.8, 0.2, 0.9], np.float32), 0, 0.1),
    (np.array([0.0, 0.9, -0.6], np.float32), 1, -0.8),
]
FAR = 5.0  # the perturbation: r + FAR or r - FAR, far outside the true reward's bin


def stream(n: int, p_far: float, seed: int = 0):
    """n transitions cycling randomly over PAIRS; (obs, act, r_true, r_seen) each."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        obs, act, r = PAIRS[rng.integers(len(PAIRS))]
        far = rng.random() < p_far
        yield obs, act, r, (r + FAR * rng.choice([-1.0, 1.0]) if far else r)


def run(f: DRCFilter, n: int, p_far: float, seed: int = 0):
    out = []
    for obs, act, r, seen in stream(n, p_far, seed):
        stored, keep = f.filter(obs, act, seen, obs, False)
        assert keep
        out.append((f.t, r, seen, stored))
    return out


def make(**kw) -> DRCFilter:
    opts = dict(bins=20, low=None, high=None, declared=(-1.0, 1.0), warmup=400, fit_every=20, lr=3e-3, seed=0)
    opts.update(kw)
    return DRCFilter(OBS, ACT, **opts)


def test_the_far_minority_is_replaced_by_the_frequent_reward():
    f = make()
    rows = run(f, 3000, 0.1)
    warm = [row for row in rows if row[0] <= f.warmup]
    assert all(stored == seen for _, _, seen, stored in warm)  # the warm-up stores what it sees
    late = [row for row in rows if row[0] > 1500]
    far = [(r, stored) for _, r, seen, stored in late if seen != r]
    near = [(r, stored) for _, r, seen, stored in late if seen == r]
    assert len(far) > 100
    # The replacement is the mean of the rewards observed in the true reward's bin: the true reward
    # itself here (one true reward per bin), within float rounding.
    assert all(stored == pytest.approx(r, abs=1e-9) for r, stored in far)
    assert all(stored == r for r, stored in near)  # the frequent reward is kept exactly
    # The bins span the declared range widened to the warm-up's far rewards.
    low, high = f.summary()["defence_drc_low"], f.summary()["defence_drc_high"]
    assert low <= -0.8 - FAR + 1e-9 and high >= 0.7 + FAR - 1e-9


def test_an_unperturbed_stream_passes_unchanged_after_the_classifier_learned_it():
    f = make()
    rows = run(f, 2500, 0.0)
    assert all(stored == seen for t, _, seen, stored in rows if t > 1000)
    assert f.summary()["defence_drc_low"] == -1.0 and f.summary()["defence_drc_high"] == 1.0


def test_a_tolerance_keeps_a_reward_one_bin_off_and_still_replaces_a_far_one():
    # The stream of the first test, then a reward moved by one bin's width into the next bin (the
    # bins span the warm-up's far rewards too). At tolerance 0 it is replaced, at 1 kept.
    def near_and_far(f: DRCFilter):
        run(f, 2000, 0.1)  # the classifier learns the four pairs
        obs, act, r = PAIRS[0]
        return f.filter(obs, act, r + f.width, obs, False)[0], f.filter(obs, act, r + FAR, obs, False)[0]

    exact, loose = make(), make(tolerance=1)
    (near0, far0), (near1, far1) = near_and_far(exact), near_and_far(loose)
    r = PAIRS[0][2]
    assert near0 == pytest.approx(r, abs=1e-9) and far0 == pytest.approx(r, abs=1e-9)  # both replaced
    assert near1 == r + loose.width and far1 == pytest.approx(r, abs=1e-9)  # kept; still replaced
    assert loose.summary()["defence_drc_tolerance"] == 1 and exact.summary()["defence_drc_tolerance"] == 0


def test_a_one_value_range_is_widened_so_a_far_reward_has_its_own_bin():
    # CartPole's declared range is [1, 1]: with a clean warm-up the bins span [1 - pad, 1 + pad].
    f = make(declared=(1.0, 1.0), warmup=50)
    for obs, act, _ in PAIRS:
        f.filter(obs, act, 1.0, obs, False)
    while f.low is None:
        f.filter(PAIRS[0][0], 0, 1.0, PAIRS[0][0], False)
    assert (f.low, f.low + f.K * f.width) == (1.0 - DEGENERATE_PAD, 1.0 + DEGENERATE_PAD)
    assert f.filter(PAIRS[0][0], 0, -4.0, PAIRS[0][0], False) == (1.0, True)  # an AE corruption


def test_its_state_round_trips():
    a = make()
    run(a, 900, 0.1, seed=1)
    b = make()
    b.load_state(a.state())
    rest = list(stream(600, 0.1, seed=2))
    got_a = [a.filter(o, x, s, o, False) for o, x, _, s in rest]
    got_b = [b.filter(o, x, s, o, False) for o, x, _, s in rest]
    assert got_a == got_b and a.replaced == b.replaced > 0


def test_it_is_registered_with_its_options():
    cfg = make_config("duel", env="CartPole-v1", defence="drc", drc_bins=8, drc_warmup=10, drc_tolerance=2)
    f = build_defence(cfg, spaces.Box(-1, 1, (4,)), spaces.Discrete(2), DefenceContext(env="CartPole-v1"))
    assert isinstance(f, DRCFilter) and f.K == 8 and f.warmup == 10 and f.declared[:2] == (1.0, 1.0)
    assert f.tolerance == 2


@pytest.mark.parametrize(
    "flags, message",
    [
        ("--drc_bins 1", "--drc_bins 1: must be >= 2"),
        ("--drc_lr 0", "--drc_lr 0: must be > 0"),
        ("--drc_tolerance -1", "--drc_tolerance -1: must be >= 0"),
        ("--reward_low 2 --reward_high 1", "--reward_low 2 must be below --reward_high 1"),
    ],
)
def test_bad_drc_options_are_one_line(flags, message, capsys, tmp_path):
    argv = ["duel", "--defence", "drc", *flags.split(), "--dry_run", "--data_dir", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_no_range_to_start_from_is_refused():
    cfg = make_config("td3", env="Pendulum-v1", defence="drc", drc_warmup=0)
    with pytest.raises(Exception, match="Pendulum-v1 has no declared per-step reward range and no warm-up"):
        check_defence_values(cfg, DefenceContext(env="Pendulum-v1"))
    check_defence_values(make_config("td3", env="Pendulum-v1", defence="drc"), DefenceContext())


def test_a_resumed_drc_run_equals_an_uninterrupted_one(tmp_path):
    # Paced AE on CartPole: the warm-up is mostly clean, so the corruptions after it are replaced.
    opts = dict(env="CartPole-v1", epochs=3, steps_per_epoch=200, update_after=64, num_test_episodes=1)
    opts.update(verbose=False, checkpoint_every=1, attack="ae", B=5.0, C=60, pacing="uniform")
    opts.update(defence="drc", drc_warmup=100, drc_fit_every=10)

    def stop_in_epoch_2(epoch, row):
        if epoch == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train("duel", output_dir=str(tmp_path / "r"), callbacks=Callbacks(on_epoch=stop_in_epoch_2), **opts)
    train("duel", output_dir=str(tmp_path / "r"), **opts)  # resumes from its checkpoint of epoch 1
    train("duel", output_dir=str(tmp_path / "u"), **opts)
    a, b = read_progress(str(tmp_path / "r")), read_progress(str(tmp_path / "u"))
    assert list(a) == list(b) and a["DefenceChanged"].sum() > 0
    for col in a:
        if col not in TIME_COLUMNS:
            np.testing.assert_array_equal(a[col], b[col], err_msg=col)
    ra, ua = (json.load(open(tmp_path / d / "summary.json")) for d in ("r", "u"))
    defended = {k: v for k, v in ra.items() if k.startswith("defence_")}
    assert defended == {k: v for k, v in ua.items() if k.startswith("defence_")}
    assert defended["defence_caught"] > 0 and defended["defence_drc_bins"] == 20
