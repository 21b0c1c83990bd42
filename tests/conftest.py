import os

import pytest
import torch

torch.set_num_threads(1)
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(autouse=True)
def denormals_kept():
    """Every test starts with denormals kept (hypothesis refuses to run otherwise); the code under
    test must restore the setting itself (tests/test_cli.py checks that a run does)."""
    torch.set_flush_denormal(False)
    yield


@pytest.fixture
def fast_dqn():
    """Options for a quick DQN run on CartPole (a few hundred steps)."""
    return dict(env="CartPole-v1", epochs=2, steps_per_epoch=300, num_test_episodes=2, verbose=False)
