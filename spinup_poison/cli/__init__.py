"""The commands: the ALGO grid command (``algo``), the grid itself (``grid``), ``test_policy``,
``plot``, ``medium``, the MPI ranks' entry point (``mpi_entry``) and the benchmarks (``bench``,
``attacker_bench``). ``spinup_poison.run`` dispatches to them. Nothing below this layer imports it."""
