"""The reproduction study: every figure and table of the paper as an item of grids at three
scales (``plan``: what an item declares, and the registry of items), one module per item
(``items``: its grids, printed values, claims and extra tables), the verdict rules that test its
claims (``rules``), the runtime that plans, trains and collects an item (``runner``), its tables
and figures (``figures``), the measured speeds behind its CPU-hours (``speeds``) and the report
(``report``). Only ``cli`` and the dispatchers import it. Importing it registers the built-in items."""

from spinup_poison.paper import items  # noqa: F401 (registers the built-in items, in their order)
