"""User defaults. Edit here, or set the environment variables named below."""

import os

# Where runs write: data/<exp_name>/<exp_name>_<variant>_s<seed>/.
DEFAULT_DATA_DIR = os.environ.get(
    "SPINUP_POISON_DATA", os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
)

# Use the short names of options (e.g. 'atk' for 'attack') when naming grid variants.
DEFAULT_SHORTHAND = True

# Processes used by `run --workers` when the flag is not given.
DEFAULT_WORKERS = 1
