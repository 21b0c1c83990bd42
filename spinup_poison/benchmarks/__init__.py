"""The speed benchmarks: a learner's steps per second in the real loop, packs against solo runs,
devices (``bench``) and the attackers' per-step cost (``attacker_bench``). The alternatives the
speed work measured and did not keep are results in docs/benchmarks.md; their code is gone.
``python -m spinup_poison.bench`` runs the benchmark."""
