"""The commands, argv to a call and nothing more: the ALGO grid command (``algo``), ``paper``,
``same_buffer``, ``medium``, ``bounds``, ``test_policy``, ``plot`` and the MPI ranks' entry point
(``mpi_entry``). ``spinup_poison.run`` dispatches to them. Nothing below this layer imports it."""
