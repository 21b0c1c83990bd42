"""Running many runs: a grid's expansion, validation, packs, worker processes and Ray
(``grid``, ``validate``, ``ray_backend``), choosing a medium target policy (``medium``) and the
same-buffer comparison with Stable-Baselines3 (``same_buffer``). Below ``paper`` and ``cli``,
above ``algos``."""
