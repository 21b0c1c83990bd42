"""spinup-poison: reward-poisoning attacks on online deep RL, in plain PyTorch."""

__version__ = "0.1.0"
