"""Running many runs: a grid's expansion, validation, packs, worker processes and Ray
(``grid``, ``validate``, ``ray_backend``), choosing a medium target policy (``medium``), the
same-buffer comparison with Stable-Baselines3 (``same_buffer``) and an env's per-step reward range
measured from a policy's steps (``bounds``). Below ``paper`` and ``cli``,
above ``algos``."""
