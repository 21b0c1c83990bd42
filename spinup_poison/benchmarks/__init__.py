"""The speed benchmarks: a learner's steps per second in the real loop, packs against solo runs,
devices (``bench``), the attackers' per-step cost (``attacker_bench``) and the alternatives the
speed work measured (``approaches``). ``python -m spinup_poison.bench`` runs them."""
