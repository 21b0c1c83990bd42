"""The reproduction study: every figure and table of the paper as an item of grids at three
scales (``plan``), the verdict rules that test its claims (``rules``), the runtime that plans,
trains and collects an item (``runner``), the measured speeds behind its CPU-hours (``speeds``)
and the report (``report``). Only ``cli`` and the dispatchers import it."""
